"""The fast region maps (rows settled early and dropped from the batch) classify every lattice
point as the full-horizon flight does.

``attraction_mask(..., fast=True)`` (the default) settles a row once its class is known:
departed; outside the controllable region (convergence criterion); or inside the invariant
set of :class:`LinearClosedLoop` where the closed loop stays linear for ever, whose end is then
computed with the exact map M. Each test compares it with ``fast=False`` (every row flown for
the whole horizon) on a lattice whose boundary is inside the window (both classes present, far
from a slice that one class fills), so a wrong certificate, a wrong end state or a compaction
that mixes rows up changes the mask.
"""

import numpy as np
import pytest

from agents.registry import make_controller
from highalpha_env.analysis.regions import (LinearClosedLoop, Slice, attraction_mask, auto_bounds,
                                            controllable_mask)
from highalpha_env.env import BatchedLatDir, sample_initial_states
from highalpha_env.rollout import fly_decided, make_core, take_rows

GRID = 21


def _both(pol, core, sl, criterion, **kw):
    fast = attraction_mask(pol, core, sl, criterion, fast=True, **kw)
    full = attraction_mask(pol, core, sl, criterion, fast=False, **kw)
    assert min(full.sum(), (~full).sum()) >= 3, "the boundary must be inside the lattice for the comparison to bite"
    return fast, full


@pytest.mark.parametrize("name", ["lqr", "place"])
@pytest.mark.parametrize("names", ["beta,p", "beta,r"])
def test_convergence_fast_equals_full_horizon(names, name):
    """The paper's convergence criterion, the slices and conventions of the P3 test (developed
    sideslip, auto window): the same mask point by point; so the consistency checks that
    tests/test_regions.py makes on fast masks hold for the flown ones."""
    core = make_core("unsteady", 40.0, envelope=False)
    sl = Slice.make(names, auto_bounds(core.dyn, names, lag_start="quasi-steady"), GRID, core.state_names,
                    "quasi-steady")
    fast, full = _both(make_controller(name, core), core, sl, "convergence")
    np.testing.assert_array_equal(fast, full)


def test_convergence_fast_equals_full_aileron_only_zero_estimator_start():
    """One input commanded (the thrust vector's deflection held at 0), the sudden-sideslip
    convention and an estimator that starts at trim (the first observation is zeroed, so the
    first period is not the linear loop's)."""
    core = make_core("unsteady", 40.0, inputs="aileron", envelope=False)
    names = "beta,p"
    sl = Slice.make(names, auto_bounds(core.dyn, names, "aileron", lag_start="zero"), GRID, core.state_names, "zero")
    fast, full = _both(make_controller("lqr", core), core, sl, "convergence", estimator_start="zero")
    np.testing.assert_array_equal(fast, full)


def test_convergence_fast_equals_full_measured_state_derivative_model():
    """A full-state policy (derivative model: no estimator in the loop), in the unsteady
    model's window where its region has a boundary for Bryson's LQR."""
    core = make_core("derivative", 40.0, envelope=False)
    u = make_core("unsteady", 40.0, envelope=False)
    names = "beta,r"
    sl = Slice.make(names, auto_bounds(u.dyn, names, lag_start="quasi-steady"), GRID, core.state_names, "zero")
    pol = make_controller("lqr-bryson", core)
    assert LinearClosedLoop.of(pol, core) is not None
    fast, full = _both(pol, core, sl, "convergence")
    np.testing.assert_array_equal(fast, full)


@pytest.mark.parametrize("name", ["lqr-bryson", "place"])
def test_task_fast_equals_full(name):
    """The task criterion (recovery box held 2 s at 30 s, the departure envelope) in the
    envelope window, with both estimator starts."""
    core = make_core("unsteady", 40.0)
    sl = Slice.make("beta,p", None, 31)
    for start in ("measured", "zero"):
        fast, full = _both(make_controller(name, core), core, sl, "task", estimator_start=start)
        np.testing.assert_array_equal(fast, full)


def test_task_fast_equals_full_nonlinear_model():
    """No linear certificate for the nonlinear plant: only departed rows leave the batch."""
    core = make_core("nonlinear", 40.0)
    pol = make_controller("lqr-bryson", core)
    assert LinearClosedLoop.of(pol, core) is None
    fast, full = _both(pol, core, Slice.make("beta,p", None, 15), "task")
    np.testing.assert_array_equal(fast, full)


