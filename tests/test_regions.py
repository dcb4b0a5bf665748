"""The paper's Fig. 10–11 findings (P1–P4), unsteady model at α0 = 40° unless said.

Each finding is tested in the convention where the paper's statement is meant (README,
"Controllability and attraction regions"): the convergence criterion (the paper's domain of
attraction: saturated closed loop, 10 × its slowest time constant, no envelope), a developed
sideslip (lag states quasi-steady) and the auto window (1.3 × the controllable region's
extent per axis), on a 21 × 21 lattice unless said: one cell is 1/16 of the region's width, so
ratios well beyond one boundary row are what the assertions rest on.
"""

import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy

from agents.linear import LinearPolicy, LQRPolicy, PolePlacementPolicy, ZeroPolicy, min_energy_lqr, place_gain
from agents.registry import make_controller
from highalpha_env.analysis.regions import (Slice, attraction_mask, auto_bounds, controllable_mask,
                                            convergence_horizon, coverage, outside_count)
from highalpha_env.analysis.cases import run_regions
from highalpha_env.dynamics import LateralDynamics
from highalpha_env.rollout import fly, make_core

GRID = 21
#: the defaults of ``highalpha regions``: the convention in which the paper's figures are drawn
LAG = "quasi-steady"


@pytest.fixture(scope="module")
def core():
    """Without the departure envelope: the paper's convergence criterion."""
    return make_core("unsteady", 40.0, envelope=False)


def _slice(core, names, grid=GRID, lag=LAG, inputs="tv,aileron", rate_limits=True):
    return Slice.make(names, auto_bounds(core.dyn, names, inputs, rate_limits, lag), grid, core.state_names, lag)


@pytest.fixture(scope="module")
def masks(core):
    out = {}
    for sl in ("beta,p", "beta,r"):
        s = _slice(core, sl)
        out[sl] = {"slice": s, "ctrl": controllable_mask(core.dyn, s, "tv,aileron", True)}
        for name in ("lqr", "place"):
            out[sl][name] = attraction_mask(make_controller(name, core), core, s, "convergence")
    return out


