"""The fast nonlinear step flies the same trajectories as a deliberately simple evaluation of it.

``Stepper`` (``highalpha_env.dynamics``) integrates the nonlinear model with a fused, in-place
evaluation of eq. (15) on preallocated buffers (``NonlinearLagSet._rates_fused``), written for
speed. The reference here shares none of that code: the right-hand side is
``highalpha_env.nonlinear_rhs.rhs_numpy`` (eq. 15 written once as plain per-component arithmetic,
the form CasADi also evaluates), the integrator a textbook RK4 along the input ramp, sub-stepped
per row by the rule the Stepper documents (m = ⌈|λ| dt / LAMBDA_DT⌉ from the lag rows'
eigenvalue bound at the step's start). The Stepper flies a batch for 150 periods (3 s) and every
period is recomputed by the reference from the Stepper's own state at its start, so that each
comparison is of one period: flown freely side by side, the two drift apart by rounding-order
differences amplified near the hysteresis folds (measured up to 3e-12 in 3 s at 35°), which says
nothing about the step. A speed-up that changed any term, stage, weight, the sub-step rule or
which rows it applies to moves a period's result by ≳ 1e-9; rounding-order differences are ~1e-15.

Both of the Stepper's implementations are held to the reference, period by period from the same
state: the NumPy one (``kernel="numpy"``) and the compiled Numba kernel
(``highalpha_env.stepper_kernel``, what ``kernel="auto"`` uses where Numba is importable).
"""

import dataclasses
import math

import numpy as np
import pytest

from highalpha_env.actuators import Actuators
from highalpha_env.aero import NonlinearModel
from highalpha_env import stepper_kernel
from highalpha_env.dynamics import LateralDynamics, SideslipRangeError, Stepper, StiffnessError
from highalpha_env.nonlinear_rhs import RhsData, rhs_numpy
from highalpha_env.task import departed

DT, STEPS, ROWS = 0.02, 150, 64
# Relative to each state's scale: |Δx| ≤ RTOL (|x| + 1e-3 · scale) with scale the typical size of
# the state (0.1 rad, rad/s; 0.05 for the lag states), i.e. 1e-12 relative wherever a state is
# not near zero. Measured: ~1e-14 per period.
RTOL = 1e-12
SCALE = np.array([0.1, 0.1, 0.1, 0.1, 0.05, 0.05])


def _starts(dyn, rng):
    """START-like states (|β| 5–20°, either sign; p, r ±5°/s; φ ±5°) with mixed lag starts:
    at 0, on the static curve, or on its mirror (ΔC up to 2 C_st: stiff rows that need sub-steps)."""
    x = np.zeros((ROWS, dyn.n))
    x[:, 0] = np.radians(rng.uniform(5.0, 20.0, ROWS)) * rng.choice([-1.0, 1.0], ROWS)
    x[:, 1:4] = np.radians(rng.uniform(-5.0, 5.0, (ROWS, 3)))
    mode = rng.integers(0, 3, ROWS)
    for j, g in enumerate(dyn._nl):
        st = g.static_delta(x[:, 0])
        x[:, 4 + j] = np.where(mode == 0, 0.0, np.where(mode == 1, st, -st))
    return x


def _reference_step(dyn, data, x, u0, u1):
    """One period by textbook RK4 on ``rhs_numpy``, each row in its own number of sub-steps."""
    lam = dyn._nl_stacked.stiffness_bound(
        np.stack([g.static_delta(x[:, 0]) - x[:, 4 + j] for j, g in enumerate(dyn._nl)]), dyn._hat)
    m_row = np.maximum(1, np.ceil(lam.max(axis=0) * DT / Stepper.LAMBDA_DT)).astype(int)
    out = np.empty_like(x)
    f = lambda xs, us: rhs_numpy(data, xs, us)  # noqa: E731
    for m in np.unique(m_row):
        rows = m_row == m
        xs, a, b, h = x[rows], u0[rows], u1[rows], DT / m
        for k in range(m):
            ua, ub = a + (b - a) * (k / m), a + (b - a) * ((k + 1) / m)
            um = 0.5 * (ua + ub)
            k1 = f(xs, ua)
            k2 = f(xs + 0.5 * h * k1, um)
            k3 = f(xs + 0.5 * h * k2, um)
            k4 = f(xs + h * k3, ub)
            xs = xs + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        out[rows] = xs
    return out, int(m_row.max())


