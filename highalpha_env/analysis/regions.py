"""Controllability and attraction regions in 2-D slices of the state space (paper Fig. 10–11).

A slice is a pair of rigid-body states, e.g. ``("beta", "p")``, sampled on a ``grid × grid``
lattice of cell centres over ``bounds`` (degrees and deg/s at this edge), with the other
rigid-body states and the actuators at zero. Three conventions decide what a map shows
(the paper states none of them; docs/regions.md):

* **lag start** (:data:`LAG_STARTS`): the lag states at 0 (``"zero"``: a *sudden* sideslip,
  the vortex flow has not yet responded) or at their quasi-steady value C_d = C_β,d β
  (``"quasi-steady"``: a *developed* sideslip). Both regions of a case use the same one.
* **criterion** (:data:`CRITERIA`) of the attraction region: ``"convergence"``, the paper's
  domain of attraction ("direct numerical integration of the closed-loop system under
  saturated control laws", §IV.B): the saturated, rate-limited closed loop flown for
  :func:`convergence_horizon` with no envelope limit (``BatchedLatDir(envelope=False)``),
  converged as :func:`converged` defines it; or ``"task"``, the env's recovery criterion
  (:data:`highalpha_env.env.RECOVERY` within 30 s, never past the departure limits).
* **estimator start** (:data:`highalpha_env.rollout.ESTIMATOR_STARTS`): the estimate starts
  at the measured rigid-body states (lag states 0) or wholly at trim.

* :func:`controllable_mask` — the open-loop null-controllable region
  (:mod:`.controllability`): closed form for amplitude limits, linear programs along rays
  for amplitude and rate limits. It is an upper bound for every controller.
* :func:`attraction_mask` — the closed loop of any policy with the SB3 ``predict``
  interface from every lattice point at once, one batched flight
  (:func:`highalpha_env.rollout.fly`).
* :func:`auto_bounds` — a window that holds the controllable region's boundary.

Fractions are of the lattice points (they depend on the window); areas are in the slice's
physical units (e.g. deg·deg/s); the coverage |attraction ∩ controllable| / |controllable|
does not depend on the window once the window holds the region.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from matplotlib.path import Path as MplPath
from scipy.linalg import solve_continuous_lyapunov

from ..dynamics import LateralDynamics, foh_discretize
from ..env import DEPARTURE, EPISODE_S, RECOVERY
from ..rollout import ESTIMATOR_STARTS, fly, fly_decided, state_norm
from .constraint_sets import rate_limits_valid  # noqa: F401  (re-exported: regions' public name)
from .recoverable import RecoverableSet, ray_extents, slice_extents
from .constraint_sets import ConstraintSet, constraint_set
from .controllability import RateLimitedRegion, axis_extent, inside_amplitude_region, slice_direction, support_region

UNIT = {"beta": "deg", "p": "dps", "r": "dps", "phi": "deg"}
UNIT_TEXT = {"deg": "deg", "dps": "deg/s"}
#: slice bounds of ``bounds="envelope"`` (deg, deg/s): the env's departure envelope
DEFAULT_BOUNDS = {n: (-DEPARTURE[f"{n}_{u}"], DEPARTURE[f"{n}_{u}"]) for n, u in UNIT.items()}
INPUTS = {"tv,aileron": (0, 1), "aileron": (1,), "tv": (0,), "aileron,rudder": (1, 0)}  # slot 0: δ_t, or δ_r (f16)
CRITERIA = ("convergence", "task")
#: lag-state conventions of the slices: name here -> name in :mod:`.controllability`
LAG_STARTS = {"zero": "zero", "quasi-steady": "developed"}
BOUNDS_MODES = ("auto", "envelope")
#: ``bounds="auto"``: the window is this many times the controllable region's extent per axis
AUTO_FACTOR = 1.3
#: angles of an ``auto`` window stay within ±90°: beyond it β and φ leave the range where the
#: lateral equations (small-angle gravity and side-force terms, eq. 8) describe any aircraft
ANGLE_LIMIT_DEG = 90.0


#: :func:`converged`: radius of the ball of trim, in :func:`highalpha_env.rollout.state_norm`
#: units (1 = one departure limit): 0.25° of β, 1.2°/s of p, 0.6°/s of r, 0.6° of φ — below
#: one lattice cell of any map here and well inside the env's recovery box (1°, 2°/s)
BALL = 0.01
#: :func:`converged`: a row that moved less than this (state_norm units, 1 % of the ball) between
#: H − τ and H is at rest: a fixed point inside the ball (a learned policy's tiny trim offset)
#: converged, whether rounding makes V(x(H)) a hair above or below V(x(H − τ)). A limit cycle
#: or a drift that moves the state by 1e-4 (0.0025° of β) over τ is not at rest.
REST = 1e-2 * BALL
#: :func:`convergence_horizon`: horizon / slowest closed-loop time constant
HORIZON_FACTOR = 10.0
#: :class:`LinearClosedLoop`: a certificate holds with this relative margin on every limit, and
#: a row is outside the controllable region with this margin on its support function (far
#: beyond the float32 rounding of the actions, ~6e-8, that the linear model leaves out)
CERT_MARGIN = 1e-3
#: rays of :func:`recoverable_mask`: the recoverable set's slice polygon on a region map
RECOVERABLE_RAYS = 48
#: control periods between two looks for settled rows in the fast maps (:func:`attraction_mask`)
CHECK_EVERY = 10


def _check(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} = {value!r}; allowed: {', '.join(allowed)}")
    return value


@dataclass(frozen=True)
class Slice:
    """A 2-D lattice in the plane of two rigid-body states (other rigid-body states zero).

    ``lag_start`` (:data:`LAG_STARTS`) sets the lag states of every point: 0, or C_β,d β.
    """

    names: tuple
    bounds: tuple  # ((lo, hi), (lo, hi)) in deg or deg/s
    grid: int
    lag_start: str = "zero"

    @classmethod
    def make(cls, names, bounds=None, grid: int = 41, state_names=("beta", "p", "r", "phi"),
             lag_start: str = "zero") -> "Slice":
        names = tuple(names.split(",")) if isinstance(names, str) else tuple(names)
        allowed = [s for s in state_names if s in DEFAULT_BOUNDS]
        if len(names) != 2 or names[0] == names[1] or any(n not in allowed for n in names):
            raise ValueError(f"slice {','.join(names)!r} must name two different states of {allowed}")
        if not isinstance(grid, (int, np.integer)) or grid < 3:
            raise ValueError(f"grid = {grid!r} must be an integer >= 3")
        _check("lag_start", lag_start, tuple(LAG_STARTS))
        bounds = tuple(tuple(map(float, b)) for b in (bounds or [DEFAULT_BOUNDS[n] for n in names]))
        for n, (lo, hi) in zip(names, bounds):
            if not lo < hi:
                raise ValueError(f"slice bounds for {n}: need lo < hi, got [{lo}, {hi}]")
        return cls(names, bounds, int(grid), lag_start)

    def axes_deg(self):
        """Lattice coordinates per axis: the centres of ``grid`` equal cells of the bounds, so
        no point sits exactly on a bound (the envelope bounds are the departure limits)."""
        return [lo + (np.arange(self.grid) + 0.5) * (hi - lo) / self.grid for lo, hi in self.bounds]

    def coords_deg(self) -> np.ndarray:
        """Lattice points in slice coordinates (grid², 2), deg or deg/s, x fastest."""
        a, b = self.axes_deg()
        A, B_ = np.meshgrid(a, b, indexing="xy")
        return np.stack([A.ravel(), B_.ravel()], axis=1)

    def directions(self, dyn) -> np.ndarray:
        """(2, n) state-space directions of the two axes (1 rad or rad/s per unit), with the
        lag states of :attr:`lag_start` (:func:`.controllability.slice_direction`)."""
        return np.array([slice_direction(dyn, a, LAG_STARTS[self.lag_start]) for a in self.names])

    def points(self, state_names, dyn=None) -> np.ndarray:
        """Lattice points as full states (grid², n) in SI/rad, x fastest.

        ``dyn`` (the model) is needed for ``lag_start="quasi-steady"``, whose lag states
        follow β; with ``"zero"`` the state names suffice.
        """
        C = np.radians(self.coords_deg())
        if dyn is not None:
            return C @ self.directions(dyn)
        if self.lag_start != "zero":
            raise ValueError("Slice.points needs the model (dyn=) for lag_start='quasi-steady'")
        X = np.zeros((len(C), len(state_names)))
        for k, n in enumerate(self.names):
            X[:, state_names.index(n)] = C[:, k]
        return X

    def cell_area(self) -> float:
        """Area of one lattice cell in the slice's units (e.g. deg·deg/s)."""
        return float(np.prod([(hi - lo) / self.grid for lo, hi in self.bounds]))

    def area_units(self) -> str:
        """The units of :meth:`cell_area`, e.g. ``"deg*deg/s"``."""
        return "*".join(UNIT_TEXT[UNIT[n]] for n in self.names)

    def bounds_json(self) -> dict:
        return {f"{n}_{UNIT[n]}": list(b) for n, b in zip(self.names, self.bounds)}


