"""Fit a coefficient's model per α group; Fourier derivatives and the two-step regression.

Model (see :mod:`highalpha_env.sysid.effects`)::

    C(t) = Σ θ_j x_j(t) + C_d(t),   dC_d/dt̂ = k0 + λ (u − C_d),   u = C_β,d β [+ C_β3 β³]

Estimation, per coefficient and α group, minimising the output error of eq. (7),
Φ = 1/(m(n+1)) Σ_runs Σ_samples (C_exp − C_mod)², i.e. the mean squared residual over all
samples of the group (the reported ``rms`` is √Φ):

1. *Linear in the parameters* (static, rotary, control, attached β³): ordinary least
   squares — the equation error and the output error coincide because no measured output is
   a regressor.
2. *Linear lag* (eq. 3): for fixed τ the lag state is linear in its input gains and in its
   initial value per run, C_d = Σ_j C_j F_τ[w_j] + Σ_runs C_d0 e^{−t̂/τ} (F_τ the lag
   filter from zero, exact for inputs linear between samples), so C is linear in everything
   but τ. τ is *profiled*: RSS(τ) on a log grid, then a bounded 1-D refinement
   (:func:`scipy.optimize.minimize_scalar`) around the best grid point. The initial value
   of the lag state of every run is estimated, not assumed zero (a wind-tunnel record starts
   in mid-oscillation).
3. *Nonlinear lag* (``hysteresis``: eq. 6, ``lag_sideslip``: Fig. 7): output error (eq. 7)
   by :func:`scipy.optimize.least_squares` over the lag parameters and initial values, the
   instantaneous parameters projected out (variable projection), started from the linear-lag
   fit.

The lag filter over one sample step h (in t̂) with the input linear between samples and a
frozen rate λ (1/τ for eq. 3) is exact::

    c₁ = a c₀ + (φ₁ − a) u₀ + (1 − φ₁) u₁ + k0 h φ₁,  a = e^{−λh},  φ₁ = (e^{z} − 1)/z, z = −λh

(integrate dc/dt̂ = λ(u − c) + k0 with u(s) = u₀ + (u₁ − u₀)s/h). Taking the input linear
between samples attenuates a sinusoid sampled n times per period by (2π/n)²/12 (1.5e-4 at
150 samples per period), which C_β,d absorbs: far below identification accuracy. For eq. (6) λ depends on
ΔC; it is frozen at the step's midpoint value from an Euler predictor (second order), and
for τ(|β|) at the midpoint sideslip.

Standard errors: from the Jacobian J of the model output with respect to all parameters
(∂/∂τ by central differences), cov = σ² (JᵀJ)⁻¹ · N/N_eff, with σ² = RSS/(N − p) and the
effective sample size N_eff of :func:`effective_samples` correcting for coloured residuals.

Fourier derivatives (eq. 4): in a forced oscillation at ω the fundamental Fourier phasors of
C, β and the rate q̂ (p̂ in roll, r̂ in yaw) satisfy C₁ = C_in β₁ + C_out q̂₁ with real
in-phase (per β) and out-of-phase (per q̂) derivatives: two real equations, two unknowns.
The two-step regression (eq. 5) then gives τ from their k dependence: for the lag model
C_in = C_β,att + C_β,d f, f = 1/(1 + τ²k²) and (DESIGN.md)
roll: C_out = C_p,att − τ sin α0 · C_β,d f  ⇒  C_out = −τ sin α0 · C_in + a0,
yaw:  C_out = C_r,att + τ cos α0 · C_β,d f  ⇒  C_out = +τ cos α0 · C_in + a0;
step 1 regresses C_out on C_in across k (slope → τ), step 2 regresses C_in on f(k)
(→ C_β,att, C_β,d) and a0 gives the attached rotary derivative.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares, minimize_scalar
from scipy.signal import lfilter, lfiltic

from .data import Measurements
from .effects import EFFECT_ORDER, ModelSpec, get_effect

TAU_GRID_POINTS = 32
MAX_NFEV = 30  # output-error iterations of the nonlinear lag fits (each one batched simulation)
_SMALL = 1e-12


class FitError(ValueError):
    """A model cannot be fitted to a group (too few samples, unusable effect)."""


# ---------------------------------------------------------------------- signals of one group
@dataclass
class GroupSignals:
    """Concatenated signals of the runs of one α group (rad, p̂, r̂, t̂)."""

    group: object
    alpha_deg: float
    run_names: list
    run_index: list
    slices: list
    beta: np.ndarray
    p_hat: np.ndarray
    r_hat: np.ndarray
    delta_a: np.ndarray | None
    t_hat: np.ndarray
    h: list  # per run, (n_r − 1,) steps in t̂
    uniform: list  # per run, bool
    y: dict  # coef -> (N,)
    beta_dot_sign: np.ndarray

    @property
    def n(self) -> int:
        return self.beta.size

    @property
    def n_runs(self) -> int:
        return len(self.slices)


def group_signals(meas: Measurements, group) -> GroupSignals:
    rows = meas.group_rows(group)
    slices, off = [], 0
    for i in group.runs:
        n = meas.runs[i].n
        slices.append(slice(off, off + n))
        off += n
    beta = meas.rad("beta")[rows]
    th = meas.t_hat[rows]
    hs, uni = [], []
    for s in slices:
        h = np.diff(th[s])
        hs.append(h)
        # uniform to 1e-4 (clock jitter, rounding in the file): using the mean step changes the
        # filter coefficients by O(1e-4 h/τ), far below any measurement noise
        uni.append(bool(h.size == 0 or np.ptp(h) <= 1e-4 * np.mean(h)))
    bdot = np.zeros_like(beta)
    for s in slices:
        bdot[s] = np.gradient(beta[s], th[s])
    return GroupSignals(
        group=group, alpha_deg=group.alpha_deg, run_names=[meas.runs[i].name for i in group.runs],
        run_index=list(group.runs), slices=slices, beta=beta, p_hat=meas.p_hat[rows],
        r_hat=meas.r_hat[rows], delta_a=meas.rad("delta_a")[rows] if meas.has("delta_a") else None,
        t_hat=th, h=hs, uniform=uni, y={c: meas.columns[c][rows] for c in meas.coefficients},
        beta_dot_sign=np.sign(bdot))


# ---------------------------------------------------------------------- lag filter (eq. 3)
def _phi1(z):
    """(e^z − 1)/z, stable at z → 0."""
    small = np.abs(z) < 1e-7
    zs = np.where(small, 1.0, z)
    return np.where(small, 1.0 + 0.5 * z, np.expm1(zs) / zs)


def foh_coefficients(h, lam):
    """Exact one-step coefficients (a, b0, b1, h φ₁) of dc/dt̂ = λ(u − c) + k0 (module docstring)."""
    z = -np.asarray(lam) * np.asarray(h)
    a = np.exp(z)
    p1 = _phi1(z)
    return a, p1 - a, 1.0 - p1, np.asarray(h) * p1


def lag_filter(sig: GroupSignals, u: np.ndarray, tau: float) -> np.ndarray:
    """Response of τ dc/dt̂ + c = u from c = 0 at each run's start, exact for u linear between samples.

    Parameters
    ----------
    sig : GroupSignals
    u : (N,) array
        Input over the group's concatenated runs.
    tau : float
        Time constant in t̂, > 0.
    """
    out = np.empty_like(u)
    for s, h, uni in zip(sig.slices, sig.h, sig.uniform):
        ur = u[s]
        out[s.start] = 0.0
        if ur.size < 2:
            continue
        if uni:
            a, b0, b1, _ = foh_coefficients(float(np.mean(h)), 1.0 / tau)
            zi = lfiltic([b1, b0], [1.0, -a], y=[0.0], x=[ur[0]])
            out[s.start + 1:s.stop] = lfilter([b1, b0], [1.0, -a], ur[1:], zi=zi)[0]
        else:
            a, b0, b1, _ = foh_coefficients(h, 1.0 / tau)
            c = 0.0
            seg = out[s]
            for k in range(h.size):
                c = a[k] * c + b0[k] * ur[k] + b1[k] * ur[k + 1]
                seg[k + 1] = c
    return out


def free_response(sig: GroupSignals, tau: float) -> np.ndarray:
    """(N, R) columns e^{−t̂/τ} on each run's rows (zero elsewhere): the lag's initial-value response."""
    E = np.zeros((sig.n, sig.n_runs))
    for j, s in enumerate(sig.slices):
        E[s, j] = np.exp(-sig.t_hat[s] / tau)
    return E


# ---------------------------------------------------------------------- effective samples
def effective_samples(res: np.ndarray, slices) -> float:
    """Effective number of independent samples of a residual, N / (1 + 2 Σ_{k<K} ρ_k).

    ρ_k is the lag-k autocorrelation pooled over the runs (autocovariances summed over runs,
    by FFT), and the sum stops before the first lag K with ρ_K ≤ 0 (Bretherton et al. 1999,
    J. Climate 12, the "integral time scale" estimator). White residuals give N_eff ≈ N;
    smooth, coloured model error gives N_eff of the order of the number of independent
    stretches. Never more than N.
    """
    n_tot = sum(s.stop - s.start for s in slices)
    maxlag = max(1, min(s.stop - s.start for s in slices) // 4)
    acov = np.zeros(maxlag + 1)
    for s in slices:
        x = res[s] - res[s].mean()
        n = x.size
        m = 1 << int(math.ceil(math.log2(2 * n)))
        f = np.fft.rfft(x, m)
        ac = np.fft.irfft(f * np.conj(f), m)[:maxlag + 1]
        acov += ac
    if acov[0] <= 0:
        return float(n_tot)
    rho = acov / acov[0]
    nonpos = np.flatnonzero(rho[1:] <= 0)
    K = int(nonpos[0]) + 1 if nonpos.size else maxlag + 1
    factor = 1.0 + 2.0 * float(np.sum(rho[1:K]))
    return float(n_tot / max(factor, 1.0))


# ---------------------------------------------------------------------- result of one fit
@dataclass
class GroupFit:
    """One coefficient's model fitted in one α group.

    Attributes
    ----------
    coefficient : str
    alpha_deg : float
    effects : list of str
    params : dict
        Parameter values (derivatives per rad, τ in t̂, ψ in deg).
    se : dict
        Standard errors of ``params`` (NaN where not identified).
    lag_initial : dict
        Estimated initial lag state per run.
    n : int
        Samples.
    n_params : int
        Parameters estimated (including lag initial values).
    rss : float
        Σ residual², the numerator of eq. (7).
    n_eff : float
        Effective samples of the residual (:func:`effective_samples`).
    residual, model : (N,) arrays
        C_exp − C_mod and C_mod on the group's samples.
    notes : list of str
        Things the user should know (parameters not identified, τ at a search bound).
    tau_profile : tuple of arrays or None
        (τ grid, RSS) of the profile, for plots.
    """

    coefficient: str
    alpha_deg: float
    effects: list
    params: dict
    se: dict
    lag_initial: dict
    n: int
    n_params: int
    rss: float
    n_eff: float
    residual: np.ndarray = field(repr=False)
    model: np.ndarray = field(repr=False)
    notes: list = field(default_factory=list)
    tau_profile: tuple | None = field(default=None, repr=False)

    @property
    def rms(self) -> float:
        """√Φ of eq. (7) over this group's samples."""
        return math.sqrt(self.rss / self.n)


