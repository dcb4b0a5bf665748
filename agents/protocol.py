"""The experiment protocol: how a controller is scored, written once.

Every comparison of the project (``eval.py``, its robustness suite, ``tools/design_vs_plant.py``,
``tools/alpha_study.py``) and their tests take the pieces from here:

* the **plant**: :func:`highalpha_env.rollout.make_core` (noise-free, the task's envelope),
  and the **design model** of a design-vs-plant run: :func:`design_core`;
* the **random test set**: :func:`test_starts` (``test_n`` starts of the env's START
  distribution, seed ``test_seed``) and its JSON record :func:`test_set_json`;
* the **lattice**: :func:`lattice`, a ``grid × grid`` slice of the state space (default (β, p),
  other states 0) in the env's departure window;
* the **controllers**: :func:`build` (a design that cannot exist on a model, e.g. pole
  placement when (A, B) is not controllable, becomes the exception that says why);
* the **scorecard** a controller gets: :func:`scorecard` (task attraction fraction on the
  lattice, the test set's figures of :meth:`highalpha_env.rollout.Flight.summary`, and with a
  judge the paper's convergence figures of :class:`agents.region_cases.ConvergenceFigures`);
* the comparisons: :func:`evaluate` (``eval.py``) and :func:`robust_suite` (``eval.py --suite
  robust``); their tables and figures are in :mod:`agents.protocol_report`.

The JSON shapes are those of ``docs/design.md`` ("eval.py JSON", "Robustness suite").
"""

from __future__ import annotations

import math
import time

import numpy as np

from highalpha_env.analysis.regions import Slice, attraction_mask, controllable_mask, outside_count
from highalpha_env.analysis.ride import RIDE_KEYS, RIDE_WINDOW_S, ride_quality
from highalpha_env.analysis.smoothness import smoothness_summary
from highalpha_env.env import START, sample_initial_states
from highalpha_env.policy import Policy
from highalpha_env.rollout import fly, make_core

from .region_cases import ConvergenceFigures
from .registry import CLASSICAL, controller_label, is_slow, make_controller

#: Controllers compared by default (names of :mod:`agents.registry`)
DEFAULT_CONTROLLERS = "lqr,lqr-bryson,place,sac,ppo"
#: Size and seed of the random test set (START distribution) every controller flies.
TEST_N, TEST_SEED = 200, 2026
#: Lattice points per axis of the comparison's slice.
GRID = 41
#: Lattice points per axis for the slow controllers (agents.registry.SLOW): one QP per point and
#: decision makes a lattice cost ~10³ times the others' per point; 15 × 15 keeps an ``mpc`` entry
#: to the order of the rest of the comparison (its measured cost: ``benchmarks/mpc_speed.py``).
MPC_GRID = 15


def test_set_json(test_n: int = TEST_N, test_seed: int = TEST_SEED) -> dict:
    """The ``"test_set"`` record of every comparison's JSON: ``{"n", "seed", "distribution", "start"}``."""
    return {"n": int(test_n), "seed": int(test_seed), "distribution": "START", "start": START}


def test_starts(core, test_n: int = TEST_N, test_seed: int = TEST_SEED) -> np.ndarray:
    """The random test set: (test_n, n) initial states (SI/rad) from the env's START distribution,
    drawn with seed ``test_seed`` in the state order of ``core`` (the same physical starts for every
    controller and every plant with the same states)."""
    if not (isinstance(test_n, (int, np.integer)) and test_n >= 1):
        raise ValueError(f"test-n = {test_n!r} must be an integer >= 1")
    return sample_initial_states(np.random.default_rng(test_seed), test_n, core.state_names)


def lattice(core, slice_: str = "beta,p", grid: int = GRID) -> Slice:
    """The comparison's ``grid × grid`` lattice of ``slice_`` (two of beta, p, r, phi; other states 0)
    in the departure window of ``core``."""
    return Slice.make(slice_, None, grid, core.state_names)