def input_limits(dyn: LateralDynamics, inputs: str, rate_limits: bool):
    """Input matrix, amplitude limits (rad) and rate limits (rad/s; inf without) of ``inputs``."""
    if inputs not in INPUTS:
        raise ValueError(f"inputs {inputs!r}: allowed {', '.join(INPUTS)}")
    idx = list(INPUTS[inputs])
    ac = dyn.aircraft
    u_max = np.radians(np.asarray(ac.deflection_limits_deg)[idx])  # each input's own limits
    rate = np.radians(np.asarray(ac.deflection_rate_limits_dps)[idx]) if rate_limits else np.full(len(idx), np.inf)
    return dyn.B[:, idx], u_max, rate


def controllable_mask(dyn: LateralDynamics, sl: Slice, inputs: str = "tv,aileron",
                      rate_limits: bool = True, rays: int = 180) -> np.ndarray:
    """Which lattice points of the slice lie in the open-loop null-controllable region.

    Parameters
    ----------
    dyn : LateralDynamics
        Linear model (a nonlinear model's linearisation at β = 0 is used).
    sl : Slice
        Its ``lag_start`` sets the lag states of the points.
    inputs : {"tv,aileron", "aileron", "tv"}
    rate_limits : bool
        With the 50°/s rate limits (LP along ``rays`` rays of the slice) or amplitude only
        (closed form).

    Returns
    -------
    (grid², ) bool array, lattice order of :meth:`Slice.points`.
    """
    B, u_max, rate = input_limits(dyn, inputs, rate_limits)
    if not rate_limits:
        sub, C, h = support_region(dyn.A, B, u_max)
        return inside_amplitude_region(sl.points(dyn.state_names, dyn), sub, C, h)
    region = RateLimitedRegion(dyn.A, B, u_max, rate)
    poly = slice_boundary(region, dyn, sl, rays)
    if poly is None:
        return np.ones(sl.grid ** 2, dtype=bool)
    return MplPath(poly).contains_points(sl.coords_deg())


def slice_boundary(region: RateLimitedRegion, dyn: LateralDynamics, sl: Slice, rays: int = 180):
    """Boundary polygon (rays, 2) of the region in the slice, in the slice's deg units.

    The region is convex and the slice's coordinates map linearly to states
    (:meth:`Slice.directions`), so its radial function along evenly spread rays (in the
    slice's box-normalised coordinates) traces it; returns None when the system is stable.
    """
    if region.sub.dim == 0:
        return None
    D = sl.directions(dyn)
    half = np.array([max(abs(lo), abs(hi)) for lo, hi in sl.bounds])
    pts = []
    for th in np.linspace(0, 2 * np.pi, rays, endpoint=False):
        d_deg = np.array([math.cos(th), math.sin(th)]) * half
        s = region.radius(np.radians(d_deg) @ D, cap=1e3)
        pts.append(d_deg * s)
    return np.array(pts)


def auto_bounds(dyn: LateralDynamics, names, inputs: str = "tv,aileron", rate_limits: bool = True,
                lag_start: str = "zero", factor: float = AUTO_FACTOR) -> list:
    """A slice window that holds the controllable region's boundary (``--bounds auto``).

    Along each axis (the other slice state zero) the window is ``factor`` × the region's
    extent (:func:`.controllability.axis_extent`, in the ``lag_start`` convention), clipped
    to where the model is valid: angles within ±:data:`ANGLE_LIMIT_DEG`, rates within
    :func:`rate_limits_valid`, and β within the tables' departure margin for a model with
    finite tables (the nonlinear one). Where the region is unbounded (a stable system) a
    rate's window is the departure envelope.

    Returns
    -------
    list of two (lo, hi) pairs, deg or deg/s
    """
    names = tuple(names.split(",")) if isinstance(names, str) else tuple(names)
    B, u_max, rate = input_limits(dyn, inputs, rate_limits)
    region = RateLimitedRegion(dyn.A, B, u_max, rate)
    out = []
    for n in names:
        ext = math.degrees(axis_extent(region, dyn, n, LAG_STARTS[_check("lag_start", lag_start, tuple(LAG_STARTS))],
                                       cap=1e3)) if region.sub.dim else math.inf
        if UNIT[n] == "deg":
            lim = ANGLE_LIMIT_DEG
        else:  # a rate: the validity clip where the region is bounded, else the envelope (below)
            lim = rate_limits_valid(dyn)[n] if math.isfinite(ext) else math.inf
        if n == "beta" and math.isfinite(dyn.aero.beta_max()):
            lim = min(lim, DEPARTURE["beta_deg"])
        half = min(factor * ext, lim)
        if not math.isfinite(half):
            half = DEFAULT_BOUNDS[n][1]
        out.append((-half, half))
    return out