# ---------------------------------------------------------------------- the model of one group
class _Problem:
    """The design of one coefficient in one group: instantaneous columns and lag inputs."""

    def __init__(self, sig: GroupSignals, coef: str, effects: list):
        self.sig, self.coef = sig, coef
        self.effects = [get_effect(e) for e in effects]
        names = {e.name for e in self.effects}
        for e in self.effects:
            for req in e.requires:
                if req not in names:
                    raise FitError(f"{coef} at alpha {sig.alpha_deg:.1f} deg: effect {e.name!r} needs {req!r}")
            if e.needs_column == "delta_a" and sig.delta_a is None:
                raise FitError(f"{coef} at alpha {sig.alpha_deg:.1f} deg: effect 'control' needs a delta_a column")
        self.lagged = "lag" in names
        self.nonlinear = any(e.nonlinear for e in self.effects)
        self.y = sig.y[coef]
        inst = [c for e in self.effects for c in e.instantaneous(sig, self.lagged)]
        self.notes = []
        keep = []
        scale = max(float(np.max(np.abs(c))) for _, c in inst) if inst else 1.0
        for name, col in inst:
            if float(np.max(np.abs(col))) <= 1e-10 * scale:
                self.notes.append(f"{name}: its regressor is zero in every run of this group "
                                  f"(e.g. r̂ in roll-only tests); not identified")
            else:
                keep.append((name, col))
        self.inst_names = [n for n, _ in keep]
        self.X = np.column_stack([c for _, c in keep]) if keep else np.zeros((sig.n, 0))
        self.lag_names = [n for e in self.effects for n, _ in e.lag_inputs(sig, self.lagged)]
        self.W = [c for e in self.effects for _, c in e.lag_inputs(sig, self.lagged)]
        self.nl_names = [n for e in self.effects for n in e.nonlinear_parameters()]
        self.Q, self.Wq = _orthonormal(self.X)
        self.y_perp = self.y - self.Q @ (self.Q.T @ self.y)
        n_par = self.X.shape[1] + (1 + len(self.W) + sig.n_runs if self.lagged else 0) + len(self.nl_names)
        if sig.n <= n_par:
            raise FitError(
                f"{coef} at alpha {sig.alpha_deg:.1f} deg (runs {', '.join(sig.run_names)}): {sig.n} samples "
                f"for {n_par} parameters of {', '.join(e.name for e in self.effects)}; need more samples than parameters")

    def perp(self, M):
        """M minus its projection onto the instantaneous regressors."""
        return M - self.Q @ (self.Q.T @ M)

    def inst_solve(self, r):
        """Least-squares instantaneous parameters for the target r (X θ = Q Qᵀ r)."""
        return self.Wq @ (self.Q.T @ r)

    # ------------------------------------------------------------ linear lag, fixed τ
    def lag_columns(self, tau):
        cols = [lag_filter(self.sig, w, tau) for w in self.W]
        return np.column_stack(cols + [free_response(self.sig, tau)])

    def solve_tau(self, tau):
        """(RSS, θ_lag, L) for fixed τ: the lag columns L and their gains, the instantaneous
        parameters projected out (variable projection; :meth:`inst_solve` recovers them)."""
        L = self.lag_columns(tau)
        Lp = self.perp(L)
        th_l = _lsq(Lp, self.y_perp)
        r = self.y_perp - Lp @ th_l
        return float(r @ r), th_l, L

    def profile_tau(self):
        sig = self.sig
        hmed = float(np.median(np.concatenate(sig.h)))
        span = max(float(sig.t_hat[s][-1]) for s in sig.slices)
        lo, hi = max(0.25 * hmed, 1e-3), max(2.0 * span, 10 * hmed)
        grid = np.geomspace(lo, hi, TAU_GRID_POINTS)
        rss = np.array([self.solve_tau(t)[0] for t in grid])
        i = int(np.argmin(rss))
        a, b = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
        opt = minimize_scalar(lambda lt: self.solve_tau(math.exp(lt))[0], bounds=(math.log(a), math.log(b)),
                              method="bounded", options={"xatol": 1e-4})
        tau = math.exp(opt.x) if opt.fun <= rss[i] else float(grid[i])
        at_bound = i in (0, grid.size - 1)
        return tau, (grid, rss), at_bound, (lo, hi)

    # ------------------------------------------------------------ assemble a result
    def _finish(self, params_lin_vec, lag_vec, tau, Cd, extra, J, notes, profile=None):
        sig = self.sig
        model = (self.X @ params_lin_vec if self.X.shape[1] else 0.0) + Cd
        res = self.y - model
        rss = float(res @ res)
        n_par = J.shape[1]
        neff = effective_samples(res, sig.slices)
        sigma2 = rss / max(sig.n - n_par, 1)
        names = list(self.inst_names)
        values = list(params_lin_vec)
        if self.lagged:
            names += ["tau"] + self.lag_names
            values += [tau] + list(lag_vec[:len(self.W)])
            names += [f"C_d0[{r}]" for r in sig.run_names]
            values += list(lag_vec[len(self.W):])
            for k, v in extra.items():
                names.append(k)
                values.append(v)
        se = _standard_errors(J, sigma2, sig.n / neff)
        params, ses, init = {}, {}, {}
        for nm, v, s in zip(names, values, se):
            if nm.startswith("C_d0["):
                init[nm[5:-1]] = float(v)
            else:
                params[nm] = float(v)
                ses[nm] = float(s)
        for nm in _all_param_names(self.effects, self.lagged):
            params.setdefault(nm, math.nan)
            ses.setdefault(nm, math.nan)
        return GroupFit(self.coef, sig.alpha_deg, [e.name for e in self.effects], params, ses, init,
                        sig.n, n_par, rss, neff, res, model, self.notes + notes, profile)

    def fit_linear(self):
        th = self.inst_solve(self.y)
        return self._finish(th, None, None, 0.0, {}, self.X, [])

    def fit_lag(self):
        tau, prof, at_bound, (lo, hi) = self.profile_tau()
        rss, th_l, L = self.solve_tau(tau)
        Cd = L @ th_l
        th_i = self.inst_solve(self.y - Cd)
        eps = 1e-4
        dL = (self.lag_columns(tau * (1 + eps)) - self.lag_columns(tau * (1 - eps))) / (2 * eps * tau)
        J = np.column_stack([self.X, (dL @ th_l)[:, None], L])
        notes = []
        if at_bound:
            notes.append(f"tau = {tau:.3g} lies at the edge of the search range [{lo:.3g}, {hi:.3g}] t̂: "
                         f"the lag is not identified by these data")
        return self._finish(th_i, th_l, tau, Cd, {}, J, notes, prof)

    def fit(self, start: GroupFit | None = None):
        if not self.lagged:
            return self.fit_linear()
        if not self.nonlinear:
            return self.fit_lag()
        return _NonlinearLag(self).fit(start)