def build(name: str, core, design_core=None, *, any_may_fail: bool = False, trust_pickle: bool = False):
    """The controller ``name`` for ``core`` (designed on ``design_core`` when given), or the
    ``ValueError``/``LinAlgError`` that says why it cannot exist on this model.

    Only a classical design can be impossible on a model (pole placement when (A, B) is not
    controllable); a learned policy that cannot be loaded raises, unless ``any_may_fail`` (a study
    grid where e.g. the MPC refuses another design model is a cell, not a failure). ``trust_pickle``:
    allow an SB3 zip by path (:func:`agents.rl.load_policy`)."""
    try:
        return make_controller(name, core, design_core=design_core, trust_pickle=trust_pickle)
    except (ValueError, np.linalg.LinAlgError) as e:
        if not any_may_fail and name not in CLASSICAL:
            raise
        return e


def build_all(names, core, design_core=None, trust_pickle: bool = False) -> dict:
    """``{label: policy or exception}`` (:func:`build`) for every name, in order; every policy is
    built before any flying, so that a missing shipped policy fails at once."""
    return {controller_label(n): build(n, core, design_core, trust_pickle=trust_pickle) for n in names}


def task_ceiling_or_error(dyn, sl, x_test):
    """:func:`highalpha_env.analysis.recoverable.task_ceiling` (the JSON ``ceiling`` and the
    set's polygon and test-set mask), or ``({"error": why}, None)`` for a model it does not cover.
    The nonlinear model's is the committed optimal-control answer for the test starts
    (:func:`highalpha_env.analysis.recoverable_nonlinear.cached_ceiling`; no lattice polygon)."""
    from highalpha_env.analysis.recoverable import task_ceiling
    if dyn.aero.is_nonlinear:
        from highalpha_env.analysis.recoverable_nonlinear import cached_ceiling
        ceiling, start = cached_ceiling(dyn, x_test)
        return ceiling, (None if start is None else (None, start))
    try:
        ceiling, poly, start = task_ceiling(dyn, sl, x_test)
    except ValueError as e:
        return {"error": str(e)}, None
    return ceiling, (poly, start)


def ceiling_line(ceiling: dict, test_n: int) -> str:
    """The log line of the ceiling record (:func:`task_ceiling_or_error`): what it covers, and what
    it does not compute said as such rather than printed as NaN."""
    if "error" in ceiling:
        return f"ceiling: not computed ({ceiling['error']})"
    if "starts_solved" in ceiling:  # the nonlinear plant's: optimal control per test start, no lattice
        return (f"ceiling (nonlinear, {ceiling['constraints']}, T = {ceiling['T_s']:g} s + hold): "
                f"{ceiling['recoverable_fraction_start']:.3f} of the first {ceiling['starts_solved']} of the "
                f"{test_n} test starts (the others not solved; the lattice is not computed on this plant)")
    c = ceiling.get("constraints")
    name = c.get("name", "?") if isinstance(c, dict) else c
    return (f"ceiling (recoverable, {name}, {ceiling['horizon_s']:g} s): {ceiling['recoverable_fraction_task']:.3f} "
            f"of the lattice, {ceiling['recoverable_fraction_start']:.3f} of the test set")


def against_ceiling(rec, sl, att, success) -> dict:
    """A controller against the ceiling: attracted / recoverable on the lattice ``sl``, its
    success rate over the recoverable test starts (NaN without a ceiling or recoverable points),
    and the attracted lattice points outside the recoverable set dilated by a cell (0 unless a
    flight or the LP is wrong)."""
    if rec is None:
        return {"coverage_recoverable_task": math.nan, "success_of_recoverable": math.nan,
                "attracted_outside_recoverable": None}
    from matplotlib.path import Path

    from highalpha_env.analysis.regions import coverage
    poly, start = rec
    succ = float(success[start].mean()) if start.any() else math.nan
    if poly is None:  # a ceiling known on the test starts only (the nonlinear model's)
        return {"coverage_recoverable_task": math.nan, "attracted_outside_recoverable": None,
                "success_of_recoverable": succ}
    lattice = Path(poly).contains_points(sl.coords_deg())
    return {"coverage_recoverable_task": coverage(att, lattice),
            "attracted_outside_recoverable": outside_count(att, lattice, sl.grid),
            "success_of_recoverable": succ}