def closed_loop_poles(policy, dyn: LateralDynamics, input_indices) -> np.ndarray:
    """Closed-loop eigenvalues (1/s) of a linear output-feedback policy on its design model.

    By the separation principle the closed loop of u = −K x̂ with the estimator
    x̂̇ = A x̂ + B u + L (y − C x̂) has the eigenvalues of A − B K and of A − L C (C = [I₄ 0]);
    a state-feedback policy (``L`` None) only the first. The policy must expose ``K``
    (m_used, n) and ``L`` (n, 4) or None, as :class:`agents.linear.LinearPolicy` does.
    """
    K = getattr(policy, "K", None)
    if K is None:
        raise ValueError(f"policy {getattr(policy, 'name', type(policy).__name__)!r} exposes no gain K: "
                         "its closed-loop time constants are unknown; pass horizon_s")
    A, B = dyn.A, dyn.B[:, list(input_indices)]
    poles = [np.linalg.eigvals(A - B @ np.asarray(K))]
    L = getattr(policy, "L", None)
    if L is not None:
        poles.append(np.linalg.eigvals(A - np.asarray(L) @ np.eye(4, dyn.n)))
    return np.concatenate(poles)


def convergence_horizon(policy, core, factor: float = HORIZON_FACTOR) -> float:
    """Flight time of the convergence criterion: ``factor`` × the slowest closed-loop time
    constant 1/min|Re λ| of the policy's closed loop on the design model
    (:func:`closed_loop_poles`), rounded up to whole control periods, s. A policy without a
    gain ``K`` that has a method ``slowest_time_constant_s()`` (its own unconstrained closed
    loop, e.g. :class:`agents.mpc.MPCPolicy`) gives that time constant instead.

    Raises ValueError when the design closed loop is not asymptotically stable (no point
    converges) or the policy has no gain to compute it from.
    """
    tau = getattr(policy, "slowest_time_constant_s", None)
    if getattr(policy, "K", None) is None and callable(tau):
        # a policy with its own (non-static-gain) closed loop, e.g. agents.mpc.MPCPolicy:
        # its unconstrained closed loop's slowest time constant, s
        slow = 1.0 / float(tau())
    else:
        lam = closed_loop_poles(policy, core.dyn, core.input_indices)
        slow = float(np.min(-lam.real))
    if not slow > 0:
        raise ValueError(f"the closed loop of {getattr(policy, 'name', 'the policy')} on the design model is not "
                         f"asymptotically stable (slowest eigenvalue real part {-slow:.3g} 1/s): no convergence horizon")
    return round(math.ceil(factor / slow / core.dt - 1e-9) * core.dt, 9)  # whole periods, no float residue


def lyapunov_matrix(policy, dyn: LateralDynamics, input_indices) -> np.ndarray | None:
    """P of the design closed loop's quadratic Lyapunov function V(x) = xᵀ P x, or None.

    For a policy exposing ``K``: (A − B K)ᵀ P + P (A − B K) = −I, so V decreases strictly along
    every unsaturated trajectory of the linear closed loop once the estimate has converged,
    oscillatory modes included (a norm of the state need not: it can rise between two
    instants of a decaying oscillation).
    """
    K = getattr(policy, "K", None)
    if K is None:
        return None
    Acl = dyn.A - dyn.B[:, list(input_indices)] @ np.asarray(K)
    return solve_continuous_lyapunov(Acl.T, -np.eye(dyn.n))


def converged(flight, x_before: np.ndarray, P: np.ndarray | None = None, ball: float = BALL) -> np.ndarray:
    """The convergence criterion at the end of a flight of horizon H.

    A row has converged when it never left the model's validity (``departed`` false under
    ``envelope=False``), its :func:`~highalpha_env.rollout.state_norm` at H is within
    ``ball`` of trim, and it is still shrinking there — V(x(H)) ≤ V(x(H − τ)) with τ = H / 10
    (one slowest time constant for the default horizon) and V the design closed loop's
    Lyapunov function (:func:`lyapunov_matrix`; the squared state norm when ``P`` is None) —
    or at rest: the state norm of x(H) − x(H − τ) is at most :data:`REST`. A saturated limit
    cycle or a drift inside the ball fails the second test. A fixed point inside the ball
    passes it: there V(x(H)) − V(x(H − τ)) is rounding noise of either sign, which decided
    about half of such rows before the at-rest branch.

    Parameters
    ----------
    flight : highalpha_env.rollout.Flight
        Flown with ``norm_times_s=(H,)``.
    x_before : (N, n) array
        The states at H − τ, SI/rad.
    P : (n, n) array, optional
    ball : float
    """
    return _converged(flight.departed, flight.norms[:, -1], x_before, flight.final_state, P, ball)


def _converged(departed, norm_end, x_before, x_end, P, ball=BALL):
    """:func:`converged` on arrays: departed (N,), state_norm at H (N,), states at H − τ and H."""
    if P is None:
        v0, v1 = (np.linalg.norm(x[:, :4], axis=1) for x in (x_before, x_end))
    else:
        v0, v1 = (np.einsum("ij,jk,ik->i", x, P, x) for x in (x_before, x_end))
    at_rest = state_norm(np.asarray(x_end) - np.asarray(x_before)) <= REST
    return ~departed & (norm_end <= ball) & ((v1 <= v0) | at_rest)