def _orthonormal(X):
    """Q with orthonormal columns spanning X and W with Q = X W, from the scaled Gram matrix.

    Tall-matrix factorisations (QR, SVD) run multi-threaded in LAPACK and are slow on a
    loaded machine; the n × n Gram matrix of a few regressors is cheap and, with column
    scaling, well enough conditioned (directions with eigenvalue < 1e-12 of the largest are
    dropped: not identified).
    """
    if X.shape[1] == 0:
        return np.zeros((X.shape[0], 0)), np.zeros((0, 0))
    s = np.sqrt(np.einsum("ij,ij->j", X, X))
    s[s == 0] = 1.0
    w, V = np.linalg.eigh((X / s).T @ (X / s))
    keep = w > w.max() * 1e-12
    W = (V[:, keep] / np.sqrt(w[keep])) / s[:, None]
    return X @ W, W


def _lsq(A, y):
    """Least squares by the column-scaled normal equations (A tall and thin); min-norm if singular."""
    s = np.sqrt(np.einsum("ij,ij->j", A, A))
    s[s == 0] = 1.0
    As = A / s
    G = As.T @ As
    b = As.T @ y
    w, V = np.linalg.eigh(G)
    tol = w.max() * 1e-13 if w.size else 0.0
    inv = np.where(w > tol, 1.0 / np.where(w > tol, w, 1.0), 0.0)
    return (V @ (inv * (V.T @ b))) / s