def scorecard(policy: Policy, core, sl: Slice, x_test: np.ndarray, *, ctrl=None, judge=None, seed=None,
              ceiling=None, ride=False):
    """What a controller gets: ``(figures, attraction mask)``.

    ``figures`` is ``{"attraction_fraction", **Flight.summary(), **smoothness_summary}`` (the task
    criterion on the lattice ``sl``, then the test set ``x_test`` with the smoothness of its
    commands, :mod:`highalpha_env.analysis.smoothness`), with ``ride`` the ride quality of the
    test flights (:func:`highalpha_env.analysis.ride.ride_quality`), with ``ctrl`` (the lattice's controllable mask)
    ``"attracted_outside_controllable"`` (a bug unless 0), with ``judge`` (a
    :class:`~agents.region_cases.ConvergenceFigures` of the plant) its convergence figures. With
    ``seed``, the core's noise and gusts are reseeded before each flight (``seed`` for the lattice,
    ``seed + 1`` for the test set), the same for every controller. With ``ceiling`` (the second
    value of :func:`task_ceiling_or_error`) also :func:`against_ceiling`'s figures. A policy with
    soft limits (:meth:`agents.mpc.MPCPolicy.soft_slack`) adds ``"soft_slack"``: ``{"lattice",
    "test_set"}``, the slack of its plans over each set's flights.
    """
    if callable(getattr(policy, "reset_stats", None)):  # the MPC: its soft limits' slack over this entry
        policy.reset_stats()
    if seed is not None:
        core.rng = np.random.default_rng(seed)
    att = attraction_mask(policy, core, sl, "task")
    slack = {}
    if callable(getattr(policy, "soft_slack", None)):
        slack["lattice"] = policy.soft_slack()
        policy.reset_stats()
    if seed is not None:
        core.rng = np.random.default_rng(seed + 1)
    flight = fly(policy, core, x_test, record=True)
    if slack:
        slack["test_set"] = policy.soft_slack()
    out = {"attraction_fraction": float(att.mean()), **flight.summary(), **smoothness_summary(flight, core)}
    if ride:
        out.update(ride_quality(flight, core))
    if slack.get("lattice") is not None:  # the MPC's soft limits' slack, lattice and test set apart
        out["soft_slack"] = slack
    if ceiling is not None:
        out.update(against_ceiling(ceiling, sl, att, flight.success))
    if ctrl is not None:
        out["attracted_outside_controllable"] = outside_count(att, ctrl, sl.grid)
    if judge is not None:
        out.update(judge.figures(policy))
    return out, att