class LinearClosedLoop:
    """The sampled closed loop of a linear output-feedback policy on a linear plant, where no
    limit is active: the exact map s_{k+1} = M s_k, and the certificates built on it that let
    :func:`attraction_mask` settle a row before the end of its flight.

    The joint state s = (x, δ, x̂) (plant state n, applied deflections 2, the policy's estimate
    n_d; no x̂ for a fully measured state) evolves, over one control period, as
    ``BatchedLatDir`` and :class:`agents.linear.LinearPolicy` compute it: the command
    c = −K x̂ (action −K x̂ / δ_max, saturated at ±1), the rate-limited actuator δ' = c when
    |c − δ| ≤ rate·dt, the plant x' = Φ x + Γ₀ δ + Γ₁ δ' (exact for the ramping deflection,
    :func:`highalpha_env.dynamics.foh_discretize`) and the estimator
    x̂' = Φₑ x̂ + Γₑ₀ (δ, y) + Γₑ₁ (δ', y') with y = (β, p, r, φ) (``KalmanEstimator``). So
    while |(K x̂)ᵢ| ≤ δ_max, |(c − δ)ⱼ| ≤ rate·dt and the rigid-body states are inside the
    core's departure limits (all linear constraints |aᵢᵀ s| ≤ bᵢ), the flight *is* s ↦ M s.
    :meth:`of` builds M from the policy's gains and checks it against the real code on a
    few small flights; anything that does not match (another policy, noise, delays, gusts, a
    nonlinear plant) gets None and is flown in full.

    **Certificate** (:meth:`certified`). With M = T Λ T⁻¹ in real modal form (a 1 × 1 block
    per real eigenvalue, a 2 × 2 block ρ R(θ), a scaled rotation, per complex pair) and
    w = T⁻¹ s, each mode's coordinate norm ‖w_g‖ is multiplied by |λ_g| < 1 every period, so
    it never grows. Then for every future period j ≥ 0

        |aᵢᵀ M^j s| = |Σ_g aᵢᵀ T_g B_g^j w_g| ≤ Σ_g ‖aᵢᵀ T_g‖ ‖w_g‖ =: βᵢ(s),

    and βᵢ(M s) ≤ βᵢ(s). A state with βᵢ(s) ≤ bᵢ for every limit therefore keeps every limit
    inactive for ever: its whole future is M^j s exactly (a positively invariant set inside the
    linear region; unlike a single Lyapunov ellipsoid it does not shrink along the slow modes,
    which are what the convergence horizon is made of). Along one mode the bound is exact; it
    is conservative only while several modes are excited, i.e. for a few time constants of
    the fast modes.

    **Outside the controllable region** (:meth:`outside`): with z = Wᵤᵀ x the plant's unstable
    coordinates (:mod:`.controllability`), no admissible deflection history brings back a
    state outside the amplitude-only null-controllable region (the rate limit only shrinks
    it): z then grows without bound for any control (for one real unstable eigenvalue λ,
    d|z|/dt ≥ λ (|z| − z_max) > 0), so the row cannot be near trim at the end of a
    convergence horizon of 10 slowest time constants. The test uses the outer polygon of
    supporting half-planes (:func:`.controllability.support_region`): outside it is outside
    the region.
    """

    def __init__(self, M, n, A_lim, b_lim, box_rows, xhat_cols, plant_A, plant_B, u_max):
        self.M, self.n = M, n
        self._A_lim, self._b_lim, self._box = A_lim, b_lim, box_rows
        self._xhat_cols = xhat_cols
        lam, V = np.linalg.eig(M)
        self.stable = bool(np.max(np.abs(lam)) < 1.0)
        self._modal(lam, V)
        self._plant = (plant_A, plant_B, u_max)
        self._support = None

    def _modal(self, lam, V):
        cols, groups, used = [], [], np.zeros(len(lam), bool)
        for i in np.argsort(-np.abs(lam)):
            if used[i]:
                continue
            used[i] = True
            if lam[i].imag == 0.0:
                groups.append([len(cols)])
                cols.append(V[:, i].real)
            else:  # its conjugate: the same block
                j = int(np.argmin(np.where(used, np.inf, np.abs(lam - lam[i].conj()))))
                used[j] = True
                v = V[:, i] if lam[i].imag > 0 else V[:, j]
                groups.append([len(cols), len(cols) + 1])
                cols += [v.real, v.imag]
        T = np.array(cols).T
        self.cond = float(np.linalg.cond(T))
        self._Ti = np.linalg.inv(T) if self.cond < 1e10 else None
        self._groups = groups
        # ‖aᵢᵀ T_g‖ per limit i and mode g
        self._C = np.array([[np.linalg.norm(a @ T[:, g]) for g in groups] for a in self._A_lim])

    @classmethod
    def of(cls, policy, core) -> "LinearClosedLoop | None":
        """The closed loop of ``policy`` on ``core`` if it is linear where no limit is active and
        matches the real code (class docstring), else None."""
        for attr in ("K", "dyn", "L", "dt", "u_scale"):
            if not hasattr(policy, attr):
                return None
        if (core.stepper.nonlinear or getattr(core, "_noisy", True) or getattr(core, "_gust_filter", 1) is not None
                or getattr(core, "_act_line", 1) is not None or getattr(core, "_sense_line", 1) is not None):
            return None
        if policy.dt != core.dt or np.any(np.asarray(policy.u_scale) != core.command_scales_rad):
            return None
        try:
            loop = cls._build(policy, core)
        except (ValueError, IndexError, np.linalg.LinAlgError):
            return None
        if not loop.stable or loop._Ti is None or not loop._matches(policy, core):
            return None
        return loop

    @classmethod
    def _build(cls, policy, core):
        n, pd = core.n, policy.dyn
        K, L = np.asarray(policy.K, float), policy.L
        names = core.observation_names
        cols = {s: i for i, s in enumerate(core.state_names)}
        d0, d1 = core.dyn.input_names  # the applied deflections: (δ_t or δ_r, δ_a)
        cols.update({d0: n, d1: n + 1})
        nd = 0 if L is None else pd.n
        m = n + 2 + nd
        O = np.zeros((len(names), m))  # obs = O s
        for r, name in enumerate(names):
            O[r, cols[name]] = 1.0
        if L is None:  # the design model's states read from the observation
            Xh = O[[names.index(s) for s in pd.state_names]]
        else:
            Xh = np.eye(nd, m, n + 2)
        idx = list(core.input_indices)
        G = np.zeros((2, m))  # command (rad) = G s
        G[idx] = -K @ Xh
        Phi, G0, G1 = core.dyn.discretize(core.dt)
        X1 = np.zeros((n, m))
        X1[:, :n], X1[:, n:n + 2] = Phi, G0
        X1 += G1 @ G
        M = np.zeros((m, m))
        M[:n], M[n:n + 2] = X1, G
        if L is not None:
            D = O[[names.index(s) for s in (d0, d1, "beta", "p", "r", "phi")]]  # (δ, y)
            Pe, E0, E1 = foh_discretize(pd.A - np.asarray(L) @ np.eye(4, nd), np.hstack([pd.B, L]), core.dt)
            M[n + 2:] = Pe @ Xh + E0 @ D + E1 @ D[:, :n + 2] @ M[:n + 2]
        A_lim, b_lim = [], []
        for i, j in enumerate(idx):  # the action stays inside ±1
            A_lim.append(K[i] @ Xh)
            b_lim.append(core.command_scales_rad[i])
        move = np.broadcast_to(core.actuators.rate_rad_s * core.dt, (2,))
        for j in range(2):  # the rate limit stays inactive
            if math.isfinite(move[j]):
                A_lim.append(G[j] - np.eye(1, m, n + j)[0])
                b_lim.append(move[j])
        for i in range(4):  # no departure (the envelope, or the model's validity without it)
            A_lim.append(np.eye(1, m, i)[0])
            b_lim.append(core._limits[0][i])
        box_rows = []
        for i, lim in enumerate(np.radians([RECOVERY["beta_deg"], RECOVERY["p_dps"], RECOVERY["r_dps"]])):
            box_rows.append(len(A_lim))
            A_lim.append(np.eye(1, m, i)[0])
            b_lim.append(lim)
        B = core.dyn.B[:, idx]
        return cls(M, n, np.array(A_lim), np.array(b_lim), np.array(box_rows), None if L is None else slice(n + 2, m),
                   core.dyn.A, B, core.actuators.max_rad[idx])

    def joint(self, core, state) -> np.ndarray:
        """s (N, m) of the rows of ``core`` whose policy returned ``state`` at this period."""
        x, d = core.x, core.delta
        if self._xhat_cols is None:
            return np.hstack([x, d])
        xhat = state[0]
        return np.hstack([x, d, xhat])

    def _matches(self, policy, core, steps: int = 12) -> bool:
        """Whether M reproduces the real code's flight of a few small (unsaturated) starts."""
        rng = np.random.default_rng(0)
        X = np.zeros((4, core.n))
        X[:, :4] = rng.uniform(-1, 1, (4, 4)) * 1e-3 * np.radians([1.0, 2.0, 2.0, 1.0])
        X[:, 4:] = rng.uniform(-1, 1, (4, core.n - 4)) * 1e-5
        verdict = {"prev": None, "ok": True}

        def check(k, rows, obs, state):  # before each step: the joint state the policy has made
            if self._xhat_cols is not None and not (isinstance(state, tuple) and np.shape(state[0]) == (4, self.M.shape[0] - self.n - 2)):
                verdict["ok"] = False
            else:
                S, prev = self.joint(core, state), verdict["prev"]
                if prev is not None and not np.abs(S - prev @ self.M.T).max() <= 1e-6 * np.abs(prev).max():
                    verdict["ok"] = False
                verdict["prev"] = S
            return np.full(len(rows), not verdict["ok"])  # a mismatch settles every row: stop

        try:  # the one closed loop (rollout.fly_decided), checked before every step
            fly_decided(policy, core, X, steps * core.dt, check, check_every=1)
        except (ValueError, TypeError, IndexError):
            return False
        return verdict["ok"]

    def limits(self, box: bool = False):
        """(A, b): the limits |A s| ≤ b (one row each) under which the loop is linear; with
        ``box`` also the recovery box's."""
        keep = np.ones(len(self._b_lim), bool)
        if not box:
            keep[self._box] = False
        return self._A_lim[keep], self._b_lim[keep]

    def certified(self, S: np.ndarray, box: bool = False) -> np.ndarray:
        """(N,) bool: the states S (N, m) whose whole future is linear (class docstring); with
        ``box``, also inside the recovery box at every future sample."""
        W = S @ self._Ti.T
        wn = np.stack([np.linalg.norm(W[:, g], axis=1) for g in self._groups], axis=1)
        bound = wn @ self._C.T <= (1.0 - CERT_MARGIN) * self._b_lim
        if not box:
            bound = np.delete(bound, self._box, axis=1)
        return bound.all(axis=1)

    def propagate(self, S: np.ndarray, steps: int) -> np.ndarray:
        """M^steps s for every row of S (N, m)."""
        return S @ np.linalg.matrix_power(self.M, int(steps)).T

    def outside(self, x: np.ndarray) -> np.ndarray:
        """(N,) bool: plant states x (N, n) outside the amplitude-only controllable region (class
        docstring); all false for a stable plant."""
        if self._support is None:
            self._support = support_region(*self._plant)
        sub, C, h = self._support
        if sub.dim == 0:
            return np.zeros(len(x), dtype=bool)
        return np.any((x @ sub.W) @ C.T > (1.0 + CERT_MARGIN) * h, axis=1)


