"""Classical stabilisers as policies: LQR with a Kalman estimator, and pole placement (paper §IV.B).

Both are designed on the linear model of the env's α0 and aerodynamic model and implement the
Stable-Baselines3 interface ``predict(obs, state, episode_start, deterministic) -> (action,
state)``, so ``stable_baselines3.common.evaluation.evaluate_policy`` and the region maps take
them unchanged. They see what the env observes: for the lag models only (β, p, r, φ) and the
applied deflections, so the unmeasurable C_l,d, C_n,d come from a Kalman estimator
(x̂̇ = A x̂ + B u + L (y − C x̂), paper §IV.B.2); the derivative model is fully measured
(C = I₄) and needs none. The control law u = K x̂ is saturated to the actuator range (the
"saturated control laws" of the paper's attraction regions); amplitude and rate limits are
then applied by the env's actuators, the same as for every agent.
"""

from __future__ import annotations

import control
import numpy as np
from scipy.linalg import solve_continuous_lyapunov

from highalpha_env.analysis.controllability import unstable_subspace
from highalpha_env.dynamics import foh_discretize

#: closed-loop poles of the paper at α0 = 40° (§IV.B.3), 1/s
PAPER_POLES = {
    "unsteady": (complex(-0.49, 2.1), complex(-0.49, -2.1), -1.41, -0.02, -1.202, -1.825),
    "derivative": (complex(-0.49, 2.1), complex(-0.49, -2.1), -1.41, -0.02),
}