def _all_param_names(effects, lagged):
    out = []
    for e in effects:
        if e.name == "static":
            out += ["C0", "C_beta"]
        elif e.name == "rotary":
            out += ["C_p", "C_r"]
        elif e.name == "control":
            out += ["C_da"]
        elif e.name == "lag":
            out += ["tau", "C_beta_d"]
        elif e.name == "static_nonlinear":
            out += ["C_beta3"]
        else:
            out += list(e.nonlinear_parameters())
    return out


def _standard_errors(J, sigma2, inflation):
    if J.shape[1] == 0:
        return np.zeros(0)
    # column scaling keeps the normal matrix well conditioned; a direction with a (numerically)
    # zero eigenvalue is not identified and gives NaN for every parameter it involves
    s = np.sqrt(np.einsum("ij,ij->j", J, J))
    s[s == 0] = 1.0
    Js = J / s
    w, V = np.linalg.eigh(Js.T @ Js)
    tol = max(w.max(), 0.0) * 1e-12
    inv = np.where(w > tol, 1.0 / np.where(w > tol, w, 1.0), np.inf)
    with np.errstate(invalid="ignore"):
        contrib = np.where(V ** 2 > 1e-8, (V ** 2) * inv[None, :], 0.0)
    var = np.sum(contrib, axis=1) * sigma2 * inflation / s ** 2
    var = np.where(np.isfinite(var), var, np.nan)
    return np.sqrt(var)