def _task_fast(policy, core, X, H, estimator_start):
    """``task`` mask of :func:`attraction_mask` with rows settled as soon as their end is known:
    departed (never successful), or certified inside the recovery box for ever
    (:meth:`LinearClosedLoop.certified` with ``box``), whose success at H is then whether their
    stay in the box, begun at :attr:`BatchedLatDir.box_entry_step`, has lasted the hold time."""
    loop = LinearClosedLoop.of(policy, core)
    K_end = round(H / core.dt)
    hold = math.ceil(RECOVERY["hold_s"] / core.dt - 1e-9)
    verdict, known = np.zeros(len(X), bool), np.zeros(len(X), bool)

    def decide(k, rows, obs, state):
        settled = core.done.copy()
        if loop is not None and k >= 1:  # (at k = 0 the estimator may have been shown a zeroed observation)
            ok = loop.certified(loop.joint(core, state), box=True) & ~settled
            new = ok & ~known[rows]
            verdict[rows[new]] = core.box_entry_step[new] <= K_end - hold
            settled |= ok
        known[rows[settled]] = True
        return settled

    rows, result, _ = fly_decided(policy, core, X, H, decide, estimator_start=estimator_start,
                                  check_every=CHECK_EVERY)
    if len(rows) and result is not None:
        verdict[rows] = result[4]["is_success"]
    return verdict


def _convergence_fast(policy, core, X, H, estimator_start, P):
    """``convergence`` mask of :func:`attraction_mask` with rows settled early: departed (not
    converged), outside the controllable region (:meth:`LinearClosedLoop.outside`: not
    converged), or certified linear for ever, whose states at H − τ and H are then M^j s exactly
    (:meth:`LinearClosedLoop.propagate`) and judged by :func:`converged` as the flown ones are."""
    loop = LinearClosedLoop.of(policy, core)
    N, n = X.shape
    K_end = round(H / core.dt)
    k_before = round((H - H / HORIZON_FACTOR) / core.dt)  # the sample at H − τ
    verdict, known = np.zeros(N, bool), np.zeros(N, bool)
    x_before = np.full((N, n), np.nan) if k_before > 0 else np.array(X, dtype=float)

    def decide(k, rows, obs, state):
        settled = core.done.copy()
        if loop is not None:
            settled |= loop.outside(core.x)
            if k >= 1:  # (at k = 0 the estimator may have been shown a zeroed observation)
                S = loop.joint(core, state)
                ok = ~settled & loop.certified(S)
                new = ok & ~known[rows]
                if new.any():
                    S = S[new]
                    x_end = loop.propagate(S, K_end - k)[:, :n]
                    xb = loop.propagate(S, k_before - k)[:, :n] if k <= k_before else x_before[rows[new]]
                    verdict[rows[new]] = _converged(np.zeros(len(S), bool), state_norm(x_end), xb, x_end, P)
                settled |= ok
        known[rows[settled]] = True
        return settled

    def after_step(k, rows, result):
        if k + 1 == k_before:
            x_before[rows] = result[4]["state"]

    rows, result, steps = fly_decided(policy, core, X, H, decide, estimator_start=estimator_start,
                                      check_every=CHECK_EVERY, after_step=after_step)
    if len(rows) and result is not None:
        x_end, dep = result[4]["state"], result[2]
        xb = x_before[rows]
        verdict[rows] = _converged(dep, state_norm(x_end), xb, x_end, P)
    return verdict


def attraction_mask(policy, core, sl: Slice, criterion: str = "convergence", *,
                    estimator_start: str = "measured", horizon_s: float | None = None,
                    return_horizon: bool = False, fast: bool = True):
    """Which lattice points the saturated closed loop of ``policy`` brings home.

    Parameters
    ----------
    policy : object with ``predict(obs, state=None, episode_start=None, deterministic=True)``
        An SB3 model or a controller of :mod:`agents.registry`, called once per control period
        on the whole batch of observations (:func:`highalpha_env.rollout.fly`).
    core : highalpha_env.env.BatchedLatDir
        The batched env, noise-free; built with ``envelope=False`` for ``"convergence"`` and
        with the envelope for ``"task"`` (checked).
    sl : Slice
        Its ``lag_start`` sets the lag states of the starts.
    criterion : {"convergence", "task"}
        Module docstring. ``"task"``: ``is_success`` of the env's recovery criterion after
        30 s. ``"convergence"``: :func:`converged` after ``horizon_s``.
    estimator_start : {"measured", "zero"}
        :func:`highalpha_env.rollout.fly`.
    horizon_s : float, optional
        Flight time, s. Default: 30 s (``task``) or :func:`convergence_horizon`.
    return_horizon : bool
        Also return the flight time used, s.
    fast : bool
        Settle rows as soon as their class is known and drop them from the batch
        (:func:`highalpha_env.rollout.fly_decided`): departed rows; for a linear policy on a
        linear plant (:class:`LinearClosedLoop`) also rows certified to stay in the linear
        region for ever, whose end is then computed exactly, and (``convergence``) rows outside
        the controllable region. The same classes as ``fast=False``, which flies every row
        for the whole horizon (``tests/test_regions_fast.py`` compares both).

    Returns
    -------
    (grid², ) bool array [, horizon_s]
    """
    _check("criterion", criterion, CRITERIA)
    _check("estimator_start", estimator_start, ESTIMATOR_STARTS)
    if bool(getattr(core, "envelope", True)) != (criterion == "task"):
        raise ValueError(f"criterion {criterion!r} needs a core built with envelope={criterion == 'task'} "
                         f"(make_core(..., envelope={criterion == 'task'}))")
    X = sl.points(core.state_names, core.dyn)
    mask, H = attracted(policy, core, X, criterion, estimator_start=estimator_start, horizon_s=horizon_s, fast=fast)
    return (mask, H) if return_horizon else mask