def test_auto_window_holds_the_boundary(core, masks):
    """``--bounds auto``: the controllable region is bounded inside the window (the boundary is
    in the picture), so fractions, areas and coverage mean something."""
    for sl in ("beta,p", "beta,r"):
        c = masks[sl]["ctrl"].reshape(GRID, GRID)
        assert 0.2 < c.mean() < 0.9
        assert c[GRID // 2, GRID // 2] and not c[0, 0] and not c[-1, -1]  # trim inside, corners outside


def test_P1_thrust_vectoring_enlarges_the_controllable_region(core):
    """Paper Fig. 10a: aileron alone controls a small region, thrust vectoring expands it (≥ 3×).
    Areas in the same window, the one that holds the TV + aileron region."""
    s = _slice(core, "beta,p", 41)
    both = controllable_mask(core.dyn, s, "tv,aileron", True).sum()
    ail = controllable_mask(core.dyn, s, "aileron", True).sum()
    assert 0 < ail < 0.4 * both
    assert both >= 3.0 * ail


def test_P2_rate_limit_shrinks_the_region_only_a_little(core):
    """Paper Fig. 10b: the 50°/s rate limit shrinks the TV + aileron region by less than 25 %,
    (β, r), in a window that holds the larger (amplitude-only) region."""
    s = _slice(core, "beta,r", 41, rate_limits=False)
    amp = controllable_mask(core.dyn, s, "tv,aileron", False).mean()
    rated = controllable_mask(core.dyn, s, "tv,aileron", True).mean()
    assert amp < 0.9, "the boundary must be inside the slice for the comparison to mean anything"
    assert rated <= amp + 1.0 / 41
    assert rated >= 0.75 * amp


@pytest.mark.parametrize("sl", ["beta,p", "beta,r"])
def test_P3_lqr_region_much_larger_than_pole_placement(masks, sl):
    """Paper Fig. 10c,d: the minimum-energy LQR's domain of attraction ≫ pole placement's (≥ 2×)."""
    m = masks[sl]
    assert m["lqr"].sum() >= 2.0 * max(m["place"].sum(), 1)


@pytest.mark.parametrize("name", ["lqr", "place"])
@pytest.mark.parametrize("sl", ["beta,p", "beta,r"])
def test_nothing_converges_from_outside_the_controllable_region(core, masks, sl, name):
    """Consistency in the same lag-start convention: no controller converges from outside the
    open-loop controllable region (tolerance one lattice cell, :func:`outside_count`). The
    region is bounded in the auto window, so the check bites (a map attracting everything
    would count > 20 % of the lattice)."""
    m = masks[sl]
    assert outside_count(np.ones_like(m["ctrl"]), m["ctrl"], GRID) > 0.2 * GRID ** 2
    assert outside_count(m[name], m["ctrl"], GRID) == 0


def test_nothing_converges_from_outside_in_the_sudden_sideslip_convention():
    """The same check with the lag states at zero: there the TV region is ±200° along β, so it
    is checked with the aileron alone, whose region is bounded in the window."""
    core = make_core("unsteady", 40.0, inputs="aileron", envelope=False)
    s = _slice(core, "beta,p", GRID, "zero", inputs="aileron")
    ctrl = controllable_mask(core.dyn, s, "aileron", True)
    assert 0.2 < ctrl.mean() < 0.9
    for name in ("lqr", "place"):
        att = attraction_mask(make_controller(name, core), core, s, "convergence")
        assert outside_count(att, ctrl, GRID) == 0, name


@pytest.fixture(scope="module")
def derivative_maps():
    """The derivative model (state measured, no estimator) in its own auto window (the region's
    extent, clipped to where the model is valid: β ±90°, the rates of ``rate_limits_valid``)."""
    d = make_core("derivative", 40.0, envelope=False)
    out = {}
    for sl in ("beta,p", "beta,r"):
        s = Slice.make(sl, auto_bounds(d.dyn, sl), GRID, d.state_names, "zero")
        out[sl] = {"slice": s, "ctrl": controllable_mask(d.dyn, s, "tv,aileron", True),
                   "lqr": attraction_mask(make_controller("lqr", d), d, s, "convergence")}
    return out


def test_P4_lqr_covers_the_derivative_models_region_beta_p(core, masks, derivative_maps):
    """Paper: with the state measured (derivative model, no estimator) the LQR covers the
    controllable region (≥ 95 %); the unsteady model, whose lag states the Kalman estimator
    must reconstruct, covers less.

    (β, p): the derivative model's region reaches |p| ≈ 19 000°/s (p̂ ≈ 35), beyond the
    validity clip (468°/s): it fills its valid window, the boundary cannot be in the picture,
    and the coverage is the LQR's attraction over the whole window (which can fail: in the
    (β, r) window Bryson's LQR covers 41 % of the region)."""
    m = derivative_maps["beta,p"]
    assert m["ctrl"].all()
    cover_d = coverage(m["lqr"], m["ctrl"])
    assert cover_d >= 0.95
    assert coverage(masks["beta,p"]["lqr"], masks["beta,p"]["ctrl"]) < cover_d


@pytest.mark.xfail(strict=True, reason="P4 fails in (β, r): the derivative model's LQR covers 88 % of its "
                                       "region (21 × 21; 86.6 % on 41 × 41), missing a band at its edge (README)")
def test_P4_lqr_covers_the_derivative_models_region_beta_r(derivative_maps):
    """(β, r): the derivative model's region is bounded inside its valid window (|r| ≈ 425°/s
    at β = 0, the window ±537°/s), so the boundary is in the picture and the coverage means
    what the paper says. The paper's ≥ 95 % does not hold here (xfail, strict: a fix shows)."""
    m = derivative_maps["beta,r"]
    assert 0.2 < m["ctrl"].mean() < 0.9
    assert coverage(m["lqr"], m["ctrl"]) >= 0.95


def test_convergence_class_is_stable_when_the_horizon_doubles(core, masks):
    """A marginal point changes class by at most one lattice cell when the horizon doubles:
    every point whose class differs between H and 2 H lies on the boundary of the H map
    (it has a 4-neighbour of the other class). A criterion that still depended on the flight
    time (a slow drift judged too early) would move the boundary by several cells."""
    s = masks["beta,p"]["slice"]
    for name in ("lqr", "place"):
        pol = make_controller(name, core)
        H = convergence_horizon(pol, core)
        m1 = masks["beta,p"][name].reshape(GRID, GRID)
        m2 = attraction_mask(pol, core, s, "convergence", horizon_s=2 * H).reshape(GRID, GRID)
        edge = np.zeros_like(m1)
        edge[1:, :] |= m1[1:, :] != m1[:-1, :]
        edge[:-1, :] |= m1[:-1, :] != m1[1:, :]
        edge[:, 1:] |= m1[:, 1:] != m1[:, :-1]
        edge[:, :-1] |= m1[:, :-1] != m1[:, 1:]
        assert not np.any((m1 != m2) & ~edge), name


def test_horizon_is_ten_slowest_time_constants(core):
    """The horizon follows the controller's slowest closed-loop eigenvalue (design model,
    separation principle: A − BK and A − LC)."""
    pol = make_controller("lqr", core)
    lam = np.concatenate([np.linalg.eigvals(core.dyn.A - core.dyn.B @ pol.K),
                          np.linalg.eigvals(core.dyn.A - pol.L @ np.eye(4, core.n))])
    assert convergence_horizon(pol, core) == pytest.approx(10.0 / np.min(-lam.real), abs=core.dt)
    with pytest.raises(ValueError, match="not asymptotically stable"):  # u = 0: the divergence stays
        convergence_horizon(LinearPolicy(core, np.zeros_like(pol.K), pol.L), core)
    with pytest.raises(ValueError, match="exposes no gain K"):
        convergence_horizon(make_controller("none", core), core)


def test_criterion_needs_the_matching_core(core):
    s = _slice(core, "beta,p", 5)
    with pytest.raises(ValueError, match="needs a core built with envelope=True"):
        attraction_mask(make_controller("lqr", core), core, s, "task")


def test_estimator_start_zero_shows_the_policy_trim_first():
    """``estimator_start="zero"``: the estimator's first estimate is the trim, so its first
    command is zero; ``"measured"`` commands from the measured state at once."""
    core = make_core("unsteady", 40.0)
    pol = make_controller("lqr", core)
    x0 = np.zeros((1, core.n))
    x0[0, 0] = np.radians(5.0)
    cmd = {}
    for start in ("measured", "zero"):
        f = fly(pol, core, x0, 0.1, estimator_start=start, record=True)
        cmd[start] = f.history["commands_deg"][0, 0]
    assert np.all(cmd["zero"] == 0.0) and np.any(np.abs(cmd["measured"]) > 0.1)
    with pytest.raises(ValueError, match="estimator_start"):
        fly(pol, core, x0, 0.1, estimator_start="trim")


def test_min_energy_lqr_mirrors_the_unstable_poles_only(ac):
    dyn = LateralDynamics(ac, "unsteady", 40.0)
    K, P = min_energy_lqr(dyn.A, dyn.B)
    # the Q = 0 Riccati equation holds
    res = dyn.A.T @ P + P @ dyn.A - P @ dyn.B @ dyn.B.T @ P
    assert np.abs(res).max() < 1e-9 * max(1.0, np.abs(P).max())
    ol = np.linalg.eigvals(dyn.A)
    want = np.sort_complex(np.where(ol.real > 0, -ol.conj(), ol))
    # u = −K x (python-control's convention): the closed loop is A − B K
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(dyn.A - dyn.B @ K)), want, atol=1e-8)


