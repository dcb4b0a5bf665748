"""Lateral/directional equations of motion: eq. (8), state space (13)/(14), nonlinear (15).

Eq. (8), linearised about level flight at α0 (decoupled from the longitudinal motion)::

    dβ/dt = p sin α0 − r cos α0 + (−T δ_Tψ + q̄ S C_y)/(m V) + (g/V) cos α0 φ
    dp/dt = q̄ S b C_l / I_x
    dr/dt = q̄ S b C_n / I_z + T R_T δ_Tψ / I_z
    dφ/dt = p + r tan α0

with T the trim thrust of the flight condition (:meth:`Aircraft.trim`). With a product of
inertia I_xz ≠ 0 (body axes) the moment rows become [[I_x, −I_xz], [−I_xz, I_z]] (ṗ, ṙ) =
(q̄ S b C_l, q̄ S b C_n + T R_T δ_Tψ), Euler's equations linearised about wings-level flight;
the paper's eq. (8) is the case I_xz = 0.

with C_y, C_l, C_n from an :class:`~highalpha_env.aero.AeroModel`. A lag state C_d obeys
τ (b/2V) dC_d/dt + C_d = C_β,d β (eq. 11), i.e. dC_d/dt = (2V/(bτ)) (C_β,d β − C_d).
States are ``(beta, p, r, phi, <lag states>)`` in rad, rad/s and dimensionless; inputs
``(delta_t, delta_a)`` in rad, or ``(delta_r, delta_a)`` for an aircraft with a rudder and
no thrust vectoring (its aerodynamics give ``derivs[c]["dr"]``: column 0 of B is then
q̄ S (C_yδr/(m V), b C_lδr, b C_nδr) through the inverse inertia, like the aileron's). All functions are batch first: ``x`` is ``(N, n)``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

from .actuators import INPUT_NAMES
from .aero import AeroModel, NonlinearLagSet, make_aero
from .aircraft import G0, Aircraft

RIGID_STATES = ("beta", "p", "r", "phi")
UNITS = {"beta": "rad", "p": "rad/s", "r": "rad/s", "phi": "rad", "Cl_d": "-", "Cn_d": "-", "Cl_d2": "-", "Cn_d2": "-",
         "delta_t": "rad", "delta_a": "rad", "delta_r": "rad"}


@dataclass(frozen=True)
class StateSpace:
    """ẋ = A x + B u, y = C x + D u, with names and units of every signal."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    state_names: tuple
    input_names: tuple
    output_names: tuple

    @property
    def state_units(self) -> tuple:
        return tuple(UNITS[s] for s in self.state_names)

    @property
    def input_units(self) -> tuple:
        return tuple(UNITS[s] for s in self.input_names)

    @property
    def output_units(self) -> tuple:
        return tuple(UNITS[s] for s in self.output_names)