def evaluate(alpha=40.0, model="unsteady", controllers=DEFAULT_CONTROLLERS.split(","), grid=GRID,
             slice_="beta,p", test_n=TEST_N, test_seed=TEST_SEED, return_masks=False, log=print, design=None,
             mpc_grid=MPC_GRID, trust_pickle=False, aircraft=None):
    """Every controller on the same slice lattice and the same random test set (``eval.py``).

    Parameters
    ----------
    alpha : float
        Trim angle of attack, deg.
    model : {"unsteady", "derivative", "nonlinear"}
    controllers : sequence of str
        Names of :func:`agents.registry.controller_names` or policy file paths.
    grid : int
        Lattice points per axis of the slice (≥ 3).
    slice_ : str
        Two of beta, p, r, phi.
    test_n, test_seed : int
        Size and seed of the random test set (env START distribution).
    return_masks : bool
        Also return the slice, the controllable mask and each attraction mask (a slow
        controller's on its own ``mpc_grid`` lattice of the same window).
    design : dict, optional
        Design on another model than the plant ``model`` (:func:`design_core`'s keywords
        ``model``, ``k``, ``fit``): the controllers are designed on (or, learned ones, trained
        on) it and flown on ``model``; the JSON gets ``"design_model"`` (that dict).
    mpc_grid : int
        Lattice points per axis (≥ 3) for the slow controllers (:data:`agents.registry.SLOW`),
        both the task lattice and the convergence figures' (the random test set is the same).
    trust_pickle : bool
        Allow SB3 ``.zip`` controllers (loading one runs its pickles; ``eval.py --trust-pickle``).
    aircraft : str, optional
        A packaged aircraft (default delta65), flown with its default inputs (f16: ``aileron,rudder``).

    Returns
    -------
    dict
        The ``eval.py`` JSON of ``docs/design.md``: ``alpha``, ``model``, ``controllable_fraction``
        and ``controllers: {name: {attraction_fraction, success_rate, mean_recovery_s, ...}}``.
        A classical controller that cannot be built (e.g. pole placement when (A, B) is not
        controllable) has ``{"error": message}`` instead; a learned one that cannot be loaded raises.
        ``wall_s`` per controller is the wall time of its entry, s.
    """
    from agents.rl.policy import trained_on

    on = {} if aircraft is None else {"aircraft": aircraft, "inputs": None}
    core = make_core(model, alpha, **on)
    x_test = test_starts(core, test_n, test_seed)  # checks test_n before any flying
    sl = lattice(core, slice_, grid)
    sl_slow = lattice(core, slice_, mpc_grid)  # checks mpc_grid before any flying
    slow = {controller_label(n) for n in controllers if is_slow(n)}
    dcore = None if design is None else design_core(alpha=alpha, **design)
    built = build_all(controllers, core, dcore, trust_pickle)
    t0 = time.perf_counter()
    ctrl = controllable_mask(core.dyn, sl, core.inputs, rate_limits=True)
    ctrl_slow = controllable_mask(core.dyn, sl_slow, core.inputs, rate_limits=True) if slow else None
    log(f"controllable region ({sl.grid}x{sl.grid}, rate limits on): {ctrl.mean():.3f} "
        f"[{time.perf_counter() - t0:.1f} s]")
    t0 = time.perf_counter()
    ceiling, rec = task_ceiling_or_error(core.dyn, sl, x_test)
    log(f"{ceiling_line(ceiling, len(x_test))} [{time.perf_counter() - t0:.1f} s]")
    out = {"alpha": float(alpha), "model": model, "inputs": core.inputs.split(","), "slice": list(sl.names),
           "bounds": sl.bounds_json(), "grid": sl.grid, "rate_limits": True,
           "controllable_fraction": float(ctrl.mean()), "test_set": test_set_json(test_n, test_seed),
           "ceiling": ceiling, "controllers": {}}
    if design is not None:
        out["design_model"] = design_json(**design)
    masks = {}
    judges = {}  # the convergence figures' plant, lattice and controllable mask, per lattice size
    for label, pol in built.items():
        if isinstance(pol, Exception):
            out["controllers"][label] = {"error": str(pol)}
            log(f"{label:>8}: cannot be built: {pol}")
            continue
        t0 = time.perf_counter()
        s_c, c_c = (sl_slow, ctrl_slow) if label in slow else (sl, ctrl)
        if label in slow:
            log(f"{label:>8}: slow controller, {s_c.grid}x{s_c.grid} lattices (--mpc-grid) ...")
        if s_c.grid not in judges:
            judges[s_c.grid] = ConvergenceFigures(model, alpha, slice_, s_c.grid, aircraft=aircraft)
        figs, masks[label] = scorecard(pol, core, s_c, x_test, ctrl=c_c, judge=judges[s_c.grid],
                                       ceiling=rec)
        out["controllers"][label] = {"grid": s_c.grid, **figs, "wall_s": round(time.perf_counter() - t0, 1)}
        if getattr(pol, "meta", None):
            m = pol.meta
            out["controllers"][label]["policy"] = {"algo": m.get("algo"), "steps": m.get("steps"),
                                                   "seed": m.get("seed"), "trained_on": m.get("model"),
                                                   "trained_on_this_plant": trained_on(m, core),
                                                   "stale_plant": bool(getattr(pol, "stale_plant", False))}
            if not trained_on(m, core):
                log(f"{label:>8}: warning: trained on another plant than this {model} model at "
                    f"{alpha:g} deg (its JSON records none or a different A, B); retrain it")
        c = out["controllers"][label]
        log(f"{label:>8}: attraction {figs['attraction_fraction']:.3f}, success {figs['success_rate']:.3f}, "
            f"coverage (convergence) {c['coverage_convergence']:.3f} [{time.perf_counter() - t0:.1f} s]")
    return (out, sl, ctrl, masks) if return_masks else out