def test_pole_placement_places_the_paper_poles(core):
    pol = PolePlacementPolicy(core)
    got = np.sort_complex(np.linalg.eigvals(core.dyn.A - core.dyn.B @ pol.K))
    want = np.sort_complex(np.array([-0.49 + 2.1j, -0.49 - 2.1j, -1.41, -0.02, -1.202, -1.825]))
    np.testing.assert_allclose(got, want, atol=1e-6)


def test_bad_poles_raise(ac):
    dyn = LateralDynamics(ac, "unsteady", 40.0)
    with pytest.raises(ValueError, match="repeated 3 times, more than rank B = 2"):
        place_gain(dyn.A, dyn.B, [-1, -1, -1, -2, -3, -4])
    with pytest.raises(ValueError, match="need 6 poles"):
        place_gain(dyn.A, dyn.B, [-1, -2])
    with pytest.raises(ValueError, match="no complex conjugate"):
        place_gain(dyn.A, dyn.B, [-1 + 1j, -1, -2, -3, -4, -5])
    with pytest.raises(ValueError, match="poles|controllable"):  # B = 0: nothing can be placed
        place_gain(dyn.A, np.zeros_like(dyn.B), [-1, -2, -3, -4, -5, -6])


@pytest.mark.parametrize("bad,msg", [
    (dict(slice_="beta,q"), "must name two different states"),
    (dict(slice_="beta,beta"), "must name two different states"),
    (dict(grid=2), "grid = 2 must be an integer >= 3"),
    (dict(alpha=60.0), "outside the aerodynamic tables"),
    (dict(controller="pid"), "unknown controller 'pid'"),
    (dict(criterion="recovery"), "criterion = 'recovery'; allowed: convergence, task"),
    (dict(lag_start="developed"), "lag_start = 'developed'; allowed: zero, quasi-steady"),
    (dict(estimator_start="trim"), "estimator_start = 'trim'; allowed: measured, zero"),
    (dict(bounds="wide"), "bounds = 'wide'; allowed: auto, envelope"),
])
def test_regions_bad_input(bad, msg):
    kw = dict(alpha=40.0, model="unsteady", controller="lqr", slice_="beta,p", grid=5)
    kw.update(bad)
    with pytest.raises(ValueError, match=msg):
        run_regions(**kw)


