"""The nonlinear MPC (agents.nmpc): hard input limits on its first decision, and a recovery on the
nonlinear plant from a start the open loop departs from."""

import math

import numpy as np
import pytest

pytest.importorskip("casadi")

from agents.nmpc import NMPCPolicy  # noqa: E402
from agents.registry import make_controller  # noqa: E402
from highalpha_env.rollout import fly, make_core  # noqa: E402


@pytest.fixture(scope="module")
def core():
    return make_core("nonlinear", 40.0)


def test_first_decision_respects_amplitude_and_rate_limits(core):
    # a large start (β 20°, p 30°/s) with the aileron already near its stop: the plan wants more
    # than the actuators give, so the limits bind; the planned deflection one period ahead must
    # stay within 20° and within 50°/s · 0.1 s of the applied deflection
    pol = NMPCPolicy(core)
    d0 = np.radians([3.0, -18.0])
    obs = np.array([math.radians(20.0), math.radians(30.0), 0.0, 0.0, *d0])
    act, state = pol.predict(obs[None])
    n = core.n
    plan0, plan1 = state[0, n:n + 2], state[0, n + 2:n + 4]
    np.testing.assert_allclose(plan0, d0)
    step = np.abs(plan1 - d0)
    assert np.all(np.abs(plan1) <= math.radians(20.0) + 1e-9), np.degrees(plan1)
    assert np.all(step <= math.radians(50.0) * 0.1 + 1e-9), np.degrees(step)
    assert step.max() >= math.radians(50.0) * 0.1 - 1e-4 or np.abs(plan1).max() >= math.radians(20.0) - 1e-4, \
        f"no limit binds from this start (plan {np.degrees(plan1)} deg): the test does not test the limits"
    assert np.all(np.abs(act) <= 1.0)
    assert state[0, -2] >= 0.0  # the soft constraints' largest slack is reported


def test_recovers_a_mild_start_the_open_loop_departs_from(core):
    # β 4°, lag states at 0 (a sudden sideslip): inside the nonlinear recoverable set (the
    # ceiling's IPOPT finds a recovery) while the open loop departs. β 8° with the lag states
    # developed is outside what the ceiling finds recoverable, so it is not asked of the NMPC.
    x0 = np.zeros((1, core.n))
    x0[0, 0] = math.radians(4.0)
    assert fly(make_controller("none", core), core, x0).departed[0]
    fl = fly(NMPCPolicy(core), core, x0, duration_s=7.0)
    assert fl.success[0] and not fl.departed[0], (fl.recovery_time_s, fl.departure_time_s)


@pytest.mark.slow
def test_ceiling_first_recovers_a_start_the_ceiling_certifies_and_lqr_bryson_loses():
    # START draw 0 of the test set (β 7.7°, lag states 0): docs/results/nonlinear_ceiling.json
    # certifies it recoverable, lqr-bryson departs from it (docs/results/nmpc.json masks). With the
    # full state, the ceiling's plan as the first decision and real-time iterations tracking it
    # must recover it: a trim-tracking NMPC from cold guesses does not (module docstring). Breaks
    # if the reference is dropped (trim tracking), the shift or the clock is wrong, or the plan
    # is put on the wrong knots. ~20 s (one ceiling solve, ~10 s, and a 13 s flight).
    from agents.nmpc import ceiling_nmpc
    from agents.protocol import test_starts

    core = make_core("nonlinear", 40.0, observe="full")
    x0 = test_starts(core)[:1]
    assert fly(make_controller("lqr-bryson", make_core("nonlinear", 40.0)), make_core("nonlinear", 40.0),
               x0).departed[0]
    pol = ceiling_nmpc(core)
    fl = fly(pol, core, x0, duration_s=13.0)
    assert pol.stats["ceiling"] == ["recoverable"]
    assert fl.success[0] and not fl.departed[0], (fl.recovery_time_s, fl.departure_time_s)


def test_ceiling_first_needs_the_box_and_a_matching_ceiling(core):
    with pytest.raises(ValueError, match="terminal='box'"):
        NMPCPolicy(core, first="ceiling")

    class Other:  # a ceiling on other knots than this NMPC's: its plan would be misread
        T, h, K = 10.0, 0.25, 48

    pol = NMPCPolicy(make_core("nonlinear", 40.0, observe="full"), terminal="box", first="ceiling",
                     coarse_s=0.2, horizon_s=3.0, ceiling=Other())
    with pytest.raises(ValueError, match="coarse_s = 0.2 s must match"):
        pol.predict(np.zeros((1, core.n + 2)))


