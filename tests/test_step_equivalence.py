"""The fast step code against its definition.

The env (``HighAlphaLatDirEnv``) and the batched path (``BatchedLatDir``) run one fused step
routine built for speed (a stacked ``[x | δ0 | δ1]`` array, one matrix product per linear
step, all lags evaluated at once). These tests recompute each step independently and in
the most straightforward way: the original actuator formula with ``np.clip``, the ODE of
the public ``LateralDynamics.rhs`` with the input ramp integrated by ``scipy.integrate.solve_ivp``
(and, for the nonlinear model, a textbook RK4 on ``rhs``), the reward, departure and recovery
criteria from the documented constants. Every step starts the reference from the env's own
previous state, so each comparison is of one step and errors cannot hide in a drift.
"""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from highalpha_env.actuators import Actuators
from highalpha_env.dynamics import LateralDynamics, SideslipRangeError
from highalpha_env.env import DEPARTURE, RECOVERY, REWARD, BatchedLatDir, HighAlphaLatDirEnv

MODELS = ("unsteady", "derivative", "nonlinear")
LIM = np.radians([DEPARTURE["beta_deg"], DEPARTURE["p_dps"], DEPARTURE["r_dps"], DEPARTURE["phi_deg"]])
BOX = np.radians([RECOVERY["beta_deg"], RECOVERY["p_dps"], RECOVERY["r_dps"]])
DMAX, RATE = math.radians(20.0), math.radians(50.0)

# Tolerances (states are O(0.1–1) rad, rad/s):
# - linear models: the env uses the exact discretisation, so it differs from the ODE solution only
#   by rounding (measured ~1e-16) plus solve_ivp's own error (DOP853, rtol 1e-13: ~1e-13 per unit
#   state). 1e-12 leaves a margin of 10; a real defect (a wrong matrix, a zero- instead of a
#   first-order hold of the input ramp: B Δδ dt/2 ~ 1e-5) is orders of magnitude larger.
# - nonlinear model: RK4 itself. Against a textbook RK4 on the public rhs the env may differ only
#   in the order of floating-point sums (measured ~1e-17): 1e-13. Against solve_ivp, RK4's local
#   truncation error O(dt^5) (measured ~4e-9 at dt = 0.02 s where τ(|β|) bends): 1e-7; a wrong
#   stage input or weight would give O(dt^2–dt^3) ≥ 1e-5.
ATOL_ODE_LINEAR, ATOL_RK4, ATOL_ODE_RK4 = 1e-12, 1e-13, 1e-7


def reference_actuator(d, cmd, dt):
    """The rate-limited actuator as first written: clip the command, clip the move, clip again."""
    target = np.clip(cmd, -DMAX, DMAX)
    return np.clip(d + np.clip(target - d, -RATE * dt, RATE * dt), -DMAX, DMAX)


def reference_state(dyn, x0, d0, d1, dt):
    """x after dt from x0 under the input ramp d0 -> d1: the ODE of the public rhs, by solve_ivp."""
    u = lambda t: d0 + (d1 - d0) * (t / dt)  # noqa: E731
    sol = solve_ivp(lambda t, y: dyn.rhs(y[None], u(t))[0], (0.0, dt), x0, method="DOP853",
                    rtol=1e-13, atol=1e-16)
    assert sol.success
    return sol.y[:, -1]


def textbook_rk4(dyn, x0, d0, d1, h):
    f = lambda x, u: dyn.rhs(x[None], u)[0]  # noqa: E731
    um = 0.5 * (d0 + d1)
    k1 = f(x0, d0)
    k2 = f(x0 + 0.5 * h * k1, um)
    k3 = f(x0 + 0.5 * h * k2, um)
    k4 = f(x0 + h * k3, d1)
    return x0 + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def reference_reward(x, d, dt):
    c = np.sum((x[:4] / LIM) ** 2) + REWARD["control"] * np.sum((d / DMAX) ** 2)
    return -(dt / 30.0) * c


