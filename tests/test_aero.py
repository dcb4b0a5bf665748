"""One database, three views: forced-oscillation consistency and linearisation."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from highalpha_env.aero import (DerivativeModel, NonlinearModel, UnsteadyModel,
                                forced_oscillation_derivatives, make_aero)
from highalpha_env.dynamics import LateralDynamics, NonFiniteError, SideslipRangeError


def _fourier_forced_oscillation(lin, coef, axis, k, amp=math.radians(2.5), periods=12):
    """Simulate the unsteady model (eq. 2–3) in a forced roll or yaw oscillation and return
    the in-phase and out-of-phase derivatives from the Fourier coefficients of the last
    four periods, as a wind-tunnel balance would (per unit β and per unit p̂ or r̂)."""
    a0 = math.radians(lin.alpha_deg)
    sa, ca = math.sin(a0), math.cos(a0)
    lag = next(g for g in lin.lags if g.coefficient == coef)
    d = lin.derivs[coef]
    # angle θ(t̂) = amp sin(k t̂); roll: β = θ sin α0, p̂ = θ'; yaw: β = −θ cos α0, r̂ = θ'
    gain = sa if axis == "roll" else -ca
    rate_var = "p" if axis == "roll" else "r"
    sol = solve_ivp(lambda t, c: [(lag.beta_d * gain * amp * math.sin(k * t) - c[0]) / lag.tau],
                    (0, periods * 2 * math.pi / k), [0.0], rtol=1e-11, atol=1e-14, dense_output=True)
    T = 2 * math.pi / k
    t = np.linspace((periods - 4) * T, periods * T, 40001)
    theta, theta_dot = amp * np.sin(k * t), amp * k * np.cos(k * t)
    C = d["beta"] * gain * theta + d[rate_var] * theta_dot + sol.sol(t)[0]
    w = 2.0 / (4 * T)
    a = w * np.trapezoid(C * np.sin(k * t), t)  # in phase with θ
    b = w * np.trapezoid(C * np.cos(k * t), t)  # in phase with θ'
    return a / (amp * gain), b / (amp * k)


@pytest.mark.parametrize("alpha", [25.0, 35.0, 40.0])
@pytest.mark.parametrize("k", [0.026, 0.07])
@pytest.mark.parametrize("coef", ["Cl", "Cn"])
def test_derivative_model_equals_simulated_forced_oscillation(ac, alpha, k, coef):
    lin = UnsteadyModel(ac).linear(alpha)
    fo = forced_oscillation_derivatives(lin, k)[coef]
    beta_roll, p_fo = _fourier_forced_oscillation(lin, coef, "roll", k)
    beta_yaw, r_fo = _fourier_forced_oscillation(lin, coef, "yaw", k)
    # transients decayed to < 1e-6 of the response after 8 periods; quadrature error ~1e-9
    for got, want in ((beta_roll, fo["beta"]), (beta_yaw, fo["beta"]), (p_fo, fo["p"]), (r_fo, fo["r"])):
        assert got == pytest.approx(want, rel=1e-4, abs=1e-6)


def test_derivative_model_tends_to_static_and_attached_limits(ac):
    lin = UnsteadyModel(ac).linear(35.0)
    slow = forced_oscillation_derivatives(lin, 1e-6)["Cl"]
    fast = forced_oscillation_derivatives(lin, 1e3)["Cl"]
    assert slow["beta"] == pytest.approx(lin.static_beta("Cl"), rel=1e-6)
    assert fast["beta"] == pytest.approx(lin.derivs["Cl"]["beta"], rel=1e-6)
    assert fast["p"] == pytest.approx(lin.derivs["Cl"]["p"], rel=1e-3)


def test_paper_eq5_in_out_phase_line(ac):
    """Eq. (5): out-of-phase = −τ · in-phase + a0 for roll oscillations, a0 = τ C_lβ,att sinα0 + C_lp,att."""
    lin = UnsteadyModel(ac).linear(30.0)
    s = math.sin(math.radians(30.0))
    tau = lin.lags[0].tau
    for k in (0.01, 0.026, 0.046, 0.07, 0.2):
        fo = forced_oscillation_derivatives(lin, k)["Cl"]
        a0 = tau * lin.derivs["Cl"]["beta"] * s + lin.derivs["Cl"]["p"]
        assert fo["p"] == pytest.approx(-tau * fo["beta"] * s + a0, rel=1e-12)


@pytest.mark.parametrize("alpha", [20.0, 27.5, 33.0, 40.0])
def test_nonlinear_linearisation_is_the_unsteady_model(ac, alpha):
    nl = LateralDynamics(ac, "nonlinear", alpha)
    un = LateralDynamics(ac, "unsteady", alpha)
    h = 1e-6
    J = np.zeros((nl.n, nl.n))
    for j in range(nl.n):
        e = np.zeros((1, nl.n))
        e[0, j] = h
        J[:, j] = (nl.rhs(e, np.zeros(2)) - nl.rhs(-e, np.zeros(2)))[0] / (2 * h)
    np.testing.assert_allclose(J, un.A, rtol=1e-7, atol=1e-9)
    np.testing.assert_array_equal(nl.B, un.B)


def test_nonlinear_term_is_cubic_at_small_sideslip(ac):
    dyn = LateralDynamics(ac, "nonlinear", 35.0)
    f1 = dyn.aero_nonlinear_term(np.array([[math.radians(1.0), 0, 0, 0, 0, 0]]))
    f2 = dyn.aero_nonlinear_term(np.array([[math.radians(2.0), 0, 0, 0, 0, 0]]))
    ratio = np.abs(f2[0, 4]) / np.abs(f1[0, 4])
    assert ratio == pytest.approx(8.0, rel=0.01)  # f(x) = O(β³)


def test_nonlinear_static_curve_steepens(ac):
    g = NonlinearModel(ac).nonlinear_lags(35.0)[0]
    b = np.radians([5.0, 20.0])
    assert np.all(g.static_delta(b) / (g.beta_d * b) > 1.0)
    # τ(|β|) of Fig. 7: τ₁ at small sideslip, τ₂ = ratio·τ₁ beyond ψ₂
    assert g.tau(np.radians(5.0)) == pytest.approx(g.tau1)
    assert g.tau(np.radians(25.0)) == pytest.approx(g.tau1 * g.tau_ratio)


def test_nonlinear_model_refuses_sideslip_outside_its_tables(ac):
    dyn = LateralDynamics(ac, "nonlinear", 40.0)
    with pytest.raises(SideslipRangeError, match=r"beta = 31.00 deg.*\|beta\| <= 30 deg"):
        dyn.rhs(np.array([[math.radians(31.0), 0, 0, 0, 0, 0]]), np.zeros(2))


def test_bad_model_inputs(ac):
    with pytest.raises(ValueError, match="unknown aerodynamic model 'quasi'.*unsteady, derivative, nonlinear"):
        make_aero(ac, "quasi")
    for k in (0.0, -0.01, float("nan"), "fast"):
        with pytest.raises(ValueError, match="must be"):
            DerivativeModel(ac, k)
    with pytest.raises(ValueError, match="derivative model only"):
        make_aero(ac, "unsteady", k=0.05)
    dyn = LateralDynamics(ac, "unsteady", 30.0)
    with pytest.raises(NonFiniteError, match="state x"):
        dyn.rhs(np.array([[0, np.nan, 0, 0, 0, 0]]), np.zeros(2))
    with pytest.raises(NonFiniteError, match="input u"):
        dyn.rhs(np.zeros((1, 6)), np.array([np.inf, 0]))
    with pytest.raises(ValueError, match=r"x must be \(N, 6\)"):
        dyn.rhs(np.zeros((1, 4)), np.zeros(2))