def test_certified_states_stay_linear_for_ever():
    """The certificate's claim itself: from states it certifies, the exact linear map M keeps
    every limit (action, rate, departure) inactive over many slowest time constants, while
    states it does not certify include ones that leave the linear region. The states are those
    of a real flight after 3 s."""
    core = make_core("unsteady", 40.0, envelope=False)
    pol = make_controller("lqr", core)
    loop = LinearClosedLoop.of(pol, core)
    sl = Slice.make("beta,p", auto_bounds(core.dyn, "beta,p", lag_start="quasi-steady"), GRID, core.state_names,
                    "quasi-steady")
    X = sl.points(core.state_names, core.dyn)
    obs, state = core.reset(X), None
    for k in range(150):
        act, state = pol.predict(obs, state=state, episode_start=np.full(len(X), k == 0))
        obs = core.step(act)[0]
    act, state = pol.predict(obs, state=state, episode_start=np.zeros(len(X), bool))
    S = loop.joint(core, state)
    cert = loop.certified(S)
    assert 0.2 < cert.mean() < 0.8
    A, b = loop.limits()
    Mk = np.linalg.matrix_power(loop.M, 25)
    worst = np.zeros(len(S))
    Z = S.copy()
    for _ in range(int(800 / (25 * core.dt))):  # 800 s, more than 10 slowest time constants
        worst = np.maximum(worst, np.max(np.abs(Z @ A.T) / b, axis=1))
        Z = Z @ Mk.T
    assert np.all(worst[cert] <= 1.0)
    assert np.any(worst[~cert] > 1.0)


def test_outside_the_amplitude_region_never_converges():
    """The early 'not converged' verdict: every lattice point that starts outside the
    amplitude-only controllable region is outside the (smaller) rate-limited one too, and the
    full-horizon flight converges from none of them."""
    core = make_core("unsteady", 40.0, envelope=False)
    pol = make_controller("lqr", core)
    loop = LinearClosedLoop.of(pol, core)
    names = "beta,p"
    sl = Slice.make(names, auto_bounds(core.dyn, names, lag_start="quasi-steady"), GRID, core.state_names,
                    "quasi-steady")
    out = loop.outside(sl.points(core.state_names, core.dyn))
    assert 0.05 < out.mean() < 0.9
    assert not np.any(out & controllable_mask(core.dyn, sl, "tv,aileron", True))
    full = attraction_mask(pol, core, sl, "convergence", fast=False)
    assert not np.any(full & out)


def test_keep_rows_continues_each_row_as_in_the_full_batch():
    """Compaction: after keep_rows the kept rows (with sensor noise from per-row generators)
    go on as the same rows of the uncompacted batch do."""
    def make():
        b = BatchedLatDir(model="unsteady", noise=0.5)
        b.row_rngs = [np.random.default_rng(i) for i in range(9)]
        return b
    a, b = make(), make()
    x0 = sample_initial_states(np.random.default_rng(1), 9, a.state_names)
    acts = np.random.default_rng(2).uniform(-1, 1, (40, 9, 2))
    a.reset(x0), b.reset(x0)
    keep = np.array([1, 0, 1, 1, 0, 0, 1, 0, 1], bool)
    for k in range(40):
        if k == 17:
            b.keep_rows(keep)
        ra = a.step(acts[k])
        rb = b.step(acts[k][keep] if k >= 17 else acts[k])
    for got, want in zip((rb[0], rb[1], rb[2], rb[4]["state"], rb[4]["recovery_time_s"]),
                         (ra[0], ra[1], ra[2], ra[4]["state"], ra[4]["recovery_time_s"])):
        np.testing.assert_allclose(got, want[keep], rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="bool array"):
        b.keep_rows(np.ones(3, bool))
    d = BatchedLatDir(model="unsteady", delay_s=0.04)
    d.reset(x0)
    with pytest.raises(ValueError, match="delay"):
        d.keep_rows(keep)


def test_fly_decided_keeps_verdicts_when_the_state_cannot_be_split():
    """A policy whose memory does not hold the rows first (an LSTM-like (1, N, h) state):
    settled rows stay in the batch, and the unsettled ones are returned as flown to the end."""
    class Memo:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 2), np.float32), (np.zeros((1, len(obs), 3)),)
    with pytest.raises(ValueError, match="rows first"):
        take_rows((np.zeros((1, 5, 3)),), np.ones(5, bool), 5)
    core = make_core("unsteady", 40.0)
    X = np.zeros((6, core.n))
    X[:, 0] = np.radians([1, 2, 3, 4, 5, 6])
    rows, result, steps = fly_decided(Memo(), core, X, 1.0, lambda k, r, o, s: r % 2 == 0)
    assert list(rows) == [1, 3, 5] and steps == 50 and result[0].shape == (3, 6)