@pytest.mark.parametrize("alpha", [30.0, 35.0, 40.0])
def test_fast_nonlinear_step_flies_the_reference_trajectories(ac, alpha):
    """64 rows × 150 periods under random rate-limited commands at α0 = 30, 35 (the hysteresis
    folds) and 40° (the k3 band): every period of the Stepper's trajectories equals the
    reference's from the same state to 1e-12 relative, sub-stepped rows included, for the NumPy
    step and (where Numba is importable) the compiled kernel from the same state; rows freeze
    when they depart (as in the env)."""
    dyn = LateralDynamics(ac, "nonlinear", alpha)
    data = RhsData.of(dyn)
    step = dyn.stepper(DT, kernel="numpy")
    compiled = dyn.stepper(DT, kernel="numba") if stepper_kernel.AVAILABLE else None
    act = Actuators.from_aircraft(dyn.aircraft)
    rng = np.random.default_rng(int(alpha * 10))
    x = _starts(dyn, rng)
    d = np.zeros((ROWS, 2))
    live = ~departed(x)
    worst, worst_compiled, substeps, flown = 0.0, 0.0, 1, 0
    for _ in range(STEPS):
        d1 = act.step(d, np.radians(20.0) * rng.uniform(-1.0, 1.0, (ROWS, 2)), DT)
        xr = x.copy()
        xr[live], m = _reference_step(dyn, data, x[live], d[live], d1[live])
        if compiled is not None:
            xc = x.copy()
            xc[live] = compiled.step(x[live], d[live], d1[live])
            assert compiled.last_substeps == m, "the kernel sub-steps as the rule says"
            worst_compiled = max(worst_compiled, float((np.abs(xc - xr) / (np.abs(xr) + 1e-3 * SCALE)).max()))
        x = x.copy()
        x[live] = step.step(x[live], d[live], d1[live])
        substeps = max(substeps, m, step.last_substeps)
        err = np.abs(x - xr) / (np.abs(xr) + 1e-3 * SCALE)
        worst = max(worst, float(err.max()))
        flown += int(live.sum())
        live &= ~departed(x)
        d = d1
    assert worst <= RTOL, f"max relative deviation {worst:.3g}"
    assert worst_compiled <= RTOL, f"compiled kernel: max relative deviation {worst_compiled:.3g}"
    assert flown >= ROWS * STEPS // 3, "most row-steps flown (the batch is a test of flight, not of departure)"
    if alpha < 36.0:
        assert substeps > 1, "the stiff starts exercise the sub-steps"


@pytest.mark.skipif(not stepper_kernel.AVAILABLE, reason="numba is not installed")
def test_compiled_kernel_refuses_what_the_numpy_step_refuses(ac):
    """Where the NumPy step raises — a stage's sideslip beyond the tables, a row too stiff for
    MAX_SUBSTEPS — the compiled kernel raises the same error with the same message (it hands the
    batch to the NumPy step), and a NaN state comes out as the NumPy step's result does."""
    dyn = LateralDynamics(ac, "nonlinear", 35.0)
    ref, fast = dyn.stepper(DT, kernel="numpy"), dyn.stepper(DT)
    assert fast.kernel == "numba" and ref.kernel == "numpy"
    x = _starts(dyn, np.random.default_rng(3))[:4]
    u = np.zeros((4, 2))
    beyond = x.copy()
    beyond[2, 0] = np.radians(29.99)  # inside at the start, outside at a later stage
    beyond[2, 1] = np.radians(200.0)
    stiff = x.copy()
    stiff[1, 4] = 3.0  # a lag state far from its static curve: |lambda| dt past 64
    for state, error, row in ((beyond, SideslipRangeError, "row 2"), (stiff, StiffnessError, "row 1")):
        errors = []
        for step in (ref, fast):
            with pytest.raises(error) as e:
                step.step(state, u, u)
            errors.append(str(e.value))
        assert errors[0] == errors[1] and row in errors[0]
    bad = x.copy()
    bad[0, 2] = np.nan
    np.testing.assert_array_equal(np.isnan(fast.step(bad, u, u)), np.isnan(ref.step(bad, u, u)))