def foh_discretize(A: np.ndarray, B: np.ndarray, dt: float):
    """Exact discretisation of ẋ = A x + B u for an input ramping from u₀ to u₁ over dt.

    x₁ = Φ x₀ + Γ₀ u₀ + Γ₁ u₁ with, from E = expm([[A dt, B dt, 0], [0, 0, I], [0, 0, 0]])
    acting on (x, u₀, u₁ − u₀): Φ = E₁₁, Γ₁ = E₁₃, Γ₀ = E₁₂ − E₁₃. With u₀ = u₁ this is the
    zero-order hold Φ x₀ + (Γ₀ + Γ₁) u₀.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt = {dt} s must be finite and > 0")
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n] = A * dt
    M[:n, n:n + m] = B * dt
    M[n:n + m, n + m:] = np.eye(m)
    E = expm(M)
    return E[:n, :n], E[:n, n:n + m] - E[:n, n + m:], E[:n, n + m:]


class NonFiniteError(ValueError):
    """A state or input holds NaN or inf."""


class SideslipRangeError(ValueError):
    """The nonlinear model was asked outside the sideslip range of its static tables."""


def _check_finite(name: str, v: np.ndarray):
    if not np.isfinite(v).all():
        bad = np.argwhere(~np.isfinite(v))[0]
        raise NonFiniteError(f"{name} holds a non-finite value at index {tuple(int(i) for i in bad)}: "
                             f"{v[tuple(bad)]}")


class LateralDynamics:
    """The lateral/directional motion of an aircraft at one trim α0 with one aerodynamic model.

    Parameters
    ----------
    aircraft : Aircraft, optional
        Defaults to ``delta65``.
    aero : AeroModel or str, optional
        An aerodynamic model or a model name (``"unsteady"``, ``"derivative"``, ``"nonlinear"``).
    alpha_deg : float
        Trim angle of attack α0, deg, inside the aircraft's tables.
    k : float, optional
        Reduced frequency when ``aero="derivative"``.
    """

    def __init__(self, aircraft: Aircraft | None = None, aero: AeroModel | str = "unsteady",
                 alpha_deg: float = 40.0, k: float | None = None):
        if isinstance(aero, str):
            aero = make_aero(aircraft, aero, k)
        elif k is not None:
            raise ValueError("pass k only with a model name, not with an AeroModel instance")
        self.aero = aero
        self.aircraft = ac = aero.aircraft
        self.alpha_deg = ac.check_alpha(alpha_deg)
        self.fc = fc = ac.trim(self.alpha_deg)
        self.lin = lin = aero.linear(self.alpha_deg)
        self.state_names = RIGID_STATES + tuple(g.state_name for g in lin.lags)
        self.n = len(self.state_names)
        self.input_names = INPUT_NAMES

        a, V, q, T = fc.alpha, fc.V, fc.qbar, fc.T
        S, b, m = ac.area_m2, ac.span_m, ac.mass_kg
        # rows 1, 2 are first the rolling and yawing moments (N m per unit state or input), then
        # mapped to (ṗ, ṙ) by the inverse inertia tensor (module docstring; Ixz = 0 gives eq. 8)
        ky, kl, kn = q * S / (m * V), q * S * b, q * S * b
        hat = b / (2 * V)  # p̂ = p b/2V
        d = lin.derivs
        A = np.zeros((self.n, self.n))
        B = np.zeros((self.n, 2))
        A[0, :4] = [ky * d["Cy"]["beta"], math.sin(a) + ky * hat * d["Cy"]["p"],
                    -math.cos(a) + ky * hat * d["Cy"]["r"], G0 / V * math.cos(a)]
        A[1, :3] = [kl * d["Cl"]["beta"], kl * hat * d["Cl"]["p"], kl * hat * d["Cl"]["r"]]
        A[2, :3] = [kn * d["Cn"]["beta"], kn * hat * d["Cn"]["p"], kn * hat * d["Cn"]["r"]]
        A[3, 1:3] = [1.0, math.tan(a)]
        # thrust T along the body x axis deflected by δ_Tψ: side force −T δ_Tψ, yawing moment T R_T δ_Tψ
        B[0] = [-T / (m * V), ky * d["Cy"]["da"]]
        B[1] = [0.0, kl * d["Cl"]["da"]]
        B[2] = [T * ac.thrust_arm_m, kn * d["Cn"]["da"]]
        if "dr" in d["Cl"]:  # a rudder instead of thrust vectoring (tabulated aircraft): column 0 is δ_r
            B[:3, 0] = [ky * d["Cy"]["dr"], kl * d["Cl"]["dr"], kn * d["Cn"]["dr"]]
            self.input_names = ("delta_r", "delta_a")
        moment_row = {"Cl": 1, "Cn": 2, "Cy": 0}
        moment_gain = {"Cl": kl, "Cn": kn, "Cy": ky}
        for i, g in enumerate(lin.lags, start=4):
            A[moment_row[g.coefficient], i] = moment_gain[g.coefficient]
            A[i, 0] = g.beta_d / (g.tau * hat)
            A[i, i] = -1.0 / (g.tau * hat)
        self._Jinv = Jinv = np.linalg.inv(ac.inertia_matrix)
        A[1:3] = Jinv @ A[1:3]
        B[1:3] = Jinv @ B[1:3]
        self.A, self.B = A, B
        self._hat = hat
        self._nl = aero.nonlinear_lags(self.alpha_deg) if aero.is_nonlinear else ()
        # all lags at once: the β-only factors of eq. (6) are shared (aero.NonlinearLagSet)
        self._nl_stacked = NonlinearLagSet(self._nl) if self._nl else None
        self._lag_cols = slice(4, 4 + len(self._nl))  # the states the nonlinear lags drive
        self._ws_cache = None  # the right-hand side's buffers for the last batch size (_own_workspace)
        self._beta_max = aero.beta_max()
        self._kin_gravity, self._kin_tan = G0 / V * math.cos(a), math.tan(a)  # see _add_kinematics
        # The attached sideslip moments C_att(β) = C_β,att β + (Fig. 7's correction): the linear
        # part is in A (the linearisation); the correction (one per lag's coefficient, zero up to
        # ψ₁) is added through G (L, n), the map of one unit of each coefficient into ẋ (side
        # force into β̇, moments through the inverse inertia into ṗ, ṙ).
        self._A_rhs, self._G = A, None
        if self._nl and self._nl_stacked.has_attached_correction:
            G = np.zeros((len(self._nl), self.n))
            for j, g in enumerate(self._nl):
                if g.coefficient == "Cy":
                    G[j, 0] = ky
                else:
                    G[j, 1:3] = Jinv[:, {"Cl": 0, "Cn": 1}[g.coefficient]] * kl
            self._G = G
            # the nonzero columns of each row, as a slice where contiguous (a view, not a copy)
            self._G_cols = [c if len(c) == 0 or c[-1] - c[0] != len(c) - 1 else slice(int(c[0]), int(c[-1]) + 1)
                            for c in (np.flatnonzero(G[j]) for j in range(len(self._nl)))]

    # ------------------------------------------------------------------ linear views
    def state_space(self) -> StateSpace:
        """Eq. (13) (derivative model) or (14) (lag models) with y = the rigid-body states.

        C ∈ R^{4×n} selects (β, p, r, φ): the paper's measurement vector (C = I₄ for the
        derivative model). For the nonlinear model this is its linearisation at β = 0.
        """
        C = np.eye(4, self.n)
        return StateSpace(self.A.copy(), self.B.copy(), C, np.zeros((4, 2)),
                          self.state_names, self.input_names, RIGID_STATES)

    def eigenvalues(self) -> np.ndarray:
        """Eigenvalues of A, 1/s."""
        return np.linalg.eigvals(self.A)

    # ------------------------------------------------------------------ right-hand side
    def rhs(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """ẋ for a batch: eq. (12) for linear models, eq. (15) for the nonlinear one (with the
        large-bank kinematics sin φ, r cos φ tan α0 of :meth:`_add_kinematics`).

        Parameters
        ----------
        x : (N, n) array
            States, SI units and rad (see :attr:`state_names`).
        u : (N, 2) or (2,) array
            Applied deflections (δ_Tψ, δ_a), rad.

        Returns
        -------
        (N, n) array
            Time derivatives, per s.
        """
        x = np.atleast_2d(np.asarray(x, float))
        u = np.atleast_2d(np.asarray(u, float))
        if x.shape[-1] != self.n or u.shape[-1] != 2:
            raise ValueError(f"x must be (N, {self.n}) {self.state_names} and u (N, 2), "
                             f"got {x.shape} and {u.shape}")
        _check_finite("state x", x)
        _check_finite("input u", u)
        return self._rhs(x, u)

    def _rhs(self, x, u):
        dx = x @ self._A_rhs.T + u @ self.B.T
        if self._nl:
            cols = self._lag_cols
            self._nonlinear_rates(x[:, 0], x[:, cols], dx, x=x)
        return dx

    def _workspace(self, n_rows: int) -> dict:
        """Buffers for :meth:`_nonlinear_rates` on ``n_rows`` rows (the lag set's and the kinematics')."""
        ws = self._nl_stacked._workspace(n_rows)
        ws["kin"], ws["kin_gain"] = np.empty((2, n_rows)), np.empty((2, n_rows))
        ws["kin_gain"][0] = self._kin_gravity  # row 1 is tan α0 r, set at each use
        ws["G"] = np.empty((n_rows, self.n))
        return ws

    def __getstate__(self):  # the buffers are scratch: not pickled (e.g. to a worker process)
        return {**self.__dict__, "_ws_cache": None}

    def _own_workspace(self, n_rows: int) -> dict:
        """:meth:`_workspace` for ``n_rows`` rows, kept for the last batch size used."""
        ws = getattr(self, "_ws_cache", None)  # (None also for an object built without __init__)
        if ws is None or ws["abs"].shape[0] != n_rows:
            ws = self._ws_cache = self._workspace(n_rows)
        return ws

    def _nonlinear_rates(self, beta, cd, dx, return_dC=False, x=None, ws=None):
        """Into ``dx`` (N, n): the lag rows (eq. 6, 1/s), added C_att(β)'s nonlinear part and, with
        the states ``x`` (N, n), the nonlinear kinematics (:meth:`_add_kinematics`).

        ``beta`` (N,), ``cd`` (N, L) the lag states; ``dx`` holds the linear part x Aᵀ + u Bᵀ.
        Raises :class:`SideslipRangeError` first, evaluating nothing, if a β is outside the tables.
        ``ws``: buffers of :meth:`_workspace` owned by the caller (a returned ΔC is then one of
        them); None: this object's own for the batch size (kept between calls, so that :meth:`rhs`
        does not allocate them each time: like :class:`Stepper`, not to be shared between threads).
        """
        if ws is None:
            ws = self._own_workspace(len(beta))
        ab = np.abs(beta, out=ws["abs"])
        amax = float(np.maximum.reduce(ab, initial=0.0))
        if amax > self._beta_max:
            self._check_beta(beta)
        corr = self._nl_stacked.rates_into(beta, cd, dx[:, self._lag_cols], self._hat, abs_beta=ab, abs_max=amax,
                                           return_dC=return_dC, workspace=ws)
        if return_dC:
            corr, dC = corr
        if self._G is not None:
            t = ws["G"]
            for j, e in enumerate(corr):
                if e is not None:
                    cols = self._G_cols[j]  # G e into its columns (one product, one sum per element)
                    g = self._G[j, cols]
                    tj = np.multiply(e[:, None], g, out=t[:, :len(g)])
                    dx[:, cols] += tj
        if x is not None:
            self._add_kinematics(x, dx, ws)
        return dC if return_dC else dx

    def _add_kinematics(self, x, dx, ws=None):
        """Add to ``dx`` the large-bank kinematics the linear rows of A leave out (nonlinear model).

        Eq. (8) is the linearisation of two exact relations about wings-level flight. The gravity
        component along the body y axis is g cos θ sin φ; as a side force per unit mass it turns
        the velocity at (g/V) cos β cos θ sin φ (plus terms in sin β sin θ and sin β cos θ cos φ
        that vanish at β = 0). Euler's kinematic relation is φ̇ = p + tan θ (q sin φ + r cos φ).
        In the decoupled lateral motion at trim the pitch rate is q = 0 and, in level flight
        (γ = 0), θ = α0; so, to first order in β,

            dβ/dt ⊃ (g/V) cos α0 sin φ,      dφ/dt = p + r cos φ tan α0,

        which eq. (8) linearises to (g/V) cos α0 φ and p + r tan α0. This adds their differences,
        (g/V) cos α0 (sin φ − φ) and r tan α0 (cos φ − 1), both of zero slope at φ = 0 (the
        linearisation at the trim stays eq. 14). Still neglected: θ̇ = q cos φ − r sin φ (a yaw
        rate while banked changes the pitch attitude, so θ, α and V leave their trim), q sin φ in
        φ̇, the cos β and sin β factors of the gravity and wind-axis terms (second order in β
        beside the first-order terms kept), and the loss of vertical lift cos φ (the height and
        speed are held at their trim, as in the paper's decoupled model).

        ``ws``: buffers of :meth:`_workspace` (None: fresh ones). The two terms are computed as
        one (2, N) array, [sin φ − φ, cos φ − 1] times [(g/V) cos α0, tan α0 r], and added to
        the columns β̇, φ̇ in one call.
        """
        if ws is None:
            ws = self._own_workspace(len(x))
        phi = x[:, 3]
        k = ws["kin"]
        np.sin(phi, out=k[0])
        np.cos(phi, out=k[1])
        k[0] -= phi
        k[1] -= 1.0
        gain = ws["kin_gain"]
        np.multiply(x[:, 2], self._kin_tan, out=gain[1])
        k *= gain
        dx[:, 0:4:3] += k.T

    def _check_beta(self, beta):
        """Raise :class:`SideslipRangeError` if a sideslip of the batch ``beta`` (N,) is outside the tables."""
        ab = np.abs(beta)
        if ab.max(initial=0.0) > self._beta_max:  # initial: an empty batch is inside
            i = int(np.argmax(ab))
            raise SideslipRangeError(
                f"beta = {math.degrees(beta[i]):.2f} deg (row {i}) is outside the nonlinear "
                f"model's static tables (|beta| <= {math.degrees(self._beta_max):g} deg)")

    def aero_nonlinear_term(self, x: np.ndarray) -> np.ndarray:
        """f(x) of eq. (15): the nonlinear model's ẋ minus its linearisation A x (zero for linear models):
        the aerodynamic terms and the large-bank kinematics (:meth:`_add_kinematics`)."""
        x = np.atleast_2d(np.asarray(x, float))
        u = np.zeros((x.shape[0], 2))
        return self.rhs(x, u) - x @ self.A.T

    # ------------------------------------------------------------------ time stepping
    def discretize(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact discretisation of the linear model for an input ramp over one period.

        With u(t) going linearly from u₀ to u₁ over [0, dt] (what the rate-limited actuator
        applies), x₁ = Φ x₀ + Γ₀ u₀ + Γ₁ u₁ exactly (:func:`foh_discretize`); a constant
        input (u₀ = u₁) gives the zero-order hold Φ x₀ + (Γ₀ + Γ₁) u₀.

        Returns
        -------
        Phi, Gamma0, Gamma1 : arrays (n, n), (n, 2), (n, 2)
        """
        return foh_discretize(self.A, self.B, dt)

    def stepper(self, dt: float, kernel: str = "auto") -> "Stepper":
        """A batched one-period integrator: exact (FOH/ZOH) for linear models, RK4 (sub-stepped where stiff) for nonlinear
        (``kernel``: see :class:`Stepper`)."""
        return Stepper(self, dt, kernel)


class StiffnessError(ValueError):
    """A nonlinear step would need more sub-steps than :attr:`Stepper.MAX_SUBSTEPS` to stay accurate."""


class Stepper:
    """Advance a batch of states over one control period with a ramped input.

    ``step(x, u0, u1)`` maps (N, n) states and (N, 2) start/end deflections (rad) to the
    states one period later. Linear models use the exact discretisation
    (:meth:`LateralDynamics.discretize`); the nonlinear model classical RK4 with the input at
    its ramp value in each stage, in one step of ``dt`` where that is accurate and in ``m``
    equal sub-steps on the rows where it is not.

    Why sub-steps: the stiff part of the nonlinear model is its lag rows (eq. 6). A lag's own
    eigenvalue λ = ∂(dC_d/dt)/∂C_d = −(g/τ₁ + 2 k2,eff ΔC + 3 k3,eff ΔC²)(2V/b) grows with the
    square of its distance ΔC from the static curve. Measured (the C_l,d row, most negative over
    |β| ≤ 25°, ΔC of either sign): at 40° it is −0.3 1/s at ΔC = 0, −3.5 1/s at |ΔC| = 0.05 and
    −13 1/s at 0.1; at 30–35°, where the hysteresis fold's k3 = 2/(τA²) is 380–640 per unit C²,
    −35 … −64 1/s at |ΔC| = 0.05 and −127 … −230 1/s at 0.1 (time scales down to 4 ms, not the
    linearisation's ≳ 0.5 s; a sudden sideslip or a reversal puts a lag 0.03–0.1 away). RK4 is stable for λ h ≥ −2.785 on
    the real axis, but already at λ h = −2.5 its amplification 0.62 is 7× the exact e^{λh} =
    0.08: a lag far from its branch then relaxes several times too slowly, and β drifts by degrees
    over 3 s (7° at 35° in the flights of ``tests/test_dynamics.py``). Each step therefore bounds |λ| per row from the first stage's ΔC
    (:meth:`~highalpha_env.aero.NonlinearLagSet.stiffness_bound`, an upper bound over the band
    weights) and integrates the rows with |λ| dt > :attr:`LAMBDA_DT` in ``m = ⌈|λ| dt /
    LAMBDA_DT⌉`` sub-steps (each row its own ``m``, so that a row's result does not
    depend on the rest of its batch). At |λ| h = 1 RK4's
    amplification 0.375 is within 2 % of e^{−1}: ``tests/test_dynamics.py`` holds β within
    0.05° of a dt/16 solution over hundreds of flights at 30–40° from mixed lag starts. A step
    that would need more than :attr:`MAX_SUBSTEPS` raises :class:`StiffnessError` (a state far
    outside anything reachable, |ΔC| ≳ 0.6) instead of running on unnoticed.

    Like :meth:`LateralDynamics.rhs`, a stage whose sideslip lies outside the nonlinear
    model's tables raises :class:`SideslipRangeError` (each stage is checked before it is
    evaluated: the message names the first offending stage's row).

    How (for small batches, where each NumPy call has a fixed cost whatever its size): the
    work is done by :meth:`_advance` on one stacked array ``z = [x | u0 | u1]``. Linear:
    one matrix product ``z @ [Φᵀ; Γ₀ᵀ; Γ₁ᵀ]`` (extended by an identity block that carries u1
    along, so the caller gets ``[x1 | u1]``, the next step's ``[x | u0]``, from one call).
    RK4: each stage evaluates all nonlinear lags at once (:class:`~highalpha_env.aero.NonlinearLagSet`,
    on buffers kept between steps), writes the rigid-body rows' nonlinear terms (C_att's Fig. 7
    correction, sin φ and r cos φ) as extra columns of its stage point, and gets the four
    rigid-body rates from one product ``[x_s | u_s | terms] @ M`` (:meth:`_stage`). The
    results equal the textbook formulas up to the order of floating-point sums (a few ulp;
    ``tests/test_nonlinear_step_reference.py`` compares them with a plain evaluation).

    ``kernel``: where Numba is importable (``"auto"``, the default, or ``"numba"``) the nonlinear
    period runs instead in one compiled loop over the rows (:mod:`highalpha_env.stepper_kernel`:
    the same stages, sub-step rule and checks, equal to this path to rounding and held to the same
    textbook reference); ``"numpy"`` keeps the path above. A batch with a row the kernel cannot
    decide (a stage past the tables, a row too stiff, NaN) is run by the NumPy path, which raises
    its usual errors. :attr:`kernel` says which one runs.
    """

    LAMBDA_DT = 1.0  # largest |λ| h of a lag row RK4 is used at (see the class docstring)
    MAX_SUBSTEPS = 64
    KERNELS = ("auto", "numba", "numpy")

    def __init__(self, dyn: LateralDynamics, dt: float, kernel: str = "auto"):
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt = {dt} s must be finite and > 0")
        if kernel not in self.KERNELS:
            raise ValueError(f"kernel = {kernel!r}: allowed {', '.join(map(repr, self.KERNELS))}")
        self.dyn, self.dt = dyn, float(dt)
        self.nonlinear = bool(dyn._nl)
        #: "numba" where the nonlinear period runs in the compiled kernel, else "numpy" (linear models:
        #: one matrix product, always "numpy")
        self.kernel = "numpy"
        self._kernel_args = None
        n = self._n = dyn.n
        if not self.nonlinear:
            if kernel == "numba":
                raise ValueError(f"kernel = 'numba' is for the nonlinear model; the {dyn.aero.name} model's step "
                                 "is one exact matrix product (use kernel='auto' or 'numpy')")
            Phi, G0_, G1 = dyn.discretize(dt)
            M = np.zeros((n + 4, n + 2))  # [x | u0 | u1] @ M = [Φx + Γ0 u0 + Γ1 u1 | u1]
            M[:n, :n], M[n:n + 2, :n], M[n + 2:, :n] = Phi.T, G0_.T, G1.T
            M[n + 2:, n:] = np.eye(2)
            self._M = M
        else:
            self._ABt = np.concatenate((dyn._A_rhs.T, dyn.B.T))  # [x | u] @ _ABt: the linear part of the rhs
            # Each stage point carries, after [x | u], the terms of the rigid-body rows that are not
            # linear in the state: per lag with one, C_att's Fig. 7 correction (into ẋ through the
            # lag's row of G), then sin(φ)/2 and r cos φ: the kinematics of _add_kinematics, whole,
            # i.e. (g/V) cos α0 sin φ in β̇ and tan α0 r cos φ in φ̇ in place of A's linear terms
            # (g/V) cos α0 φ and tan α0 r, which _M_rigid leaves out. One product of the stage point
            # with _M_rigid then gives the four rigid-body rates: the sums of rhs, in another order.
            self._att = ([j for j, g in enumerate(dyn._nl) if g._fig7_att and g.att_beta != 0.0]
                         if dyn._G is not None else [])
            rows = [self._ABt[:, :4]] + [dyn._G[j, None, :4] for j in self._att]
            kin = np.zeros((2, 4))
            kin[0, 0], kin[1, 3] = 2.0 * dyn._kin_gravity, dyn._kin_tan
            M = np.concatenate(rows + [kin])  # (n + 2 + F, 4)
            M[3, 0] = M[2, 3] = 0.0  # A's (g/V) cos α0 φ and tan α0 r, replaced by the kinematics' terms
            self._M_rigid = M
            self._n_feat = len(self._att) + 2
            self._scratch = None  # (S, K, tmp) of the last batch size, reused (see _advance)
            self.last_substeps = 1  # sub-steps the last step needed on its stiffest rows (1: none)
            if kernel != "numpy":
                self._kernel_args = self._compiled_kernel_args(kernel == "numba")
                if self._kernel_args is not None:
                    self.kernel = "numba"

    def _compiled_kernel_args(self, required: bool):
        """The constants of :func:`highalpha_env.stepper_kernel.advance` for this model, or None
        where the kernel is not importable (Numba absent) or does not apply (``required``: raise)."""
        from . import stepper_kernel as sk
        P = sk.pack_lags(self.dyn._nl_stacked) if sk.AVAILABLE else None
        if P is None:
            if required:
                raise ValueError("kernel = 'numba' needs the numba package and lag tables the kernel covers "
                                 + ("(a hysteresis band with band1 > band2 is not covered)" if sk.AVAILABLE
                                    else "(numba is not importable: pip install numba)") + "; use kernel='numpy'")
            return None
        dyn, n = self.dyn, self._n
        W = np.ascontiguousarray(self._M_rigid[:n + 2])  # [x | u] rows of the rigid-body product
        G = np.zeros((len(dyn._nl), 4)) if dyn._G is None else np.ascontiguousarray(dyn._G[:, :4])
        return (sk.advance, W, P, G, float(dyn._hat), 2.0 * dyn._kin_gravity, float(dyn._kin_tan),
                float(dyn._beta_max), self.dt, float(self.LAMBDA_DT), int(self.MAX_SUBSTEPS))

    def step(self, x: np.ndarray, u0: np.ndarray, u1: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        n = self._n
        X = x.reshape(-1, n)
        z = np.empty((len(X), n + 4), order="F")
        z[:, :n], z[:, n:n + 2], z[:, n + 2:] = X, u0, u1
        out = self._advance(z, np.empty((len(X), n + 2), order="F"))[:, :n]
        return out if x.ndim == 2 else out.reshape(x.shape)

    def _advance(self, z: np.ndarray, out: np.ndarray) -> np.ndarray:
        """``[x1 | u1]`` into ``out`` (N, n + 2) from ``z = [x | u0 | u1]`` (N, n + 4); returns ``out``.

        ``out`` may be a view (e.g. the first columns of the caller's next ``z``). Any memory
        order works; column-major (Fortran) arrays are the fast ones for a big batch, because
        then every block of columns (x, u0, u1) is contiguous and NumPy's inner loops run
        over the rows, not over 2–6 columns at a time.
        """
        if not self.nonlinear:
            return np.matmul(z, self._M, out=out)
        if self._kernel_args is not None:
            kern, *args = self._kernel_args
            flagged, m_max = kern(z, out, *args)
            if not flagged:
                self.last_substeps = m_max
                return out
            # a row the NumPy path may refuse (a stage past the tables, too stiff, NaN): it decides
            # for the whole batch, raising its own error or returning its numbers
        n, N = self._n, len(z)
        x, u0, u1 = z[:, :n], z[:, n:n + 2], z[:, n + 2:]
        if self._scratch is None or self._scratch[2].shape[0] != N:
            # the stage point [x_s | u_s | terms], stage derivatives K[i] = k_i, a temporary:
            # column-major views (see above), kept between calls (nothing returned refers to
            # them) so that a big batch does not fault in fresh pages every step; this makes a
            # Stepper unsafe to share between threads
            self._scratch = _rk4_scratch(self, N)
        lam, worst = self._rk4(x, u0, u1, self.dt, out[:, :n], self._scratch, stiffness=True)
        out[:, n:] = u1
        self.last_substeps = 1
        if worst * self.dt > self.LAMBDA_DT:
            lam_row = lam.max(axis=0)
            rows = np.flatnonzero(lam_row * self.dt > self.LAMBDA_DT)
            m_row = np.ceil(lam_row[rows] * (self.dt / self.LAMBDA_DT)).astype(int)
            m = int(m_row.max())  # <= MAX_SUBSTEPS: _rk4 raised before its second stage otherwise
            self.last_substeps = m
            # each row by its own count (a row's result must not depend on the rest of the batch)
            for mk in np.unique(m_row):
                rk = rows[m_row == mk]
                self._substep(z[rk], rk, int(mk), out)
        return out

    def _substep(self, zr, rows, m, out):
        """Rows ``rows`` of ``out`` from ``zr = z[rows]`` by ``m`` RK4 sub-steps along the input ramp."""
        n, h = self._n, self.dt / m
        x, u0, u1 = zr[:, :n], zr[:, n:n + 2], zr[:, n + 2:]
        scratch = _rk4_scratch(self, len(zr))
        xs = np.array(x)
        nxt = np.empty_like(xs)
        for k in range(m):  # the input ramp u0 → u1 over dt, sub-step k over [k/m, (k + 1)/m]
            ua = u0 + (u1 - u0) * (k / m)
            ub = u0 + (u1 - u0) * ((k + 1) / m)
            self._rk4(xs, ua, ub, h, nxt, scratch)
            xs, nxt = nxt, xs
        out[rows, :n] = xs

    def _check_stiffness(self, lam, x, h, worst=None):
        """Raise :class:`StiffnessError` (before anything else is evaluated) if a row would need more
        than :attr:`MAX_SUBSTEPS` sub-steps of ``h`` s for its lag rows' eigenvalue bound ``lam`` (L, N)
        (``worst``: its maximum, if at hand)."""
        worst = float(lam.max(initial=0.0)) if worst is None else worst
        if worst * h > self.LAMBDA_DT * self.MAX_SUBSTEPS:
            i = int(np.argmax(lam.max(axis=0)))
            m = math.ceil(worst * h / self.LAMBDA_DT)
            raise StiffnessError(
                f"row {i}: a lag row's eigenvalue bound {worst:.3g} 1/s (|lambda| dt = {worst * h:.3g} at "
                f"dt = {h:g} s) would need {m} RK4 sub-steps, more than {self.MAX_SUBSTEPS}: beta = "
                f"{math.degrees(x[i, 0]):.2f} deg, lag states {x[i, self.dyn._lag_cols].tolist()} lie far from "
                f"the static curve (the bound allows |lambda| dt <= {self.LAMBDA_DT * self.MAX_SUBSTEPS:g})")

    def _stage(self, s, k, ws, return_dC):
        """The right-hand side at the stage point ``s`` = [x | u | ·] (N, n + 2 + F) into ``k`` (N, n):
        the lag rows (eq. 6), then the terms after [x | u] (see __init__) into ``s`` and the rigid
        rows as one product. Returns ΔC (L, N) with ``return_dC``. The stage's sideslip is checked
        before anything is evaluated."""
        dyn, n = self.dyn, self._n
        beta = s[:, 0]
        ab = np.abs(beta, out=ws["abs"])
        amax = float(np.maximum.reduce(ab, initial=0.0))
        if amax > dyn._beta_max:
            dyn._check_beta(beta)
        feat = n + 2
        corr_out = [None] * len(dyn._nl)
        for c, j in enumerate(self._att):
            corr_out[j] = s[:, feat + c]
        cols = dyn._lag_cols
        out = dyn._nl_stacked.rates_into(beta, s[:, cols], k[:, cols], dyn._hat, abs_beta=ab, abs_max=amax,
                                         return_dC=return_dC, workspace=ws, corr_out=corr_out)
        corr = out[0] if return_dC else out
        for c, j in enumerate(self._att):
            if corr[j] is None:  # no |β| of the batch past ψ₁: the correction is 0
                s[:, feat + c] = 0.0
        # sin φ and cos φ from one sine (the transcendental functions cost as much as a dozen
        # arithmetic passes), of φ/2: with h = sin(φ/2), cos φ = 1 − 2h² and, where |φ| ≤ π so that
        # cos(φ/2) = √(1 − h²), sin φ = 2h √(1 − h²); beyond (no flight banks past 180°) both directly
        phi = s[:, 3]
        sn, cs, h = s[:, feat + len(self._att)], s[:, feat + len(self._att) + 1], ws["t"]
        np.multiply(phi, _HALF, out=h)
        if np.maximum.reduce(np.abs(h, out=cs), initial=0.0) <= _HALF_PI:
            np.sin(h, out=h)
            np.multiply(h, h, out=cs)
            np.subtract(_ONE, cs, out=sn)  # cos²(φ/2)
            np.subtract(sn, cs, out=cs)  # cos φ
            np.sqrt(sn, out=sn)
            sn *= h  # sin(φ)/2: _M_rigid holds 2 (g/V) cos α0
        else:
            np.sin(phi, out=sn)
            sn *= _HALF
            np.cos(phi, out=cs)
        cs *= s[:, 2]
        np.matmul(s, self._M_rigid, out=k[:, :4])
        return out[1] if return_dC else None

    def _rk4(self, x, u0, u1, h, out_x, scratch, stiffness=False):
        """One classical RK4 step of ``h`` s from ``x`` (N, n), input ramp u0 → u1, into ``out_x``.

        With ``stiffness``, returns the lag rows' eigenvalue bound (L, N), 1/s, at ``x`` and its
        maximum.
        """
        n = self._n
        dyn = self.dyn
        s, K, tmp, ws = scratch  # one stage point, rewritten stage by stage (a small working set)
        s[:, :n], s[:, n:n + 2] = x, u0
        half, full, sixth = (np.array(v) for v in (0.5 * h, h, h / 6.0))  # 0-d: see NonlinearLagSet._fusion
        offsets = (half, half, full)  # stage i + 1 at x + offset_i k_i
        lam = worst = None
        mul, add = np.multiply, np.add
        for i in range(4):
            k = K[i]
            dC = self._stage(s, k, ws, stiffness and i == 0)
            if stiffness and i == 0:
                lam = dyn._nl_stacked.stiffness_bound(dC, dyn._hat, workspace=ws)
                worst = float(np.maximum.reduce(lam, axis=None, initial=0.0))
                self._check_stiffness(lam, x, h, worst)
            if i < 3:
                add(x, mul(k, offsets[i], out=tmp), out=s[:, :n])
                if i == 0:  # stages 2 and 3 at the ramp's middle, stage 4 at its end
                    um = add(u0, u1, out=s[:, n:n + 2])
                    um *= _HALF
                elif i == 2:
                    s[:, n:n + 2] = u1
        acc = add(K[1], K[2], out=tmp)  # x1 = x + (h/6)(k1 + 2 k2 + 2 k3 + k4)
        acc *= _TWO
        acc += K[0]
        acc += K[3]
        acc *= sixth
        add(x, acc, out=out_x)
        return (lam, worst) if stiffness else None


_HALF, _TWO, _ONE, _HALF_PI = np.array(0.5), np.array(2.0), np.array(1.0), math.pi / 2


def _rk4_scratch(stepper, N):
    """Column-major stage point (N, n + 2 + F), stage derivatives (4, N, n), a temporary (N, n) and the
    right-hand side's buffers (:meth:`LateralDynamics._workspace`) for ``N`` rows."""
    n, dyn = stepper._n, stepper.dyn
    return (np.empty((n + 2 + stepper._n_feat, N)).T, np.empty((4, n, N)).transpose(0, 2, 1),
            np.empty((n, N)).T, dyn._workspace(N))
