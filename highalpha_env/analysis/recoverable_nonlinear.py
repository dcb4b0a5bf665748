"""The nonlinear plant's recoverable set, by optimal control (CasADi + IPOPT, direct multiple shooting).

A start x0 is **recoverable** under a constraint set if some admissible deflection history brings
the state into the env's recovery box by T and holds it there for ``RECOVERY["hold_s"]``, with the
state inside the constraint set all the way. Admissible, as the env's actuators: deflections
|δ| ≤ 20°, rates |δ̇| ≤ 50°/s from the start deflections (0), linear ramps between knots (the
actuator's ramp, integrated exactly as :class:`~highalpha_env.dynamics.Stepper` does, by RK4
along the ramp).

The transcription: K knots h = (T + hold)/K apart; decision variables the states X_k and
deflections D_k at the knots; X_{k+1} = RK4^m(X_k; D_k → D_{k+1}) with m sub-steps chosen from the
lag rows' stiffness bound (:meth:`~highalpha_env.aero.NonlinearLagSet.stiffness_bound`) over the
constraint set; |D_{k+1} − D_k| ≤ 50°/s · h; the rigid states inside the constraint set at every
knot; inside the recovery box (|β| ≤ 1°, |p|, |r| ≤ 2°/s) at every knot from T on. IPOPT either
finds a feasible point (recoverable; the flight it describes is then re-flown with the
production :class:`~highalpha_env.dynamics.Stepper` at the env's dt, and its worst constraint
excess reported) or declares local infeasibility (counted not recoverable). A nonlinear program
has no certificate of infeasibility: an "infeasible" answer is IPOPT's, from its start, so the
share is a lower bound of the true ceiling whose convergence with K and T the tool reports.

Constraint sets (absolute bounds on β, p, r, φ, rad and rad/s, :func:`constraint_limits`):

``validity``
    Where the model means something: |β| ≤ the nonlinear tables' edge (``beta_max``), |φ| ≤ 90°,
    |p|, |r| within :func:`~highalpha_env.analysis.regions.rate_limits_valid`.
``envelope``
    The env's departure limits :data:`~highalpha_env.env.DEPARTURE`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..aircraft import Aircraft
from ..dynamics import LateralDynamics, SideslipRangeError
from ..env import DEPARTURE, DEPARTURE_RAD, RECOVERY
from ..task import DEFAULT_DT
from ..nonlinear_rhs import RhsData, casadi_ramp_integrator
from .constraint_sets import rate_limits_valid

CONSTRAINT_SETS = ("validity", "envelope")
#: A feasible answer counts only if the production Stepper, flying its deflections at the env's dt,
#: stays within this (rad, rad/s: 0.06°, 0.06°/s) of every constraint; else status "reflown_outside".
REFLOWN_TOL = 1e-3
DEFLECTION_MAX_DEG, RATE_MAX_DPS = 20.0, 50.0  # the env's actuators (delta65 [limits], paper §IV.B.1)


def constraint_limits(dyn: LateralDynamics, which: str = "envelope") -> dict:
    """Absolute bounds {beta, p, r, phi} (rad, rad/s) of a constraint set (module docstring)."""
    if which == "envelope":
        return {"beta": math.radians(DEPARTURE["beta_deg"]), "p": math.radians(DEPARTURE["p_dps"]),
                "r": math.radians(DEPARTURE["r_dps"]), "phi": math.radians(DEPARTURE["phi_deg"])}
    if which == "validity":
        rl = rate_limits_valid(dyn)
        return {"beta": float(dyn.aero.beta_max()), "p": math.radians(rl["p"]), "r": math.radians(rl["r"]),
                "phi": math.pi / 2}
    raise ValueError(f"unknown constraint set {which!r}; allowed: {', '.join(CONSTRAINT_SETS)}")


@dataclass
class Answer:
    """One start's answer.

    ``recoverable``: a deflection history was found whose flight by the production Stepper keeps
    the constraints and ends in the recovery box (the certificate; ``reflown`` says whether the
    plan was flown open loop or with the tracking feedback, module docstring). ``status`` one of
    :data:`STATUSES`; ``violation`` the least constraint violation the solver reached (in units of
    the limits; 0 for a feasible plan); ``attempts`` IPOPT's return status per initial guess tried;
    the plan's deflections (K + 1, 2) rad and states (K + 1, n) at the knots, and the re-flown
    flight's worst excess over the constraints (rad or rad/s; ≤ 0 inside). ``plan`` says where a
    certified plan came from: ``"solved"`` (this transcription's IPOPT solve) or ``"carried"``
    (the ``carried`` plan of :meth:`NonlinearCeiling.solve`, flown as it was given)."""

    recoverable: bool
    status: str
    deflections: np.ndarray | None = None
    states: np.ndarray | None = None
    reflown_excess: float | None = None
    violation: float | None = None
    attempts: tuple = ()
    reflown: str | None = None
    plan: str | None = None


#: ``recoverable``: certified by the re-flown flight. ``infeasible``: every initial guess ended at a
#: converged local minimum of the constraint violation > 0 (IPOPT's answer from those starts, not a
#: proof). ``gave_up``: some guess stopped on IPOPT's iteration limit (or a restoration failure)
#: without a feasible plan, and none was certified. ``reflown_outside``: a feasible plan that the
#: production Stepper, flying it, does not keep within :data:`REFLOWN_TOL`.
STATUSES = ("recoverable", "infeasible", "gave_up", "reflown_outside")
_CONVERGED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: an attempt stopped by the iteration limit this close to feasible (units of the limits) is continued once
CONTINUE_BELOW = 0.05
#: a feasible plan the re-flight leaves is solved once more with its margins this many times larger
RETRY_MARGIN = 3.0
#: a plan with a largest slack below this (units of the limits) is feasible: it is then re-flown
FEASIBLE_SLACK = 1e-5


def _lqr_gain(dyn) -> np.ndarray:
    """The full-state LQR gain of the linearisation at β = 0 with Bryson's weights on the
    departure limits and the deflection limit (the ``lqr-bryson`` design on the true state; the
    lags carry a tiny weight so that the Riccati solution exists): δ = −K x, (2, n)."""
    from scipy.linalg import solve_continuous_are
    q = np.r_[1.0 / DEPARTURE_RAD ** 2, np.full(dyn.n - 4, 1e-6)]
    R = np.eye(2) / math.radians(DEFLECTION_MAX_DEG) ** 2
    P = solve_continuous_are(dyn.A, dyn.B, np.diag(q), R)
    return np.linalg.solve(R, dyn.B.T @ P)


#: the public name of the ceiling's feedback gain (the nonlinear MPC's cold guess flies it too)
lqr_gain = _lqr_gain


class NonlinearCeiling:
    """Feasibility of recovery from given starts on the nonlinear plant (module docstring).

    Parameters
    ----------
    alpha_deg : float
        Trim angle of attack, deg.
    constraints : {"validity", "envelope"}
    T : float
        Time by which the recovery box must be reached, s (then held ``RECOVERY["hold_s"]``).
    knot_s : float
        Knot spacing h, s (the hold is rounded up to whole knots).
    aircraft : Aircraft, optional
    max_iter : int
        IPOPT's iteration limit per initial guess (an attempt stopped by it close to a plan,
        :data:`CONTINUE_BELOW`, is continued once from where it stopped).
    aero : AeroModel, optional
        A nonlinear aerodynamic model other than the aircraft's own (:func:`physics_variant`).
    margin : (float, float)
        The plan keeps this fraction of the constraint set and of the recovery box in hand
        (default 1 % and 5 %) so that the flight by the production Stepper, which integrates at
        the env's dt rather than on the knots, stays inside (a plan the re-flight leaves is
        solved once more with :data:`RETRY_MARGIN` times these).
    elastic : bool
        Slack variables on the state constraints with their sum as the cost, instead of hard
        constraints (default False: measured slower to converge on the START draws).
    guesses : sequence of {"line", "lqr", "last"}
        Initial guesses tried in turn (:meth:`solve`).
    ipopt : dict, optional
        More IPOPT options (default: adaptive barrier parameter, which settles START draws the
        monotone strategy leaves at its iteration limit).
    substeps : int, optional
        RK4 sub-steps per knot. Default: the larger of the lag rows' stiffness bound (module
        docstring) and ``knot_s / DEFAULT_DT``, which makes the transcription the production
        Stepper's own RK4 step at the env's dt wherever the Stepper does not sub-step: a long
        open-loop plan on the unstable plant then re-flies as planned instead of amplifying the
        transcription's integration error.
    """

    def __init__(self, alpha_deg: float = 40.0, constraints: str = "envelope", T: float = 10.0,
                 knot_s: float = 0.2, aircraft: Aircraft | None = None, max_iter: int = 300,
                 aero=None, margin=(0.01, 0.05), elastic: bool = False, guesses=("line", "lqr", "last"),
                 ipopt: dict | None = None, substeps: int | None = None):
        import casadi as ca

        self.dyn = dyn = LateralDynamics(aircraft, aero if aero is not None else "nonlinear", alpha_deg)
        self.limits = lim = constraint_limits(dyn, constraints)
        self.constraints, self.T, self.h = constraints, float(T), float(knot_s)
        if not (self.T > 0 and self.h > 0 and self.h <= self.T):
            raise ValueError(f"need 0 < knot_s <= T, got knot_s = {knot_s} s, T = {T} s")
        self.k_box = int(math.ceil(self.T / self.h - 1e-9))  # first knot in the box
        self.K = K = self.k_box + int(math.ceil(RECOVERY["hold_s"] / self.h - 1e-9))
        data = RhsData.of(dyn)
        n = self.n = dyn.n
        # sub-steps: the lag rows' eigenvalue bound for a lag at 0 with β at the set's edge (a START
        # lag, or a sudden sideslip), with RK4 at |λ| h_sub ≤ 1 (the Stepper's own choice); the
        # accuracy is not assumed but checked: every answer is re-flown by the production Stepper
        ss = dyn._nl_stacked
        dC = np.array([[abs(float(g.static_delta(min(lim["beta"], dyn.aero.beta_max()))))] for g in dyn._nl])
        lam = float(ss.stiffness_bound(dC, dyn._hat).max())
        # and at least the production Stepper's own steps (dt = DEFAULT_DT): wherever the Stepper
        # does not sub-step, the transcription is then its flight, and a long open-loop plan on the
        # unstable plant re-flies as planned (with coarser sub-steps the integration error grows
        # along the plan: T = 20 s plans were measured to leave the re-flight)
        per_dt = round(self.h / DEFAULT_DT)
        m = max(1, math.ceil(lam * self.h / 1.0))
        if abs(per_dt * DEFAULT_DT - self.h) <= 1e-9 * self.h:
            m = max(m, per_dt)
        self.substeps = m = m if substeps is None else int(substeps)
        if m < 1:
            raise ValueError(f"substeps = {substeps!r}: need an integer >= 1 (or None: from the lags' stiffness)")
        F = self._F = casadi_ramp_integrator(data, self.h, m)  # RK4 along the ramp d0 → d1, as the Stepper

        # the elastic form: slacks S (units of the limits) on every state constraint, their sum the
        # cost. Always feasible, so IPOPT ends at a least violation (0: a plan) instead of in its
        # restoration phase, and "infeasible" and "gave up" can be told apart
        nb = K - self.k_box + 1
        opti = ca.Opti()
        X, D = opti.variable(n, K + 1), opti.variable(2, K + 1)
        S, Sr = (opti.variable(4, K), opti.variable(3, nb))
        self._x0, self._d0 = opti.parameter(n), opti.parameter(2)
        opti.subject_to(X[:, 0] == self._x0)
        opti.subject_to(D[:, 0] == self._d0)
        dmax, rate = math.radians(DEFLECTION_MAX_DEG), math.radians(RATE_MAX_DPS) * self.h
        box = np.array([lim["beta"], lim["p"], lim["r"], lim["phi"]])
        rec = np.radians([RECOVERY["beta_deg"], RECOVERY["p_dps"], RECOVERY["r_dps"]])
        self.margin = (float(margin[0]), float(margin[1]))
        for k in range(K):
            opti.subject_to(X[:, k + 1] == F(X[:, k], D[:, k], D[:, k + 1]))
            opti.subject_to(opti.bounded(-rate, D[:, k + 1] - D[:, k], rate))
        opti.subject_to(opti.bounded(-dmax, ca.vec(D), dmax))
        self.elastic, self.guesses = bool(elastic), tuple(guesses)
        if not elastic:
            S, Sr = ca.DM.zeros(4, K), ca.DM.zeros(3, nb)
        self._mb, self._mr = opti.parameter(), opti.parameter()  # the margins, per solve
        for i in range(4):
            e = 1.0 - self._mb + S[i, :]
            opti.subject_to(opti.bounded(-e, X[i, 1:] / box[i], e))
        for i in range(3):
            e = 1.0 - self._mr + Sr[i, :]
            opti.subject_to(opti.bounded(-e, X[i, self.k_box:] / rec[i], e))
        J = ca.sumsqr(D[:, 1:] - D[:, :-1]) / rate ** 2 * 1e-3  # keeps IPOPT's steps regular
        if elastic:
            opti.subject_to(ca.vec(S) >= 0)
            opti.subject_to(ca.vec(Sr) >= 0)
            J = J + 1e2 * (ca.sum1(ca.vec(S)) + ca.sum1(ca.vec(Sr)))
        opti.minimize(J)
        opti.solver("ipopt", {"print_time": False},
                    {"print_level": 0, "max_iter": max_iter, "tol": 1e-7, "acceptable_tol": 1e-5,
                     "sb": "yes", "mu_strategy": "adaptive", **(ipopt or {})})
        self._opti, self._X, self._D, self._S, self._Sr = opti, X, D, S, Sr
        self._box, self._rec, self._warm = box, rec, None
        self._Kfb = _lqr_gain(dyn)
        self._dmax, self._rate = dmax, rate

    # ------------------------------------------------------------------ initial guesses
    def lqr_guess(self, x0: np.ndarray, d0=(0.0, 0.0)):
        """A dynamically consistent initial guess: the knots of the full-state ``lqr-bryson`` law
        δ = −K x flown on the transcription (deflections within their limits and rates), the states
        then clipped to the constraint set (a departing flight leaves it: the guess stays inside)."""
        K, n = self.K, self.n
        Xw, Dw = np.empty((K + 1, n)), np.empty((K + 1, 2))
        Xw[0], Dw[0] = x0, d0
        for k in range(K):
            want = -self._Kfb @ Xw[k]
            Dw[k + 1] = np.clip(Dw[k] + np.clip(want - Dw[k], -self._rate, self._rate), -self._dmax, self._dmax)
            Xw[k + 1] = np.array(self._F(Xw[k], Dw[k], Dw[k + 1])).ravel()
            if not np.all(np.isfinite(Xw[k + 1])) or np.any(np.abs(Xw[k + 1, :4]) > 2 * self._box):
                Xw[k + 1:] = Xw[k]
                Dw[k + 1:] = Dw[k + 1]
                break
        Xw[:, :4] = np.clip(Xw[:, :4], -self._box, self._box)
        return Xw, Dw

    def carry(self, states: np.ndarray, deflections: np.ndarray, knot_s: float) -> tuple:
        """A plan of another transcription (knot spacing ``knot_s`` s, states (K' + 1, n) and
        deflections (K' + 1, 2) at its knots) on this ceiling's knots: (states (K + 1, n),
        deflections (K + 1, 2)), a warm start and a flight to certify (:meth:`solve`).

        The deflections are the plan's own ramps sampled at these knots: when ``knot_s`` is a
        whole multiple of this ``knot_s`` (halving the knot) the deflection history is exactly the
        same, knot for knot, so the carried plan is the same flight. The states are the plan's at
        the knots the two share and this transcription's step from the knot before elsewhere (the
        defects stay those of one step). Past the plan's end (a longer T) the deflections are
        ``lqr-bryson``'s law δ = −K x flown from the plan's last state, which is in the recovery
        box, where the linearisation holds (within the deflection limits and rates): the plan
        extended by holding the box."""
        Xs, Ds = np.asarray(states, float), np.asarray(deflections, float)
        hs = float(knot_s)
        if Xs.ndim != 2 or Ds.shape != (len(Xs), 2) or Xs.shape[1] != self.n:
            raise ValueError(f"carry: states (K' + 1, {self.n}) and deflections (K' + 1, 2) of one plan, got "
                             f"{Xs.shape} and {Ds.shape}")
        ts = hs * np.arange(len(Ds))
        X, D = np.empty((self.K + 1, self.n)), np.empty((self.K + 1, 2))
        X[0], D[0] = Xs[0], Ds[0]
        for k in range(self.K):
            t1 = (k + 1) * self.h
            if t1 <= ts[-1] + 1e-9 * hs:
                D[k + 1] = [np.interp(t1, ts, Ds[:, i]) for i in range(2)]
                j = int(round(t1 / hs))
                on_knot = abs(j * hs - t1) <= 1e-9 * hs
            else:
                want = -self._Kfb @ X[k]
                D[k + 1] = np.clip(D[k] + np.clip(want - D[k], -self._rate, self._rate), -self._dmax, self._dmax)
                on_knot = False
            X[k + 1] = Xs[j] if on_knot else np.array(self._F(X[k], D[k], D[k + 1])).ravel()
        return X, D

    def _one(self, x0, d0, w):
        """IPOPT from the guess w = (states, deflections): (status, X, D, largest slack) or Nones."""
        opti, X, D = self._opti, self._X, self._D
        Xw = np.array(w[0], float)
        Xw[0] = x0
        opti.set_initial(X, Xw.T)
        opti.set_initial(D, np.array(w[1]).T)
        if self.elastic:
            opti.set_initial(self._S, 0.0)
            opti.set_initial(self._Sr, 0.0)
        try:
            sol = opti.solve()
            get, status = sol.value, sol.stats()["return_status"]
        except RuntimeError:
            get, status = opti.debug.value, opti.stats()["return_status"]
        Xs, Ds = np.array(get(X)).T, np.array(get(D)).T
        if self.elastic:
            viol = max(float(np.max(get(self._S))), float(np.max(get(self._Sr))))
        else:  # the largest constraint violation of the iterate, in units of the limits
            x = Xs[1:, :4] / self._box
            xr = Xs[self.k_box:, :3] / self._rec
            mb, mr = self._margin_now
            viol = max(0.0, float(np.abs(x).max()) - 1 + mb, float(np.abs(xr).max()) - 1 + mr)
            if status in ("Infeasible_Problem_Detected", "Restoration_Failed") or status not in _CONVERGED:
                viol = max(viol, self._dyn_defect(Xs, Ds))
        if not (np.all(np.isfinite(Xs)) and np.all(np.isfinite(Ds)) and math.isfinite(viol)):
            return status, None, None, math.inf
        return status, Xs, Ds, viol

    def solve(self, x0: np.ndarray, d0=(0.0, 0.0), warm: tuple | None = None,
              carried: tuple | None = None, carried_first: bool = False) -> Answer:
        """Whether the start ``x0`` (n,) with deflections ``d0`` (rad) is recoverable (class docstring).

        Initial guesses, in turn until one is certified: ``warm`` (states (K + 1, n), deflections
        (K + 1, 2)) if given, then those of ``guesses``: ``"line"`` a straight line from x0 to trim
        with zero deflection, ``"lqr"`` the ``lqr-bryson`` flight (:meth:`lqr_guess`), ``"last"``
        the last certified answer of this object (a neighbouring start's plan).

        ``carried`` (states, deflections on this ceiling's knots, e.g. :meth:`carry` of another
        transcription's certified plan): if IPOPT from ``warm`` does not certify a plan, this plan
        is re-flown as it is (:meth:`reflown`) before the cold guesses are tried. A certificate is a
        flight of the production Stepper, whatever transcription proposed its deflections, so a
        start certified with coarse knots or a shorter T stays certified with finer knots or a
        longer T when its plan is carried (``Answer.plan`` says which certified it). With
        ``carried_first`` the carried plan is flown before IPOPT runs from ``warm`` (a longer T: the
        carried flight holds the box by the shorter T, already the longer T's success, so IPOPT
        runs only if its extension leaves the constraints).
        """
        x0 = np.asarray(x0, float).reshape(self.n)
        d0 = np.asarray(d0, float)
        opti = self._opti
        opti.set_value(self._x0, x0)
        opti.set_value(self._d0, d0)
        self._set_margin(self.margin)
        guesses = [warm] if warm is not None else []
        if carried is not None:  # flown as it is, after IPOPT from warm (or before), before the cold guesses
            guesses.insert(0 if carried_first else len(guesses), "carried")
        for g in self.guesses:
            if g == "line":
                t = np.linspace(1.0, 0.0, self.K + 1)[:, None]
                guesses.append((x0[None] * t, np.zeros((self.K + 1, 2))))
            elif g == "lqr":
                guesses.append(self.lqr_guess(x0, d0))
            elif g == "last" and self._warm is not None:
                guesses.append(self._warm)
        attempts, best, gave_up, outside = [], math.inf, False, None
        for w in guesses:
            if isinstance(w, str):
                Xc, Dc = (np.asarray(v, float) for v in carried)
                if Xc.shape != (self.K + 1, self.n) or Dc.shape != (self.K + 1, 2):
                    raise ValueError(f"carried plan of shapes {Xc.shape}, {Dc.shape}; this ceiling's knots need "
                                     f"({self.K + 1}, {self.n}) and ({self.K + 1}, 2) (NonlinearCeiling.carry)")
                if not self._admissible(Dc, d0):
                    attempts.append("carried: not admissible")
                    continue
                how, excess = self.reflown(x0, Dc, Xc)
                if excess <= REFLOWN_TOL:
                    attempts.append("carried: certified")
                    self._warm = (Xc, Dc)
                    return Answer(True, "recoverable", Dc, Xc, excess, None, tuple(attempts), how, "carried")
                attempts.append("carried: left the constraints")
                continue
            status, Xs, Ds, viol = self._one(x0, d0, w)
            attempts.append(status)
            if status == "Maximum_Iterations_Exceeded" and Xs is not None and viol < CONTINUE_BELOW:
                # close to a plan when the iterations ran out: more iterations, from where it stopped
                status, Xs, Ds, viol = self._one(x0, d0, (Xs, Ds))
                attempts.append(status)
            best = min(best, viol)
            if status not in _CONVERGED:
                gave_up = True
            if Xs is None or viol > FEASIBLE_SLACK:
                continue
            how, excess = self.reflown(x0, Ds, Xs)
            if excess <= REFLOWN_TOL:
                self._warm = (Xs, Ds)
                return Answer(True, "recoverable", Ds, Xs, excess, viol, tuple(attempts), how, "solved")
            outside = Answer(False, "reflown_outside", Ds, Xs, excess, viol, tuple(attempts), how)
        if outside is not None:
            # a plan the transcription keeps but the env's stepper does not: it rides a constraint
            # on a knife edge. Once more with RETRY_MARGIN times the margins, from that plan
            self._set_margin(tuple(RETRY_MARGIN * m for m in self.margin))
            status, Xs, Ds, viol = self._one(x0, d0, (outside.states, outside.deflections))
            self._set_margin(self.margin)
            attempts.append(f"{status} (margins x{RETRY_MARGIN:g})")
            if Xs is not None and viol <= FEASIBLE_SLACK:
                how, excess = self.reflown(x0, Ds, Xs)
                if excess <= REFLOWN_TOL:
                    self._warm = (Xs, Ds)
                    return Answer(True, "recoverable", Ds, Xs, excess, viol, tuple(attempts), how, "solved")
            outside.attempts = tuple(attempts)
            return outside
        return Answer(False, "gave_up" if gave_up else "infeasible", violation=best, attempts=tuple(attempts))

    def _admissible(self, D, d0) -> bool:
        """Whether knot deflections (K + 1, 2) are the actuators': from ``d0``, |δ| within the limit,
        ramps within the rate (a carried plan is flown only if it is)."""
        tol = 1e-9
        return bool(np.all(np.abs(D[0] - np.asarray(d0, float)) <= tol) and np.all(np.abs(D) <= self._dmax + tol)
                    and np.all(np.abs(np.diff(D, axis=0)) <= self._rate + tol))

    def _set_margin(self, margin):
        self._margin_now = (float(margin[0]), float(margin[1]))
        self._opti.set_value(self._mb, self._margin_now[0])
        self._opti.set_value(self._mr, self._margin_now[1])

    def _dyn_defect(self, Xs, Ds) -> float:
        """Largest defect of the shooting equations of an iterate: rigid states in units of their
        limits, lag states in units of C."""
        F = self._F.map(self.K)
        nxt = np.array(F(Xs[:-1].T, Ds[:-1].T, Ds[1:].T)).T
        scale = np.r_[self._box, np.ones(self.n - 4)]
        return float((np.abs(nxt - Xs[1:]) / scale).max())

    # ------------------------------------------------------------------ the certificate
    def reflown(self, x0, deflections, states=None, dt: float = 0.02) -> tuple:
        """Fly a plan with the production Stepper at ``dt``: open loop (the deflection ramps between
        knots); if that leaves the constraints, with the tracking feedback δ = D(t) + K (x_plan − x)
        (``lqr-bryson``'s gain; δ held within its limit and rate) that a real recovery would fly,
        first corrected at the knots only (the correction held between them), then corrected every
        step (x_plan the plan's own deflections flown from its last knot: a controller at the env's
        control period). Returns
        (``"open_loop"``, ``"tracked"`` or ``"tracked_step"``, worst excess, rad or rad/s; of the
        last flight tried): any admissible flight that keeps the constraints is a certificate,
        whatever made its deflections. An unstable plant amplifies the transcription's
        integration error over a long open-loop plan, so that a long plan is flyable only with
        feedback."""
        e = self.reflown_excess(x0, deflections, dt)
        if e <= REFLOWN_TOL or states is None:
            return "open_loop", e
        e = min(e, self.reflown_excess(x0, deflections, dt, states))
        if e <= REFLOWN_TOL:
            return "tracked", e
        return "tracked_step", min(e, self.reflown_excess(x0, deflections, dt, states, track="step"))

    def reflown_excess(self, x0: np.ndarray, deflections: np.ndarray, dt: float = 0.02,
                       states: np.ndarray | None = None, track: str = "knot") -> float:
        """Fly the deflection history (ramps between knots) with the production Stepper at ``dt``,
        with the tracking feedback toward ``states`` (the plan's knots) if given (:meth:`reflown`;
        ``track`` ``"knot"``: corrected at the knots, ``"step"``: every step): the worst excess over
        the constraint set (all samples) and over the recovery box (the best stay of
        ``RECOVERY["hold_s"]`` that begins by T: the env's success criterion, the box held for the
        hold), rad or rad/s (≤ 0: the answer holds on the plant as flown; inf if it leaves the
        nonlinear tables)."""
        sub = int(round(self.h / dt))
        if abs(sub * dt - self.h) > 1e-9 * self.h:
            raise ValueError(f"knot_s = {self.h} s must be a whole number of re-flight steps dt = {dt} s "
                             "(the plan is flown step by step as the env would)")
        flight = fly_plan(self.dyn, dt, x0, deflections, self.h, states, track, gain=self._Kfb)
        if flight is None:  # left the tables between knots: not a flight the plant has
            return math.inf
        X = flight[0][1:]
        worst = float((np.abs(X[:, :4]) - self._box).max())
        box = (np.abs(X[:, :3]) - self._rec).max(axis=1)
        # the env's success: the box held for the hold, from a sample at or before T (the
        # transcription asks for the stay to begin at T exactly, a stricter plan of the same answer)
        L = (self.K - self.k_box) * sub + 1
        held = np.lib.stride_tricks.sliding_window_view(box, L).max(axis=1)
        return max(worst, float(held[:self.k_box * sub].min()))


def fly_plan(dyn, dt: float, x0, deflections, h: float, states=None, track: str = "knot", d0=None, gain=None):
    """A plan flown on the production Stepper at ``dt`` s along its deflection ramps (``deflections``
    (K + 1, 2) rad on knots ``h`` s apart), as :meth:`NonlinearCeiling.reflown` certifies it: open
    loop, or with ``states`` (K + 1, n) the tracking feedback δ = D(t) + K (x_ref − x), δ held within
    the actuators' limit and rate (:data:`DEFLECTION_MAX_DEG`, :data:`RATE_MAX_DPS`); ``K`` is
    ``gain`` (2, n) or ``lqr-bryson``'s full-state gain. ``track`` ``"knot"``: x_ref = the plan's
    state at the last knot, corrected there; ``"step"``: every step, x_ref the plan's own flight from
    its last knot (the lag rows are too fast for a line between knots). ``d0``: the deflection
    applied at the start (default the plan's first).

    Returns (X, D): states (M + 1, n) and applied deflections (M + 1, 2) rad at every step from
    ``x0``, or None if the flight leaves the nonlinear tables.
    """
    if track not in ("knot", "step"):
        raise ValueError(f"track = {track!r}; allowed: 'knot', 'step'")
    sub = int(round(h / dt))
    if sub < 1 or abs(sub * dt - h) > 1e-9 * h:
        raise ValueError(f"the plan's knot spacing {h} s must be a whole number of steps dt = {dt} s")
    stepper = dyn.stepper(dt)
    if states is not None and gain is None:
        gain = _lqr_gain(dyn)
    dmax, rate = math.radians(DEFLECTION_MAX_DEG), math.radians(RATE_MAX_DPS) * dt
    u = np.asarray(deflections[0] if d0 is None else d0, float)
    x = np.asarray(x0, float)[None]
    X, D = [x[0].copy()], [u.copy()]
    for k in range(len(deflections) - 1):
        for j in range(sub):
            plan = deflections[k] + (deflections[k + 1] - deflections[k]) * ((j + 1) / sub)
            if states is not None:
                if j == 0:
                    ref = np.asarray(states[k], float)[None]
                if track == "step" or j == 0:
                    corr = gain @ (ref[0] - x[0])
                u1 = np.clip(u + np.clip(plan + corr - u, -rate, rate), -dmax, dmax)
            else:
                u1 = plan
            try:
                if track == "step" and states is not None:
                    prev = deflections[k] + (deflections[k + 1] - deflections[k]) * (j / sub)
                    both = stepper.step(np.vstack([x, ref]), np.vstack([u, prev]), np.vstack([u1, plan]))
                    x, ref = both[:1], both[1:]
                else:
                    x = stepper.step(x, u[None], u1[None])
            except SideslipRangeError:
                return None
            u = u1
            X.append(x[0].copy())
            D.append(np.asarray(u, float).copy())
    return np.array(X), np.array(D)


def start_share(ceiling: NonlinearCeiling, starts: np.ndarray, progress: bool = True, from_answers=None,
                from_knot_s: float | None = None, answers: list | None = None, carried_first: bool = False) -> dict:
    """Recoverable share of ``starts`` (M, n): counts per :data:`STATUSES`, IPOPT's return statuses
    over all attempts, how the certified plans were flown and where they came from, and per start
    its status and least violation (units of the limits).

    ``from_answers``: answers (M,) of another transcription of the same starts (``from_knot_s`` its
    knot spacing, s): each certified one's plan is carried onto this ceiling's knots
    (:meth:`NonlinearCeiling.carry`) as the warm start and the carried flight of :meth:`~NonlinearCeiling.solve`
    (flown first with ``carried_first``).
    ``answers``: a list the :class:`Answer` objects are appended to."""
    from tqdm import tqdm

    out = []
    for i, x0 in enumerate(tqdm(starts, desc=f"START draws ({ceiling.constraints}, T {ceiling.T:g} s, knot "
                                               f"{ceiling.h:g} s)", disable=not progress)):
        a = from_answers[i] if from_answers is not None else None
        if a is not None and a.recoverable:
            w = ceiling.carry(a.states, a.deflections, from_knot_s)
            out.append(ceiling.solve(x0, warm=w, carried=w, carried_first=carried_first))
        else:
            out.append(ceiling.solve(x0))
    if answers is not None:
        answers.extend(out)
    return share_json(out)


def share_json(answers) -> dict:
    """The JSON record of a list of :class:`Answer` (:func:`start_share`)."""
    ok = [a.recoverable for a in answers]
    ipopt, flown, plan = {}, {}, {}
    for a in answers:
        for s in a.attempts:
            ipopt[s] = ipopt.get(s, 0) + 1
        if a.recoverable:
            flown[a.reflown] = flown.get(a.reflown, 0) + 1
            plan[a.plan] = plan.get(a.plan, 0) + 1
    excess = [a.reflown_excess for a in answers if a.recoverable]
    return {"n": len(answers), "recoverable": int(sum(ok)), "share": float(np.mean(ok)) if ok else float("nan"),
            "status": {s: sum(a.status == s for a in answers) for s in STATUSES},
            "ipopt_status": ipopt, "certified_by": flown, "plan": plan, "recoverable_mask": [bool(v) for v in ok],
            "answer": [a.status for a in answers],
            "violation": [None if a.violation is None or not math.isfinite(a.violation) else round(a.violation, 6)
                          for a in answers],
            "reflown_worst_excess": float(max(excess)) if excess else None}


def ray_extent(ceiling: NonlinearCeiling, direction: np.ndarray, s_max: float, tol: float = 0.02,
               bracket: bool = False, lo: float = 0.0, warm: tuple | None = None):
    """Largest s in [lo, s_max] with s·direction (n,) recoverable, by bisection (relative ``tol``),
    warm-started from the last feasible answer; ``lo`` if even the first probe fails. Assumes the
    recoverable set is star-shaped about trim along the ray (bisection finds one boundary).
    With ``bracket``: ``(lo, hi, solves)``, the extent, the smallest probe found not recoverable
    (None when s_max itself is) and the number of problems solved.

    ``lo`` > 0 with ``warm`` (the plan certified at ``lo``·direction on this ceiling's knots): a
    bisection above a known recoverable probe (e.g. a coarser transcription's extent, re-solved
    with finer knots), warm-started from that plan."""
    lo, hi, solves = float(lo), float(s_max), 1
    if ceiling.solve(hi * direction, warm=warm).recoverable:
        return (hi, None, solves) if bracket else hi
    while hi - lo > tol * s_max:
        mid = 0.5 * (lo + hi)
        a = ceiling.solve(mid * direction, warm=warm)
        solves += 1
        if a.recoverable:
            lo, warm = mid, (a.states, a.deflections)
        else:
            hi = mid
    return (lo, hi, solves) if bracket else lo


#: Large-amplitude effects of eq. (6) that :func:`physics_variant` switches off, one at a time:
#: the field values each sets on every nonlinear lag.
PHYSICS_VARIANTS = {
    # Fig. 7: τ(|β|) and C_β,att(|β|) held at their small-sideslip values
    "no_fig7": {"tau_ratio": 1.0, "att_ratio": 1.0},
    # the k terms of eq. (6): the constant ones, the band-weighted ones and the constructed fold
    "no_k": {"k0": 0.0, "k2": 0.0, "k3": 0.0, "k0_band": 0.0, "k2_band": 0.0, "k3_band": 0.0, "hyst_strength": 0.0},
    # the static vortex part linear in β (no cubic growth, no saturation): C_st − C_att = C_β,d β
    "linear_static": {"cubic": 0.0, "sat": math.inf},
}


def physics_variant(name: str, aircraft: Aircraft | None = None):
    """The nonlinear aerodynamic model with one large-amplitude effect of :data:`PHYSICS_VARIANTS`
    switched off (an :class:`~highalpha_env.aero.NonlinearModel` whose lags have those fields
    replaced); the linearisation at β = 0 is unchanged except through what the switched term
    contributes there (none of them does: each vanishes at β = 0 with the lag on its branch)."""
    import dataclasses

    from ..aero import NonlinearModel

    if name not in PHYSICS_VARIANTS:
        raise ValueError(f"unknown physics variant {name!r}; allowed: {', '.join(PHYSICS_VARIANTS)}")
    changes = PHYSICS_VARIANTS[name]

    class Variant(NonlinearModel):
        def nonlinear_lags(self, alpha_deg):
            return tuple(dataclasses.replace(g, **changes) for g in super().nonlinear_lags(alpha_deg))

    m = Variant(aircraft if aircraft is not None else Aircraft.load())
    m.variant = name
    return m


#: Where ``tools/nonlinear_ceiling.py`` results are committed (one JSON per constraint set).
CACHED = {"envelope": "nonlinear_ceiling.json", "validity": "nonlinear_ceiling_validity.json"}


def cached_ceiling(dyn, X_start, constraints: str = "envelope", results_dir=None) -> tuple[dict, np.ndarray | None]:
    """The committed nonlinear ceiling (``tools/nonlinear_ceiling.py``) for a comparison's test set.

    Solving the optimal-control problem takes minutes per start, so comparisons read the
    committed answers instead, for the starts they fly: the JSON's starts are the protocol's test
    set (START, its seed and size), so a test set ``X_start`` equal to that one gets the per-start
    answers of the starts the JSON solved (its first ``n``).

    Parameters
    ----------
    dyn : LateralDynamics
        The plant (the nonlinear model at the JSON's α0).
    X_start : (N, n) array or None
        The comparison's start states (None: the record only).
    constraints : {"envelope", "validity"}
    results_dir : path, optional
        Default the checkout's ``docs/results``.

    Returns
    -------
    ceiling : dict
        ``{"constraints", "source", "command", "horizon_s", "T_s", "starts_solved", "status",
        "recoverable_fraction_start", "slice_beta_p"}``, or ``{"error": why}`` when there is no
        JSON for this plant and test set.
    start : (N,) bool array or None
        Recoverable per start of ``X_start`` (False for the starts the JSON did not solve; the
        JSON's ``starts_solved`` says how many it did), None with an error.
    """
    import json
    from pathlib import Path

    from ..task import sample_initial_states

    d = Path(results_dir) if results_dir is not None else Path(__file__).resolve().parents[2] / "docs" / "results"
    p = d / CACHED[constraints]
    if not dyn._nl:
        return {"error": f"the {dyn.aero.name} model is linear: its ceiling is the LP of analysis.recoverable"}, None
    if not p.is_file():
        return {"error": f"no committed nonlinear ceiling at {p} (tools/nonlinear_ceiling.py writes it)"}, None
    j = json.loads(p.read_text())
    missing = [k for k in ("draws_of", "test_seed", "batch", "T_s", "hold_s", "start") if k not in j]
    if missing:
        return {"error": f"{p} lacks {', '.join(missing)}: written by an older tools/nonlinear_ceiling.py, rerun it"}, None
    if abs(j["alpha_deg"] - dyn.alpha_deg) > 1e-9 or j.get("physics", "full") != "full":
        return {"error": f"{p} is for alpha = {j['alpha_deg']} deg ({j.get('physics', 'full')} physics), "
                         f"the plant is at {dyn.alpha_deg} deg"}, None
    rec = {"constraints": constraints, "source": f"docs/results/{CACHED[constraints]}", "command": j["command"],
           "horizon_s": j["T_s"] + j["hold_s"], "T_s": j["T_s"], "starts_solved": j["batch"][1] - j["batch"][0],
           "status": j["start"]["status"], "recoverable_fraction_start": j["start"]["share"],
           "slice_beta_p": j.get("slice_beta_p")}
    if X_start is None:
        return rec, None
    X = np.atleast_2d(np.asarray(X_start, float))
    ref = sample_initial_states(np.random.default_rng(j["test_seed"]), j["draws_of"], dyn.state_names)
    i0, i1 = j["batch"]
    if X.shape != ref.shape or not np.allclose(X, ref, rtol=0, atol=1e-12) or i0 != 0:
        return {"error": f"{p} solved starts {i0}..{i1 - 1} of the START test set of seed {j['test_seed']} and "
                         f"size {j['draws_of']}; this comparison's {len(X)} starts are another set"}, None
    start = np.zeros(len(X), bool)
    start[:i1] = j["start"]["recoverable_mask"]
    return rec, start