def test_slice_coverage_bound_stops_at_the_first_failed_probe_and_scales_as_an_area():
    """tools/nmpc_slice.py: a ray's bound is the last probe before the first failure (a later
    success from a fragile plan does not extend it), and the area bound of a uniform fraction f
    is f² of the ceiling polygon's area."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from nmpc_slice import area_bound, ray_bounds

    rows = [{"angle_deg": 90.0, "fraction": f, "success": s} for f, s in ((0.5, True), (0.75, False), (1.0, True))]
    rows += [{"angle_deg": 0.0, "fraction": f, "success": True} for f in (0.5, 1.0)]
    assert ray_bounds(rows) == {"0": 1.0, "90": 0.5}
    rays = [{"angle_deg": a, "extent": e} for a, e in ((0.0, 0.95), (45.0, 0.77), (90.0, 0.89), (135.0, 0.86))]
    assert area_bound(rays, {k: 0.6 for k in ("0", "45", "90", "135")}) == pytest.approx(0.36, rel=1e-12)
    assert area_bound(rays, {"0": 1.0, "45": 1.0, "90": 0.5, "135": 1.0}) < 1.0


def test_plan_flight_is_the_flight_the_env_flies():
    """agents.nmpc.plan_flight (the reference nmpc-ceiling tracks) must be the plant's own flight of
    a deflection history on 0.2-s knots: replayed through the env (commands = the ramp's value at
    each step's end, within the rate limit, so the actuator applies the ramp), the env's states and
    applied deflections must equal it. Breaks if the ramp is indexed a step off, the start
    deflection is dropped, or another integrator than the production Stepper is used."""
    from agents.nmpc import plan_flight

    core = make_core("nonlinear", 40.0, observe="full")
    h, K = 0.2, 15  # 3 s
    t = np.arange(K + 1) * h
    D = np.radians(np.stack([1.5 * np.sin(1.3 * t), -1.0 * np.sin(0.9 * t + 0.5)], 1))  # rates ≤ 2°/s: the rate limit never binds
    D[0] = 0.0
    x0 = np.zeros(core.n)
    x0[:4] = np.radians([1.0, 1.0, -0.5, 1.0])
    tr, X, Dr = plan_flight(core.dyn, core.dt, x0, np.zeros(2), D, h)
    assert X.shape == (K * 10 + 1, core.n) and np.allclose(tr[-1], K * h)

    class Replay:
        def __init__(self):
            self.k = 0

        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            self.k += 1
            cmd = Dr[min(self.k, len(Dr) - 1)]
            return (cmd[list(core.input_indices)] / np.asarray(core.command_scales_rad))[None], None

    fl = fly(Replay(), core, x0[None], duration_s=K * h, record=True)
    assert not fl.departed[0]
    np.testing.assert_allclose(fl.history["state"][:, 0], X, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.radians(fl.history["actuators_deg"][:, 0]), Dr, rtol=0, atol=1e-9)


@pytest.mark.slow
def test_ceiling_first_recovers_draw_14_whose_certified_plan_touches_the_bank_limit():
    # START draw 14 (β −12.7°, lag states 0): the ceiling certifies it, but its plan as flown
    # reaches |φ| = 1.0001 × 60° (inside the ceiling's re-flight tolerance, a departure in the
    # env). Measured: tracked on its knots without margins (the controller before), the NMPC
    # departed at 2.8 s; tracked as flown with neither margin (plan_margin=None,
    # limit_margin=0), at 3.9 s on the bank limit; either margin alone recovers it. ~20 s (two
    # ceiling solves and a 30 s flight of real-time iterations).
    from agents.nmpc import ceiling_nmpc
    from agents.protocol import test_starts

    core = make_core("nonlinear", 40.0, observe="full")
    x0 = test_starts(core)[14:15]
    pol = ceiling_nmpc(core)
    fl = fly(pol, core, x0)
    assert pol.stats["ceiling"] == ["recoverable"]
    assert fl.success[0] and not fl.departed[0], (fl.recovery_time_s, fl.departure_time_s)