def test_regions_json_shape():
    out = run_regions(40.0, "unsteady", "place", "tv,aileron", "beta,r", 5, True, bounds="envelope",
                      criterion="task", lag_start="zero")
    assert set(out) >= {"alpha", "model", "controller", "inputs", "slice", "bounds", "grid",
                        "controllable_fraction", "attraction_fraction", "attracted_outside_controllable",
                        "criterion", "lag_start", "estimator_start", "horizon_s", "controllable_area",
                        "attraction_area", "area_units", "coverage"}
    assert out["inputs"] == ["tv", "aileron"] and out["slice"] == ["beta", "r"]
    assert out["bounds"] == {"beta_deg": [-25.0, 25.0], "r_dps": [-60.0, 60.0]}
    assert (out["criterion"], out["lag_start"], out["horizon_s"]) == ("task", "zero", 30.0)
    assert out["area_units"] == "deg*deg/s"
    # areas are fractions of the window's area (50° × 120°/s)
    assert out["controllable_area"] == pytest.approx(out["controllable_fraction"] * 50 * 120)
    assert out["attraction_area"] == pytest.approx(out["attraction_fraction"] * 50 * 120)
    assert 0 <= out["attraction_fraction"] <= out["controllable_fraction"] <= 1


def test_regions_defaults_are_the_papers_convention():
    """All defaults: convergence criterion, developed sideslip, estimator at the measured
    states, a window holding the boundary (controllable fraction < 1)."""
    out = run_regions(40.0, "unsteady", "lqr", grid=5)
    assert (out["criterion"], out["lag_start"], out["estimator_start"]) == ("convergence", "quasi-steady", "measured")
    assert out["horizon_s"] > 300.0  # 10 × the slow spiral root the minimum-energy LQR keeps
    assert out["controllable_fraction"] < 1.0 and out["bounds"]["beta_deg"][1] < 25.0


def test_policies_work_through_sb3_evaluate_policy():
    """SB3's evaluate_policy threads the estimator state (explicit state/episode_start): the
    stabilisers recover START episodes that the open loop loses (every open-loop episode departs,
    penalty −4.2). On delta65 v2 ``lqr-bryson`` recovers 92.5 % of START (eval.py's 200 starts), so
    at least 5 of 8 episodes (a binomial miss below 0.3 %); a broken state thread departs in all."""
    import gymnasium as gym
    import highalpha_env  # noqa: F401
    from stable_baselines3.common.monitor import Monitor
    env = Monitor(gym.make("HighAlphaLatDir-v0", alpha0=40.0))
    returns = {}
    for name, pol in (("none", ZeroPolicy(env)), ("lqr-bryson", LQRPolicy(env, weights="bryson")),
                      ("place", PolePlacementPolicy(env))):
        env.reset(seed=11)
        returns[name], _ = evaluate_policy(pol, env, n_eval_episodes=8, deterministic=True,
                                           return_episode_rewards=True)
    recovered = {k: sum(r > -4.0 for r in v) for k, v in returns.items()}
    assert recovered["none"] == 0
    assert recovered["lqr-bryson"] >= 5 and recovered["place"] >= 1, recovered


def test_linear_policy_memory_is_the_explicit_state():
    """The estimator lives in the returned state, not in the object: a flight interleaved with
    another flight of the same policy equals the flight flown alone, and episode_start
    restarts only its rows."""
    core = make_core("unsteady", 40.0)
    pol = LQRPolicy(core, weights="bryson")
    rng = np.random.default_rng(5)
    obs = rng.normal(0, 0.05, (8, 3, 6))
    alone = []
    st = None
    for k in range(8):
        a, st = pol.predict(obs[k], state=st)
        alone.append(a)
    st1 = st2 = None
    for k in range(8):  # the same flight interleaved with another
        a1, st1 = pol.predict(obs[k], state=st1)
        _, st2 = pol.predict(obs[7 - k], state=st2)
        np.testing.assert_array_equal(a1, alone[k])
    # a restarted row forgets its estimate, the others keep theirs
    _, st_r = pol.predict(obs[0], state=st, episode_start=np.array([True, False, False]))
    np.testing.assert_allclose(st_r[0][0, :4], obs[0][0, :4])
    np.testing.assert_array_equal(st_r[0][0, 4:], 0.0)
    assert not np.allclose(st_r[0][1, 4:], 0.0)
    with pytest.raises(ValueError, match="state holds 3 rows, the observation 2"):
        pol.predict(obs[0, :2], state=st)