def pick_hard_point(sl, ctrl, masks):
    """The attracted lattice point farthest out (box-normalised) that not every controller brings home,
    else the farthest attracted one; returns ({name: deg}, index) or (None, None). Masks on another
    lattice than ``sl`` (slow controllers) are left out: they were not flown from these points."""
    masks = {k: m for k, m in masks.items() if len(m) == sl.grid ** 2}
    if not masks:
        return None, None
    M = np.array(list(masks.values()))
    some, every = M.any(axis=0), M.all(axis=0)
    cand = some & ~every if (some & ~every).any() else some
    if not cand.any():
        return None, None
    a, b = sl.axes_deg()
    A, B = np.meshgrid(a, b, indexing="xy")
    half = [max(abs(lo), abs(hi)) for lo, hi in sl.bounds]
    rad = np.hypot(A.ravel() / half[0], B.ravel() / half[1])
    i = int(np.argmax(np.where(cand, rad, -1.0)))
    return {sl.names[0]: float(A.ravel()[i]), sl.names[1]: float(B.ravel()[i])}, i


def record(path, alpha, model, controllers, point_deg: dict, duration_s=30.0):
    """One rollout per controller from the same initial state into one ``.rrd``.

    Each rollout's entities are named by its controller (``/beta_deg/ppo``, ...), flown by
    :func:`highalpha_env.rollout.fly` until departure or ``duration_s``.
    """
    import rerun as rr

    from highalpha_env.recording import RolloutWriter

    core = make_core(model, alpha)
    x0 = np.zeros((1, core.n))
    for k, v in point_deg.items():
        x0[0, core.state_names.index(k)] = math.radians(v)
    ac = core.dyn.aircraft
    w = RolloutWriter(path, core.state_names, core.dt, core.alpha_deg, ac.span_m, ac.area_m2, core.dyn.input_names)
    legend = []
    for i, (label, pol) in enumerate(controllers.items()):
        f = fly(pol, core, x0, duration_s, record=True)
        T, h = int(f.steps_flown[0]), f.history
        ok, t_rec = bool(f.success[0]), float(f.recovery_time_s[0])
        w.write_episode(i, h["state"][:T + 1, 0], h["actuators_deg"][:T + 1, 0], h["commands_deg"][:T, 0],
                        h["reward"][:T, 0], ok, t_rec, name=entity_name(label))
        legend.append(f"{entity_name(label)} = {label}: " + (f"recovered at {t_rec:.2f} s" if ok else
                                                             ("departed" if f.departed[0] else "not recovered")))
    start_txt = ", ".join(f"{k} = {v:g}" for k, v in point_deg.items())
    w.rec.log("/controllers", rr.TextDocument(f"{model} model, alpha0 = {alpha:g} deg, start {start_txt} "
                                              "(deg, deg/s)\n" + "\n".join(legend)), static=True)
    w.close()
    return legend