def attracted(policy, core, X, criterion: str = "convergence", *, estimator_start: str = "measured",
              horizon_s: float | None = None, fast: bool = True):
    """:func:`attraction_mask` for any start states X (N, n), SI/rad: ((N,) bool, horizon_s)."""
    _check("criterion", criterion, CRITERIA)
    X = np.asarray(X, float)
    if criterion == "task":
        H = EPISODE_S if horizon_s is None else float(horizon_s)
        if fast:
            mask = _task_fast(policy, core, X, H, estimator_start)
        else:
            mask = fly(policy, core, X, H, estimator_start=estimator_start).success
    elif fast:
        H = convergence_horizon(policy, core) if horizon_s is None else float(horizon_s)
        mask = _convergence_fast(policy, core, X, H, estimator_start,
                                 lyapunov_matrix(policy, core.dyn, core.input_indices))
    else:
        H = convergence_horizon(policy, core) if horizon_s is None else float(horizon_s)
        k_before = round((H - H / HORIZON_FACTOR) / core.dt) - 1  # after step k the time is (k + 1) dt
        before = {}

        def keep(k, obs, start, action, result):
            if k == k_before:
                before["x"] = result[4]["state"]

        f = fly(policy, core, X, H, norm_times_s=(H,), estimator_start=estimator_start, observer=keep)
        # every row departed before H - τ: the flight stopped early and the states are frozen
        mask = converged(f, before.get("x", f.final_state), lyapunov_matrix(policy, core.dyn, core.input_indices))
    return mask, H


def recoverable_mask(dyn: LateralDynamics, sl: Slice, constraints: ConstraintSet, inputs: str = "tv,aileron",
                     rate_limits: bool = True, rays: int = RECOVERABLE_RAYS):
    """Which lattice points of the slice are recoverable under ``constraints``
    (:class:`.recoverable.RecoverableSet` at its default horizon and knots).

    The set is convex and holds trim, so its slice is the polygon of its extents along
    ``rays`` rays (:func:`.recoverable.slice_extents`); the polygon is inscribed in the set
    (a point inside it is recoverable, to the LP's tolerance), clipped to the window.

    Returns
    -------
    mask : (grid², ) bool array, lattice order of :meth:`Slice.points`
    polygon : (rays, 2) array, deg and deg/s
    rset : RecoverableSet
    """
    rset = RecoverableSet(dyn, constraints, inputs=inputs, rate_limits=rate_limits)
    _, poly = slice_extents(rset, sl, rays, window_only=True)
    return MplPath(poly).contains_points(sl.coords_deg()), poly, rset


def flight_excursions(policy, core, X, horizon_s: float, estimator_start: str = "measured"):
    """Whether each flight from X (N, n) left the core's limits (departed) and the peak |β|,
    |p|, |r|, |φ| (N, 4) it reached, rad and rad/s (up to its departure), over ``horizon_s``."""
    peak = np.abs(np.asarray(X, float)[:, :4]).copy()

    def keep(k, obs, start, action, result):
        np.maximum(peak, np.abs(result[4]["state"][:, :4]), out=peak)

    f = fly(policy, core, X, horizon_s, estimator_start=estimator_start, observer=keep)
    return f.departed, peak


def coverage_from_extents(theta, rho_r, att_lo, att_hi) -> dict:
    """The coverage |A ∩ R| / |R| of a star-shaped set R by A from their extents along rays, with bounds.

    Parameters
    ----------
    theta : (k,) array
        Ray angles, rad (box-normalised slice coordinates), any order, in [0, 2π).
    rho_r : (k,) array
        R's extent along each ray.
    att_lo, att_hi : (k,) arrays
        A bracket on A's extent along each ray (A star-shaped about trim along the ray).

    Returns
    -------
    dict
        ``{"coverage", "coverage_low", "coverage_high", "angular_error"}``.

    Notes
    -----
    With m = min(ρ_A, ρ_R), the covered area is I = ½∮ m² dθ and the uncovered U = ½∮ (ρ_R² − m²) dθ,
    coverage I / (I + U). The point value integrates both by the trapezoidal rule between
    neighbouring rays (with evenly spread rays: Σ m² / Σ ρ_R²). The bounds take, on each
    angular interval, the smaller and the larger of the interval's two end values of m² and of
    ρ_R² − m² — exact when the radial functions are monotone between neighbouring rays, i.e. no
    spike of the set narrower than the rays' spacing — with the bisection's bracket on ρ_A at
    the ends: coverage_low = I_min / (I_min + U_max), coverage_high = I_max / (I_max + U_min).
    ``angular_error`` is the part of the interval's width that the angular sampling alone adds
    (the same bounds with the bracket collapsed to its midpoint).
    """
    order = np.argsort(theta)
    th = np.asarray(theta, float)[order]
    r = np.asarray(rho_r, float)[order]
    lo, hi = (np.minimum(np.asarray(x, float)[order], r) for x in (att_lo, att_hi))
    dth = np.diff(np.concatenate([th, [th[0] + 2 * np.pi]]))
    nxt = lambda x: np.roll(x, -1)

    def bounds(mlo, mhi):
        i_lo = np.minimum(mlo ** 2, nxt(mlo) ** 2)
        i_hi = np.maximum(mhi ** 2, nxt(mhi) ** 2)
        u_lo = np.minimum(r ** 2 - mhi ** 2, nxt(r ** 2 - mhi ** 2))
        u_hi = np.maximum(r ** 2 - mlo ** 2, nxt(r ** 2 - mlo ** 2))
        I0, I1, U0, U1 = (float(np.sum(x * dth)) for x in (i_lo, i_hi, u_lo, u_hi))
        return (I0 / (I0 + U1) if I0 + U1 > 0 else math.nan, I1 / (I1 + U0) if I1 + U0 > 0 else math.nan)

    mid = 0.5 * (lo + hi)
    trap = lambda f: float(np.sum(0.5 * (f + nxt(f)) * dth))
    den = trap(r ** 2)
    cov = trap(mid ** 2) / den if den > 0 else math.nan
    c_lo, c_hi = bounds(lo, hi)
    a_lo, a_hi = bounds(mid, mid)
    return {"coverage": cov, "coverage_low": min(c_lo, cov), "coverage_high": max(c_hi, cov),
            "angular_error": max(cov - a_lo, a_hi - cov)}