def test_kernel_choice_is_checked(ac):
    """An unknown kernel name, or the compiled kernel asked of a linear model, is refused by name."""
    with pytest.raises(ValueError, match="allowed 'auto', 'numba', 'numpy'"):
        LateralDynamics(ac, "nonlinear", 40.0).stepper(DT, kernel="fortran")
    with pytest.raises(ValueError, match="for the nonlinear model"):
        LateralDynamics(ac, "unsteady", 40.0).stepper(DT, kernel="numba")


class _EveryTerm(NonlinearModel):
    """The delta65 nonlinear model with every term of eq. (6) switched on that its tables leave at
    zero (constant k0, k2, k3; band k0_b, k2_b; an unsaturated static part with another c₃; a
    second ψ₁, ψ₂ and C_att correction on C_n): not a physical model, a test of the code paths."""

    def nonlinear_lags(self, alpha_deg):
        cl, cn = super().nonlinear_lags(alpha_deg)
        return (dataclasses.replace(cl, k0=0.001, k2=0.5, k3=20.0, k0_band=0.002, k2_band=3.0, k3_band=30.0),
                dataclasses.replace(cn, sat=math.inf, cubic=1.0, psi1=0.1, psi2=0.3, att_ratio=0.8, k2=-1.0))


@pytest.mark.parametrize("kernel", ["numpy", pytest.param("numba", marks=pytest.mark.skipif(
    not stepper_kernel.AVAILABLE, reason="numba is not installed"))])
@pytest.mark.parametrize("alpha", [32.5, 40.0])
def test_every_term_of_eq6_steps_as_the_reference(ac, kernel, alpha):
    """One period of 64 rows (mixed lag starts, 8 of them banked past 180°) of a model with every
    term of eq. (6) active equals the textbook reference to 1e-12, sub-steps included: the terms
    the delta65 tables leave at zero are integrated as written, by either implementation."""
    dyn = LateralDynamics(aero=_EveryTerm(ac), alpha_deg=alpha)
    rng = np.random.default_rng(5)
    x = _starts(dyn, rng)
    x[:8, 3] = rng.uniform(3.3, 5.0, 8) * rng.choice([-1.0, 1.0], 8)
    u0 = np.radians(10.0) * rng.uniform(-1.0, 1.0, (ROWS, 2))
    u1 = u0 + np.radians(1.0) * rng.uniform(-1.0, 1.0, (ROWS, 2))
    ref, m = _reference_step(dyn, RhsData.of(dyn), x, u0, u1)
    step = dyn.stepper(DT, kernel=kernel)
    got = step.step(x, u0, u1)
    assert step.kernel == kernel and m > 1 and step.last_substeps == m
    err = float((np.abs(got - ref) / (np.abs(ref) + 1e-3 * SCALE)).max())
    assert err <= RTOL, f"max relative deviation {err:.3g}"


@pytest.mark.skipif(not stepper_kernel.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("alpha", [30.0, 35.0, 40.0])
def test_compiled_kernel_row_does_not_depend_on_its_batch(ac, alpha):
    """With the compiled kernel a row's next state is the same bit for bit whether it is stepped
    with 63 others (some sub-stepped, some banked past 180°), alone, or in another sub-batch: a
    vector env's trajectories do not depend on how many envs run or what the others do."""
    dyn = LateralDynamics(ac, "nonlinear", alpha)
    rng = np.random.default_rng(2)
    x = _starts(dyn, rng)
    x[:4, 3] = 3.5
    u0 = np.radians(10.0) * rng.uniform(-1.0, 1.0, (ROWS, 2))
    u1 = u0 + np.radians(1.0) * rng.uniform(-1.0, 1.0, (ROWS, 2))
    step = dyn.stepper(DT, kernel="numba")
    full = step.step(x, u0, u1)
    alone = np.stack([step.step(x[i:i + 1], u0[i:i + 1], u1[i:i + 1])[0] for i in range(ROWS)])
    np.testing.assert_array_equal(full, alone)
    np.testing.assert_array_equal(full[5:12], step.step(x[5:12], u0[5:12], u1[5:12]))