def min_energy_lqr(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The paper's minimum-energy regulator: Q = 0, R = I, K = −BᵀP with AᵀP + PA − PBBᵀP = 0.

    With Q = 0 the Hamiltonian has eigenvalues ±λᵢ(A) and general ARE solvers are poorly
    conditioned (the stable part of the solution is exactly zero). It is obtained robustly on
    the unstable left-invariant subspace instead: with z = Wᵤᵀx, ż = Λz + βu (Λ anti-stable),
    P = Wᵤ Pᵤ Wᵤᵀ and ΛᵀPᵤ + PᵤΛ − PᵤββᵀPᵤ = 0. Multiplying by X = Pᵤ⁻¹ on both sides gives the
    Lyapunov equation ΛX + XΛᵀ = ββᵀ, whose solution is positive definite when (Λ, β) is
    controllable. The closed loop keeps every stable eigenvalue of A and mirrors the unstable
    ones (λ → −λ̄).

    Parameters
    ----------
    A, B : arrays (n, n), (n, m)

    Returns
    -------
    K : (m, n) array, u = K x
    P : (n, n) array
    """
    sub = unstable_subspace(A, B)
    n = A.shape[0]
    if sub.dim == 0:
        return np.zeros((B.shape[1], n)), np.zeros((n, n))
    X = solve_continuous_lyapunov(sub.Lam, sub.beta @ sub.beta.T)
    if np.linalg.cond(X) > 1e12:
        raise ValueError("the unstable modes are not controllable with these inputs: "
                         "the minimum-energy LQR does not exist")
    P = sub.W @ np.linalg.inv(X) @ sub.W.T
    P = 0.5 * (P + P.T)
    return -B.T @ P, P


def lqr_gain(A, B, Q=None, R=None) -> np.ndarray:
    """LQR state feedback u = K x: minimum-energy (paper) when Q is None, else python-control ``lqr``."""
    if Q is None:
        if R is not None:
            raise ValueError("R without Q: the paper's minimum-energy LQR uses R = I; pass Q too")
        return min_energy_lqr(A, B)[0]
    R = np.eye(B.shape[1]) if R is None else np.asarray(R, float)
    K, _, _ = control.lqr(A, B, np.asarray(Q, float), R)
    return -np.asarray(K)


def kalman_gain(A, C, Qn=None, Rn=None) -> np.ndarray:
    """Steady-state Kalman estimator gain L (python-control ``lqe``).

    Process noise enters every state (G = I) with intensity Qn (default I) and measurement
    noise has intensity Rn (default I), the paper's Qn = I, Rn = I. G = I gives the
    unmeasured lag states their own noise, so the filter corrects them from the residual.
    """
    n, p = A.shape[0], C.shape[0]
    Qn = np.eye(n) if Qn is None else np.asarray(Qn, float)
    Rn = np.eye(p) if Rn is None else np.asarray(Rn, float)
    L, _, _ = control.lqe(A, np.eye(n), C, Qn, Rn)
    return np.asarray(L)


def place_gain(A, B, poles) -> np.ndarray:
    """Pole placement u = K x (python-control ``place``) with a clear error for bad poles."""
    poles = np.asarray(poles, complex)
    n, m = B.shape
    if len(poles) != n:
        raise ValueError(f"need {n} poles for the {n}-state model, got {len(poles)}")
    for p in poles:
        if abs(p.imag) > 1e-12 and not np.any(np.isclose(poles, p.conjugate())):
            raise ValueError(f"pole {p} has no complex conjugate among the poles")
        mult = int(np.sum(np.isclose(poles, p)))
        if mult > m:
            raise ValueError(f"pole {p} repeated {mult} times, more than rank B = {m} allows")
    try:
        K = -np.asarray(control.place(A, B, poles))
    except Exception as e:  # python-control/scipy raise ValueError or LinAlgError
        raise ValueError(f"poles {np.round(poles, 4).tolist()} cannot be placed: {e}") from None
    # an uncontrollable mode keeps its open-loop eigenvalue whatever K is: check the result
    got = np.sort_complex(np.linalg.eigvals(A + B @ K))
    want = np.sort_complex(poles)
    if not np.allclose(got, want, rtol=1e-4, atol=1e-6):
        raise ValueError(f"(A, B) is not controllable enough to place {np.round(want, 4).tolist()}: "
                         f"closed-loop poles came out {np.round(got, 4).tolist()}")
    return K


def paper_poles(model: str, V: float, V40: float) -> tuple:
    """Closed-loop poles for pole placement at any α0.

    At α0 = 40° the paper's poles (§IV.B.3). Elsewhere the same poles scaled by V(α0)/V(40°):
    the aerodynamic time scale is b/2V, so this keeps the same non-dimensional closed-loop
    dynamics (t̂ = 2tV/b) across the α0 range. Models with other lag states than the
    unsteady model's two take the derivative model's four poles plus the unsteady lag poles.
    """
    base = PAPER_POLES["unsteady" if model in ("unsteady", "nonlinear") else "derivative"]
    return tuple(p * V / V40 for p in base)


class LinearPolicy:
    """A linear output-feedback controller (estimator + state feedback) as an SB3-style policy.

    Parameters
    ----------
    env : gymnasium.Env or BatchedLatDir
        A ``HighAlphaLatDir-v0`` env (wrapped or not) or its batched core: the dynamics,
        observation layout and action scaling are read from it.
    K : (m_used, n) array
        State feedback u = K x̂ in rad for the env's used inputs.
    L : (n, 4) array or None
        Estimator gain; None when the state is measured (derivative model).
    """

    def __init__(self, env, K, L=None, name="linear"):
        u = env_core(env)
        self.name = name
        self.dyn = u.dyn
        self.dt = u.dt
        self.n = self.dyn.n
        self.K = np.asarray(K, float)
        self.u_scale = float(u.command_scale_rad)
        self.obs_layout = u.observation_names
        self._y = _index(self.obs_layout, ("beta", "p", "r", "phi"))
        self._d = _index(self.obs_layout, ("delta_t", "delta_a"))
        self._full = [self.obs_layout.index(s) for s in self.dyn.state_names] \
            if all(s in self.obs_layout for s in self.dyn.state_names) else None
        self.L = None if (L is None or self._full is not None) else np.asarray(L, float)
        if self._full is None and self.L is None:
            raise ValueError("the env does not observe every state and no estimator gain L was given")
        if self.L is not None:
            C = np.eye(4, self.n)
            # estimator driven by ramps of the applied deflection and of the measurement
            Phi, G0, G1 = foh_discretize(self.dyn.A - self.L @ C, np.hstack([self.dyn.B, self.L]), self.dt)
            self._PhiT, self._G0T, self._G1T = Phi.T.copy(), G0.T.copy(), G1.T.copy()
        self._xhat = None
        self._last = None  # (δ, y) of the previous observation

    # -------------------------------------------------------------- SB3 interface
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Action for an observation or a batch (N, obs_dim); see the class docstring.

        ``state`` (optional) is the estimator state returned by a previous call; without it
        the policy keeps its own. ``episode_start`` (N,) resets the estimator of those rows.
        """
        obs = np.asarray(observation, float)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        y, d = obs[:, self._y], obs[:, self._d]
        if self._full is not None:
            xhat = obs[:, self._full]
        else:
            xhat = self._estimate(y, d, state, episode_start)
        u = xhat @ self.K.T
        act = np.clip(u / self.u_scale, -1.0, 1.0).astype(np.float32)
        out = act[0] if single else act
        return out, (None if self._full is not None else self._xhat.copy())

    def _estimate(self, y, d, state, episode_start):
        N = y.shape[0]
        yd = np.hstack([d, y])
        if state is not None:
            self._xhat = np.atleast_2d(np.asarray(state, float)).copy()
        fresh = self._xhat is None or self._xhat.shape[0] != N or (self._last is None and state is None)
        if fresh:
            self._xhat = np.zeros((N, self.n))
            self._xhat[:, :4] = y
        elif self._last is not None:
            self._xhat = self._xhat @ self._PhiT + self._last @ self._G0T + yd @ self._G1T
        if episode_start is not None and not fresh:
            es = np.asarray(episode_start, bool).reshape(-1)
            if es.any():
                self._xhat[es] = 0.0
                self._xhat[es, :4] = y[es]
        self._last = yd
        return self._xhat

    def reset(self):
        """Forget the estimator state (the next call starts from the measured states)."""
        self._xhat = None
        self._last = None


def _index(names, wanted):
    """Positions of ``wanted`` in ``names``, as a slice when contiguous (a view, no copy)."""
    idx = [names.index(s) for s in wanted]
    return slice(idx[0], idx[-1] + 1) if idx == list(range(idx[0], idx[0] + len(idx))) else idx


def env_core(env):
    """The :class:`~highalpha_env.env.BatchedLatDir` behind a (wrapped) env, or the core itself."""
    env = getattr(env, "unwrapped", env)
    return getattr(env, "core", env)


def _design_matrices(env):
    u = env_core(env)
    return u.dyn.A, u.dyn.B[:, list(u.input_indices)]


def bryson_weights(env) -> tuple[np.ndarray, np.ndarray]:
    """Bryson's rule on the env's scales: Q = diag(1/x_max²) on (β, p, r, φ) with x_max the
    departure limits (:data:`highalpha_env.env.DEPARTURE`), 0 on the lag states; R = I/δ_max².
    """
    from highalpha_env.env import DEPARTURE
    u = env_core(env)
    xmax = np.radians([DEPARTURE["beta_deg"], DEPARTURE["p_dps"], DEPARTURE["r_dps"], DEPARTURE["phi_deg"]])
    Q = np.zeros((u.dyn.n, u.dyn.n))
    Q[:4, :4] = np.diag(xmax ** -2.0)
    R = np.eye(len(u.input_indices)) / u.command_scale_rad ** 2
    return Q, R


def LQRPolicy(env, Q=None, R=None, Qn=None, Rn=None, weights: str = "paper") -> LinearPolicy:
    """LQR state feedback plus a Kalman estimator (Qn = I, Rn = I) when the lag states are not
    observed.

    ``weights="paper"`` (default): the paper's minimum-energy regulator (Q = 0, R = I), which
    only mirrors the unstable eigenvalues and leaves every stable mode at its open-loop speed.
    ``weights="bryson"``: :func:`bryson_weights`, a regulator of the whole rigid-body state.
    Explicit ``Q``, ``R`` override both.
    """
    A, B = _design_matrices(env)
    if Q is None and weights == "bryson":
        Q, R = bryson_weights(env)
    elif weights not in ("paper", "bryson"):
        raise ValueError(f"weights {weights!r}: allowed 'paper' (Q = 0, R = I) or 'bryson'")
    K = lqr_gain(A, B, Q, R)
    L = kalman_gain(A, np.eye(4, A.shape[0]), Qn, Rn) if A.shape[0] > 4 else None
    return LinearPolicy(env, K, L, name="lqr" if weights == "paper" and Q is None else "lqr-bryson")


def PolePlacementPolicy(env, poles=None, Qn=None, Rn=None) -> LinearPolicy:
    """Pole placement (python-control ``place``) with the paper's poles (:func:`paper_poles`)
    or ``poles``, plus the same Kalman estimator as :func:`LQRPolicy`."""
    u = env_core(env)
    A, B = _design_matrices(env)
    if poles is None:
        if A.shape[0] not in (4, 6):
            raise ValueError(f"no paper poles for a {A.shape[0]}-state model: pass poles")
        V40 = u.dyn.aircraft.trim(40.0).V
        poles = paper_poles("unsteady" if A.shape[0] == 6 else "derivative", u.dyn.fc.V, V40)
    K = place_gain(A, B, poles)
    L = kalman_gain(A, np.eye(4, A.shape[0]), Qn, Rn) if A.shape[0] > 4 else None
    return LinearPolicy(env, K, L, name="place")