# ---------------------------------------------------------------------- nonlinear lag (eq. 6, Fig. 7)
class _NonlinearLag:
    """Output-error fit (eq. 7) of eq. (6) / Fig. 7 by least squares with variable projection."""

    def __init__(self, prob: _Problem):
        self.p = prob
        sig = prob.sig
        self.hyst = "hysteresis" in {e.name for e in prob.effects}
        self.side = "lag_sideslip" in {e.name for e in prob.effects}
        R = sig.n_runs
        L = max(s.stop - s.start for s in sig.slices)
        self.R, self.L = R, L
        self.mask = np.zeros((R, L), bool)
        pad = lambda v: np.stack([np.concatenate([v[s], np.full(L - (s.stop - s.start), v[s][-1])])  # noqa: E731
                                  for s in sig.slices])
        for j, s in enumerate(sig.slices):
            self.mask[j, :s.stop - s.start] = True
        self.W = np.stack([pad(w) for w in prob.W])  # (m, R, L)
        self.B = pad(sig.beta)
        self.Bmid = 0.5 * (self.B[:, 1:] + self.B[:, :-1])
        self.H = np.stack([np.concatenate([h, np.zeros(L - 1 - h.size)]) for h in sig.h])  # (R, L-1)
        self.bmax = float(np.max(np.abs(sig.beta)))
        self.m = len(prob.W)
        # parameter layout: [log tau, C_in (m), (k0,k2,k3), (log ratio, psi1, dpsi), c0 (R)]
        self.n_shared = 1 + self.m + (3 if self.hyst else 0) + (3 if self.side else 0)
        self._cache = {}

    def unpack(self, T):
        """T: (S, P) parameter batch → dict of (S, 1) arrays and (S, R) initial values."""
        i = 0
        d = {"tau": np.exp(T[:, i:i + 1])}
        i += 1
        d["cin"] = T[:, i:i + self.m]
        i += self.m
        if self.hyst:
            d["k0"], d["k2"], d["k3"] = (T[:, i + j:i + j + 1] for j in range(3))
            i += 3
        if self.side:
            d["ratio"] = np.exp(T[:, i:i + 1])
            d["psi1"] = T[:, i + 1:i + 2]
            d["psi2"] = T[:, i + 1:i + 2] + T[:, i + 2:i + 3]
            i += 3
        d["c0"] = T[:, i:i + self.R]
        return d

    def tau_of(self, d, beta):
        """τ(|β|) of Fig. 7 for a batch: beta (R, K) → (S, R, K) (τ up to ψ1, τ2 beyond ψ2)."""
        tau = d["tau"][:, :, None]
        if not self.side:
            return np.broadcast_to(tau, (tau.shape[0],) + beta.shape)
        psi1, psi2 = d["psi1"][:, :, None], d["psi2"][:, :, None]
        s = np.clip((np.abs(beta)[None] - psi1) / (psi2 - psi1), 0.0, 1.0)
        # Fig. 7's transition from τ to τ2 between ψ1 and ψ2, in the C² quintic smoothstep form
        # of highalpha_env.aero.NonlinearLag.tau, so a fitted model means the same in the dynamics
        return tau * (1.0 + (d["ratio"][:, :, None] - 1.0) * s * s * s * (10.0 + s * (6.0 * s - 15.0)))

    def simulate(self, T):
        """Lag state for a parameter batch T (S, P): (S, R, L)."""
        d = self.unpack(T)
        S = T.shape[0]
        U = np.einsum("sj,jrk->srk", d["cin"], self.W)
        lam_mid = 1.0 / self.tau_of(d, self.Bmid)  # (S, R, L-1)
        C = np.empty((S, self.R, self.L))
        c = np.broadcast_to(d["c0"], (S, self.R)).copy()
        C[:, :, 0] = c
        H = self.H[None]
        if not self.hyst:
            a, b0, b1, _ = foh_coefficients(H, lam_mid)
            G = b0 * U[:, :, :-1] + b1 * U[:, :, 1:]
            for k in range(self.L - 1):
                c = a[:, :, k] * c + G[:, :, k]
                C[:, :, k + 1] = c
            return C
        # eq. (6) with λ frozen at the Euler-predicted midpoint; the exact step of the module
        # docstring rewritten as c₁ = u₁ + a (c₀ − u₀) + φ₁ (u₀ − u₁ + k0 h) to save operations
        k0, k2, k3 = d["k0"], d["k2"], d["k3"]
        lam_k = 1.0 / self.tau_of(d, self.B)
        Umid = 0.5 * (U[:, :, 1:] + U[:, :, :-1])
        Hh = np.broadcast_to(0.5 * H, lam_mid.shape)
        nH = np.broadcast_to(-H, lam_mid.shape)
        dU = U[:, :, :-1] - U[:, :, 1:] + k0[:, :, None] * H
        # iterate over time with views of (S, R) slices
        Uk = np.moveaxis(U, 2, 0)
        Um, Lk, Lm = np.moveaxis(Umid, 2, 0), np.moveaxis(lam_k, 2, 0), np.moveaxis(lam_mid, 2, 0)
        HH, NH, DU = np.moveaxis(Hh, 2, 0), np.moveaxis(nH, 2, 0), np.moveaxis(dU, 2, 0)
        exp, expm1 = np.exp, np.expm1
        with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
            for k in range(self.L - 1):
                dc = Uk[k] - c
                rate = k0 + (Lk[k] + (k2 + k3 * dc) * dc) * dc
                dcm = Um[k] - c - HH[k] * rate
                z = (Lm[k] + (k2 + k3 * dcm) * dcm) * NH[k]
                c = Uk[k + 1] - exp(z) * dc + (expm1(z) / z) * DU[k]
                C[:, :, k + 1] = c
        # padded steps (h = 0) give 0/0 after a run's end; those samples are masked out
        return C

    def flat(self, C):
        """(S, R, L) → (S, N) in the group's sample order."""
        return C[:, self.mask]

    def _evaluate(self, x):
        """Residual and unprojected ∂C_d/∂θ at x from one batched simulation (cached).

        The batch holds x, x + δ_j e_j for each shared parameter and x + δ on all initial
        values at once (each initial value acts on its own run only): forward differences.
        """
        key = x.tobytes()
        if self._cache.get("key") == key:
            return self._cache["r"], self._cache["D"]
        ns = self.n_shared
        steps = self.steps(x)
        T = np.repeat(x[None], ns + 2, axis=0)
        for j in range(ns):
            T[1 + j, j] += steps[j]
        T[ns + 1, ns:] += steps[ns:]
        F = self.flat(self.simulate(T))
        base = F[0]
        D = np.zeros((F.shape[1], x.size))
        for j in range(ns):
            D[:, j] = (F[1 + j] - base) / steps[j]
        dinit = F[ns + 1] - base
        for r, s in enumerate(self.p.sig.slices):
            D[s, ns + r] = dinit[s] / steps[ns + r]
        D = np.where(np.isfinite(D), D, 0.0)
        r = self.p.perp(self.p.y - base)
        r = np.where(np.isfinite(r), r, 1e3)
        self._cache = {"key": key, "r": r, "D": D, "Cd": base}
        return r, D

    def residual(self, x):
        return self._evaluate(x)[0]

    def dCd(self, x, steps=None):
        return self._evaluate(x)[1]

    def steps(self, x):
        typ = np.concatenate([[1.0], np.full(self.m, 0.01), [1e-3, 1.0, 10.0] if self.hyst else [],
                              [0.1, 0.05, 0.05] if self.side else [], np.full(self.R, 0.01)])
        return 1e-6 * np.maximum(np.abs(x), typ)

    def fit(self, start: GroupFit | None):
        p = self.p
        if start is None or "lag" not in start.effects or not math.isfinite(start.params.get("tau", math.nan)):
            base_effects = [e.name for e in p.effects if not e.nonlinear]
            start = _Problem(p.sig, p.coef, base_effects).fit()
        x0 = [math.log(start.params["tau"])]
        x0 += [start.params.get(n, 0.0) if math.isfinite(start.params.get(n, math.nan)) else 0.0
               for n in p.lag_names]
        lb = [-np.inf] * len(x0)
        ub = [np.inf] * len(x0)
        if self.hyst:
            x0 += [0.0, 0.0, 0.0]
            lb += [-np.inf] * 3
            ub += [np.inf] * 3
        if self.side:
            bm = max(self.bmax, 1e-6)
            x0 += [0.0, bm / 3, bm / 3]
            lb += [math.log(0.05), 0.0, 0.02 * bm]
            ub += [math.log(20.0), bm, 2 * bm]
        x0 += [start.lag_initial.get(r, 0.0) for r in p.sig.run_names]
        lb += [-np.inf] * self.R
        ub += [np.inf] * self.R
        x0 = np.array(x0, float)
        lb, ub = np.array(lb), np.array(ub)
        fin_l, fin_u = np.isfinite(lb), np.isfinite(ub)
        x0 = np.where(fin_l, np.maximum(x0, np.where(fin_l, lb, 0) + 1e-9), x0)
        x0 = np.where(fin_u, np.minimum(x0, np.where(fin_u, ub, 0) - 1e-9), x0)

        def jac(x):
            return -p.perp(self.dCd(x))

        sol = least_squares(self.residual, x0, jac=jac, bounds=(lb, ub), method="trf", x_scale="jac", tr_solver="lsmr",
                            max_nfev=MAX_NFEV, ftol=1e-8, xtol=1e-8)
        x = sol.x
        self._evaluate(x)
        Cd = self._cache["Cd"]
        th_i = p.inst_solve(p.y - Cd)
        D = self.dCd(x)
        d = self.unpack(x[None])
        # Jacobian columns in the reported parameters: ∂/∂τ = ∂/∂logτ / τ etc.
        Jn = D.copy()
        tau = float(d["tau"][0, 0])
        Jn[:, 0] /= tau
        extra = {}
        i = 1 + self.m
        if self.hyst:
            extra.update(k0=float(x[i]), k2=float(x[i + 1]), k3=float(x[i + 2]))
            i += 3
        if self.side:
            ratio = float(d["ratio"][0, 0])
            psi1, psi2 = float(d["psi1"][0, 0]), float(d["psi2"][0, 0])
            extra.update(tau2=ratio * tau, psi1_deg=math.degrees(psi1), psi2_deg=math.degrees(psi2))
            # reparametrise (log ratio, ψ1, Δψ) → (τ2, ψ1°, ψ2°): chain rule on the columns
            c_lr, c_p1, c_dp = D[:, i].copy(), D[:, i + 1].copy(), D[:, i + 2].copy()
            Jn[:, i] = c_lr / (ratio * tau)  # ∂/∂τ2 at fixed τ (log ratio = log τ2 − log τ)
            Jn[:, 0] -= c_lr / tau
            Jn[:, i + 1] = (c_p1 - c_dp) * math.pi / 180.0
            Jn[:, i + 2] = c_dp * math.pi / 180.0
        lag_vec = np.concatenate([x[1:1 + self.m], x[self.n_shared:]])
        # reorder columns: inst, tau, lag inputs, c0s, extras (the order _finish names them)
        cols = [Jn[:, 0:1], Jn[:, 1:1 + self.m], Jn[:, self.n_shared:], Jn[:, 1 + self.m:self.n_shared]]
        J = np.column_stack([p.X] + cols)
        notes = []
        if not sol.success or sol.status == 0:
            notes.append(f"output-error fit stopped after {sol.nfev} evaluations without converging")
        return p._finish(th_i, lag_vec, tau, Cd, extra, J, notes)