def boundary_extents(policy, core, sl: Slice, rset: RecoverableSet, rays: int, criterion: str = "convergence",
                     estimator_start: str = "measured", horizon_s: float | None = None, rel_tol: float = 2e-3,
                     max_rays: int | None = None, width_tol: float = 0.05):
    """Recoverable and attraction extents along rays of the slice, and the coverage from them.

    Along each ray (box-normalised slice coordinates, as :func:`.recoverable.slice_extents`)
    the recoverable extent ρ_R is one LP; the attraction extent ρ_A is found by bisection on
    the flown closed loop (every ray in one batch per step) over [0, 1.5 ρ_R], to ``rel_tol``
    of ρ_R: the attraction region is assumed star-shaped about trim along the ray (the first
    failure found ends it). Both are measured inside the window, as a lattice map is: where the
    set reaches past it (``clipped_at_window``; e.g. along the slab of a one-unstable-mode
    region without constraints) ρ_R is the window's edge and ρ_A is searched up to it.

    The coverage and its bounds are :func:`coverage_from_extents`: the bounds hold both the
    bisection's brackets and the angular sampling (an elongated set's area sits in a few rays:
    8 evenly spread rays can over- or under-weight its long axis). Starting from ``rays`` even
    rays, the angular intervals that carry the most of the bounds' width are halved (new rays,
    their LPs and bisections) until the width coverage_high − coverage_low is at most
    ``width_tol`` or ``max_rays`` rays are used (default 8 × ``rays``; ``max_rays = rays``:
    no refinement, the bounds still cover the sampling).

    Returns
    -------
    list of dict
        ``{"angle_deg", "recoverable_extent", "attraction_extent", "clipped_at_window"}`` per ray
        (sorted by angle), extents in units of the window's half-widths (a point of extent s is
        s × (cos θ · half_x, sin θ · half_y)).
    summary : dict
        ``{"coverage", "coverage_low", "coverage_high", "angular_error", "rays", "rays_used",
        "width_tol", "horizon_s"}`` (:func:`coverage_from_extents`; ``rays`` the even start).
    """
    max_rays = 8 * int(rays) if max_rays is None else int(max_rays)
    if max_rays < rays:
        raise ValueError(f"max_rays = {max_rays} must be >= rays = {rays}")
    half = np.array([max(abs(lo), abs(hi)) for lo, hi in sl.bounds])
    D = sl.directions(core.dyn)
    H = horizon_s

    def extents(th, rho_r):
        """Attraction brackets (lo, hi) along rays th with recoverable extents rho_r."""
        nonlocal H
        edge = 1.0 / np.maximum(np.abs(np.cos(th)), np.abs(np.sin(th)))  # the window's edge along each ray
        clipped = rho_r >= edge * (1 - 1e-9)  # the set reaches past the window: its extent there is the edge
        dirs = np.radians(np.stack([np.cos(th), np.sin(th)], axis=1) * half) @ D  # (k, n) per unit extent
        lo, hi = np.zeros(len(th)), np.where(clipped, rho_r, 1.5 * rho_r)
        ok_hi, H = attracted(policy, core, hi[:, None] * dirs, criterion, estimator_start=estimator_start, horizon_s=H)
        lo[ok_hi] = hi[ok_hi]  # attracted at the top of the search (clipped rays, or C does not bind)
        while np.any((hi - lo) > rel_tol * rho_r):
            mid = 0.5 * (lo + hi)
            ok, _ = attracted(policy, core, mid[:, None] * dirs, criterion, estimator_start=estimator_start, horizon_s=H)
            lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
        hi[ok_hi] = lo[ok_hi]
        return lo, hi, clipped

    th0, pts = slice_extents(rset, sl, rays, window_only=True)
    th, rho_r = th0, np.linalg.norm(pts / half, axis=1)
    lo, hi, clipped = extents(th, rho_r)
    while True:
        summary = coverage_from_extents(th, rho_r, lo, hi)
        if not (summary["coverage_high"] - summary["coverage_low"] > width_tol and len(th) < max_rays):
            break
        # each interval's share of the bounds' width: the spread of its two end values
        o = np.argsort(th)
        th, rho_r, lo, hi, clipped = th[o], rho_r[o], lo[o], hi[o], clipped[o]
        dth = np.diff(np.concatenate([th, [th[0] + 2 * np.pi]]))
        m = np.minimum(0.5 * (lo + hi), rho_r)
        spread = (np.abs(m ** 2 - np.roll(m, -1) ** 2) + np.abs((rho_r ** 2 - m ** 2) - np.roll(rho_r ** 2 - m ** 2, -1))) * dth
        k = min(max(1, len(th) // 2), max_rays - len(th))  # at most the count doubles per round
        pick = np.argsort(spread)[::-1][:k]
        pick = pick[spread[pick] >= 0.25 * spread[pick[0]]]
        new = th[pick] + 0.5 * dth[pick]
        new = np.where(new >= 2 * np.pi, new - 2 * np.pi, new)
        r_new = ray_extents(rset, sl, new, window_only=True)
        l_new, h_new, c_new = extents(new, r_new)
        th, rho_r = np.concatenate([th, new]), np.concatenate([rho_r, r_new])
        lo, hi, clipped = np.concatenate([lo, l_new]), np.concatenate([hi, h_new]), np.concatenate([clipped, c_new])
    o = np.argsort(th)
    rows = [{"angle_deg": float(math.degrees(t)), "recoverable_extent": float(r), "attraction_extent": float(0.5 * (a + b)),
             "clipped_at_window": bool(c)}
            for t, r, a, b, c in zip(th[o], rho_r[o], lo[o], hi[o], clipped[o])]
    summary.update({"rays": int(rays), "rays_used": int(len(th)), "width_tol": float(width_tol), "horizon_s": float(H)})
    return rows, summary


def outside_count(attracted: np.ndarray, controllable: np.ndarray, grid: int) -> int:
    """Attracted points outside the controllable region dilated by one lattice cell."""
    c = controllable.reshape(grid, grid)
    dil = c.copy()
    dil[1:, :] |= c[:-1, :]
    dil[:-1, :] |= c[1:, :]
    dil[:, 1:] |= c[:, :-1]
    dil[:, :-1] |= c[:, 1:]
    return int(np.sum(attracted & ~dil.ravel()))


def coverage(attracted: np.ndarray, controllable: np.ndarray) -> float:
    """|attraction ∩ controllable| / |controllable| (NaN for an empty controllable mask)."""
    n = int(controllable.sum())
    return float((attracted & controllable).sum() / n) if n else math.nan


def _nonlinear_ceiling_on_slice(core, sl, constraints, out):
    """The committed nonlinear ceiling (:func:`.recoverable_nonlinear.cached_ceiling`) into ``out``
    (``"nonlinear_ceiling"``: its START share and (β, p) rays) and, when the map is the rays' slice
    (β, p with the lag states at 0) under the same constraint set, its lattice mask: the polygon
    of the rays' extents and their mirror images (the model is odd in the state), a star-shaped
    set about trim through as many rays as were solved, coarse; else None."""
    from matplotlib.path import Path as _Path

    from .recoverable_nonlinear import CACHED, cached_ceiling

    name = constraints.name
    if name not in CACHED:
        out["nonlinear_ceiling"] = {"error": f"no nonlinear ceiling for the {name!r} set (have: {', '.join(CACHED)})"}
        return None
    j, _ = cached_ceiling(core.dyn, None, name)  # the record and its rays (no test starts here)
    out["nonlinear_ceiling"] = j
    rays = (j.get("slice_beta_p") or {}).get("rays")
    if "error" in j or not rays or tuple(sl.names) != ("beta", "p") or sl.lag_start != "zero":
        return None
    pts = [(r["beta_deg"], r["p_dps"]) for r in rays]
    poly = np.array(pts + [(-b, -p) for b, p in pts])
    out["nonlinear_ceiling"]["slice_polygon_deg"] = poly.tolist()
    return _Path(poly).contains_points(sl.coords_deg())


def region_case(core, policy, controller: str, sl: Slice, inputs: str = "tv,aileron",
                rate_limits: bool = True, model: str | None = None, criterion: str = "convergence",
                estimator_start: str = "measured", horizon_s: float | None = None,
                constraints: ConstraintSet | str | None = None, boundary_rays: int | None = None,
                recoverable_rays: int = RECOVERABLE_RAYS):
    """One ``highalpha regions`` case: the controllable and attraction masks and their JSON.

    Parameters
    ----------
    core : BatchedLatDir
        Noise-free, built with the same ``inputs`` and ``rate_limits``, and ``envelope``
        as ``criterion`` needs (:func:`attraction_mask`). With ``constraints`` its departure
        limits are tightened to C (:meth:`BatchedLatDir.limit_states`): a flight that leaves C
        ends there, not attracted.
    policy : SB3-style policy
        The controller flown (``controller`` is its name in the JSON).
    controller : str
    sl : Slice
        With the lag start of the case (both regions use it).
    inputs : {"tv,aileron", "aileron"}
    rate_limits : bool
    model : str, optional
        Model name for the JSON (default: the core's aerodynamic model's name).
    criterion, estimator_start, horizon_s
        :func:`attraction_mask`.
    constraints : ConstraintSet or {"validity", "envelope", "none"}, optional
        The state-constraint set C (:mod:`.constraint_sets`). None: the JSON of before, without
        C, the recoverable set or the excursions.
    boundary_rays : int, optional
        Also the extents along this many rays (:func:`boundary_extents`).
    recoverable_rays : int
        Rays of the recoverable set's polygon on the lattice (:func:`recoverable_mask`).

    Returns
    -------
    out : dict
        The ``highalpha regions --json`` object (``docs/design.md``).
    ctrl, att : (grid², ) bool arrays
        Controllable and attraction masks.
    """
    if isinstance(constraints, str):
        constraints = constraint_set(constraints, core.dyn)
    if constraints is not None:
        core.limit_states(constraints.array())
    ctrl = controllable_mask(core.dyn, sl, inputs, rate_limits)
    if callable(getattr(policy, "reset_stats", None)):  # e.g. agents.mpc.MPCPolicy: its soft limits' slack
        policy.reset_stats()
    att, H = attraction_mask(policy, core, sl, criterion, estimator_start=estimator_start,
                             horizon_s=horizon_s, return_horizon=True)
    slack = policy.soft_slack() if callable(getattr(policy, "soft_slack", None)) else None
    cell = sl.cell_area()
    out = {"alpha": float(core.alpha_deg), "model": model or core.dyn.aero.name, "controller": controller,
           "inputs": inputs.split(","), "slice": list(sl.names), "bounds": sl.bounds_json(),
           "grid": sl.grid, "rate_limits": bool(rate_limits),
           "criterion": criterion, "lag_start": sl.lag_start, "estimator_start": estimator_start,
           "horizon_s": float(H),
           "controllable_fraction": float(ctrl.mean()), "attraction_fraction": float(att.mean()),
           "controllable_area": float(ctrl.sum() * cell), "attraction_area": float(att.sum() * cell),
           "area_units": sl.area_units(), "coverage": coverage(att, ctrl),
           "attracted_outside_controllable": outside_count(att, ctrl, sl.grid)}
    if slack is not None:  # over the map's flights
        out["soft_slack"] = slack
    if constraints is None:
        return out, ctrl, att
    left, peak = flight_excursions(policy, core, sl.points(core.state_names, core.dyn), H, estimator_start)
    pk = np.degrees(peak[att])
    out["constraints"] = constraints.to_json()
    # what the flights were actually held to: the set, or the core's own departure limits where
    # they are tighter (a set wider than the envelope, e.g. validity's |β| to the tables' edge,
    # still ends a flight at the envelope unless the core was made with envelope=False)
    flown = np.asarray(core._limits[0], float)
    out["constraints"]["flown_limits"] = {f"{s}_{'deg' if s in ('beta', 'phi') else 'dps'}": float(np.degrees(v))
                                          for s, v in zip(("beta", "p", "r", "phi"), flown)}
    try:
        rec, _, rset = recoverable_mask(core.dyn, sl, constraints, inputs, rate_limits, recoverable_rays)
    except ValueError as e:  # a nonlinear model: its recoverable set is not this LP
        rec = rset = None
        out.update({"recoverable_error": str(e), "recoverable_fraction": None, "recoverable_area": None,
                    "coverage_recoverable": None, "attracted_outside_recoverable": None})
        if core.dyn.aero.is_nonlinear:
            rec = _nonlinear_ceiling_on_slice(core, sl, constraints, out)
            if rec is not None:
                out.update({"recoverable_error": None, "recoverable_horizon_s": out["nonlinear_ceiling"]["T_s"],
                            "recoverable_fraction": float(rec.mean()),
                            "recoverable_area": float(rec.sum() * cell), "coverage_recoverable": coverage(att, rec),
                            "attracted_outside_recoverable": outside_count(att, rec, sl.grid)})
                rec = None  # the LP's figures below are not this set's
    if rec is not None:
        out.update({"recoverable_horizon_s": rset.horizon_s, "recoverable_knot_dt_s": rset.knot_dt,
                    "recoverable_fraction": float(rec.mean()), "recoverable_area": float(rec.sum() * cell),
                    "coverage_recoverable": coverage(att, rec),
                    "attracted_outside_recoverable": outside_count(att, rec, sl.grid)})
    out.update({"left_constraints_fraction": float(left.mean()),
                "peak_deg": {s: ({"median": float(np.median(pk[:, i])), "max": float(pk[:, i].max())} if len(pk)
                                 else {"median": None, "max": None})
                             for i, s in enumerate(("beta", "p", "r", "phi"))}})
    if boundary_rays and rset is not None:
        rows, summary = boundary_extents(policy, core, sl, rset, int(boundary_rays), criterion, estimator_start, H)
        out["boundary"] = rows
        out["boundary_coverage"] = summary
    return out, ctrl, att