def test_estimator_start_measured_or_zero():
    """At a start the estimate is the measurement (lag states 0) or zero: the first command is
    −K x̂ with that x̂ (0 for a zero estimate), and the zero start converges to the measured one."""
    core = make_core("unsteady", 40.0)
    obs = core.reset(np.array([[0.2, 0.1, -0.05, 0.02, 0.0, 0.0]]))
    meas = LQRPolicy(core, weights="bryson")
    zero = LQRPolicy(core, weights="bryson", estimator_start="zero")
    a_m, _ = meas.predict(obs)
    a_z, st = zero.predict(obs)
    want = np.clip(-(meas.K[:, :4] @ obs[0, :4]) / core.command_scale_rad, -1, 1)
    np.testing.assert_allclose(a_m[0], want, rtol=1e-6)
    np.testing.assert_array_equal(a_z, 0.0)
    _, st_m = meas.predict(core.reset(np.array([[0.2, 0.1, -0.05, 0.02, 0.0, 0.0]])))
    err0 = np.abs(st[0] - st_m[0]).max()
    for _ in range(250):  # 5 s of both estimators on the same open-loop flight
        obs, *_ = core.step(np.zeros((1, 2)))
        _, st = zero.predict(obs, state=st)
        _, st_m = meas.predict(obs, state=st_m)
    assert np.abs(st[0] - st_m[0]).max() < 0.01 * err0  # the estimators forget their start
    with pytest.raises(ValueError, match="estimator_start 'hot'"):
        LQRPolicy(core, estimator_start="hot")


class _Biased:
    """``lqr-bryson`` plus a constant command offset: its closed loop settles at a fixed point a
    little off trim (state norm ~1e-3, inside the ball), as a learned policy whose output at
    trim is not exactly zero does."""

    def __init__(self, inner, bias):
        self.inner, self.bias = inner, bias

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        a, s = self.inner.predict(obs, state=state, episode_start=episode_start, deterministic=deterministic)
        return a + self.bias, s


def test_a_fixed_point_inside_the_ball_converges_whatever_rounding_says():
    """Every row of a loop that settles at a fixed point inside the ball has converged; with
    the shrinking test alone, rounding decided (0.6 of these 40 rows)."""
    from highalpha_env.analysis.cases import case_core
    from highalpha_env.analysis.regions import BALL, converged
    from highalpha_env.rollout import fly

    core = case_core("unsteady", 40.0, criterion="convergence")
    policy = _Biased(make_controller("lqr-bryson", core), 0.002)
    rng = np.random.default_rng(1)
    X = np.zeros((40, core.dyn.n))
    X[:, 0], X[:, 1] = np.radians(rng.uniform(-3, 3, 40)), np.radians(rng.uniform(-10, 10, 40))
    H = 60.0
    k_before = round((H - H / 10) / core.dt)
    before = {}

    def keep(k, obs, start, action, result):
        if k + 1 == k_before:
            before["x"] = result[4]["state"].copy()

    f = fly(policy, core, X, H, norm_times_s=(H,), observer=keep)
    assert not f.departed.any() and (f.norms[:, -1] < BALL).all() and (f.norms[:, -1] > BALL / 100).all()
    assert converged(f, before["x"]).all()


def test_a_state_still_moving_inside_the_ball_and_growing_has_not_converged():
    """The at-rest branch is no loophole: a row inside the ball whose norm grew and which moved
    by twice REST over τ (a slow drift, a small limit cycle) fails; one that moved by half passes."""
    from highalpha_env.analysis.regions import REST, _converged
    from highalpha_env.rollout import _NORM_SCALE, state_norm

    x_before = np.zeros((2, 6))
    x_before[:, 0] = 0.005 * _NORM_SCALE[0]  # state norm 0.005: inside the ball
    step = np.zeros((2, 6))
    step[:, 0] = _NORM_SCALE[0] * np.array([2.0, 0.5]) * REST
    x_end = x_before + step  # grows in both rows
    verdict = _converged(np.zeros(2, bool), state_norm(x_end), x_before, x_end, None)
    assert list(verdict) == [False, True]