# ---------------------------------------------------------------------- fit of a whole file
class Fitter:
    """Fits per coefficient and α group, with a cache keyed by the effects (used by explain)."""

    def __init__(self, meas: Measurements):
        self.meas = meas
        self.groups = meas.groups()
        self.signals = [group_signals(meas, g) for g in self.groups]
        self._cache = {}

    def fit_group(self, coef: str, g: int, effects, start: GroupFit | None = None) -> GroupFit:
        key = (coef, g, tuple(effects))
        if key not in self._cache:
            if start is None and any(get_effect(e).nonlinear for e in effects):
                base = tuple(e for e in effects if not get_effect(e).nonlinear)
                start = self.fit_group(coef, g, base)
            try:
                self._cache[key] = _Problem(self.signals[g], coef, list(effects)).fit(start)
            except FitError as e:
                raise FitError(f"{self.meas.source}: {e}") from None
        return self._cache[key]

    def fit(self, spec: ModelSpec) -> "FitResult":
        fits = {c: [self.fit_group(c, g, spec.effects_in(c, g)) for g in range(len(self.groups))]
                for c in spec.coefficients}
        return FitResult(self.meas, spec, fits)


@dataclass
class FitResult:
    """Fits of every measured coefficient in every α group."""

    meas: Measurements
    spec: ModelSpec
    fits: dict  # coef -> list of GroupFit (one per group)

    def rms(self, coef: str) -> float:
        """√Φ (eq. 7) of ``coef`` over all samples."""
        fs = self.fits[coef]
        return math.sqrt(sum(f.rss for f in fs) / sum(f.n for f in fs))

    def residual(self, coef: str) -> np.ndarray:
        """Residual in the file's sample order."""
        out = np.empty(self.meas.n)
        for g, f in zip(self.meas.groups(), self.fits[coef]):
            out[self.meas.group_rows(g)] = f.residual
        return out

    def model(self, coef: str) -> np.ndarray:
        out = np.empty(self.meas.n)
        for g, f in zip(self.meas.groups(), self.fits[coef]):
            out[self.meas.group_rows(g)] = f.model
        return out

    def parameters_json(self) -> dict:
        out = {}
        for c in self.spec.coefficients:
            names = _all_param_names([get_effect(e) for e in self.spec.names(c)], True)
            rows = []
            for f in self.fits[c]:
                row = {"alpha": round(f.alpha_deg, 2)}
                for n in names:
                    row[n] = _num(f.params.get(n, math.nan))
                row["se"] = {n: _num(f.se.get(n, math.nan)) for n in names}
                row["effects"] = list(f.effects)
                if f.lag_initial:
                    row["lag_initial"] = {k: _num(v) for k, v in f.lag_initial.items()}
                row["rms"] = f.rms
                row["n"] = f.n
                if f.notes:
                    row["notes"] = list(f.notes)
                rows.append(row)
            out[c] = rows
        return out

    def to_json(self) -> dict:
        """The ``highalpha sysid fit`` JSON of DESIGN.md."""
        return {"effects": self.spec.to_json(),
                "rms": {c: self.rms(c) for c in self.spec.coefficients},
                "parameters": self.parameters_json()}

    def aero_model(self, aircraft=None, name: str = "fitted"):
        """This fit as an :class:`~highalpha_env.aero.AeroModel` (see :mod:`.model`)."""
        from .model import FittedAero
        return FittedAero.from_fit(self, aircraft=aircraft, name=name)


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def fit(meas: Measurements, effects="static,rotary") -> FitResult:
    """Fit the model ``effects`` (a :class:`ModelSpec` or its string) to measurements."""
    spec = effects if isinstance(effects, ModelSpec) else ModelSpec.parse(
        effects, meas.coefficients, len(meas.groups()), tuple(meas.columns))
    return Fitter(meas).fit(spec)