def recovery_by_definition(inside, dt):
    """(is_success, recovery_time_s) at the last sample from the per-sample 'inside the box' flags."""
    if not inside[-1]:
        return False, math.inf
    j = len(inside) - 1
    while j > 0 and inside[j - 1]:
        j -= 1
    held = (len(inside) - 1 - j) * dt >= RECOVERY["hold_s"] - 1e-9
    return held, (j * dt if held else math.inf)


def check_episode(env, x0, actions):
    """Step ``env`` from ``x0`` with ``actions(k)``, checking every step against the definitions.

    Returns the per-sample 'inside the recovery box' flags and whether the episode departed.
    """
    core, dyn, dt = env.core, env.dyn, env.dt
    obs, info = env.reset(options={"x0": x0})
    x, d = info["state"].copy(), np.zeros(2)
    inside = [bool(np.all(np.abs(x[:3]) <= BOX))]
    for k in range(400):
        a = np.asarray(actions(k), dtype=np.float32)  # what a Box(float32) action is
        obs, r, term, trunc, info = env.step(a)
        cmd = np.zeros(2)
        cmd[list(core.input_indices)] = a.astype(float) * DMAX
        np.testing.assert_allclose(np.radians(info["commands_deg"]), cmd, rtol=1e-15, atol=1e-17)
        d_ref = reference_actuator(d, cmd, dt)
        d1 = obs[4:]  # the applied deflection, rad (exact; info has it in degrees)
        np.testing.assert_allclose(np.radians(info["actuators_deg"]), d1, rtol=1e-15, atol=0)
        # the env's actuator returns the target exactly when it is within reach (no d + (t - d)):
        # the same as the clip formula up to one rounding (|δ| ≤ 0.35 rad: 1 ulp ≤ 5.6e-17)
        np.testing.assert_allclose(d1, d_ref, rtol=0, atol=1e-16)
        x1 = info["state"]
        if dyn.aero.is_nonlinear:
            np.testing.assert_allclose(x1, textbook_rk4(dyn, x, d, d1, dt), rtol=0, atol=ATOL_RK4)
            if k % 10 == 0 or term:  # solve_ivp is slow: every 10th step, and the last
                np.testing.assert_allclose(x1, reference_state(dyn, x, d, d1, dt), rtol=0, atol=ATOL_ODE_RK4)
        else:
            np.testing.assert_allclose(x1, reference_state(dyn, x, d, d1, dt), rtol=0, atol=ATOL_ODE_LINEAR)
        # observation, reward, departure, recovery from the definitions, on the env's own state
        np.testing.assert_array_equal(obs[:4], x1[:4])
        departed = bool(np.any(np.abs(x1[:4]) > LIM))
        assert term is departed and trunc is False
        assert r == pytest.approx(reference_reward(x1, d1, dt) - REWARD["departure_penalty"] * departed,
                                  rel=1e-12, abs=1e-15)
        inside.append(bool(np.all(np.abs(x1[:3]) <= BOX)))
        ok, t_rec = recovery_by_definition(inside, dt)
        assert info["is_success"] is (ok and not departed)
        want = t_rec if ok and not departed else math.inf
        assert info["recovery_time_s"] == want or info["recovery_time_s"] == pytest.approx(want, abs=1e-12)
        x, d = x1.copy(), d1
        if term:
            return inside, True
    return inside, False


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("inputs", ["tv,aileron", "aileron"])
def test_env_step_is_the_documented_step(model, inputs):
    env = HighAlphaLatDirEnv(model=model, inputs=inputs)
    shape = env.action_space.shape
    rng = np.random.default_rng(3)
    # in the box and held there (recovered after 2 s), then random actions: with the thrust vector
    # they kick the state out of the box (the weak elevons at 40° alone may not)
    inside, departed = check_episode(env, {"beta": math.radians(0.5)},
                                     lambda k: np.zeros(shape) if k < 110 else rng.uniform(-1, 1, shape))
    held = [recovery_by_definition(inside[:j + 1], env.dt)[0] for j in range(len(inside))]
    assert any(held) and not departed and len(inside) == 401
    assert not held[-1] or inputs == "aileron"
    # banked near the limit and rolling outwards (bank has no restoring moment): departs
    inside, departed = check_episode(env, {"phi": math.radians(59.0), "p": 0.3}, lambda k: rng.uniform(-1, 1, shape))
    assert departed