def entity_name(label: str) -> str:
    """A controller label as a rerun entity-path part (characters other than letters, digits, ``-_.`` become ``_``)."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in label)


# ------------------------------------------------------------------ design on one model, fly on another

def design_core(model: str = "derivative", alpha: float = 40.0, k: float | None = None, fit: str | None = None):
    """The core the controllers are designed on (``eval.py --design-model``, the ``design_core``
    of :func:`agents.registry.make_controller`): a model name (with ``k``, the reduced frequency,
    for the derivative model) or ``model="fitted"`` with ``fit`` a JSON of ``highalpha sysid fit
    --save-model`` (or of ``explain --json``), read by ``FittedAero.from_json``; ``alpha`` in deg."""
    import json
    from pathlib import Path

    if model == "fitted" or fit is not None:
        if fit is None or model not in ("fitted", None):
            raise ValueError("a fitted design model needs --design-model fitted with --design-fit F.json "
                             f"(got model {model!r}, fit {fit!r})")
        if k is not None:
            raise ValueError("--design-k applies to the derivative model, not to a fitted one")
        from highalpha_env.sysid.model import FittedAero

        aero = FittedAero.from_json(json.loads(Path(fit).read_text()), name=f"fitted:{Path(fit).stem}")
        return make_core(alpha=alpha, aero=aero)
    if k is not None and model != "derivative":
        raise ValueError(f"--design-k applies to the derivative model, not to {model!r}")
    return make_core(model, alpha, **({"k": float(k)} if k is not None else {}))


def design_json(model: str = "derivative", k: float | None = None, fit: str | None = None) -> dict:
    """``"design_model"`` of the eval JSON: ``{"model", "k", "fit"}`` (k: derivative model only; fit: path)."""
    if model == "derivative" and k is None:
        from highalpha_env.aero import DEFAULT_K as k_default
        k = k_default
    return {"model": "fitted" if fit is not None else model, "k": None if k is None else float(k),
            "fit": None if fit is None else str(fit)}


def design_suffix(design) -> str:
    """``_design-<model>[k]`` for default output names of a design-vs-plant run ('' without one)."""
    if design is None:
        return ""
    d = design_json(**design)
    tag = Path(d["fit"]).stem if d["fit"] else d["model"] + (f"{d['k']:g}" if d["k"] is not None else "")
    return f"_design-{tag}"



# ------------------------------------------------------------------ robustness suite
#: Sensor noise levels of the suite: σ on β, p, r, φ in deg and deg/s (an air-data vane and rate
#: gyros of a small aircraft: 0.1 good, 0.3 ordinary, 1.0 poor).
ROBUST_NOISE = {"noise_1": 0.1, "noise_2": 0.3, "noise_3": 1.0}

#: Pure delays of the suite, s: whole control periods at the default dt = 0.02 s (1, 2, 3 periods);
#: the shipped policies' observation history is defined at that dt, so the suite does not change it.
ROBUST_DELAYS_S = (0.02, 0.04, 0.06)

#: Parameter groups of the suite, each scaled by ±30 %: the lag gain C_lβ,d, both time constants τ,
#: and every control derivative (aileron C_y, C_l, C_n and the thrust vector's yawing moment).
ROBUST_PARAMS = {"Cl_beta_d": ("Cl_beta_d",), "tau": ("tau",), "control": ("Cy_da", "Cl_da", "Cn_da", "Cn_dt")}

ROBUST_SCALE = 0.3

ROBUST_TURBULENCE = ("light", "moderate", "severe")



def robust_conditions() -> list:
    """``[(name, env options)]`` of the suite, the nominal plant first."""
    out = [("nominal", {})]
    out += [(name, {"noise": s}) for name, s in ROBUST_NOISE.items()]
    for where in ("actuation", "sensing"):
        out += [(f"delay_{where}_{round(d * 1000)}ms", {"delay_s": {where: d}}) for d in ROBUST_DELAYS_S]
    for group, names in ROBUST_PARAMS.items():
        for sign in (+1, -1):
            f = 1.0 + sign * ROBUST_SCALE
            out.append((f"{group}_{'+' if sign > 0 else '-'}{round(ROBUST_SCALE * 100)}pct",
                        {"param_scale": {n: f for n in names}}))
    out += [(f"turbulence_{t}", {"turbulence": t}) for t in ROBUST_TURBULENCE]
    return out



def robust_suite(alpha=40.0, model="unsteady", controllers=DEFAULT_CONTROLLERS.split(","), grid=15,
                 test_n=TEST_N, test_seed=TEST_SEED, seed=0, log=print, trust_pickle=False) -> dict:
    """Every controller, designed (or trained) on the nominal plant, flown on each condition.

    Per condition and controller: the success rate and departure rate on the random test set
    (``test_n`` START starts, seed ``test_seed``) and the task attraction fraction on the
    ``grid × grid`` (β, p) lattice of ``eval.py``. Noise and gusts are seeded (``seed`` for
    the lattice flights, ``seed + 1`` for the test set), the same for every controller. In the
    turbulence rows the gusts are larger than the 1° recovery box, so success and attraction
    say nothing there: those rows report the ride quality instead, the departure rate and the
    RMS of β and φ over the last :data:`~highalpha_env.analysis.ride.RIDE_WINDOW_S` s of the test
    flights that did not depart (:func:`highalpha_env.analysis.ride.ride_quality`).

    Returns
    -------
    dict
        ``{"suite": "robust", "alpha", "model", "grid", "slice", "test_set", "dt", "conditions":
        [{"name", "options", "controllers": {name: {"success_rate", "attraction_fraction",
        "departure_rate", "mean_recovery_s", "rms_deflection_deg"} | {"error"}}}, ...]}``, a
        turbulence row's controllers ``{"departure_rate", "ride_beta_rms_deg", "ride_phi_rms_deg",
        "rms_deflection_deg"}``; ``"ride_window_s"`` (docs/design.md, "Robustness suite").
    """
    nominal = make_core(model, alpha)
    sl = lattice(nominal, "beta,p", grid)
    built = build_all(controllers, nominal, trust_pickle=trust_pickle)
    x_test = test_starts(nominal, test_n, test_seed)
    out = {"suite": "robust", "alpha": float(alpha), "model": model, "grid": sl.grid, "slice": list(sl.names),
           "test_set": test_set_json(test_n, test_seed), "dt": nominal.dt, "seed": int(seed),
           "ride_window_s": RIDE_WINDOW_S, "conditions": []}
    keys = ("success_rate", "attraction_fraction", "departure_rate", "mean_recovery_s", "rms_deflection_deg")
    ride_keys = RIDE_KEYS + ("rms_deflection_deg",)
    for cname, opts in robust_conditions():
        t0 = time.perf_counter()
        core = make_core(model, alpha, **opts)
        row = {"name": cname, "options": opts, "controllers": {}}
        for label, pol in built.items():
            if isinstance(pol, Exception):
                row["controllers"][label] = {"error": str(pol)}
                continue
            turb = "turbulence" in opts
            figs, _ = scorecard(pol, core, sl, x_test, seed=seed, ride=turb)
            row["controllers"][label] = {k: figs[k] for k in (ride_keys if turb else keys)}
        out["conditions"].append(row)
        log(f"{cname:>24}: " + ", ".join(f"{n} {c.get('success_rate', float('nan')):.2f}/"
                                         f"{c.get('departure_rate', float('nan')):.2f}"
                                         for n, c in row["controllers"].items())
            + f"  (success/departed; turbulence: success not scored) [{time.perf_counter() - t0:.1f} s]")
    return out