# ---------------------------------------------------------------------- Fourier derivatives (eq. 4)
def _harmonic_fit(t, x, omega, nh=3):
    cols = [np.ones_like(t)]
    for j in range(1, nh + 1):
        cols += [np.cos(j * omega * t), np.sin(j * omega * t)]
    B = np.column_stack(cols)
    th = _lsq(B, x)
    res = x - B @ th
    dof = max(t.size - B.shape[1], 1)
    cov = (res @ res / dof) * np.linalg.pinv(B.T @ B)
    return th, res, cov


def _frequency(t, q):
    """Dominant angular frequency of q(t) (rad/s): periodogram peak, refined by least squares.

    The periodogram is the FFT of q interpolated onto a uniform grid (zero-padded 8×); the
    refinement fits one sinusoid at the measured times (:func:`minimize_scalar`).
    """
    n = t.size
    tu = np.linspace(t[0], t[-1], n)
    qu = np.interp(tu, t, q - q.mean())
    m = 8 * n
    P = np.abs(np.fft.rfft(qu, m)) ** 2
    P[0] = 0.0
    dw = 2 * math.pi / (m * (tu[1] - tu[0]))
    i = int(np.argmax(P))
    lo, hi = max((i - 1) * dw, 0.25 * dw), (i + 1) * dw
    one = np.ones_like(t)

    def neg(om):
        B = np.column_stack([one, np.cos(om * t), np.sin(om * t)])
        th = _lsq(B, q)
        r = q - B @ th
        return float(r @ r)

    opt = minimize_scalar(neg, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * hi})
    return float(opt.x)