@pytest.mark.parametrize("model", MODELS)
def test_batched_rows_are_the_documented_step_and_freeze_at_departure(model):
    b = BatchedLatDir(model=model, observe="full")
    dyn, dt, N = b.dyn, b.dt, 50
    rng = np.random.default_rng(7)
    x0 = np.zeros((N, b.n))
    x0[:, 0] = np.radians(np.linspace(-24.5, 24.5, N))
    x0[:, 1:4] = rng.uniform(-0.05, 0.05, (N, 3))
    x0[0, 0] = math.radians(26.0)  # starts departed: frozen from the start
    x0[1:6, 3] = np.radians([59.0, -59.0, 58.5, -58.0, 59.5])  # banked near the limit, rolling
    x0[1:6, 1] = np.sign(x0[1:6, 3]) * 0.3                      # outwards: they depart in the run
    b.reset(x0)
    X, D, done = x0.copy(), np.zeros((N, 2)), b.done.copy()
    assert done.tolist() == [True] + [False] * (N - 1)
    for k in range(12):
        a = rng.uniform(-1, 1, (N, 2))
        obs, r, term, trunc, info = b.step(a)
        D1 = np.where(done[:, None], D, reference_actuator(D, a * DMAX, dt))
        np.testing.assert_allclose(obs[:, b.n:], D1, rtol=0, atol=1e-16)  # observe="full": (x, δ)
        np.testing.assert_allclose(np.radians(info["actuators_deg"]), obs[:, b.n:], rtol=1e-15, atol=0)
        D1 = obs[:, b.n:].copy()
        for i in range(N):
            if done[i]:  # frozen: state, deflection kept, reward 0, still terminated
                np.testing.assert_array_equal(info["state"][i], X[i])
                assert r[i] == 0.0 and term[i] and not info["is_success"][i]
                continue
            ref = (textbook_rk4(dyn, X[i], D[i], D1[i], dt) if model == "nonlinear"
                   else reference_state(dyn, X[i], D[i], D1[i], dt))
            np.testing.assert_allclose(info["state"][i], ref, rtol=0,
                                       atol=ATOL_RK4 if model == "nonlinear" else ATOL_ODE_LINEAR)
            x1 = info["state"][i]
            dep = bool(np.any(np.abs(x1[:4]) > LIM))
            assert term[i] == dep
            assert r[i] == pytest.approx(reference_reward(x1, D1[i], dt) - REWARD["departure_penalty"] * dep,
                                         rel=1e-12, abs=1e-15)
        np.testing.assert_array_equal(obs[:, :b.n], info["state"])
        X, D, done = info["state"].copy(), D1, term.copy()
    assert 1 < done.sum() < N, "some rows departed during the run, others did not"


def test_returned_arrays_and_state_views_are_not_changed_by_later_steps():
    b = BatchedLatDir(model="nonlinear")
    b.reset(np.full((3, 6), 0.01))
    x_view, d_view = b.x, b.delta
    obs, r, term, trunc, info = b.step(np.full((3, 2), 0.5))
    kept = [a.copy() for a in (x_view, d_view, obs, r, term, *info.values())]
    for _ in range(5):
        b.step(np.full((3, 2), -0.5))
    for a, c in zip((x_view, d_view, obs, r, term, *info.values()), kept):
        np.testing.assert_array_equal(a, c)
    env = HighAlphaLatDirEnv()
    env.reset(seed=0)
    o, _, _, _, i = env.step(np.array([0.3, -0.3], np.float32))
    kept = (o.copy(), i["state"].copy(), i["actuators_deg"].copy())
    env.step(np.array([-1.0, 1.0], np.float32))
    for a, c in zip((o, i["state"], i["actuators_deg"]), kept):
        np.testing.assert_array_equal(a, c)


