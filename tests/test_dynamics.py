"""Equations of motion: state space, exact discretisation, RK4, batching, actuators."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

from highalpha_env.actuators import Actuators
from highalpha_env.dynamics import LateralDynamics


def test_state_space_names_units_and_measurement(ac):
    ss = LateralDynamics(ac, "unsteady", 40.0).state_space()
    assert ss.state_names == ("beta", "p", "r", "phi", "Cl_d", "Cn_d")
    assert ss.input_names == ("delta_t", "delta_a")
    assert ss.state_units == ("rad", "rad/s", "rad/s", "rad", "-", "-")
    assert ss.A.shape == (6, 6) and ss.B.shape == (6, 2) and ss.C.shape == (4, 6) and ss.D.shape == (4, 2)
    np.testing.assert_array_equal(ss.C, np.eye(4, 6))
    ssd = LateralDynamics(ac, "derivative", 40.0, k=0.046).state_space()
    assert ssd.state_names == ("beta", "p", "r", "phi")
    np.testing.assert_array_equal(ssd.C, np.eye(4))


def test_matrix_entries_follow_eq14(ac):
    """Spot-check eq. (14) entry by entry from the aircraft data."""
    a = 35.0
    dyn = LateralDynamics(ac, "unsteady", a)
    fc, A, B = dyn.fc, dyn.A, dyn.B
    S, b, m = ac.area_m2, ac.span_m, ac.mass_kg
    q, V = fc.qbar, fc.V
    assert A[0, 0] == pytest.approx(q * S / (m * V) * ac.table("Cy_beta", a))
    assert A[0, 1] == pytest.approx(math.sin(math.radians(a)))
    assert A[0, 3] == pytest.approx(9.80665 / V * math.cos(math.radians(a)))
    assert A[1, 1] == pytest.approx(q * S * b * b / (2 * ac.Ix_kgm2 * V) * ac.table("Cl_p_att", a))
    assert A[1, 4] == pytest.approx(q * S * b / ac.Ix_kgm2)
    assert A[2, 5] == pytest.approx(q * S * b / ac.Iz_kgm2)
    assert A[3, 2] == pytest.approx(math.tan(math.radians(a)))
    assert A[4, 0] == pytest.approx(2 * V / (ac.table("tau_l", a) * b) * ac.table("Cl_beta_d", a))
    assert A[5, 5] == pytest.approx(-2 * V / (ac.table("tau_n", a) * b))
    assert B[0, 0] == pytest.approx(-ac.thrust_N / (m * V))
    assert B[2, 0] == pytest.approx(ac.thrust_N * ac.thrust_arm_m / ac.Iz_kgm2)
    assert B[1, 1] == pytest.approx(q * S * b / ac.Ix_kgm2 * ac.table("Cl_da", a))


@pytest.mark.parametrize("model", ["unsteady", "derivative"])
def test_exact_discretisation_matches_ode_with_ramped_input(ac, model):
    dyn = LateralDynamics(ac, model, 40.0)
    dt = 0.02
    step = dyn.stepper(dt)
    rng = np.random.default_rng(0)
    x0 = rng.normal(scale=0.05, size=(1, dyn.n))
    u0, u1 = np.radians([[3.0, -2.0]]), np.radians([[4.0, -1.0]])
    ode = solve_ivp(lambda t, x: dyn.rhs(x[None], u0 + (u1 - u0) * t / dt)[0], (0, dt), x0[0],
                    rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(step.step(x0, u0, u1)[0], ode.y[:, -1], rtol=1e-9, atol=1e-13)
    # constant input: the zero-order hold
    Phi, G0, G1 = dyn.discretize(dt)
    np.testing.assert_allclose(step.step(x0, u0, u0)[0], Phi @ x0[0] + (G0 + G1) @ u0[0], atol=1e-15)


def test_rk4_nonlinear_converges_to_ode_at_fourth_order(ac):
    dyn = LateralDynamics(ac, "nonlinear", 40.0)
    x0 = np.array([[math.radians(15.0), 0.1, -0.05, 0.0, 0.01, 0.0]])
    u = np.radians([[5.0, -5.0]])
    ode = solve_ivp(lambda t, y: dyn.rhs(y[None], u)[0], (0, 1.0), x0[0], rtol=1e-12, atol=1e-14)
    errs = []
    for dt in (0.02, 0.01):
        step, x = dyn.stepper(dt), x0
        for _ in range(round(1.0 / dt)):
            x = step.step(x, u, u)
        errs.append(np.abs(x[0] - ode.y[:, -1]).max())
    assert errs[0] < 1e-5  # at the env's dt, far below any state resolution that matters (0.3 rad)
    assert 10.0 < errs[0] / errs[1] < 22.0  # halving dt divides the error by ~2⁴


@pytest.mark.parametrize("model", ["unsteady", "nonlinear"])
def test_batch_equals_rows(ac, model):
    dyn = LateralDynamics(ac, model, 35.0)
    step = dyn.stepper(0.02)
    rng = np.random.default_rng(1)
    X = rng.normal(scale=0.1, size=(7, dyn.n))
    U0, U1 = rng.normal(scale=0.1, size=(7, 2)), rng.normal(scale=0.1, size=(7, 2))
    batch = step.step(X, U0, U1)
    for i in range(7):
        np.testing.assert_allclose(batch[i], step.step(X[i:i + 1], U0[i:i + 1], U1[i:i + 1])[0], rtol=1e-13, atol=1e-16)


def test_bad_dt(ac):
    dyn = LateralDynamics(ac, "unsteady", 30.0)
    for dt in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="dt"):
            dyn.stepper(dt)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(-5, 5)), min_size=1, max_size=80),
       st.sampled_from([0.005, 0.02, 0.1]))
def test_actuators_never_exceed_amplitude_or_rate(commands, dt):
    act = Actuators.from_degrees(20.0, 50.0)
    d = np.zeros((1, 2))
    for c in commands:
        new = act.step(d, np.array([c]), dt)
        assert np.all(np.abs(new) <= act.max_rad)
        assert np.all(np.abs(new - d) <= act.rate_rad_s * dt * (1 + 1e-12))
        d = new


def test_actuator_reaches_command_at_full_rate():
    act = Actuators.from_degrees(20.0, 50.0)
    d = np.zeros((1, 2))
    for _ in range(10):  # 0.2 s at 50 deg/s = 10 deg
        d = act.step(d, np.radians([[15.0, -30.0]]), 0.02)
    np.testing.assert_allclose(np.degrees(d), [[10.0, -10.0]], atol=1e-12)
    for _ in range(40):
        d = act.step(d, np.radians([[15.0, -30.0]]), 0.02)
    np.testing.assert_allclose(np.degrees(d), [[15.0, -20.0]], atol=1e-12)  # saturates at 20 deg