def fourier_derivatives(meas: Measurements, min_fraction: float = 0.95) -> list:
    """In-phase and out-of-phase derivatives per forced-oscillation run (eq. 4, module docstring).

    A run counts as a forced oscillation when one sinusoid explains at least
    ``min_fraction`` of the variance of its dominant rate (p or r) over at least one full
    cycle; other runs get ``{"run", "forced_oscillation": False, "reason"}``.

    Returns
    -------
    list of dict
        Per run: ``run``, ``alpha`` (group α, deg), ``group``, ``axis`` (roll|yaw), ``k``,
        ``omega`` (rad/s), ``amplitude_deg`` (rotation amplitude |q̂₁|/k), ``cycles`` and per
        coefficient ``{coef: {"in": .., "out": .., "in_se": .., "out_se": ..}}`` (per rad and
        per q̂).
    """
    out = []
    gid = {}
    for g in meas.groups():
        for i in g.runs:
            gid[i] = g
    p_hat, r_hat, beta, t_all = meas.p_hat, meas.r_hat, meas.rad("beta"), meas.columns["t"]
    for run in meas.runs:
        s = run.rows
        t = t_all[s] - t_all[s][0]
        g = gid[run.index]
        axis = "roll" if np.std(p_hat[s]) >= np.std(r_hat[s]) else "yaw"
        q = (p_hat if axis == "roll" else r_hat)[s]
        row = {"run": run.name, "alpha": g.alpha_deg, "group": g.index, "axis": axis}
        if run.n < 16 or np.std(q) == 0:
            out.append(dict(row, forced_oscillation=False, reason="no rotation"))
            continue
        om = _frequency(t, q)
        th_q, res_q, _ = _harmonic_fit(t, q, om, 1)
        frac = 1.0 - float(res_q @ res_q) / float(((q - q.mean()) ** 2).sum())
        cycles = om * t[-1] / (2 * math.pi)
        if frac < min_fraction or cycles < 1.0:
            out.append(dict(row, forced_oscillation=False,
                            reason=f"not a single-frequency oscillation (fundamental explains {frac:.0%} of the "
                                   f"rate, {cycles:.1f} cycles)"))
            continue
        V = float(np.mean(meas.columns["V"][s]))
        k = om * meas.span_m / (2 * V)
        ph = lambda th: complex(th[1], -th[2])  # x ≈ a cos + b sin = Re((a − ib) e^{iωt})  # noqa: E731
        th_b, _, _ = _harmonic_fit(t, beta[s], om)
        th_q3, _, _ = _harmonic_fit(t, q, om)
        b1, q1 = ph(th_b), ph(th_q3)
        M = np.array([[b1.real, q1.real], [b1.imag, q1.imag]])
        row.update(forced_oscillation=True, k=k, omega=om, amplitude_deg=math.degrees(abs(q1) / k),
                   cycles=cycles)
        if abs(np.linalg.det(M)) < 1e-14:
            row["reason"] = "sideslip and rate in phase: derivatives not separable"
            out.append(row)
            continue
        Minv = np.linalg.inv(M)
        for c in meas.coefficients:
            th_c, _, cov = _harmonic_fit(t, meas.columns[c][s], om)
            c1 = ph(th_c)
            cin, cout = Minv @ np.array([c1.real, c1.imag])
            S = cov[1:3, 1:3] * np.array([[1, -1], [-1, 1]])
            C = Minv @ S @ Minv.T
            row[c] = {"in": float(cin), "out": float(cout), "in_se": math.sqrt(C[0, 0]),
                      "out_se": math.sqrt(C[1, 1])}
        out.append(row)
    return out


def two_step_regression(fourier: list, coef: str, amplitude_factor: float = 1.5) -> list:
    """The paper's two-step linear regression (eq. 5) per α group and axis: τ from C_out vs C_in.

    Uses the small-amplitude runs (amplitude ≤ ``amplitude_factor`` × the smallest in the
    group and axis), as the paper does. Needs ≥ 2 distinct k; standard errors need ≥ 3.

    Returns
    -------
    list of dict
        ``alpha``, ``axis``, ``n_runs``, ``k`` (list), ``slope``, ``tau``, ``tau_se``,
        ``a0``, ``C_beta_att``, ``C_beta_d``, and ``C_p_att`` (roll) or ``C_r_att`` (yaw).
        τ in t̂; NaN standard errors where there are too few runs.
    """
    rows = [r for r in fourier if r.get("forced_oscillation") and coef in r]
    out = []
    for key in sorted({(r["group"], r["axis"]) for r in rows}):
        sel = [r for r in rows if (r["group"], r["axis"]) == key]
        amin = min(r["amplitude_deg"] for r in sel)
        sel = [r for r in sel if r["amplitude_deg"] <= amplitude_factor * amin]
        ks = np.array([r["k"] for r in sel])
        if np.unique(np.round(ks, 6)).size < 2:
            continue
        alpha = sel[0]["alpha"]
        cin = np.array([r[coef]["in"] for r in sel])
        cout = np.array([r[coef]["out"] for r in sel])
        A = np.column_stack([cin, np.ones_like(cin)])
        (slope, a0), se1 = _ols(A, cout)
        trig = math.sin(math.radians(alpha)) if key[1] == "roll" else -math.cos(math.radians(alpha))
        tau = -slope / trig
        tau_se = se1[0] / abs(trig)
        f = 1.0 / (1.0 + (tau * ks) ** 2)
        res = {"alpha": alpha, "axis": key[1], "n_runs": len(sel), "k": ks.tolist(), "slope": float(slope),
               "tau": float(tau), "tau_se": float(tau_se), "a0": float(a0)}
        if np.ptp(f) > 1e-9:
            (att, d), _ = _ols(np.column_stack([np.ones_like(f), f]), cin)
            res.update(C_beta_att=float(att), C_beta_d=float(d))
            # roll: a0 = C_p,att + τ sinα0 C_β,att; yaw: a0 = C_r,att − τ cosα0 C_β,att
            res["C_p_att" if key[1] == "roll" else "C_r_att"] = float(a0 - tau * trig * att)
        out.append(res)
    return out


def _ols(A, y):
    th, *_ = np.linalg.lstsq(A, y, rcond=None)
    dof = A.shape[0] - A.shape[1]
    if dof <= 0:
        return th, np.full(A.shape[1], math.nan)
    r = y - A @ th
    cov = (r @ r / dof) * np.linalg.pinv(A.T @ A)
    return th, np.sqrt(np.diag(cov))


__all__ = ["fit", "Fitter", "FitResult", "GroupFit", "FitError", "lag_filter", "free_response",
           "effective_samples", "fourier_derivatives", "two_step_regression", "EFFECT_ORDER"]