def test_actuator_step_matches_the_clip_formula_to_one_rounding():
    act = Actuators.from_degrees(20.0, 50.0)
    rng = np.random.default_rng(0)
    for dt in (0.005, 0.02, 0.1):
        d = rng.uniform(-1, 1, (5000, 2)) * DMAX
        d[:50] = DMAX * np.sign(d[:50])
        c = rng.uniform(-1.5, 1.5, (5000, 2)) * DMAX
        new = act.step(d, c, dt)
        np.testing.assert_allclose(new, reference_actuator(d, c, dt), rtol=0, atol=1e-16)
        assert np.all(np.abs(new) <= DMAX)
        reach = np.abs(np.clip(c, -DMAX, DMAX) - d) <= RATE * dt
        np.testing.assert_array_equal(new[reach], np.clip(c, -DMAX, DMAX)[reach])  # exactly the target


def test_nonlinear_lags_evaluated_together_equal_one_call_per_lag():
    dyn = LateralDynamics(aero="nonlinear")
    assert dyn._nl_stacked is not None  # the fast path is the one in use
    rng = np.random.default_rng(1)
    x = rng.normal(scale=0.2, size=(200, 6))
    x[:, 0] = np.radians(rng.uniform(-30, 30, 200))
    dx = dyn.rhs(x, rng.normal(size=(200, 2)))
    for j, g in enumerate(dyn._nl, start=4):
        np.testing.assert_array_equal(dx[:, j], g.rate_hat(x[:, 0], x[:, j]) / dyn._hat)


def test_empty_batch():
    for model in MODELS:
        dyn = LateralDynamics(aero=model)
        assert dyn.rhs(np.zeros((0, dyn.n)), np.zeros((0, 2))).shape == (0, dyn.n)
        assert dyn.stepper(0.02).step(np.zeros((0, dyn.n)), np.zeros((0, 2)), np.zeros((0, 2))).shape == (0, dyn.n)
        b = BatchedLatDir(model=model)
        assert b.reset(np.zeros((0, b.n))).shape == (0, 6)
        obs, r, term, trunc, info = b.step(np.zeros((0, 2)))
        assert obs.shape == (0, 6) and r.shape == term.shape == (0,) and info["state"].shape == (0, b.n)


def test_stepper_raises_for_a_stage_outside_the_tables_like_the_stage_by_stage_check():
    dyn = LateralDynamics(aero="nonlinear")
    step = dyn.stepper(0.02)
    u = np.zeros((1, 2))
    inside = np.array([[math.radians(29.9), 0.0, 0.0, 0.0, 0.0, 0.0]])
    leaving = np.array([[math.radians(29.9), 3.0, 0.0, 0.0, 0.0, 0.0]])  # dβ/dt > 0: stage 2 is beyond 30°
    np.testing.assert_allclose(step.step(inside, u, u)[0], textbook_rk4(dyn, inside[0], u[0], u[0], 0.02),
                               rtol=0, atol=ATOL_RK4)
    with pytest.raises(SideslipRangeError) as ours:
        step.step(np.vstack((inside, leaving)), np.zeros((2, 2)), np.zeros((2, 2)))
    with pytest.raises(SideslipRangeError) as textbook:  # the textbook RK4 on rhs stops at the same stage
        textbook_rk4(dyn, leaving[0], u[0], u[0], 0.02)
    assert str(ours.value).split(" (row")[0] == str(textbook.value).split(" (row")[0]
    assert "(row 1)" in str(ours.value)
    with pytest.raises(SideslipRangeError, match="row 0"):
        step.step(np.array([[math.radians(30.5), 0, 0, 0, 0, 0]]), u, u)
