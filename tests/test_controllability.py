"""The null-controllable region: closed forms, the LP with rate limits, and their agreement."""

import numpy as np
import pytest

from highalpha_env.analysis.controllability import (RateLimitedRegion, inside_amplitude_region,
                                                    support_region, unstable_subspace)
from highalpha_env.dynamics import LateralDynamics

U = np.radians([20.0, 20.0])
RATE = np.radians([50.0, 50.0])


def test_unstable_subspace_is_left_invariant(ac):
    dyn = LateralDynamics(ac, "unsteady", 40.0)
    sub = unstable_subspace(dyn.A, dyn.B)
    assert sub.dim >= 1
    np.testing.assert_allclose(sub.W.T @ dyn.A, sub.Lam @ sub.W.T, atol=1e-12)
    assert np.all(np.linalg.eigvals(sub.Lam).real > 0)


def test_stable_system_is_globally_controllable(ac):
    dyn = LateralDynamics(ac, "unsteady", 25.0)
    sub, C, h = support_region(dyn.A, dyn.B, U)
    assert sub.dim == 0
    X = np.random.default_rng(0).normal(scale=10.0, size=(50, dyn.n))
    assert inside_amplitude_region(X, sub, C, h).all()
    assert RateLimitedRegion(dyn.A, dyn.B, U, RATE).radius(np.ones(dyn.n)) == np.inf


def _one_unstable_case(ac):
    for model, a in (("unsteady", 35.0), ("derivative", 35.0), ("derivative", 40.0), ("unsteady", 40.0)):
        dyn = LateralDynamics(ac, model, a)
        if unstable_subspace(dyn.A, dyn.B).dim == 1:
            return dyn
    pytest.skip("no case with exactly one unstable eigenvalue")


def test_slab_closed_form_for_one_real_unstable_eigenvalue(ac):
    """|wᵀx| < Σ|wᵀb_j| ū_j / λ (Hu & Lin): the support function must equal it."""
    dyn = _one_unstable_case(ac)
    sub, C, h = support_region(dyn.A, dyn.B, U)
    lam = sub.Lam[0, 0]
    slab = np.abs(sub.beta[0]) @ U / lam
    np.testing.assert_allclose(h, slab, rtol=1e-7)


@pytest.mark.parametrize("direction", [0, 1, 2, 3])
def test_lp_without_rate_limits_reproduces_closed_form(ac, direction):
    dyn = _one_unstable_case(ac)
    sub, C, h = support_region(dyn.A, dyn.B, U)
    d = np.zeros(dyn.n)
    d[direction] = 1.0
    closed = h[0] / abs(sub.W[:, 0] @ d)
    lp = RateLimitedRegion(dyn.A, dyn.B, U, np.full(2, np.inf)).radius(d, cap=1e9)
    # the LP truncates the steering time at 8 time constants: e^-8 = 3e-4 short of the boundary
    assert lp == pytest.approx(closed, rel=1e-3)
    assert lp <= closed * (1 + 1e-9)


def test_lp_matches_support_function_for_two_unstable_modes():
    """Two unstable modes (a real pair and, separately, a complex pair): the boundary point the
    LP finds along a ray must touch the support function of the closed form."""
    rng = np.random.default_rng(3)
    T = rng.normal(size=(4, 4))
    for Lam in (np.diag([0.3, 0.1, -1.0, -2.0]),
                np.array([[0.2, 0.5, 0, 0], [-0.5, 0.2, 0, 0], [0, 0, -1.0, 0], [0, 0, 0, -0.5]])):
        A = T @ Lam @ np.linalg.inv(T)
        B = rng.normal(size=(4, 2))
        sub, C, h = support_region(A, B, U)
        assert sub.dim == 2
        lp = RateLimitedRegion(A, B, U, np.full(2, np.inf))
        for _ in range(5):
            d = rng.normal(size=4)
            s = lp.radius(d, cap=1e9)
            gap = np.max(C @ (s * (sub.W.T @ d)) - h) / np.max(h)
            assert abs(gap) < 2e-3


def test_rate_limits_only_shrink_the_region(ac):
    dyn = LateralDynamics(ac, "unsteady", 40.0)
    amp = RateLimitedRegion(dyn.A, dyn.B, U, np.full(2, np.inf))
    rated = RateLimitedRegion(dyn.A, dyn.B, U, RATE)
    slower = RateLimitedRegion(dyn.A, dyn.B, U, RATE / 5)
    for d in np.eye(dyn.n)[:4]:
        r0, r1, r2 = amp.radius(d, cap=1e9), rated.radius(d, cap=1e9), slower.radius(d, cap=1e9)
        assert r2 <= r1 * (1 + 1e-6) and r1 <= r0 * (1 + 1e-6)
