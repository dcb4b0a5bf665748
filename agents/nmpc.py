"""Nonlinear model predictive control on the nonlinear model: CasADi + IPOPT, direct multiple shooting.

:class:`agents.mpc.MPCPolicy` plans on the linearisation at β = 0; on the nonlinear plant the
lag rows' large-sideslip terms (the k terms and the fold of eq. 6) are what departs the aircraft,
and a linear plan does not see them. :class:`NMPCPolicy` plans on eq. (15) itself: the
right-hand side written once (:mod:`highalpha_env.nonlinear_rhs`), the transcription of the
nonlinear recoverable set (:mod:`highalpha_env.analysis.recoverable_nonlinear`) with a cost in
place of its recovery-box constraint.

Transcription
-------------
Knots t_0 = 0 < t_1 < … < t_K: ``fine_knots`` decision periods T_d (0.1 s), then blocks of
``coarse_s`` up to the horizon. Decision variables: the states X_k and the applied deflections
D_k at the knots, with the deflection linear between knots (the actuator's ramp) and
X_{k+1} = RK4^m(X_k; D_k → D_{k+1}), m sub-steps per block chosen from the lag rows' stiffness
bound over the constraint set as the ceiling does (|λ| h/m ≤ 1). X_0 is the state estimate and
D_0 the applied deflection the env reports.

Constraints
-----------
Hard, on the inputs: |D_k| ≤ 20° (and the command scale), |D_{k+1} − D_k| ≤ 50°/s · h_k from
the current deflections: δ is linear between knots, so these bound |δ| and |δ̇| at every
instant. An input the env does not command (``inputs="aileron"``) is held at 0.

Soft, on the states: |x_i(t_k)| ≤ (1 + s_i,k)(1 − m) x_i,lim at k ≥ 1 for (β, p, r, φ)
(m = ``limit_margin``, default 0), the
limits of a constraint set of :func:`~highalpha_env.analysis.recoverable_nonlinear.constraint_limits`
(default ``"envelope"``: the env's departure limits), s ≥ 0, penalised ℓ₁ + ℓ₂ per second of
violation (as :class:`agents.mpc.MPCPolicy`'s soft limits): the NLP stays feasible from any
start. The largest slack of a row's last plan is reported (``slack`` in :meth:`NMPCPolicy.predict`'s
state and :attr:`NMPCPolicy.last_slack`): > 0 means the plan found no way to stay inside.

Cost
----
Tracking to trim: Σ_k h_k (X_kᵀ Q X_k + D_kᵀ R D_k) (the rectangle rule of ∫ xᵀQx + δᵀRδ dt)
with Bryson's weights on the departure limits (:func:`agents.linear.bryson_weights`, those of
``lqr-bryson``), plus the terminal cost X_Kᵀ P X_K with P the continuous Riccati solution of the
linearisation at β = 0 (the unconstrained LQR's cost-to-go once the plan has brought the
aircraft near trim, where the linearisation holds). Trim is the middle of the recovery box, so
the tracking cost drives the state into the box.

Solution and warm start
-----------------------
A row's first decision (and any after a failed one) is a full IPOPT solve (exact Hessians of
the SX expression graph, ``expand``), at most ``max_iter`` iterations. With ``solver="rti"``
(default) every later decision is a real-time iteration: the constraints are linearised once at
the shifted last plan and the full step of that QP is taken (``rti_iter`` such steps; OSQP,
warm-started from the last multipliers, tolerances 1e-5 and at most 10⁴ iterations: at 1e-6 and
4000 OSQP stopped unconverged on a third of draw 12's decisions after its box deadline, each one
then a full IPOPT solve). The cost is quadratic, so the QP's Hessian is the cost's
own, constant and positive semidefinite (the Gauss-Newton Hessian: the constraints' curvature is
left out, which is what keeps the QP convex and one decision one Jacobian evaluation plus one
sparse QP). ``solver="ipopt"`` solves every decision fully. Each row keeps its last plan; the next decision starts from it shifted by one
decision period (states and deflections interpolated at t_k + T_d, the last knot repeated), so
near a converged trajectory IPOPT needs few iterations. If IPOPT stops without an acceptable
point, its last iterate is used (counted in :attr:`NMPCPolicy.stats` ``"not_converged"``); a
non-finite iterate holds the current deflection (``"failed"``). The first move is finally put
back into its limits box and the largest correction is kept in ``stats["max_projection"]``
(IPOPT's bound tolerance for a converged solve, the constraints being hard in the NLP; more
only for a non-converged iterate). The NLP is built with CasADi's ``Opti`` and handed to
``nlpsol`` directly (Opti's own per-solve bookkeeping is avoided).

The recovery box and the ceiling's plan
---------------------------------------
With ``terminal="box"`` the recovery box (|β| ≤ 1°, |p|, |r| ≤ 2°/s, less ``box_margin``) is a
soft constraint on the knots at or after the row's deadline ``box_s`` (default 10 s, the
ceiling's T) counted from the episode's start: a shrinking horizon to the deadline, a receding
one after it. Its slack (units of the box) costs ``box_weight`` (ℓ₁, ℓ₂) per second.

Tracking to trim from cold guesses does not find the recoveries the ceiling finds: from START
draws the NLP's local minima keep a slack (a departing plan), also from the ceiling's own plan as
the initial guess, because the trim-tracking cost pulls the plan off the narrow feasible
manoeuvre. With ``first="ceiling"`` the row's first decision is therefore the ceiling's problem
itself (:meth:`~highalpha_env.analysis.recoverable_nonlinear.NonlinearCeiling.solve`: hard
envelope and box constraints, T = ``box_s``, knots ``coarse_s`` apart; ``ceiling`` may hand in a
shared instance), and its plan, held as the row's **reference**, is what the cost tracks from
then on: Σ h_k ((X_k − X_ref)ᵀ Q (X_k − X_ref) + (D_k − D_ref)ᵀ R (D_k − D_ref)), X_ref, D_ref the
reference at t + t_k (trim after its end). On the reference the cost's minimum is the reference
itself (slack 0), so the real-time iterations correct deviations from the manoeuvre instead of
re-deciding it, and a short horizon suffices. When the RTI's QP fails, or its plan's largest
slack grows by more than ``resolve_slack`` over the last plan's, the decision is a full IPOPT
solve from the shifted plan (``stats["resolves"]``). If the ceiling finds no plan the reference
is trim. ``polish`` solves this NLP by IPOPT from the ceiling's plan before the first move
(default off: the plan is taken as it is).

The reference as the plant flies it (``reference="flown"``, default)
    The ceiling's plan is a deflection history on knots 0.2 s apart; its states between knots
    are not its own. The reference is therefore the plan flown by the production Stepper at the
    env's dt (:func:`plan_flight`: open loop, or with the tracking feedback the ceiling
    certifies with; of the two that which stays farther inside the envelope among those that
    come within :data:`BOX_NEAR` of the box from the deadline on), states and applied
    deflections at every step. Tracking the knots instead, with the states linear between them, pulls every other
    decision toward states the aircraft cannot be in: measured on START draws 5, 12 and 14 of
    the test set (full state, ``reference="knots"``), the plant stays within 0.1–2° of the plan
    for 1–3 s, then a re-solve from that deviation lands in another local solution of the 3-s
    NLP with a slack, and the flight departs (draws 5 and 12 at 8.4 s: once the recovery box
    enters the horizon at 7 s its slack reaches 8–14 box units; draw 14 at 2.8 s, 0.2–0.3° past
    the sideslip its plan rides at 24.75°). The NLP's model is the
    transcription's RK4 on its own knots, not the Stepper; each block's step therefore carries
    the offset C_k = x_ref(t_{k+1}) − F(x_ref(t_k), δ_ref(t_k) → δ_ref(t_{k+1})) (a parameter,
    0 off the reference's end), so that the reference is an exact trajectory of the NLP and the
    noise-free flight follows it to ≲ 0.1°.
The plan with margins (``plan_margin``, default 3 % of the envelope, 5 % of the box)
    The ceiling keeps 1 % of the envelope in hand at its knots; between them its plans touch the
    limits: flown as certified, draw 12's reaches 0.9998 of the bank limit, draw 14's 1.0001
    (a departure the ceiling's re-flight tolerance, 1e-3 rad, admits), and any tracking error
    then departs (draw 12 at 5.5 s, draw 14 at 3.9 s, both at |φ| = 60°, tracking the flown
    reference). The first decision therefore solves the ceiling's problem once more with
    ``plan_margin``, IPOPT from its plan alone, and takes that plan when IPOPT reaches a
    feasible point whose flight stays farther inside the envelope than the first plan's and
    is not farther from the box (up to :data:`BOX_NEAR` of it: after T the NMPC's own soft box
    and horizon close the rest; a flight that missed the box by 1.7 box units lost START draw 4);
    ``stats["plan_margin"]`` says what each row got. A plan the ceiling found but did not
    certify (``reflown_outside``: its flight leaves the envelope by more than the tolerance) is
    treated alike: flown, re-solved with the margins, tracked.
The soft limits with a margin (``limit_margin``, ``nmpc-ceiling`` 1 %)
    Where the plan with margins is not found, the plan flown still crosses a limit between the
    NMPC's knots; with its own soft limits at 0.99 of the envelope the NMPC keeps off the edge
    the plan rides (measured: the (β, p) probe β0 = 17.9°, p0 = 0, whose uncertified plan departs
    at 6.3 s tracked without it, recovers with it).

State estimate
--------------
With ``observe="full"`` on the env the policy uses the true state from the observation (say
so in a comparison: that is more than the linear controllers get). Otherwise it runs the
steady-state Kalman estimator of ``lqr-bryson`` (:class:`agents.linear.KalmanEstimator`,
Qn = Rn = I, on the linearisation at β = 0), lag states started at 0: the simplest honest
choice, the same information as the linear controllers.

``estimator="nonlinear"`` replaces the linear prediction by the nonlinear model's own step
(the production Stepper along the applied deflections' ramp), takes the measured β, p, r, φ as
they are (the evaluation's measurements are noise-free) and corrects the lag states with the lag
rows of the same Kalman gain times the sample period: a Luenberger observer on the nonlinear
model. The linear estimator mis-predicts the lag rows at large sideslip, which the ceiling's
narrow manoeuvres do not forgive (docs/results/nmpc.json).

Between decisions the policy commands the ramp from δ₀ to the plan's D_1 in equal steps of the
env's dt (as :class:`agents.mpc.MPCPolicy`'s ``hold_mode="ramp"``): each step asks the actuator
for at most δ̇_max dt, so the rate limiter never engages and the applied deflection is the
planned ramp.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.linalg import solve_continuous_are

from highalpha_env.analysis.recoverable_nonlinear import constraint_limits, fly_plan, lqr_gain
from highalpha_env.task import RECOVERY
from highalpha_env.nonlinear_rhs import RhsData, casadi_ramp_integrator

from .linear import KalmanEstimator, bryson_weights, env_core, finite_observations, kalman_gain, obs_index

#: default decision period, s (10 Hz, as agents.mpc)
DECISION_PERIOD_S = 0.1
#: default deadline of ``terminal="box"``, s from the episode's start: the nonlinear ceiling's T
#: (:class:`~highalpha_env.analysis.recoverable_nonlinear.NonlinearCeiling`, docs/results/nonlinear_ceiling.json)
BOX_S = 10.0
#: the box bound (units of the box) on the knots before the deadline: never active
BOX_OFF = 1e3
#: a flown plan this near the recovery box from the deadline on (fraction of the box) counts as
#: reaching it: the NMPC's soft box after the deadline closes the rest (module docstring)
BOX_NEAR = 1.25
_RIGID = ("beta", "p", "r", "phi")


class NMPCPolicy:
    """Nonlinear MPC with hard input limits and soft state limits, as an SB3-style policy (module docstring).

    Parameters
    ----------
    core : BatchedLatDir or gymnasium.Env
        The batched env core (or an env wrapping one); its model must be ``"nonlinear"``.
    constraints : {"envelope", "validity"}
        The soft state-constraint set (:func:`~highalpha_env.analysis.recoverable_nonlinear.constraint_limits`).
    horizon_s : float
        Prediction horizon, s (default 3: the open loop departs within ~1.5 s, and the
        terminal cost stands for the rest).
    fine_knots : int
        Knots one decision period apart at the start of the horizon (default 10).
    coarse_s : float
        Knot spacing after them, s (default 0.25, the ceiling's).
    decision_period_s : float
        Time between decisions, s (default 0.1); a whole number of env steps.
    soft_weight : (float, float)
        (ℓ₁, ℓ₂) penalty per unit of slack (in units of the limit) and second, in units of the
        cost (default (100, 1000), :class:`agents.mpc.MPCPolicy`'s).
    max_iter : int
        IPOPT iterations per full solve (default 40).
    solver : {"rti", "ipopt"}
        Warm decisions by real-time iterations (default) or by full IPOPT solves (module docstring).
    rti_iter : int
        SQP steps per real-time iteration (default 1).
    qpsol : str
        CasADi QP solver of the real-time iterations (default ``"osqp"``).
    Qn, Rn : arrays, optional
        Kalman estimator intensities (default I, I, as ``lqr-bryson``).
    terminal : {"lqr", "box", "hold<seconds>"}
        Terminal cost X_Kᵀ P X_K (``"lqr"``, default), the same plus the soft recovery box from
        the deadline on (``"box"``, module docstring), or the last stage cost held that long.
    box_s : float
        Deadline of the recovery box, s from the episode's start (default :data:`BOX_S`).
    box_weight : (float, float)
        (ℓ₁, ℓ₂) penalty per unit of box slack (units of the box) and second (default (1, 10)).
    box_margin : float
        Fraction of the box kept in hand (default 0.05, the ceiling's).
    first_max_iter : int
        IPOPT iterations of a cold solve or a re-solve (default 300; adaptive barrier parameter).
    resolve_slack : float
        Slack growth (units of the limits or of the box) that turns an RTI decision into a full
        solve (default 1e-3; ``nmpc-ceiling`` 0.05: docs/results/nmpc.json).
    first : {"guesses", "ceiling"}
        A row's first decision: IPOPT from the ``lqr-bryson`` flight and from the held deflections,
        the better kept (default), or the nonlinear ceiling's plan, tracked thereafter (needs
        ``terminal="box"``; module docstring).
    polish : bool
        With ``first="ceiling"``: solve this NLP from the ceiling's plan before the first move.
    estimator : {"kalman", "nonlinear"}
        Without the full state in the observation: ``lqr-bryson``'s linear Kalman estimator
        (default) or the nonlinear-model observer (module docstring).
    reference : {"flown", "knots"}
        With ``first="ceiling"``: the plan as the plant flies it, every env step, with the
        transcription's offsets along it (default), or the plan's knots, states linear between
        them (module docstring).
    plan_margin : (float, float) or None
        With ``first="ceiling"``: fractions of the envelope and of the box the plan keeps in hand
        at its knots when re-solved from the ceiling's plan (default (0.03, 0.05); None: the
        ceiling's plan as it is; module docstring).
    limit_margin : float
        Fraction of the soft state limits kept in hand: they sit at (1 − ``limit_margin``) of the
        constraint set's (default 0; ``nmpc-ceiling`` 0.01, module docstring).
    ceiling : NonlinearCeiling, optional
        The ceiling ``first="ceiling"`` asks (its T and knot spacing must be ``box_s`` and
        ``coarse_s``); default one built on first use. Anything with ``solve(x0, d0)`` returning
        an :class:`~highalpha_env.analysis.recoverable_nonlinear.Answer` and attributes T, h, K
        (``plan_margin`` needs ``solve(x0, d0, warm=...)`` and settable ``margin``, ``guesses``).

    Notes
    -----
    Call :meth:`predict` once per env step; each row decides on its first call and every
    ``hold`` calls after that. The returned state is (N, n + 2·2 + 1 + 6 + 2): the estimate x̂,
    the current ramp's start and end deflections (rad), the step within the period, the last
    measurement (applied δ, then β, p, r, φ), the largest slack of the row's last plan and the
    row's clock (s since its episode started: the box deadline's reference).
    Plans for warm starts are kept per row internally (they change speed, and IPOPT's answer
    only within its tolerance); a new batch size restarts them.
    """

    def __init__(self, core, *, constraints: str = "envelope", horizon_s: float = 3.0, fine_knots: int = 10,
                 coarse_s: float = 0.25, decision_period_s: float = DECISION_PERIOD_S,
                 soft_weight=(100.0, 1000.0), terminal: str = "lqr", max_iter: int = 40, Qn=None, Rn=None,
                 solver: str = "rti", rti_iter: int = 1, qpsol: str = "osqp", box_s: float = BOX_S,
                 box_weight=(1.0, 10.0), box_margin: float = 0.05, first_max_iter: int = 300,
                 resolve_slack: float = 1e-3, first: str = "guesses", polish: bool = False, ceiling=None,
                 estimator: str = "kalman", reference: str = "flown", plan_margin=(0.03, 0.05),
                 limit_margin: float = 0.0):
        import casadi as ca

        u = env_core(core)
        self.name = "nmpc"
        self.dyn = dyn = u.dyn
        if not getattr(dyn, "_nl", None):
            raise ValueError(f"nmpc plans on the nonlinear model; the core's model is {dyn.aero.name!r} "
                             "(use make_core('nonlinear', ...), or 'mpc' for a linear plant)")
        self.dt = float(u.dt)
        self.n = n = dyn.n
        self.inputs = tuple(u.input_indices)
        hold = decision_period_s / self.dt
        if not (decision_period_s > 0 and abs(hold - round(hold)) < 1e-9 and round(hold) >= 1):
            raise ValueError(f"decision_period_s = {decision_period_s} s must be a positive whole number "
                             f"of env steps (dt = {self.dt} s)")
        self.hold = int(round(hold))
        self.decision_period_s = Td = self.hold * self.dt
        if not (fine_knots >= 1 and coarse_s >= Td and horizon_s >= fine_knots * Td):
            raise ValueError(f"need fine_knots >= 1 ({fine_knots}), coarse_s >= the decision period "
                             f"({coarse_s} s vs {Td} s) and horizon_s >= fine_knots decision periods "
                             f"({horizon_s} s vs {fine_knots * Td} s)")
        steps = [Td] * fine_knots
        while sum(steps) < horizon_s - 1e-9:
            steps.append(min(coarse_s, horizon_s - sum(steps)))
        self._coarse_s = float(coarse_s)
        self.steps = np.array(steps)
        self.knot_times = np.concatenate([[0.0], np.cumsum(self.steps)])
        self.K = K = len(self.steps)
        self.horizon_s = float(self.knot_times[-1])

        # input limits (rad, rad/s) of both deflections; an input the env does not command is 0
        self.u_scale = np.array(u.command_scales_rad)  # (m,) each commanded input's own, action order
        used = np.zeros(2, bool)
        used[list(self.inputs)] = True
        self._used = used
        scale = np.zeros(2)  # the command scales in slot order (0 where not commanded)
        scale[list(self.inputs)] = self.u_scale
        dmax = np.where(used, np.minimum(u.actuators.max_rad, scale), 0.0)
        rate = np.asarray(u.actuators.rate_rad_s, float) * np.ones(2)
        self.delta_max, self.rate_max = dmax, rate

        self.constraints = constraints
        self.limits = lim = constraint_limits(dyn, constraints)
        xlim = self._xlim = np.array([lim[s] for s in _RIGID])
        self.soft_weight = tuple(float(w) for w in soft_weight)

        Q, R = bryson_weights(u)
        Rfull = np.zeros((2, 2))
        ii = list(self.inputs)
        Rfull[np.ix_(ii, ii)] = R
        Rfull[~used, ~used] = 1.0  # an unused input is fixed at 0: any weight
        self.Q, self.R = Q, Rfull
        # terminal cost: the LQR cost-to-go of the linearisation (lag rows' tiny Q: P is then
        # positive definite, and the lags carry no weight of their own in Bryson's rule)
        Qt = Q + np.diag(np.r_[np.zeros(4), np.full(n - 4, 1e-6)])
        Bu = dyn.B[:, ii]
        self.P = solve_continuous_are(dyn.A, Bu, Qt, R)

        # sub-steps per block from the lag rows' stiffness bound over the constraint set
        data = RhsData.of(dyn)
        dC = np.array([[abs(float(g.static_delta(lim["beta"])))] for g in dyn._nl])
        lam = float(dyn._nl_stacked.stiffness_bound(dC, dyn._hat).max())
        Fs = {}
        for h in sorted(set(np.round(self.steps, 12))):
            Fs[h] = casadi_ramp_integrator(data, float(h), max(1, math.ceil(lam * h)))

        opti = ca.Opti()
        X, D, S = opti.variable(n, K + 1), opti.variable(2, K + 1), opti.variable(4, K)
        self._x0, self._d0 = opti.parameter(n), opti.parameter(2)
        # the reference the cost tracks (trim, 0, unless first="ceiling": its plan, shifted)
        Xr, Dr = opti.parameter(n, K + 1), opti.parameter(2, K + 1)
        # the model's offset per block: the plant's flight of the reference minus this
        # transcription's step along it (0 without a flown reference; module docstring)
        Cm = opti.parameter(n, K)
        opti.subject_to(X[:, 0] == self._x0)
        opti.subject_to(D[:, 0] == self._d0)
        J = 0
        w1, w2 = self.soft_weight
        if not 0 <= limit_margin < 1:
            raise ValueError(f"limit_margin = {limit_margin!r}: a fraction in [0, 1) of the soft limits kept in hand")
        keep = 1.0 - float(limit_margin)  # the soft limits at (1 − limit_margin) of the constraint set's
        for k, h in enumerate(self.steps):
            F = Fs[round(float(h), 12)]
            opti.subject_to(X[:, k + 1] == F(X[:, k], D[:, k], D[:, k + 1]) + Cm[:, k])
            for i in range(2):
                if used[i]:
                    opti.subject_to(opti.bounded(-rate[i] * h, D[i, k + 1] - D[i, k], rate[i] * h))
                    opti.subject_to(opti.bounded(-dmax[i], D[i, k + 1], dmax[i]))
                else:
                    opti.subject_to(D[i, k + 1] == 0)
            for i in range(4):  # soft limit in units of the limit
                opti.subject_to(opti.bounded(-1 - S[i, k], X[i, k + 1] / (keep * xlim[i]), 1 + S[i, k]))
            xk, dk = X[:, k + 1] - Xr[:, k + 1], D[:, k + 1] - Dr[:, k + 1]
            J = J + h * (ca.bilin(Q, xk, xk) + ca.bilin(Rfull, dk, dk))
            J = J + h * (w1 * ca.sum1(S[:, k]) + 0.5 * w2 * ca.sumsqr(S[:, k]))
        opti.subject_to(ca.vec(S) >= 0)
        if terminal not in ("lqr", "box") and not terminal.startswith("hold"):
            raise ValueError(f"terminal = {terminal!r}; allowed: 'lqr', 'box', 'hold<seconds>'")
        self.terminal = terminal
        self.box = terminal == "box"
        self.box_s, self.box_margin = float(box_s), float(box_margin)
        self.box_weight = tuple(float(w) for w in box_weight)
        if self.box:
            if not (self.box_s >= 0 and 0 <= self.box_margin < 1):
                raise ValueError(f"need box_s >= 0 s ({box_s}) and 0 <= box_margin < 1 ({box_margin})")
            # the recovery box, soft, on the knots at or after the row's deadline (a parameter:
            # the bound in units of the box, 1 − margin where the box applies, BOX_OFF elsewhere)
            rec = np.radians([RECOVERY["beta_deg"], RECOVERY["p_dps"], RECOVERY["r_dps"]])
            self._rec = rec
            Sr = opti.variable(3, K)
            self._ubox = opti.parameter(K)
            b1, b2 = self.box_weight
            for k, h in enumerate(self.steps):
                for i in range(3):
                    opti.subject_to(X[i, k + 1] / rec[i] - Sr[i, k] <= self._ubox[k])
                    opti.subject_to(-X[i, k + 1] / rec[i] - Sr[i, k] <= self._ubox[k])
                J = J + h * (b1 * ca.sum1(Sr[:, k]) + 0.5 * b2 * ca.sumsqr(Sr[:, k]))
            opti.subject_to(ca.vec(Sr) >= 0)
        xK = X[:, K] - Xr[:, K]
        if terminal in ("lqr", "box"):
            J = J + ca.bilin(self.P, xK, xK)
        elif terminal.startswith("hold"):  # the last knot's stage cost held for that many s more
            J = J + float(terminal[4:]) * ca.bilin(Q, xK, xK)
        opti.minimize(J)
        # the NLP handed to nlpsol directly: Opti's per-solve bookkeeping costs as much as IPOPT
        # here; opti.x stacks vec(X), vec(D), vec(S) in their creation order, opti.p (x0, d0)
        self._nlp_problem = {"x": opti.x, "p": opti.p, "f": opti.f, "g": opti.g}
        self._ipopt_iter = {"warm": int(max_iter), "cold": int(first_max_iter)}
        self._nlpsols = {}  # built on first use (expanding the graph takes seconds)
        self.resolve_slack = float(resolve_slack)
        if first not in ("guesses", "ceiling"):
            raise ValueError(f"first = {first!r}; allowed: 'guesses' (IPOPT from the lqr-bryson flight and "
                             "the held deflections), 'ceiling' (NonlinearCeiling.solve's plan, terminal='box')")
        if first == "ceiling" and not self.box:
            raise ValueError("first='ceiling' plans to the recovery box: it needs terminal='box'")
        self.first, self.polish = first, bool(polish)
        if reference not in ("flown", "knots"):
            raise ValueError(f"reference = {reference!r}; allowed: 'flown' (the ceiling's plan flown by the "
                             "production Stepper, every env step), 'knots' (its knots, states linear between)")
        self.reference = reference
        if plan_margin is not None and not (len(plan_margin) == 2 and all(0 <= float(v) < 1 for v in plan_margin)):
            raise ValueError(f"plan_margin = {plan_margin!r}: None or two fractions in [0, 1) (envelope, box)")
        self.plan_margin = plan_margin
        self._ceiling = ceiling
        if solver not in ("rti", "ipopt"):
            raise ValueError(f"solver = {solver!r}; allowed: 'rti' (warm decisions by SQP real-time "
                             "iterations, cold ones by IPOPT), 'ipopt'")
        self.solver = solver
        self._rti = None
        if solver == "rti":
            # a real-time iteration (Gauss-Newton): the cost is quadratic, so its Hessian H is
            # constant and positive semidefinite; each warm decision linearises the constraints
            # at the shifted last plan once and takes the full step of that QP (OSQP, warm-started
            # from the last step and multipliers): one Jacobian evaluation and one sparse QP
            z, pp = opti.x, opti.p
            H = ca.Function("H", [z, pp], [ca.hessian(opti.f, z)[0]])(np.zeros(z.shape[0]), np.zeros(pp.shape[0]))
            H = ca.DM(ca.sparsify(H))
            lin = ca.Function("lin", [z, pp], [ca.gradient(opti.f, z), opti.g, ca.jacobian(opti.g, z)])
            self._rti_lin = lin.expand()
            self._rti_H = H
            Jsp = self._rti_lin.sparsity_out(2)
            self._rti = ca.conic("nmpc_qp", qpsol, {"h": H.sparsity(), "a": Jsp},
                                 {"error_on_fail": False, "print_time": False,
                                  **({"osqp": {"verbose": False, "eps_abs": 1e-5, "eps_rel": 1e-5,
                                               "max_iter": 10000, "polish": False}} if qpsol == "osqp" else {})})
            self._rti_iter = int(rti_iter)
        # Opti writes X_0 == x0 as a bound on g: the bounds depend on the parameters
        self._bounds = ca.Function("bounds", [opti.p], [opti.lbg, opti.ubg])
        self._nX, self._nD = n * (K + 1), 2 * (K + 1)
        if opti.x.shape[0] != self._nX + self._nD + (7 if self.box else 4) * K:
            raise AssertionError(f"unexpected NLP layout: {opti.x.shape[0]} variables")
        self._opti, self._X, self._D, self._S = opti, X, D, S
        self._F_of_block = [Fs[round(float(h), 12)] for h in self.steps]
        self._Fs = Fs

        # warm-start shift: values at t_k + T_d interpolated on the knots (last knot repeated)
        t = np.minimum(self.knot_times + Td, self.knot_times[-1])
        Wsh = np.zeros((K + 1, K + 1))
        for j, tj in enumerate(t):
            k = min(np.searchsorted(self.knot_times, tj, side="right") - 1, K - 1)
            w = (tj - self.knot_times[k]) / (self.knot_times[k + 1] - self.knot_times[k])
            Wsh[j, k], Wsh[j, k + 1] = 1.0 - w, w
        self._shift = Wsh

        # estimator: lqr-bryson's Kalman filter, unless the observation holds the full state
        self.obs_layout = u.observation_names
        self._y = obs_index(self.obs_layout, _RIGID)
        self._d = obs_index(self.obs_layout, dyn.input_names)
        self._ny = 6
        self._full = [self.obs_layout.index(s) for s in dyn.state_names] \
            if all(s in self.obs_layout for s in dyn.state_names) else None
        self.estimator = None
        if estimator not in ("kalman", "nonlinear"):
            raise ValueError(f"estimator = {estimator!r}; allowed: 'kalman', 'nonlinear' (module docstring)")
        self.estimator_kind = estimator
        if self._full is None:
            Lk = kalman_gain(dyn.A, np.eye(4, n), Qn, Rn)
            self.estimator = KalmanEstimator(dyn.A, dyn.B, Lk, self.dt)
            self._L_lag = Lk[4:].copy()
            self._stepper = dyn.stepper(self.dt) if estimator == "nonlinear" else None
        # the cold guess's feedback: the ceiling's full-state lqr-bryson gain (an input the env
        # does not command has its row zeroed)
        self._Kfb = lqr_gain(dyn) * used[:, None]
        self.stats = {"ceiling": [], "plan_margin": [], "solves": 0, "full_solves": 0, "rti": 0, "resolves": 0, "not_converged": 0, "failed": 0,
                      "iterations_max": 0,
                      "max_projection": 0.0, "solve_s": []}
        self.reset()

    # ------------------------------------------------------------------ policy interface
    def reset(self):
        """Forget every row (the next :meth:`predict` starts afresh)."""
        self._rows = None
        self._last = None

    def _new_rows(self, N):
        self._rows = N
        self._xhat = np.zeros((N, self.n))
        self._last = None
        self._phase = np.zeros(N, dtype=int)
        self._plan0 = np.zeros((N, 2))
        self._plan1 = np.zeros((N, 2))
        self.last_slack = np.zeros(N)
        self._clock = np.zeros(N)
        self._warm = [None] * N
        self._ref = [None] * N
        self._offset = [None] * N

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        """Actions for a batch (N, obs_dim) of observations (or one observation).

        Parameters
        ----------
        observation : (N, obs_dim) or (obs_dim,) array
            The env's observation (rad, rad/s; applied deflections in rad).
        state : (N, n + 13) array, optional
            A state returned by a previous call (class notes).
        episode_start : (N,) bool array, optional
            Rows whose episode starts here: their estimate and plan restart.
        deterministic : bool
            Ignored (the policy is deterministic).

        Returns
        -------
        actions : (N, act_dim) or (act_dim,) array in [−1, 1]
            Commanded deflection / command scale (20°).
        state : (N, n + 13) array
        """
        obs, single = finite_observations(observation, self.obs_layout, "the NMPC")
        N = len(obs)
        y, d = obs[:, self._y], obs[:, self._d]
        fresh = self._rows != N
        if fresh:
            self._new_rows(N)
        if state is not None:
            self._set_state(np.atleast_2d(np.asarray(state, float)), N)
            fresh = False
        restart = (np.zeros(N, dtype=bool) if episode_start is None
                   else np.asarray(episode_start, bool).reshape(-1).copy())
        if fresh:
            restart[:] = True
        yd = np.hstack([d, y])
        if self._full is not None:
            self._xhat = obs[:, self._full].copy()
        else:
            if fresh:
                self._xhat = self.estimator.start(y, "measured")
            elif self._last is not None:
                self._xhat = self._advance(self._xhat, self._last, yd)
            if not fresh and restart.any():
                self._xhat[restart] = self.estimator.start(y[restart], "measured")
        self._last = yd
        for r in np.flatnonzero(restart):
            self._phase[r] = 0
            self._warm[r] = None
            self._ref[r] = None
            self._offset[r] = None
            self._clock[r] = 0.0
        for r in np.flatnonzero(self._phase == 0):
            self._plan0[r] = d[r]
            self._plan1[r] = self._decide(r, self._xhat[r], d[r])
        self._clock += self.dt
        j = self._phase + 1
        cmd = self._plan0 + (j / self.hold)[:, None] * (self._plan1 - self._plan0)
        self._phase = j % self.hold
        act = cmd[:, list(self.inputs)] / self.u_scale
        st = self._get_state()
        return (act[0] if single else act), st

    def _advance(self, xhat, last, yd):
        """The next estimate from the last and this (δ, y) sample (N, 6) (module docstring)."""
        if self._stepper is None:
            return self.estimator.advance(xhat, last, yd)
        from highalpha_env.dynamics import SideslipRangeError
        try:  # the nonlinear model along the applied deflections' ramp, as the plant
            pred = self._stepper.step(xhat, last[:, :2], yd[:, :2])
        except SideslipRangeError:  # the estimate left the tables: the linear estimator's step instead
            return self.estimator.advance(xhat, last, yd)
        y = yd[:, 2:]
        out = pred.copy()
        out[:, :4] = y  # noise-free measurement of the rigid states
        out[:, 4:] += self.dt * (y - pred[:, :4]) @ self._L_lag.T  # lag rows of the Kalman gain
        return out

    def _params(self, r, x0, d0):
        """The NLP's parameters of row r: (x0, d0) and, with the box, its bound per knot."""
        ref = self._ref[r]
        if ref is None:
            Xr, Dr = np.zeros((self.K + 1, self.n)), np.zeros((self.K + 1, 2))
        else:  # the plan from the row's first decision, at t + t_k (trim after its end)
            t = self._clock[r] + self.knot_times
            tc, Xc, Dc = ref
            Xr = np.stack([np.interp(t, tc, Xc[:, i], right=0.0) for i in range(self.n)], 1)
            Dr = np.stack([np.interp(t, tc, Dc[:, i], right=0.0) for i in range(2)], 1)
        p = [x0, d0, Xr.ravel(), Dr.ravel(), self._offsets(r).ravel()]
        if self.box:
            left = self.box_s - self._clock[r]  # s from now to the row's deadline (shrinking)
            on = self.knot_times[1:] >= left - 1e-9
            p.append(np.where(on, 1.0 - self.box_margin, BOX_OFF))
        return np.concatenate(p)

    def _offset_table(self, Xr, Dr):
        """Per block length h of the transcription: the offsets C(t_i) = x(t_i + h) − F_h(x(t_i),
        δ(t_i), δ(t_i + h)) (M, n) along a flown reference sampled every dt (t_i = i·dt; 0 where
        t_i + h passes its end), F_h this NLP's integrator of a block: added to F_h, the
        transcription reproduces the plant's flight of the reference exactly."""
        out, M = {}, len(Xr)
        for h, F in self._Fs.items():
            j = int(round(h / self.dt))
            C = np.zeros((M, self.n))
            if abs(j * self.dt - h) < 1e-9 and M > j:
                nxt = np.array(F.map(M - j)(Xr[:-j].T, Dr[:-j].T, Dr[j:].T)).T
                C[:-j] = Xr[j:] - nxt
            out[h] = C
        return out

    def _offsets(self, r):
        """The model offsets (K, n) of row r's blocks now (:meth:`_offset_table`; 0 without one)."""
        C = np.zeros((self.K, self.n))
        tab = self._offset[r]
        if tab is None:
            return C
        i = np.rint((self._clock[r] + self.knot_times[:-1]) / self.dt).astype(int)
        for k, h in enumerate(self.steps):
            T = tab.get(round(float(h), 12))
            if T is not None and i[k] < len(T):
                C[k] = T[i[k]]
        return C

    def _guesses(self, x0, d0):
        """Cold initial guesses (states (K+1, n), deflections (K+1, 2)): the full-state
        ``lqr-bryson`` law flown on the transcription (the ceiling's ``"lqr"`` guess; deflections
        within limits and rates, a departing flight frozen where it leaves twice the limits), then
        the deflections held (a dynamically consistent guess), each with a finite flight."""
        out = []
        for law in ("lqr", "hold"):
            Dw = np.repeat(d0[None], self.K + 1, 0)
            Xw = np.empty((self.K + 1, self.n))
            Xw[0] = x0
            for k, F in enumerate(self._F_of_block):
                if law == "lqr":
                    h = self.steps[k]
                    want = -self._Kfb @ Xw[k]
                    step = np.clip(want - Dw[k], -self.rate_max * h, self.rate_max * h)
                    Dw[k + 1] = np.clip(Dw[k] + step, -self.delta_max, self.delta_max)
                Xw[k + 1] = np.array(F(Xw[k], Dw[k], Dw[k + 1])).ravel()
                if not np.all(np.isfinite(Xw[k + 1])) or np.any(np.abs(Xw[k + 1, :4]) > 2 * self._xlim):
                    Xw[k + 1:], Dw[k + 1:] = Xw[k], Dw[k + 1]
                    break
            Xw[:, :4] = np.clip(Xw[:, :4], -self._xlim, self._xlim)
            out.append((Xw, Dw))
        return out

    def _z0(self, Xw, Dw, x0, d0):
        Xw, Dw = Xw.copy(), Dw.copy()
        Xw[0], Dw[0] = x0, d0
        ns = (7 if self.box else 4) * self.K
        return np.concatenate([Xw.ravel(), Dw.ravel(), np.zeros(ns)])  # vec(): column-major of (n, K+1)

    def _nlp(self, which):
        """IPOPT on the NLP, ``"warm"`` (``max_iter``) or ``"cold"`` (``first_max_iter``, adaptive
        barrier parameter as the ceiling's), built on first use."""
        if which not in self._nlpsols:
            import casadi as ca
            self._nlpsols[which] = ca.nlpsol(
                f"nmpc_{which}", "ipopt", self._nlp_problem,
                {"print_time": False, "expand": True,
                 "ipopt": {"print_level": 0, "max_iter": self._ipopt_iter[which], "tol": 1e-6,
                           "acceptable_tol": 1e-4, "acceptable_iter": 3, "sb": "yes",
                           **({"mu_strategy": "adaptive"} if which == "cold" else {})}})
        return self._nlpsols[which]

    def _ipopt(self, solver, z0, p, lbg, ubg):
        res = solver(x0=z0, p=p, lbg=lbg, ubg=ubg)
        st = solver.stats()
        self.stats["full_solves"] += 1
        if not st["success"]:
            self.stats["not_converged"] += 1
        self.stats["iterations_max"] = max(self.stats["iterations_max"], int(st.get("iter_count", 0)))
        return np.array(res["x"]).ravel(), np.array(res["lam_g"]).ravel(), float(res["f"])

    def _rti_step(self, z0, lam, p, lbg, ubg):
        """The real-time iteration(s) from z0: (z, multipliers) or None if the QP failed."""
        zk = z0
        for _ in range(self._rti_iter):
            grad, g, Jg = self._rti_lin(zk, p)
            g = np.array(g).ravel()
            if not (np.all(np.isfinite(g)) and np.all(np.isfinite(np.array(Jg.nonzeros())))):
                return None
            try:
                qp = self._rti(h=self._rti_H, g=grad, a=Jg, lba=lbg - g, uba=ubg - g, lam_a0=lam)
            except RuntimeError:  # OSQP refuses a non-quasidefinite KKT matrix: a full solve instead
                return None
            if not self._rti.stats()["success"]:
                return None
            zk = zk + np.array(qp["x"]).ravel()
            lam = np.array(qp["lam_a"]).ravel()
        self.stats["rti"] += 1
        return zk, lam

    def _decide(self, r, x0, d0):
        """Solve row r's NLP from (x0, d0); the planned deflection one decision period ahead (rad)."""
        w = self._warm[r]
        t0 = time.perf_counter()
        p = self._params(r, x0, d0)
        lbg, ubg = (np.array(b).ravel() for b in self._bounds(p))
        z = None
        if w is None and self.first == "ceiling" and self._clock[r] == 0:
            z, lam = self._from_ceiling(r, x0, d0)
            p = self._params(r, x0, d0)  # now with the plan as the reference
            w = "done" if z is not None else None
        if w is None:  # cold: IPOPT from each guess, the best objective kept
            best = None
            for Xw, Dw in self._guesses(x0, d0):
                zc, lam, f = self._ipopt(self._nlp("cold"), self._z0(Xw, Dw, x0, d0), p, lbg, ubg)
                if np.all(np.isfinite(zc)) and (best is None or f < best[2]):
                    best = (zc, lam, f)
            if best is not None:
                z, lam = best[0], best[1]
        elif w != "done":
            z0 = self._z0(self._shift @ w[0], self._shift @ w[1], x0, d0)
            if self._rti is not None:
                out = self._rti_step(z0, w[2], p, lbg, ubg)
                if out is not None:
                    z, lam = out
                    if self._slack_of(z) > max(self.resolve_slack, w[3] + self.resolve_slack):
                        z = None  # the plan drifted to a violation the last one did not have
                if z is None:  # re-solve fully from the shifted plan
                    self.stats["resolves"] += 1
                    z, lam, _ = self._ipopt(self._nlp("cold"), z0, p, lbg, ubg)
            else:
                z, lam, _ = self._ipopt(self._nlp("warm"), z0, p, lbg, ubg)
        self.stats["solve_s"].append(time.perf_counter() - t0)
        self.stats["solves"] += 1
        if z is not None:
            Xs = z[:self._nX].reshape(self.K + 1, self.n)
            Ds = z[self._nX:self._nX + self._nD].reshape(self.K + 1, 2)
        if z is None or not np.all(np.isfinite(Xs)) or not np.all(np.isfinite(Ds[1])):
            # no usable iterate: hold the current deflection (admissible), forget the plan
            self.stats["failed"] += 1
            self._warm[r] = None
            return d0.copy()
        d1 = Ds[1]
        lo = np.maximum(-self.delta_max, d0 - self.rate_max * self.steps[0])
        hi = np.minimum(self.delta_max, d0 + self.rate_max * self.steps[0])
        d1c = np.minimum(np.maximum(d1, lo), hi)
        self.stats["max_projection"] = max(self.stats["max_projection"], float(np.abs(d1c - d1).max()))
        slack = self._slack_of(z)
        self._warm[r] = (Xs, Ds, lam, slack)
        self.last_slack[r] = slack
        return d1c

    def _from_ceiling(self, r, x0, d0):
        """The first decision of ``first="ceiling"``: the nonlinear ceiling's feasibility problem from
        (x0, d0) (:meth:`NonlinearCeiling.solve`: T = ``box_s``, knots ``coarse_s`` apart, hard
        envelope and box constraints, its three guesses), its plan put on this NLP's knots
        (deflections linear between the ceiling's knots, the states at the knots between them
        integrated by this transcription) and, with ``polish``, solved by IPOPT from there. The
        plan and its multipliers (z, λ), or (None, None) when the ceiling finds no plan."""
        if self._ceiling is None:
            from highalpha_env.analysis.recoverable_nonlinear import NonlinearCeiling
            self._ceiling = NonlinearCeiling(self.dyn.alpha_deg, self.constraints, T=self.box_s,
                                             knot_s=self._coarse_s, aero=self.dyn.aero)
        c = self._ceiling
        if not (abs(c.T - self.box_s) < 1e-9 and abs(c.h - self._coarse_s) < 1e-9):
            raise ValueError(f"the ceiling given plans T = {c.T} s on knots {c.h} s apart; this NMPC's deadline "
                             f"box_s = {self.box_s} s and coarse_s = {self._coarse_s} s must match them")
        a = c.solve(x0, d0)
        self.stats["ceiling"].append(a.status)
        if a.states is None:
            return None, None
        tc = np.arange(c.K + 1) * c.h
        ref = None
        if self.reference == "flown":  # also a plan the ceiling did not certify (reflown_outside)
            ref, frac, box = self._flown(x0, d0, a, c.h)
            b = self._with_margin(c, x0, d0, a) if ref is not None and self.plan_margin is not None else None
            if b is not None:  # taken if farther inside the envelope and not farther from the box
                rb, fb, bb = self._flown(x0, d0, b, c.h)
                took = rb is not None and fb < frac and bb <= max(box, BOX_NEAR)
                self.stats["plan_margin"].append(f"{b.status}, kept {fb:.4f} of the limits vs {frac:.4f}, "
                                                 f"box {bb:.2f} vs {box:.2f}" + ("" if took else " (not taken)"))
                if took:
                    ref = rb
        if ref is None:  # the plan's knots (states linear between them)
            ref = (tc, a.states, a.deflections)
        self._ref[r] = ref
        tr, Xr, Dr = ref
        if self.reference == "flown" and tr is not tc:
            self._offset[r] = self._offset_table(Xr, Dr)
        Dw = np.stack([np.interp(self.knot_times, tr, Dr[:, i]) for i in range(2)], 1)
        Xw = np.empty((self.K + 1, self.n))
        Xw[0] = x0
        for k, F in enumerate(self._F_of_block):
            j = np.flatnonzero(np.abs(tr - self.knot_times[k + 1]) < 1e-9)
            Xw[k + 1] = Xr[j[0]] if len(j) else np.array(F(Xw[k], Dw[k], Dw[k + 1])).ravel()
        z0 = self._z0(Xw, Dw, x0, d0)
        p = self._params(r, x0, d0)
        lbg, ubg = (np.array(b).ravel() for b in self._bounds(p))
        if not self.polish:
            return z0, np.zeros(len(lbg))
        z, lam, _ = self._ipopt(self._nlp("cold"), z0, p, lbg, ubg)
        return (z, lam) if np.all(np.isfinite(z)) else (z0, np.zeros(len(lbg)))

    def _flown(self, x0, d0, a, h):
        """A ceiling plan flown by the plant (:func:`plan_flight`), open loop and with the tracking
        feedback from its states, and which of the two to track: of the flights within
        :data:`BOX_NEAR` of the recovery box from the deadline on, the one that stays farther
        inside the constraint set (else the one nearest the box). Returns ((t, X, D), the largest
        fraction of a limit it reaches, the largest fraction of the box from the deadline on), or
        (None, inf, inf) if both leave the tables."""
        best, key = (None, math.inf, math.inf), None
        for states in (None, a.states):
            f = plan_flight(self.dyn, self.dt, x0, d0, a.deflections, h, states)
            if f is None:
                continue
            env = float((np.abs(f[1][:, :4]) / self._xlim).max())
            late = f[0] >= self.box_s - 1e-9
            box = float((np.abs(f[1][late, :3]) / self._rec).max()) if late.any() else 0.0
            k = (0, env) if box <= BOX_NEAR else (1, box)
            if key is None or k < key:
                best, key = (f, env, box), k
        return best

    def _with_margin(self, c, x0, d0, a):
        """The ceiling's problem solved once more with the margins ``plan_margin`` (fractions of the
        envelope and of the box kept in hand at its knots), IPOPT from the plan ``a`` alone: the
        :class:`Answer` if IPOPT reached a feasible point of the transcription (whether or not the
        ceiling's re-flight certifies it: the caller compares the flights), else None. The
        ceiling's own margin (1 % of the envelope) sits on its knots; between them the flight of
        its plan reaches the limits (module docstring)."""
        from highalpha_env.analysis.recoverable_nonlinear import FEASIBLE_SLACK
        if not all(hasattr(c, k) for k in ("margin", "guesses")):
            return None
        m = tuple(float(v) for v in self.plan_margin)
        if all(mi <= ci + 1e-12 for mi, ci in zip(m, c.margin)):
            return None
        keep = (c.margin, c.guesses)
        try:
            c.margin, c.guesses = m, ()
            b = c.solve(x0, d0, warm=(a.states, a.deflections))
        finally:
            c.margin, c.guesses = keep
        ok = b.states is not None and b.violation is not None and b.violation <= FEASIBLE_SLACK
        if not ok:
            self.stats["plan_margin"].append(b.status)
        return b if ok else None

    def _slack_of(self, z):
        """The largest slack of a plan z: the state limits' (units of the limits) and, with the box,
        the box's (units of the box)."""
        return float(np.max(z[self._nX + self._nD:], initial=0.0))

    # ------------------------------------------------------------------ state
    def _get_state(self):
        last = self._last if self._last is not None else np.full((self._rows, self._ny), np.nan)
        return np.hstack([self._xhat, self._plan0, self._plan1, self._phase[:, None], last,
                          self.last_slack[:, None], self._clock[:, None]])

    def _set_state(self, s, N):
        n = self.n
        width = n + 5 + self._ny + 2
        if s.shape != (N, width):
            raise ValueError(f"state must have shape ({N}, {width}) (x̂, ramp start, ramp end, step, last "
                             f"measurement, slack, clock), got {s.shape}")
        self._xhat = s[:, :n].copy()
        self._plan0, self._plan1 = s[:, n:n + 2].copy(), s[:, n + 2:n + 4].copy()
        self._phase = np.rint(s[:, n + 4]).astype(int) % self.hold
        last = s[:, n + 5:n + 5 + self._ny]
        if np.all(np.isfinite(last)):
            self._last = last.copy()
        self.last_slack = s[:, -2].copy()
        self._clock = s[:, -1].copy()


def plan_flight(dyn, dt, x0, d0, deflections, h, states=None):
    """A ceiling plan flown as :meth:`NonlinearCeiling.reflown` certifies it: the production
    Stepper at ``dt`` along the plan's deflection ramps (``deflections`` (K + 1, 2) rad on knots
    ``h`` s apart), open loop, or with ``states`` (K + 1, n) the tracking feedback δ = D(t) +
    K (x_plan(t_k) − x) (``lqr-bryson``'s full-state gain, corrected at each knot, δ held within
    its limit and rate) with which the ceiling certified a plan the open loop does not keep.

    Returns (t, X, D): times (M,) s, states (M, n) and applied deflections (M, 2) rad at every
    step, the flight the plant flies from ``x0`` with ``d0`` applied (the same integrator, so a
    noise-free plant starting there follows it exactly); None if the flight leaves the tables.
    """
    flight = fly_plan(dyn, dt, x0, deflections, h, states, d0=d0)
    if flight is None:
        return None
    return (np.arange(len(flight[0])) * dt, *flight)


#: The options of the registry's ``nmpc-ceiling``: the nonlinear ceiling's plan as the first
#: decision, then real-time iterations tracking it (module docstring, "From the ceiling's plan").
CEILING_OPTIONS = {"terminal": "box", "first": "ceiling", "horizon_s": 3.0, "coarse_s": 0.2, "resolve_slack": 0.05,
                   "limit_margin": 0.01}


def ceiling_nmpc(core, **options) -> NMPCPolicy:
    """:class:`NMPCPolicy` with :data:`CEILING_OPTIONS` (``options`` override them): the registry's
    ``nmpc-ceiling``."""
    return NMPCPolicy(core, **{**CEILING_OPTIONS, **options})
