"""The Gymnasium environment ``HighAlphaLatDir-v0`` and its batched fast path.

:class:`BatchedLatDir` steps N aircraft as one ``(N, n)`` array: the actuators of
:mod:`~highalpha_env.actuators` (amplitude ±20°, rate ±50°/s), one control period of
:class:`~highalpha_env.dynamics.Stepper` (exact for the linear models, RK4 for the nonlinear
one), the reward, the departure limits and the recovery criterion. :class:`HighAlphaLatDirEnv`
is that same code with N = 1 behind the Gymnasium API, the vector envs
(:mod:`~highalpha_env.vector_env`, ``agents.sb3_vecenv``) the same code with N rows and
per-row episodes; region maps and evaluations run :class:`BatchedLatDir` directly, so every
controller is judged by the same :data:`DEPARTURE` limits and :data:`RECOVERY` criterion.

Units: states and observations in SI and radians (rad, rad/s; lag states dimensionless),
in the order of :attr:`LateralDynamics.state_names`; at the edges people read (the info
dict's ``*_deg`` entries, the constants below) degrees and deg/s, and the name says so.

The task it poses (departure limits, recovery criterion, reward, start distribution) is
:mod:`highalpha_env.task`; the noise, delay and turbulence parts it composes are
:mod:`highalpha_env.components`. Both are re-exported here, so ``from highalpha_env.env import
DEPARTURE`` keeps working.

This file is over 500 lines for a reason: :class:`BatchedLatDir` is one class, the batched
kernel, whose step is fused into few NumPy calls over one stacked array (:meth:`BatchedLatDir._advance`);
the Gymnasium env at the end is its N = 1 face.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import gymnasium as gym
import numpy as np

from .actuators import INPUT_NAMES, Actuators
from .aero import AeroModel, make_aero
from .aircraft import Aircraft
from .components import DELAY_PLACES, gust_input_matrix  # noqa: F401  (re-exported: env is the one import)
from .components import GustStepper as _GustStepper
from .components import delays as _delays
from .components import noise_std as _noise_std
from .delay import DelayLine
from .dynamics import RIGID_STATES, LateralDynamics
from .param_scale import check_factors, scaled_aero
from .task import (DEFAULT_DT, DEPARTURE, DEPARTURE_RAD, DT_MAX, EPISODE_S, MAX_EPISODE_STEPS,  # noqa: F401
                   RECOVERY, RECOVERY_RAD, REWARD, START, departed, in_recovery_box, sample_initial_states,
                   starts_from_uniforms)  # (re-exported: highalpha_env.env is the one import of the task)
from .turbulence import DrydenLateral, dryden_parameters


#: Commanded inputs per ``inputs`` option; the action has one entry per commanded input.
INPUTS = {"tv,aileron": ("delta_t", "delta_a"), "aileron": ("delta_a",), "aileron,rudder": ("delta_a", "delta_r")}
OBSERVE = ("measured", "full")
#: Observation bound of a lag state (a moment coefficient): at least twice the largest static
#: value of C_l,d or C_n,d that the vortex flow reaches before departure (|β| ≤ 25°, any α0 of
#: the tables, linear or with the nonlinear model's cubic term; ≈ 0.2 for delta65 at 40°), which
#: the lag only approaches; tests/test_env.py checks the margin on the aircraft's tables.
LAG_BOUND = 1.0
#: Draws made at a time by a row with its own generator (BatchedLatDir.row_rngs): observations
#: of sensor noise (4 normals each) and start states (5 uniforms each)
NOISE_BLOCK, START_BLOCK = 64, 16

#: BatchedLatDir attributes the env exposes as its own (``env.unwrapped.<name>``).
_SHARED = ("dyn", "actuators", "dt", "alpha_deg", "state_names", "observation_names", "input_names",
           "input_indices", "command_scales_rad", "action_to_command_rad", "command_to_action")
_OPTIONS = ("aircraft", "model", "alpha0", "k", "dt", "inputs", "noise", "observe", "aero", "rate_limits", "envelope",
            "delay_s", "turbulence", "param_scale")
#: Standard normals of the gust filter (3 per period) drawn at a time by a row with its own generator
GUST_BLOCK = 64
_DEP, _REC = DEPARTURE_RAD, RECOVERY_RAD


def _aircraft(aircraft):
    """The ``aircraft`` option: None (delta65), a packaged name (``"f16"``) or an :class:`Aircraft`."""
    return aircraft if aircraft is None or isinstance(aircraft, Aircraft) else Aircraft.load(aircraft)
_REC4 = np.append(_REC, np.inf)  # bank is not part of the recovery box
# both tests of one step in one comparison: |(β, p, r, φ)| > _LIMITS gives (N, 2, 4) booleans,
# i.e. (N, 2) words: (departed, outside the recovery box)
_LIMITS = np.stack((_DEP, _REC4))
# From this many rows on, the step runs the same tests column by column (see _advance): the
# word trick above iterates NumPy's inner loop over 4 bytes per row, ~10× slower than a
# pass over one contiguous column once N is large. 16: where the two cost the same here.
_WIDE = 16
_REC_COL = _REC[:, None]
_PENALTY = np.array(REWARD["departure_penalty"])
#: ``envelope=False``: a numerical guard (rad, rad/s) on every rigid-body state, two orders of
#: magnitude beyond any controllable region of the aircraft (|β| < 100 rad even for the
#: derivative model at α0 = 40°), there only so that diverging rows stop before they overflow.
RUNAWAY = 1e4


def _check_choice(name, value, allowed):
    if value not in allowed:
        raise ValueError(f"{name} = {value!r} is not allowed; allowed: {', '.join(map(repr, allowed))}")
    return value


def render_frame(beta: float, phi: float) -> np.ndarray:
    """An RGB frame (120 × 240 × 3, uint8): rear view with bank φ, top view with sideslip β.

    Left: the wing seen from behind, rolled by φ (right wing down for φ > 0), with its fin.
    Right: the wing seen from above, nose up the page, and the airspeed direction swung by
    β (to the right for β > 0: the wind comes from the right). Angles (rad) are drawn true.
    """
    img = np.full((120, 240, 3), 255, dtype=np.uint8)
    c, s = math.cos(phi), math.sin(phi)
    segs = [((60, 60), (60 + 50 * c, 60 + 50 * s), (0, 0, 0)), ((60, 60), (60 - 50 * c, 60 - 50 * s), (0, 0, 0)),
            ((60, 60), (60 + 20 * s, 60 - 20 * c), (0, 0, 0)),  # fin, up in body axes
            ((180, 15), (135, 95), (0, 0, 0)), ((180, 15), (225, 95), (0, 0, 0)),
            ((135, 95), (225, 95), (0, 0, 0)),  # delta planform, apex up
            ((180, 60), (180 + 45 * math.sin(beta), 60 - 45 * math.cos(beta)), (200, 30, 30))]
    for (x0, y0), (x1, y1), color in segs:
        u = np.linspace(0.0, 1.0, 120)[:, None]
        px = np.rint((1 - u) * (x0, y0) + u * (x1, y1)).astype(int)
        for dx, dy in ((0, 0), (1, 0), (0, 1)):
            img[px[:, 1] + dy, px[:, 0] + dx] = color  # every segment lies inside the frame
    return img


class BatchedLatDir:
    """N aircraft stepped as one array: the code behind :class:`HighAlphaLatDirEnv`.

    Parameters
    ----------
    model : {"unsteady", "derivative", "nonlinear"}, optional
        Aerodynamic model (default ``"unsteady"``); exclusive with ``aero``.
    alpha0 : float
        Trim angle of attack, deg, inside the aircraft's tables (20–40 for delta65).
    k : float, optional
        Reduced frequency of the derivative model (default 0.046).
    dt : float
        Control period, s, 0 < dt ≤ 0.1 (the nonlinear model needs dt small enough that one
        step cannot carry β from the departure limit out of its tables; module docstring).
    inputs : {"tv,aileron", "aileron", "aileron,rudder"}, optional
        Commanded inputs. With ``"aileron"`` the action has one entry (δ_a) and the thrust
        vector is commanded to 0. Default: the aircraft's effectors, ``"tv,aileron"`` for delta65,
        ``"aileron,rudder"`` for an aircraft with a rudder (f16; the action is (δ_a, δ_r)).
    aircraft : str or Aircraft, optional
        A packaged aircraft name (``"delta65"``, ``"f16"``) or an :class:`Aircraft`; default delta65.
    noise : float or sequence of 4 floats
        Standard deviation of white Gaussian noise on the measured β, p, r, φ, in deg and
        deg/s (default 0). The actuator positions and the lag states are exact.
    observe : {"measured", "full"}
        ``"measured"``: (β, p, r, φ, δ_t, δ_a) applied; ``"full"`` inserts the lag states
        after φ (privileged: C_l,d and C_n,d cannot be measured in flight).
    aero : AeroModel, optional
        An aerodynamic model instance (e.g. fitted by :mod:`highalpha_env.sysid`); exclusive
        with ``model`` and ``k``. Its lag states may be any number.
    rate_limits : bool
        ``False`` removes the 50°/s rate limit (amplitude limit only), for the paper's Fig. 10b.
    duration_s : float
        Rows are ``truncated`` once this much time has passed (default 30 s; inf: never).
    envelope : bool
        ``True`` (default): rows depart at the :data:`DEPARTURE` limits. ``False``: only the
        model's validity ends a row (the paper's convergence criterion of the attraction
        regions): |β| beyond the departure limit for a model with finite tables (the nonlinear
        one; the same table margin as with the envelope), and :data:`RUNAWAY` on every
        rigid-body state otherwise.
    delay_s : float or mapping, optional
        A pure time delay, s, a whole number of control periods (otherwise ``ValueError``:
        :mod:`~highalpha_env.delay` does not round). A number delays the commands
        (actuation: the actuators receive the command of ``delay_s`` ago, zero before the
        first; ``commands_deg`` reports what arrives); ``{"sensing": s1, "actuation": s2}``
        (either key may be left out) also or instead delays the whole observation (sensing:
        every entry is ``s1`` old; before that much time has passed the sensors show the
        first observation). Default 0.
    turbulence : {"none", "light", "moderate", "severe"} or float, optional
        Lateral Dryden turbulence of MIL-F-8785C (:mod:`~highalpha_env.turbulence`) at the
        aircraft's flight altitude and trim airspeed, or σ in m/s: the side gust β_g and the
        rolling gust p_g, each row its own realisation (stationary from the start; drawn from
        :attr:`row_rngs` when set, else from :attr:`rng`). They enter the aerodynamics as the
        air-relative β − β_g and p − p_g (:func:`gust_input_matrix`); the sideslip sensor (a
        vane) measures β − β_g, the gyros the inertial p, r; reward and recovery judge the
        inertial state. A row also departs when its air-relative sideslip exceeds the β
        departure limit at the start of a period (the nonlinear model's table margin is on
        the sideslip the aerodynamics see). Default ``"none"``.
    param_scale : mapping of str to float, optional
        Aerodynamic parameters scaled by name (:func:`~highalpha_env.param_scale.scaled_aero`:
        e.g. ``{"Cl_beta_d": 1.3, "tau": 0.7, "Cl_da": 0.7}``), model error on the plant
        flown. Default none.

    Attributes
    ----------
    dyn : LateralDynamics
    actuators : Actuators
    dt : float
        Control period, s.
    state_names, observation_names, input_names : tuple of str
        Names of the states, the observation entries and the commanded inputs (action entries).
    input_indices : tuple of int
        Positions of the commanded inputs in (δ_t, δ_a).
    command_scales_rad : (act_dim,) array
        The deflection limit of each commanded input (action order), rad: command = action ·
        command_scales_rad on each commanded input, 0 on the others (delta65: 20° on both; the
        F-16: aileron 21.5°, rudder 30°).
    command_scale_rad : float
        The same when every commanded input shares one limit (delta65's 20°); raises otherwise.
    x : (N, n) array
        Current true states after :meth:`reset` (a view; each step makes a new array).
    delta : (N, 2) array
        Current applied deflections (δ_t, δ_a), rad (likewise).
    done : (N,) bool array
        Rows that have departed (frozen: no longer integrated).
    t : float
        Time since :meth:`reset`, s.
    rng : numpy.random.Generator
        Sensor noise generator of the batch (set by ``reset(seed=...)``), unless
        :attr:`row_rngs` gives each row its own.
    row_rngs : list of numpy.random.Generator or None
        Per-row sensor noise generators (see the property).
    episode_steps : (N,) int array
        Control periods since each row's episode began (:meth:`reset`, :meth:`reset_rows`,
        ``step(restart=...)``); truncation and ``recovery_time_s`` count on it.
    delay_s : dict
        ``{"sensing": s, "actuation": s}``, the delays in force (0: none).
    param_scale : dict
        The validated factors of ``param_scale`` (``tau`` expanded; empty: none).
    gust : (N, 2) array or None
        The current gusts (β_g, p_g), rad and rad/s, with ``turbulence``; None without.
    """

    def __init__(self, *, model: str | None = None, alpha0: float = 40.0, k: float | None = None,
                 dt: float = DEFAULT_DT, inputs: str | None = None, noise=0.0,
                 observe: str = "measured", aero: AeroModel | None = None, rate_limits: bool = True,
                 duration_s: float = EPISODE_S, envelope: bool = True, delay_s=0.0, turbulence="none",
                 param_scale: Mapping | None = None, aircraft=None, **unknown):
        if unknown:
            raise TypeError(f"unknown option(s) {', '.join(sorted(unknown))}; allowed: {', '.join(_OPTIONS)}")
        if aero is not None:
            if model is not None or k is not None:
                raise ValueError("pass either aero=<AeroModel> or model=/k=, not both")
            if not isinstance(aero, AeroModel):
                raise TypeError(f"aero must be an AeroModel instance, got {type(aero).__name__}")
        else:
            aero = "unsteady" if model is None else model
            if not isinstance(aero, str):
                raise TypeError(f"model must be a model name, got {type(model).__name__}; "
                                "pass AeroModel instances as aero=")
        try:
            dt = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f"dt = {dt!r} must be a number of seconds") from None
        if not 0.0 < dt <= DT_MAX:
            raise ValueError(f"dt = {dt!r} s is outside 0 < dt <= {DT_MAX} s")
        if not isinstance(rate_limits, (bool, np.bool_)):
            raise TypeError(f"rate_limits must be True or False, got {rate_limits!r}")
        if not duration_s > 0:
            raise ValueError(f"duration_s = {duration_s!r} must be > 0 s")
        self.observe = _check_choice("observe", observe, OBSERVE)
        self.param_scale = {} if param_scale is None else check_factors(param_scale)
        if self.param_scale:  # the plant's parameters scaled; a derivative model is rebuilt on its scaled base
            aero = scaled_aero(make_aero(_aircraft(aircraft), aero, k) if isinstance(aero, str) else aero, self.param_scale)
            k = None
        if aircraft is not None and not isinstance(aero, str):
            raise ValueError("pass either aero=<AeroModel> (it holds its aircraft) or aircraft=, not both")
        self.dyn = dyn = LateralDynamics(aircraft=_aircraft(aircraft), aero=aero, alpha_deg=alpha0, k=k)
        # default inputs: the aircraft's two effectors (thrust vector or rudder, and aileron)
        self.inputs = _check_choice("inputs", inputs or ("tv,aileron" if "delta_t" in dyn.input_names else "aileron,rudder"),
                                    tuple(INPUTS))
        self.alpha_deg, self.dt, self.duration_s = dyn.alpha_deg, dt, float(duration_s)
        self.state_names, self.n = dyn.state_names, dyn.n
        self.stepper = dyn.stepper(dt)
        self.actuators = Actuators.from_aircraft(dyn.aircraft, rate_limits=bool(rate_limits))
        self._check_dt_for_tables()

        self.input_names = INPUTS[self.inputs]
        if not set(self.input_names) <= set(dyn.input_names):
            raise ValueError(f"inputs = {self.inputs!r} needs {self.input_names}; {dyn.aircraft.name} has "
                             f"{dyn.input_names}: allowed {[k for k, v in INPUTS.items() if set(v) <= set(dyn.input_names)]}")
        self.input_indices = tuple(dyn.input_names.index(s) for s in self.input_names)
        self.act_dim = len(self.input_names)
        # action 1 commands each input's deflection limit
        self.command_scales_rad = np.array([math.radians(dyn.aircraft.deflection_limits_deg[i])
                                            for i in self.input_indices])
        self._a2c = np.zeros((self.act_dim, 2))  # command (rad) = action @ _a2c
        self._a2c[range(self.act_dim), self.input_indices] = self.command_scales_rad
        self.observation_names = (self.state_names if observe == "full" else RIGID_STATES) + dyn.input_names
        self.noise_std = _noise_std(noise)
        self._noisy = bool(np.any(self.noise_std > 0))
        lag_high = np.full(self.n - 4 if observe == "full" else 0, LAG_BOUND)
        self.obs_high = np.concatenate((2.0 * _DEP, lag_high, self.actuators.max_rad))
        # reward = rd² @ _neg_cost for rd = (β, p, r, φ, δ_t, δ_a): −(dt/30 s) · c
        self._neg_cost = -(dt / EPISODE_S) * np.concatenate(
            (_DEP ** -2.0, REWARD["control"] / self.actuators.max_rad ** 2))
        self._hold = math.ceil(RECOVERY["hold_s"] / dt - 1e-9)  # samples the box must hold
        self._k_max = self.duration_s / dt - 1e-9
        self.rng = np.random.default_rng()
        # per-row generators and what each has drawn ahead (see row_rngs)
        self._row_rngs = self._noise_buf = self._noise_pos = self._start_buf = self._start_pos = None
        # step-code constants (see _advance)
        mm = self.actuators.rate_rad_s * dt  # rate limit per period, rad
        # one number when both inputs share it (delta65): no broadcast in the rate limiter
        self._max_move = float(mm[0]) if mm[0] == mm[1] else mm
        if not np.all(self.command_scales_rad <= self.actuators.max_rad[list(self.input_indices)]):
            raise ValueError("the command scale exceeds the actuators' deflection limit")  # |action| <= 1 stays inside
        self._scale = self.command_scales_rad.copy() if self.input_indices == (0, 1) else None  # action in slot order
        self._rd_cols = np.array([0, 1, 2, 3, self.n, self.n + 1])  # (β, p, r, φ, δ_t, δ_a) in _z
        self._z = None  # (N, n + 6): [x | δ | scratch for the next δ | command] (see _advance)
        valid = np.where(np.arange(4) == 0, _DEP[0] if math.isfinite(dyn.aero.beta_max()) else RUNAWAY, RUNAWAY)
        self.envelope = bool(envelope)
        self._limits = _LIMITS if envelope else np.stack((valid, _REC4))  # (departure, recovery box)
        self._dep_col = self._limits[0][:, None]  # the same departure limits for the column-wise tests
        self._lim_rows = None  # _dep_col and the recovery box over the rows of a batch (see _advance)
        # actions to commands with one product when every input has the same scale (see _advance)
        same = self._scale is not None and bool(np.all(self._scale == self._scale[0]))
        self._scale0 = np.array(float(self._scale[0])) if same else None
        # options that add work to a step; each is None when off, so the step pays one test for it
        self.delay_s = _delays(delay_s)
        self._act_line = DelayLine(self.delay_s["actuation"], dt) if self.delay_s["actuation"] != 0 else None
        self._sense_line = DelayLine(self.delay_s["sensing"], dt) if self.delay_s["sensing"] != 0 else None
        params = dryden_parameters(turbulence, dyn.aircraft.altitude_m)
        self.turbulence = turbulence
        self._gust_filter = self._gust_x = self._gust_buf = self._gust_pos = None
        self.gust = None
        if params.sigma_v > 0 or params.sigma_w > 0:
            self._gust_filter = DrydenLateral(params, dyn.fc.V, dyn.aircraft.span_m, dt)
            self.stepper = _GustStepper(self.stepper, dyn, dt)

    @property
    def command_scale_rad(self) -> float:
        """The deflection limit shared by every commanded input, rad (delta65: 20°); raises when
        they differ (the F-16's aileron and rudder): use :attr:`command_scales_rad` then."""
        s = self.command_scales_rad
        if np.any(s != s[0]):
            raise ValueError(f"the commanded inputs {self.input_names} have different deflection limits "
                             f"{np.degrees(s).round(6).tolist()} deg: use command_scales_rad (one per input)")
        return float(s[0])

    def _delta0_message(self) -> str:
        lim = ", ".join(f"|{n}| <= {math.degrees(m):g}" for n, m in zip(self.dyn.input_names, self.actuators.max_rad))
        return f"delta0 must be finite and within the deflection limits ({lim} deg)"

    def _check_dt_for_tables(self):
        """Raise if one step from the departure limits could carry β outside the model's tables."""
        beta_max = self.dyn.aero.beta_max()
        if not math.isfinite(beta_max):
            return
        A, B = self.dyn.A, self.dyn.B
        rate = (np.abs(A[0, :4]) @ _DEP + np.abs(A[0, 4:]).sum() * LAG_BOUND
                + np.abs(B[0]) @ self.actuators.max_rad)  # largest |dβ/dt| inside the limits, rad/s
        reach = _DEP[0] + 1.5 * rate * self.dt
        if reach > beta_max:
            dt_ok = (beta_max - _DEP[0]) / (1.5 * rate)
            raise ValueError(
                f"dt = {self.dt} s is too long for the {self.dyn.aero.name} model: from the departure "
                f"limits one step can move beta to {math.degrees(reach):.1f} deg, outside its tables "
                f"(|beta| <= {math.degrees(beta_max):g} deg); use dt <= {math.floor(dt_ok * 1e4) / 1e4} s")

    # ------------------------------------------------------------------ action mapping
    def action_to_command_rad(self, action) -> np.ndarray:
        """Commanded deflections (δ_t, δ_a) in rad for an action in [-1, 1]^act_dim.

        command = action · that input's deflection limit (:attr:`command_scales_rad`; 20° on
        delta65) on each commanded input, 0 on the others (``inputs="aileron"``: δ_t command 0).

        Parameters
        ----------
        action : (..., act_dim) array

        Returns
        -------
        (..., 2) array, rad
        """
        a = np.asarray(action, dtype=float)
        if a.shape[-1:] != (self.act_dim,):
            raise ValueError(f"action must have shape (..., {self.act_dim}) {self.input_names}, got {a.shape}")
        if not np.abs(a).max(initial=0.0) <= 1.0:
            self._bad_action(a)
        return a @ self._a2c

    def command_to_action(self, command_rad, saturate: bool = False) -> np.ndarray:
        """The action that commands ``command_rad`` (the inverse of :meth:`action_to_command_rad`).

        Parameters
        ----------
        command_rad : (..., 2) array
            Commanded (δ_t, δ_a), rad. With ``inputs="aileron"`` the δ_t entry must be 0.
        saturate : bool
            ``True`` limits commands beyond an input's deflection limit to it (the command
            saturation of a saturated control law, identical to what the actuator would do);
            ``False`` raises.

        Returns
        -------
        (..., act_dim) array in [-1, 1]
        """
        u = np.asarray(command_rad, dtype=float)
        if u.shape[-1:] != (2,):
            raise ValueError(f"command must have shape (..., 2) {INPUT_NAMES}, got {u.shape}")
        unused = [i for i in range(2) if i not in self.input_indices]
        if np.any(u[..., unused] != 0):
            raise ValueError(f"this env commands {self.input_names} only; the {INPUT_NAMES[unused[0]]} "
                             f"command must be 0, got {np.degrees(u[..., unused]).ravel().tolist()} deg")
        a = u[..., list(self.input_indices)] / self.command_scales_rad
        if saturate:
            return np.clip(a, -1.0, 1.0)
        if not np.abs(a).max(initial=0.0) <= 1.0:
            lim = ", ".join(f"{n} ±{math.degrees(m):g}°" for n, m in zip(self.input_names, self.command_scales_rad))
            raise ValueError(f"command {np.degrees(u).tolist()} deg exceeds the deflection limits ({lim}) "
                             "(pass saturate=True for a saturated control law)")
        return a

    def _bad_action(self, a):
        bad = np.argwhere(~(np.abs(a) <= 1.0))[0]
        raise ValueError(f"action {a.tolist()} holds {a[tuple(bad)]} at index {tuple(int(i) for i in bad)}; "
                         f"actions must be finite and in [-1, 1] (command / deflection limit) for {self.input_names}")

    # ------------------------------------------------------------------ states
    def state_vector(self, x0) -> np.ndarray:
        """A state (n,) in SI/rad from a mapping ``{name: value}`` (missing names 0) or a sequence."""
        if isinstance(x0, Mapping):
            unknown = set(x0) - set(self.state_names)
            if unknown:
                raise ValueError(f"x0 has unknown state(s) {sorted(unknown)}; states of this model: "
                                 f"{self.state_names} (SI units, rad)")
            v = np.zeros(self.n)
            for name, val in x0.items():
                v[self.state_names.index(name)] = val
        else:
            v = np.array(x0, dtype=float)
            if v.shape != (self.n,):
                raise ValueError(f"x0 must have shape ({self.n},) {self.state_names}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError(f"x0 = {v.tolist()} holds a non-finite value")
        return v

    def reset(self, x0: np.ndarray, delta0: np.ndarray | None = None, seed: int | None = None) -> np.ndarray:
        """Start N rows at exactly ``x0``.

        Parameters
        ----------
        x0 : (N, n) array
            Initial states, SI units and rad. Rows already beyond the :data:`DEPARTURE`
            limits start as departed (``done``, frozen, never successful).
        delta0 : (N, 2) array, optional
            Initial applied deflections, rad, within the deflection limits (default 0).
        seed : int, optional
            Seeds the sensor noise generator.

        Returns
        -------
        (N, obs_dim) array
            Observations.
        """
        x = np.array(x0, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.n:
            raise ValueError(f"x0 must have shape (N, {self.n}) {self.state_names}, got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"x0 holds a non-finite value in row {int(np.argwhere(~np.isfinite(x))[0, 0])}")
        d = np.zeros((len(x), 2)) if delta0 is None else np.array(delta0, dtype=float)
        if d.shape != (len(x), 2):
            raise ValueError(f"delta0 must have shape ({len(x)}, 2) {INPUT_NAMES}, got {d.shape}")
        if not np.all(np.abs(d) <= self.actuators.max_rad):
            raise ValueError(self._delta0_message())
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        n = self.n
        self._z = z = np.zeros((len(x), n + 6), order="F")  # column-major: see Stepper._advance
        z[:, :n], z[:, n:n + 2] = x, d
        self.k = 0
        self.done = np.any(np.abs(x[:, :4]) > self._limits[0], axis=1)
        self._any_done = bool(self.done.any())
        # per-row episode clocks, in control periods of the global clock k: _k0 is the step at
        # which each row's episode began (0 here; reset_rows and step(restart=...) move it),
        # _entry_k the step of the first sample of the current stay in the recovery box (inf
        # outside). Both are integers held as floats, so (k - _k0) dt is exact to one rounding.
        self._k0 = np.zeros(len(x))
        self._k0_min = 0.0
        self._entry_k = np.where(in_recovery_box(x), 0.0, np.inf)
        if self._gust_filter is not None:
            self._gust_x = np.zeros((len(x), DrydenLateral.n_filter))
            self._gust_start(np.arange(len(x)))
        obs = self._observe(z, z.take(self._rd_cols, axis=1))
        if self._act_line is not None:
            self._act_line.reset(np.zeros((len(x), 2)))  # trim commands before the first
        if self._sense_line is not None:
            self._sense_line.reset(obs)
        return obs

    def reset_rows(self, rows, x0: np.ndarray, delta0: np.ndarray | None = None) -> np.ndarray:
        """Start new episodes on some rows, now, leaving the others as they are.

        The same-step autoreset of Stable-Baselines3's ``VecEnv`` and gymnasium's
        ``reset(options={"reset_mask": ...})``: the selected rows are set to ``x0`` and their
        episode clocks restart at 0 (their ``episode_steps``, truncation and recovery timer
        count from now); the global clock :attr:`t` goes on. The current state arrays are
        written in place: the views :attr:`x` and :attr:`delta` taken since the last step
        show the restarted rows (arrays returned by :meth:`step` are not affected).

        Parameters
        ----------
        rows : (N,) bool array
            The rows to restart.
        x0 : (M, n) array
            Their initial states, SI units and rad, M = ``rows.sum()``, inside the
            :data:`DEPARTURE` limits.
        delta0 : (M, 2) array, optional
            Their initial applied deflections, rad, within the deflection limits (default 0).

        Returns
        -------
        (M, obs_dim) array
            Observations of the restarted rows (sensor noise from :attr:`row_rngs` when set).
        """
        rows = self._row_mask(rows)
        x, d = self._check_restart(rows, x0, delta0)
        return self._reset_rows(rows, x, d)

    def _reset_rows(self, rows, x, d):
        """:meth:`reset_rows` with checked arguments (``d``: (M, 2) array)."""
        n = self.n
        z = self._z  # in place (no copy of the batch): the views x and delta show the new rows
        z[rows, :n], z[rows, n:n + 2] = x, d
        self.done = self.done & ~rows
        self._any_done = bool(self.done.any())
        self._k0, self._entry_k = self._k0.copy(), self._entry_k.copy()
        self._k0[rows] = self.k
        self._k0_min = float(self._k0.min(initial=np.inf))
        self._entry_k[rows] = np.where(in_recovery_box(x), float(self.k), np.inf)
        if self._gust_filter is not None:
            self._gust_start(np.flatnonzero(rows))
        zr = z[rows]
        obs = self._observe(zr, zr.take(self._rd_cols, axis=1), rows)
        self._restart_lines(rows, obs)
        return obs

    def keep_rows(self, rows) -> None:
        """Drop every row but ``rows`` from the batch, now (compaction of a batch whose other
        rows are decided: :func:`highalpha_env.rollout.fly_decided`).

        Every per-row quantity keeps its value for the kept rows (state, deflections, the
        departed flags, the episode and recovery clocks, gusts, per-row generators and what
        they have drawn ahead), so each kept row goes on exactly as it would have in the full
        batch: the step code is row by row. The global clock :attr:`t` goes on.

        Parameters
        ----------
        rows : (N,) bool array
            The rows to keep, in their order.

        Raises
        ------
        ValueError
            With a pure delay (``delay_s``): its lines hold the batch's recent past and are
            not compacted.
        """
        keep = self._row_mask(rows)
        if self._act_line is not None or self._sense_line is not None:
            raise ValueError("keep_rows: a core with delay_s holds each row's past in its delay lines; "
                             "compaction is not supported there")
        idx = np.flatnonzero(keep)
        self._z = np.asfortranarray(self._z[idx])  # column-major, as reset makes it (see _advance)
        self.done = self.done[idx]
        self._any_done = bool(self.done.any())
        self._k0, self._entry_k = self._k0[idx], self._entry_k[idx]
        self._k0_min = float(self._k0.min(initial=np.inf))
        if self._gust_filter is not None:
            self._gust_x, self.gust = self._gust_x[idx], self.gust[idx]
        if self._row_rngs is not None:
            self._row_rngs = [self._row_rngs[i] for i in idx]
            for name in ("_noise_buf", "_noise_pos", "_start_buf", "_start_pos", "_gust_buf", "_gust_pos"):
                v = getattr(self, name)
                if v is not None:
                    setattr(self, name, v[idx])

    def limit_states(self, limits_rad) -> None:
        """Tighten the departure limits to a state-constraint set: (4,) absolute limits on
        (β, p, r, φ), rad and rad/s (inf = keep the current limit). A row past them departs, as
        past the envelope; region maps use it to end a flight that leaves the constraint set
        (:mod:`highalpha_env.analysis.constraint_sets`). Call before :meth:`reset`."""
        lim = np.asarray(limits_rad, float)
        if lim.shape != (4,) or not np.all(lim > 0):  # (NaN fails too)
            raise ValueError(f"limits_rad = {lim.tolist()}: need 4 limits > 0 on (beta, p, r, phi), rad, rad/s")
        self._limits = np.stack((np.minimum(self._limits[0], lim), self._limits[1]))
        self._dep_col = self._limits[0][:, None]
        self._lim_rows = None

    @property
    def box_entry_step(self) -> np.ndarray:
        """(N,) float: the step of the global clock (``t / dt``) at which each row's current stay in
        the :data:`RECOVERY` box began; inf outside the box. ``is_success`` holds once the stay
        has lasted ``hold_s``."""
        return self._entry_k.copy()

    def _restart_lines(self, rows, obs):
        """Delay lines of restarted rows (mask or indices) start afresh: zero commands, sensors at ``obs``."""
        if self._act_line is not None:
            self._act_line.reset_rows(rows, 0.0)
        if self._sense_line is not None:
            self._sense_line.reset_rows(rows, obs)

    # ------------------------------------------------------------------ turbulence
    def _gust_normals(self, idx):
        """(M, 3) standard normals for the gust filters of the rows ``idx``: from :attr:`rng`, or
        each row's own generator, ``GUST_BLOCK`` periods at a time (as the sensor noise)."""
        if self._row_rngs is None:
            return self.rng.standard_normal((len(idx), DrydenLateral.n_filter))
        gens, N = self._row_rngs, len(self._z)
        if len(gens) != N:
            raise ValueError(f"row_rngs holds {len(gens)} generators for {N} rows")
        if self._gust_buf is None:
            self._gust_buf = np.empty((N, GUST_BLOCK, DrydenLateral.n_filter))
        pos = self._gust_pos
        for i in idx[pos[idx] >= GUST_BLOCK]:
            self._gust_buf[i] = gens[i].standard_normal((GUST_BLOCK, DrydenLateral.n_filter))
            pos[i] = 0
        e = self._gust_buf[idx, pos[idx]]
        pos[idx] += 1
        return e

    def _gust_start(self, idx):
        """Rows ``idx`` (int array) start their gusts in the stationary distribution."""
        f = self._gust_filter
        self._gust_x[idx] = f.stationary(self._gust_normals(idx))
        self.gust = f.outputs(self._gust_x)

    def _row_mask(self, rows) -> np.ndarray:
        m = np.asarray(rows)
        if self._z is None:
            raise RuntimeError("call reset() before restarting rows")
        if m.dtype != np.bool_ or m.shape != (len(self._z),):
            raise ValueError(f"rows must be a bool array of shape ({len(self._z)},), got {m.dtype} {m.shape}")
        return m

    def _check_restart(self, rows, x0, delta0):
        """Validated (M, n) start states and (M, 2) deflections for the rows of the mask ``rows``."""
        M = int(np.count_nonzero(rows))
        x = np.array(x0, dtype=float)
        if x.shape != (M, self.n):
            raise ValueError(f"x0 must have shape ({M}, {self.n}) {self.state_names} for the {M} restarted "
                             f"row(s), got {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"x0 holds a non-finite value in row {int(np.argwhere(~np.isfinite(x))[0, 0])}")
        bad = np.any(np.abs(x[:, :4]) > self._limits[0], axis=1)  # (the envelope option's limits)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"x0 row {i} (beta, p, r, phi) = {np.degrees(x[i, :4]).round(3).tolist()} deg, deg/s "
                             f"is beyond the departure limits {DEPARTURE}; a new episode must start inside them")
        if delta0 is None:
            return x, np.zeros((M, 2))
        d = np.array(delta0, dtype=float)
        if d.shape != (M, 2):
            raise ValueError(f"delta0 must have shape ({M}, 2) {INPUT_NAMES}, got {d.shape}")
        if not np.all(np.abs(d) <= self.actuators.max_rad):
            raise ValueError(self._delta0_message())
        return x, d

    @property
    def episode_steps(self) -> np.ndarray:
        """(N,) int array: control periods since each row's episode began (reset or restart)."""
        return (self.k - self._k0).astype(np.int64)

    @property
    def t(self) -> float:
        return self.k * self.dt

    @property
    def x(self):
        return None if self._z is None else self._z[:, :self.n]

    @property
    def delta(self):
        return None if self._z is None else self._z[:, self.n:self.n + 2]

    @property
    def row_rngs(self):
        """Per-row sensor-noise generators (list of N ``numpy.random.Generator``), or ``None``.

        ``None`` (the default): the noise of the whole batch comes from :attr:`rng`. Set
        (by the envs: the single env's ``np_random``, one generator per row of the vector
        envs), each row draws its sensor noise and its start states (:meth:`sample_starts`)
        from its own generator, ``NOISE_BLOCK`` observations (4 normals each) or
        ``START_BLOCK`` starts (5 uniforms each) at a time, and uses them in order: so what a
        row draws depends only on its generator and on the sequence of its resets and
        observations, and a vector env's row reproduces the single env with the same seed
        (one generator call per row every 16 resets or 64 steps instead of one per event).
        Assigning a list keeps what was drawn for every row whose generator is the same
        object as before and discards the others'.
        """
        return self._row_rngs

    @row_rngs.setter
    def row_rngs(self, rngs):
        if rngs is None:
            self._row_rngs = self._noise_buf = self._noise_pos = self._start_buf = self._start_pos = None
            self._gust_buf = self._gust_pos = None
            return
        rngs, old = list(rngs), self._row_rngs
        if old is None or len(old) != len(rngs):
            self._noise_buf, self._noise_pos = None, np.full(len(rngs), NOISE_BLOCK)
            self._start_buf, self._start_pos = None, np.full(len(rngs), START_BLOCK)
            self._gust_buf, self._gust_pos = None, np.full(len(rngs), GUST_BLOCK)
        else:
            changed = [i for i, (a, b) in enumerate(zip(old, rngs)) if a is not b]
            self._noise_pos[changed], self._start_pos[changed] = NOISE_BLOCK, START_BLOCK
            self._gust_pos[changed] = GUST_BLOCK
        self._row_rngs = rngs

    def _draw(self, rows, buf, pos, block, width, draw):
        """(M, width) values for the rows of the mask ``rows`` (all if ``None``) from per-row blocks.

        ``buf`` (N, block, width) holds each row's drawn values, ``pos`` (N,) the next unused
        one; ``draw(generator, (block, width))`` fills a row's block when it is used up.
        """
        gens = self._row_rngs
        idx = np.arange(len(gens)) if rows is None else np.flatnonzero(rows)
        for i in idx[pos[idx] >= block]:  # a new block: one generator call per row every ``block`` draws
            buf[i] = draw(gens[i], (block, width))
            pos[i] = 0
        out = buf[idx, pos[idx]]
        pos[idx] += 1
        return out

    def _row_noise(self, rows):
        """(M, 4) standard normals for the rows of the mask ``rows`` (all rows if ``None``), from :attr:`row_rngs`."""
        gens, N = self._row_rngs, len(self._z)
        if len(gens) != N:
            raise ValueError(f"row_rngs holds {len(gens)} generators for {N} rows")
        if self._noise_buf is None:
            self._noise_buf = np.empty((N, NOISE_BLOCK, 4))
        return self._draw(rows, self._noise_buf, self._noise_pos, NOISE_BLOCK, 4, lambda g, s: g.standard_normal(s))

    def sample_starts(self, rows=None) -> np.ndarray:
        """Start states from the :data:`START` distribution, each row from its own generator.

        Parameters
        ----------
        rows : (N,) bool array, optional
            The rows that start (default: all rows of :attr:`row_rngs`).

        Returns
        -------
        (M, n) array
            States in rad and rad/s (:func:`starts_from_uniforms` of the row's next 5
            uniforms; see :attr:`row_rngs`).
        """
        gens = self._row_rngs
        if gens is None:
            raise RuntimeError("sample_starts needs row_rngs (one generator per row); sample_initial_states "
                               "draws a batch from one generator")
        if rows is not None and np.shape(rows) != (len(gens),):
            raise ValueError(f"rows must be a bool array of shape ({len(gens)},), got shape {np.shape(rows)}")
        if self._start_buf is None:  # the drawn starts themselves, so that a reset is one gather
            self._start_buf = np.empty((len(gens), START_BLOCK, self.n))
        return self._draw(rows, self._start_buf, self._start_pos, START_BLOCK, self.n,
                          lambda g, shape: starts_from_uniforms(g.random((shape[0], 5)), self.n))

    def _observe(self, z, rd, rows=None):
        """Observation from ``z = [x | δ | ...]`` and ``rd`` = (β, p, r, φ, δ_t, δ_a), a fresh array.

        Sensor noise comes from :attr:`rng` (one draw for the batch), or, when
        :attr:`row_rngs` is set, from each row's own generator (``rows``: the mask of the
        rows observed, all if ``None``).
        """
        obs = z[:, :self.n + 2].copy(order="K") if self.observe == "full" else rd
        if self._noisy:
            e = self.rng.standard_normal((len(z), 4)) if self._row_rngs is None else self._row_noise(rows)
            obs[:, :4] += e * self.noise_std
        if self.gust is not None:  # the vane measures the air-relative sideslip
            obs[:, 0] -= self.gust[:, 0] if rows is None else self.gust[rows, 0]
        return obs

    # ------------------------------------------------------------------ step
    def step(self, actions: np.ndarray, *, repeat: int = 1, restart: np.ndarray | None = None,
             x0: np.ndarray | None = None):
        """Advance every live row by one control period (or ``repeat`` of them).

        Parameters
        ----------
        actions : (N, act_dim) array
            Actions in [-1, 1] (command / deflection limit, see :meth:`action_to_command_rad`); NaN or
            out-of-range actions raise. Actions of departed (and of restarted) rows are ignored.
        repeat : int
            Hold each action for this many control periods (≥ 1): the rewards are summed (so
            an episode's return is the same time average of −c whatever the decision rate),
            the rest is returned as after the last period. Departed rows freeze at once, as
            always; a row that reaches ``duration_s`` within the periods goes on to the last
            one (choose ``duration_s`` a multiple of ``repeat`` · dt).
        restart : (N,) bool array, optional
            Rows that begin a new episode in this call instead of being stepped (the
            next-step autoreset of gymnasium's vector envs): they are set to ``x0`` with
            deflections 0, their episode clocks restart at 0, and they return what
            :meth:`reset` returns for a row (reward 0, not terminated, not truncated, the
            start state in ``info``, ``is_success`` false). Only with ``repeat=1``.
        x0 : (M, n) array
            Start states of the restarted rows, M = ``restart.sum()``, inside the
            :data:`DEPARTURE` limits.

        Returns
        -------
        obs : (N, obs_dim) array
        reward : (N,) array
            0 for rows departed before this step.
        terminated : (N,) bool array
            Rows that have departed, at this step or before (those are frozen).
        truncated : (N,) bool array
            Live rows whose episode has lasted ``duration_s`` (per-row clocks, see
            :attr:`episode_steps`).
        info : dict of arrays
            ``state`` (N, n) true states; ``actuators_deg`` and ``commands_deg`` (N, 2) applied
            and commanded (δ_t, δ_a), deg; ``is_success`` (N,) bool and ``recovery_time_s``
            (N,) s (time into the row's episode at which the current stay in the box began;
            inf while not recovered), by the :data:`RECOVERY` criterion.
        """
        if repeat != 1:
            if not (isinstance(repeat, (int, np.integer)) and repeat >= 1):
                raise ValueError(f"repeat = {repeat!r} must be an integer >= 1 (control periods per action)")
            if restart is not None:
                raise ValueError("restart needs repeat=1 (a restarted row is not stepped in that call)")
        if restart is not None:
            restart = self._row_mask(restart)
            if restart.any():
                x0, _ = self._check_restart(restart, x0, None)
            else:
                restart = None
        elif x0 is not None:
            raise ValueError("x0 is the start of the restarted rows: pass restart=<bool mask> with it")
        return self._step(actions, repeat, restart, x0)

    def _step(self, actions, repeat=1, restart=None, x0=None):
        """:meth:`step` with its arguments already checked (``restart``: ``None`` or a mask with a row set)."""
        obs, reward, dep, at_limit, state, act_deg, cmd_deg, success, rec_s = self._advance(actions, restart, x0)
        for _ in range(repeat - 1):
            obs, r, dep, at_limit, state, act_deg, cmd_deg, success, rec_s = self._advance(actions)
            reward += r
        truncated = np.zeros(len(dep), dtype=bool) if at_limit is None else at_limit & ~dep
        info = {"state": state, "actuators_deg": act_deg, "commands_deg": cmd_deg, "is_success": success,
                "recovery_time_s": rec_s}
        return obs, reward, dep, truncated, info

    def _advance(self, actions, restart=None, x_restart=None):
        """The step code, shared by :meth:`step` and :class:`HighAlphaLatDirEnv` (with N = 1).

        Returns obs, reward, terminated, ``at_limit`` (rows whose episode has lasted
        ``duration_s``, departed or not; ``None`` when no row has), and the info arrays
        state, actuators_deg, commands_deg, is_success, recovery_time_s. ``restart``: a
        bool mask (or ``None``) of rows set to the validated states ``x_restart`` instead
        of being stepped (see :meth:`step`).

        Each NumPy call has a fixed cost whatever its size (``benchmarks/step_speed.py``), so the
        step is written in few calls: the rows live in one array ``_z = [x | δ | scratch | command]`` (N, n + 6;
        column-major, so that every block of columns is contiguous and NumPy's inner loops
        run over the rows). The command and then the actuator's new deflection are written
        into the last columns, so ``_z[:, :n + 4]`` is ``[x | δ0 | δ1]``, and one
        :meth:`Stepper._advance` call writes ``[x1 | δ1]`` into the next step's array — a
        new one each step, never written again (:meth:`reset_rows` aside), so the views
        ``x`` and ``delta`` stay valid. For N < 16 departure and the recovery box are one
        comparison on the rows (``_LIMITS``), from 16 rows on a few passes over contiguous
        columns. Every returned array is new (``state`` is a copy); the applied and
        commanded deflections in degrees are two halves of one.
        """
        a = np.asarray(actions)
        if a.dtype != np.float64 and a.dtype != np.float32:  # float32 (policies) is used as it is:
            a = a.astype(float)  # every product below is formed in float64, as after a conversion
        z = self._z
        N, n = len(z), self.n
        if a.shape != (N, self.act_dim):
            raise ValueError(f"actions must have shape ({N}, {self.act_dim}) {self.input_names}, "
                             f"got {a.shape}")
        if restart is not None:
            ridx = np.flatnonzero(restart)  # few rows: index arrays are cheaper than masks
        if not np.maximum.reduce(np.abs(a), axis=None, initial=0.0) <= 1.0:  # also false for NaN
            if restart is not None:  # a restarted row's action is not used (nor checked)
                a = a.copy()
                a[ridx] = 0.0
            if not np.maximum.reduce(np.abs(a), axis=None, initial=0.0) <= 1.0:
                self._bad_action(a.astype(float))
        wide = N >= _WIDE
        # the command (inside ±δ_max) into z's last columns: z = [x | δ0 | scratch | command]
        cmd = z[:, n + 4:]
        if not wide:
            a = a.astype(float, copy=False)
            if self._scale is not None:
                np.multiply(a, self._scale, out=cmd)
            else:
                cmd[:] = a @ self._a2c
        elif self._scale0 is not None:  # one command scale (delta65): a cast copy and one product
            cmd[...] = a
            cmd *= self._scale0
        else:  # column by column: each a contiguous pass
            for j in range(2):
                if j in self.input_indices:
                    np.multiply(a[:, self.input_indices.index(j)], self._a2c[self.input_indices.index(j), j],
                                out=cmd[:, j], dtype=np.float64)
                else:
                    cmd[:, j] = 0.0
        if self._act_line is not None:  # the actuators receive the command of delay_s ago
            cmd[:] = self._act_line.push(cmd)  # in place: z's command columns are what is reported
        done0, any_done0 = self.done, self._any_done
        gust_dep = None
        if self._gust_filter is not None:
            done0, any_done0, gust_dep = self._gust_period(restart, done0, any_done0)
        z1 = np.empty((N, n + 6), order="F")
        nxt = z1[:, :n + 2]  # [x1 | δ1]
        # the new deflection into z's scratch: z = [x | δ0 | δ1 | command], [x | δ0 | δ1] the stepper's input
        self.actuators.ramp(z[:, n:n + 2], cmd, self._max_move, out=z[:, n + 2:n + 4])
        zs = z[:, :n + 4]
        if any_done0 or restart is not None:  # departed rows stay frozen, restarted rows are set below
            skip = np.flatnonzero(done0 if restart is None else done0 | restart if any_done0 else restart)
            z[skip, n + 2:n + 4] = z[skip, n:n + 2]  # a frozen row keeps its deflection
            if self.stepper.nonlinear:  # a departed row's β may leave the tables within a step:
                kept = z[skip, :n]  # integrate the state 0 in its place, then put it back (so the
                z[skip, :n] = 0.0  # views x of earlier steps show no change once step returns)
                try:
                    self.stepper._advance(zs, nxt)
                finally:
                    z[skip, :n] = kept
            else:  # integrating the skipped rows is harmless for a linear model; replaced below
                self.stepper._advance(zs, nxt)
            nxt[skip] = z[skip, :n + 2]
        else:
            self.stepper._advance(zs, nxt)
        entry0, k0 = self._entry_k, self._k0
        if restart is not None:  # the new episodes begin at this sample
            nxt[ridx, :n], nxt[ridx, n:] = x_restart, 0.0
            z[ridx, n + 2:] = 0.0  # their applied and commanded deflections
            if any_done0:
                frozen = done0 & ~restart
                any_done0 = bool(frozen.any())
            else:
                frozen = done0
            entry0, k0 = entry0.copy(), k0.copy()
            entry0[ridx] = np.inf
            k0[ridx] = self.k + 1  # (_k0_min stays a lower bound: refreshed where it is used)
            self._k0 = k0
        else:
            frozen = done0
        self.k = k = self.k + 1

        if not wide:
            rd = z1.take(self._rd_cols, axis=1)  # (β, p, r, φ, δ_t, δ_a), fresh
            ard = np.abs(rd)
            flags = (ard[:, None, :4] > self._limits).view(np.uint32)[:, :, 0] != 0  # (N, 2), see _LIMITS
            dep, outside = flags[:, 0], flags[:, 1]
        else:  # the same, on contiguous columns
            rd = np.empty((N, 6), order="F")
            rd[:, :4], rd[:, 4:] = z1[:, :4], z1[:, n:n + 2]
            ard = np.abs(rd)
            aT = ard.T  # (6, N), C-contiguous rows
            lim = self._lim_rows
            if lim is None or lim[0].shape[1] != N:  # the limits written out over the rows: comparing
                # with a column would broadcast, several times slower than two arrays of one shape
                lim = self._lim_rows = (np.repeat(self._dep_col, N, axis=1), np.repeat(_REC_COL, N, axis=1),
                                        np.empty((4, N), dtype=bool))
            dep = np.logical_or.reduce(np.greater(aT[:4], lim[0], out=lim[2]), axis=0)
            outside = np.logical_or.reduce(np.greater(aT[:3], lim[1], out=lim[2][:3]), axis=0)
        reward = (ard * ard) @ self._neg_cost
        entry = np.minimum(entry0, k)  # a stay in the box began at its first sample
        np.putmask(entry, outside, np.inf)
        if gust_dep is not None:  # departed by the air-relative sideslip: penalised like any departure
            reward_dep = reward[gust_dep] - REWARD["departure_penalty"]
        if any_done0:
            reward[frozen] = 0.0
            entry[frozen] = entry0[frozen]
        if gust_dep is not None:
            reward[gust_dep] = reward_dep
        if restart is not None:
            reward[ridx] = 0.0
        self._any_done = any_dep = any_done0 or np.count_nonzero(dep) > 0
        if any_dep:
            np.subtract(reward, _PENALTY, out=reward, where=dep & ~frozen)  # (no bool-to-float product)
            dep = dep | frozen
        success = entry <= k - self._hold  # held for _hold samples (inf: outside)
        if any_dep:
            success &= ~dep
        self._z, self.done, self._entry_k = z1, dep, entry
        at_limit = None
        if k - self._k0_min >= self._k_max:
            self._k0_min = float(k0.min())
            if k - self._k0_min >= self._k_max:
                at_limit = (k - k0) >= self._k_max
        # recovery_time_s: time into the row's episode at which its held stay in the box began
        rec = np.where(success, (entry - k0) * self.dt, np.inf) if success.any() else np.full(N, np.inf)
        deg = np.degrees(z[:, n + 2:])  # applied and commanded (δ_t, δ_a), one fresh array
        if self._gust_filter is not None and restart is not None:
            self._gust_start(ridx)
        obs = self._observe(z1, rd)
        if self._sense_line is not None:
            raw, obs = obs, self._sense_line.push(obs)
            if restart is not None:  # a new episode's sensors show its first observation, as after reset
                obs[ridx] = raw[ridx]
        if restart is not None and (self._act_line is not None or self._sense_line is not None):
            self._restart_lines(ridx, obs[ridx])
        return obs, reward, dep, at_limit, z1[:, :n].copy(order="K"), deg[:, :2], deg[:, 2:], success, rec

    def _gust_period(self, restart, done0, any_done0):
        """Advance the gusts one period and hand them to the stepper (:class:`_GustStepper`).

        Returns the departed-before-this-step mask and flag with the rows added whose
        air-relative sideslip |β − β_g| is beyond the β departure limit now (they are frozen
        at this state and penalised at this step), and the mask of those rows (or None).
        """
        f, N = self._gust_filter, len(self._z)
        g0 = self.gust
        live = np.arange(N) if restart is None else np.flatnonzero(~restart)
        self._gust_x[live] = f.propagate(self._gust_x[live], self._gust_normals(live))
        self.gust = g1 = f.outputs(self._gust_x)
        gust_dep = (np.abs(self._z[:, 0] - g0[:, 0]) > self._limits[0][0]) & ~done0
        if restart is not None:
            gust_dep &= ~restart
        if gust_dep.any():
            done0, any_done0 = done0 | gust_dep, True
        else:
            gust_dep = None
        skip = done0 if restart is None else done0 | restart
        if skip.any():  # frozen and restarted rows are integrated from 0 in still air (see _advance)
            g0, g1 = g0.copy(), g1.copy()
            g0[skip] = g1[skip] = 0.0
        self.stepper.g0, self.stepper.g1 = g0, g1
        return done0, any_done0, gust_dep


class HighAlphaLatDirEnv(gym.Env):
    """Recover a 65° delta wing at high angle of attack from a large sideslip.

    The lateral/directional motion (eq. 8) of the paper's aircraft, trimmed in level flight
    at α0, with thrust-vector yaw δ_t and aileron δ_a through saturated, rate-limited
    actuators (|δ| ≤ 20°, |δ̇| ≤ 50°/s). At α0 = 40° the unsteady model is aperiodically
    unstable (eigenvalue +0.33 1/s): left alone, a sideslip grows until departure.
    Everything below is :class:`BatchedLatDir` with one row; the numbers are the module
    constants (see the module docstring for why they are what they are).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: commanded deflection / 20°. With ``inputs="aileron"``,
    ``Box(-1, 1, (1,))`` (δ_a only; δ_t is commanded to 0). The applied deflection follows
    the command at ≤ 50°/s (``env.unwrapped.action_to_command_rad`` maps actions to rad).
    Another aircraft scales each action entry by that input's own limits (``aircraft="f16"``:
    ``(aileron / 21.5°, rudder / 30°)``, rates 80 and 120°/s; ``env.unwrapped.command_scales_rad``).
    NaN or out-of-range actions raise ``ValueError``.

    | Num | Action                              | Min | Max |
    |-----|-------------------------------------|-----|-----|
    | 0   | thrust-vector yaw command δ_t / 20° | -1  | 1   |
    | 1   | aileron command δ_a / 20°           | -1  | 1   |

    ## Observation Space

    ``Box(float64)``, physical and unscaled. ``observe="measured"`` (default; what sensors
    give on a real aircraft, with optional Gaussian noise ``noise`` on entries 0–3):

    | Num | Observation               | Unit  | Min   | Max  |
    |-----|---------------------------|-------|-------|------|
    | 0   | sideslip β                | rad   | -50°  | 50°  |
    | 1   | roll rate p               | rad/s | -240° | 240° |
    | 2   | yaw rate r                | rad/s | -120° | 120° |
    | 3   | bank angle φ              | rad   | -120° | 120° |
    | 4   | applied δ_t               | rad   | -20°  | 20°  |
    | 5   | applied δ_a               | rad   | -20°  | 20°  |

    ``observe="full"`` inserts the lag states C_l,d, C_n,d (dimensionless, ±1; as many as the
    model has) after φ. Bounds are twice the departure limits, so even the terminal
    observation lies inside.

    ## Rewards

    ``-(dt/30 s) · [(β/25°)² + (p/120°/s)² + (r/60°/s)² + (φ/60°)² + 0.1 ((δ_t/20°)² + (δ_a/20°)²)]``
    per step, on the true state (each state term is 1 at its departure limit); −4.2 more at
    departure (the bracket's largest value inside the limits). A full episode's return is the
    time average of the bracket: −0.013 for the full-state LQR recovery from β0 = 10°, −4.2 at
    the limits throughout.

    ## Starting State

    |β0| uniform in 5°–20° with random sign; p0, r0 uniform in ±5°/s; φ0 in ±5°; lag states
    and deflections 0. ``reset(options={"x0": {"beta": 0.2, ...}})`` sets the state exactly
    (SI/rad, missing states 0; or a sequence in ``state_names`` order); ``"delta0"`` (rad, (2,))
    sets the initial deflections. Start states beyond the departure limits raise.

    ## Episode End

    Termination (departure): |β| > 25°, |p| > 120°/s, |r| > 60°/s or |φ| > 60°.
    Truncation: 1500 steps (30 s at the default dt; for another dt pass
    ``max_episode_steps=round(30 / dt)`` to ``gym.make``). ``info["is_success"]``: |β| ≤ 1°,
    |p| ≤ 2°/s, |r| ≤ 2°/s held for ≥ 2 s (the episode goes on; read it at the end).

    ## Info

    ``state`` (n,) true state, SI/rad; ``state_names``; ``actuators_deg`` applied and
    ``commands_deg`` commanded (δ_t, δ_a), deg; ``is_success``; ``recovery_time_s`` (start of
    the current stay in the recovery box, s; inf while not recovered).

    ## Arguments

    ``gym.make("HighAlphaLatDir-v0", model="unsteady", alpha0=40, k=None, dt=0.02,
    inputs="tv,aileron", noise=0.0, observe="measured", aero=None, rate_limits=True,
    delay_s=0.0, turbulence="none", param_scale=None)``; see :class:`BatchedLatDir` for each
    (``delay_s``: a number delays the commands, ``{"sensing": s, "actuation": s}`` either;
    ``turbulence``: MIL-F-8785C Dryden side and rolling gusts, the vane then measures β − β_g;
    ``param_scale``: ``{parameter: factor}``). Unknown options raise ``TypeError``.
    ``gym.make_vec("HighAlphaLatDir-v0", num_envs=N)`` takes the same options and returns the
    native vector env (:class:`~highalpha_env.vector_env.HighAlphaLatDirVectorEnv`), row by
    row this env with the same seeds.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / DEFAULT_DT)}

    def __init__(self, render_mode: str | None = None, **options):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}; allowed: None, 'rgb_array' (for 3D "
                             "recordings use highalpha_env.recording.RerunRecorder)")
        if "duration_s" in options:
            raise TypeError("unknown option duration_s; the episode length is max_episode_steps of gym.make")
        self.render_mode = render_mode
        self.core = core = BatchedLatDir(duration_s=math.inf, **options)
        self.metadata = {**self.metadata, "render_fps": 1.0 / core.dt}
        for name in _SHARED:  # the env's public view of its core (see BatchedLatDir)
            setattr(self, name, getattr(core, name))
        self.action_space = gym.spaces.Box(-1.0, 1.0, (core.act_dim,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-core.obs_high, core.obs_high, dtype=np.float64)
        self._act_shape = (core.act_dim,)

    @property
    def command_scale_rad(self) -> float:
        """The core's :attr:`BatchedLatDir.command_scale_rad` (one limit shared by the commanded inputs)."""
        return self.core.command_scale_rad

    def render(self):
        """An RGB frame (120 × 240 × 3, uint8) of the current state: see :func:`render_frame`."""
        if self.render_mode != "rgb_array":
            raise RuntimeError(f"render() needs render_mode='rgb_array', this env has {self.render_mode!r}")
        return render_frame(self.core.x[0, 0], self.core.x[0, 3])

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = {} if options is None else options
        unknown = set(options) - {"x0", "delta0"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: 'x0', 'delta0'")
        core = self.core
        core.row_rngs = [self.np_random]  # draws as a vector env's row with this generator does
        x0 = options.get("x0")
        x = core.sample_starts() if x0 is None else core.state_vector(x0)[None]
        if np.any(np.abs(x[0, 4:]) > LAG_BOUND):
            raise ValueError(f"x0 lag states {x[0, 4:].tolist()} exceed ±{LAG_BOUND} (observation bounds)")
        delta0 = options.get("delta0")
        obs = core.reset(x, None if delta0 is None else np.asarray(delta0, dtype=float).reshape(1, -1))
        if core.done[0]:
            raise ValueError(f"x0 (beta, p, r, phi) = {np.degrees(x[0, :4]).round(3).tolist()} deg, deg/s "
                             f"is beyond the departure limits {DEPARTURE}")
        d = np.degrees(core.delta[0])
        return obs[0], {"state": x[0].copy(), "state_names": self.state_names, "actuators_deg": d,
                        "commands_deg": d.copy(), "is_success": False, "recovery_time_s": math.inf}

    def step(self, action):
        a = np.asarray(action)  # converted to float once, in the core
        if a.shape != self._act_shape:
            raise ValueError(f"action must have shape {self._act_shape} {self.input_names}, got {a.shape}")
        obs, reward, term, _, state, act_deg, cmd_deg, success, rec_s = self.core._advance(a[None])
        ok = success.item(0)
        # the arrays are fresh from this step and never written again: rows (views) are safe
        return obs[0], reward.item(0), term.item(0), False, {
            "state": state[0], "state_names": self.state_names, "actuators_deg": act_deg[0],
            "commands_deg": cmd_deg[0], "is_success": ok, "recovery_time_s": rec_s.item(0)}
