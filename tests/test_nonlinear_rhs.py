"""The nonlinear right-hand side written once (highalpha_env.nonlinear_rhs) against the production path."""

import math

import numpy as np
import pytest

from highalpha_env.dynamics import LateralDynamics
from highalpha_env.nonlinear_rhs import RhsData, casadi_rhs, rhs_numpy


def _random_states(dyn, n_rows, rng):
    """States over the tables' whole sideslip range (|β| ≤ 29.5°, through every band, fold and
    Fig. 7 ramp), large bank and rates, lag states up to 0.15 from the static curve either way."""
    X = np.empty((n_rows, dyn.n))
    X[:, 0] = np.radians(rng.uniform(-29.5, 29.5, n_rows))
    X[:, 1] = np.radians(rng.uniform(-200, 200, n_rows))
    X[:, 2] = np.radians(rng.uniform(-100, 100, n_rows))
    X[:, 3] = np.radians(rng.uniform(-90, 90, n_rows))
    for j, g in enumerate(dyn._nl):
        X[:, 4 + j] = g.static_delta(X[:, 0]) + rng.uniform(-0.15, 0.15, n_rows)
    return X, np.radians(rng.uniform(-20, 20, (n_rows, 2)))


@pytest.mark.parametrize("alpha", [25.0, 31.0, 32.5, 40.0])
def test_one_rhs_for_numpy_and_casadi_equals_the_production_path(ac, alpha):
    """An optimal-control ceiling computed on a different model than the one flown would be no
    ceiling: the written-once rhs, evaluated by NumPy and by CasADi, equals LateralDynamics.rhs
    (fused, in place) to 1e-10 on 500 random states."""
    dyn = LateralDynamics(ac, "nonlinear", alpha)
    X, U = _random_states(dyn, 500, np.random.default_rng(int(alpha * 10)))
    ref = dyn.rhs(X, U)
    data = RhsData.of(dyn)
    np.testing.assert_allclose(rhs_numpy(data, X, U), ref, rtol=1e-10, atol=1e-10)
    f = casadi_rhs(data)
    got = np.array(f(X.T, U.T)).T
    np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10)


def test_rhs_data_refuses_a_linear_model(ac):
    with pytest.raises(ValueError, match="linear"):
        RhsData.of(LateralDynamics(ac, "unsteady", 40.0))
    assert math.isfinite(RhsData.of(LateralDynamics(ac, "nonlinear", 40.0)).hat)


def test_ceiling_recovers_an_easy_start_within_the_actuator_limits_as_flown(ac):
    """The optimal-control ceiling (analysis.recoverable_nonlinear) on a mild START-like state at
    40°: recoverable, with a deflection history the actuators can apply (|δ| ≤ 20°, ≤ 50°/s from
    0) that, flown by the production Stepper, stays in the envelope and ends in the recovery box;
    a start beyond what any deflection can hold (p = 115°/s rolling the sideslip up at β = 24°,
    at the envelope's edge) is not."""
    from highalpha_env.analysis.recoverable_nonlinear import REFLOWN_TOL, NonlinearCeiling

    c = NonlinearCeiling(40.0, "envelope", T=6.0, knot_s=0.5, aircraft=ac)
    x0 = np.zeros(c.n)
    x0[:4] = np.radians([5.6, -3.2, 3.6, 0.4])
    a = c.solve(x0)
    assert a.recoverable and a.reflown_excess <= REFLOWN_TOL
    d = a.deflections
    assert np.all(np.abs(d) <= np.radians(20.0) + 1e-6) and np.all(np.abs(d[0]) < 1e-9)
    assert np.all(np.abs(np.diff(d, axis=0)) <= np.radians(50.0) * c.h + 1e-6)
    x0[:4] = np.radians([24.0, 115.0, 0.0, 0.0])
    assert not c.solve(x0).recoverable


def test_a_certified_plan_carried_to_finer_knots_or_longer_T_stays_certified(ac):
    """The ceiling is monotone in the transcription: a start certified with knots 0.4 s and T = 6 s
    stays recoverable with half the knots (the carried plan is the same deflection history, so the
    same flight, certified again without a solve) and with twice T (the plan warm-starts the longer
    problem); a carried plan the actuators cannot fly is not a certificate."""
    from highalpha_env.analysis.recoverable_nonlinear import NonlinearCeiling

    c = NonlinearCeiling(40.0, "envelope", T=6.0, knot_s=0.4, aircraft=ac)
    x0 = np.zeros(c.n)
    x0[:4] = np.radians([5.6, -3.2, 3.6, 0.4])
    a = c.solve(x0)
    assert a.recoverable
    fine = NonlinearCeiling(40.0, "envelope", T=6.0, knot_s=0.2, aircraft=ac, guesses=())
    w = fine.carry(a.states, a.deflections, c.h)
    b = fine.solve(x0, carried=w)  # no warm start, no cold guesses: the carried flight alone
    assert b.recoverable and b.plan == "carried"
    if a.reflown == "open_loop":
        assert abs(b.reflown_excess - a.reflown_excess) < 1e-9  # the same flight, knot for knot
    long = NonlinearCeiling(40.0, "envelope", T=12.0, knot_s=0.4, aircraft=ac, guesses=())
    w = long.carry(a.states, a.deflections, c.h)
    assert long.solve(x0, warm=w, carried=w).recoverable
    bad = (w[0], w[1] * 10.0)  # ten times the deflections: past the limit and the rate
    r = long.solve(x0, carried=bad)
    assert not r.recoverable and "carried: not admissible" in r.attempts and r.reflown_excess is None


def test_physics_variants_switch_off_large_amplitude_terms_only(ac):
    """Each variant of the ceiling's physics table (recoverable_nonlinear.physics_variant) keeps
    the model's linearisation at β = 0 (the unsteady model) and differs from the full model at a
    large sideslip with the lag off its branch (a START state): what it switches off is a
    large-amplitude effect, and it is switched off."""
    from highalpha_env.analysis.recoverable_nonlinear import PHYSICS_VARIANTS, physics_variant

    full = LateralDynamics(ac, "nonlinear", 40.0)
    x = np.zeros((1, full.n))
    x[0, 0] = np.radians(18.0)
    u = np.zeros((1, 2))
    for name in PHYSICS_VARIANTS:
        v = LateralDynamics(None, physics_variant(name, ac), 40.0)
        assert np.allclose(v.A, full.A, rtol=0, atol=1e-12), name
        assert np.abs(v.rhs(x, u) - full.rhs(x, u)).max() > 1e-3, name


def test_cached_ceiling_only_for_its_own_test_starts(ac, tmp_path):
    """The committed nonlinear ceiling is handed to a comparison only for the starts it solved
    (the protocol's test set): another test set gets an error, not someone else's mask."""
    import json

    from highalpha_env.analysis.recoverable_nonlinear import cached_ceiling
    from highalpha_env.task import sample_initial_states

    dyn = LateralDynamics(ac, "nonlinear", 40.0)
    mask = [True, False, True]
    rec = {"command": "x", "alpha_deg": 40.0, "physics": "full", "T_s": 10.0, "hold_s": 2.0, "draws_of": 5,
           "test_seed": 7, "batch": [0, 3], "start": {"recoverable_mask": mask, "share": 2 / 3, "status": {}}}
    (tmp_path / "nonlinear_ceiling.json").write_text(json.dumps(rec))
    X = sample_initial_states(np.random.default_rng(7), 5, dyn.state_names)
    c, start = cached_ceiling(dyn, X, results_dir=tmp_path)
    assert start.tolist() == mask + [False, False] and c["starts_solved"] == 3
    other = sample_initial_states(np.random.default_rng(8), 5, dyn.state_names)
    c, start = cached_ceiling(dyn, other, results_dir=tmp_path)
    assert start is None and "another set" in c["error"]


def test_eval_log_says_what_the_nonlinear_ceiling_does_not_cover(ac, tmp_path):
    """eval.py's ceiling line on the nonlinear plant names the starts solved and says the lattice
    is not computed, instead of printing NaN for it."""
    import json

    from agents.protocol import ceiling_line
    from highalpha_env.analysis.recoverable_nonlinear import cached_ceiling

    dyn = LateralDynamics(ac, "nonlinear", 40.0)
    rec = {"command": "x", "alpha_deg": 40.0, "physics": "full", "T_s": 10.0, "hold_s": 2.0, "draws_of": 5,
           "test_seed": 7, "batch": [0, 3], "start": {"recoverable_mask": [True, False, True], "share": 2 / 3,
                                                      "status": {}}}
    (tmp_path / "nonlinear_ceiling.json").write_text(json.dumps(rec))
    c, _ = cached_ceiling(dyn, None, results_dir=tmp_path)
    line = ceiling_line(c, 5)
    assert "nan" not in line.lower() and "first 3 of the 5" in line and "not computed" in line


def test_regions_on_the_nonlinear_plant_report_and_draw_the_committed_ceiling(tmp_path, capsys):
    """``highalpha regions --model nonlinear`` in the committed ceiling's own slice (β, p, lag
    states at 0, the envelope) prints the ceiling polygon's fraction and horizon, and draws it."""
    from highalpha_env.cli import main

    png = tmp_path / "nl.png"
    rc = main(["regions", "--model", "nonlinear", "--controller", "lqr-bryson", "--constraints", "envelope",
               "--lag-start", "zero", "--bounds", "envelope", "--grid", "5", "--plot", str(png)])
    text = capsys.readouterr().out
    assert rc == 0 and png.stat().st_size > 0
    assert "recoverable fraction (10 s)" in text or "recoverable set: not computed" in text


def test_ceiling_slice_pieces_join_and_contradictions_are_refused():
    """Rays of a slice solved in pieces (``--ray-index``) join in angle order with their boundary
    checks flattened; a ray solved twice with different answers is an error, not a silent pick."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    from nonlinear_ceiling import join_slices

    def ray(a, s, hi, **kw):
        return {"angle_deg": a, "extent": s, "not_recoverable_at": hi, **kw}

    note = {"note": "n", "of_rays": 4}
    check = {"knot/2": {"at_extent": True, "at_not_recoverable": True}, "2T": {"at_extent": True,
                                                                            "at_not_recoverable": False}}
    j = join_slices([{**note, "rays": [ray(90.0, 0.9, 0.91)]},
                     {**note, "rays": [ray(0.0, 0.95, 0.97), ray(45.0, 0.77, 0.78)]},
                     {**note, "rays": [ray(45.0, 0.77, 0.78, convergence=check)]}])
    assert [r["angle_deg"] for r in j["rays"]] == [0.0, 45.0, 90.0]
    assert j["rays"][1]["knot2_at_not"] is True and j["rays"][1]["T2_at_not"] is False
    assert j["rays"][0]["knot2_at_extent"] is None
    with pytest.raises(ValueError, match="different answers"):
        join_slices([{**note, "rays": [ray(45.0, 0.77, 0.78)]}, {**note, "rays": [ray(45.0, 0.5, 0.52)]}])
    with pytest.raises(ValueError, match="different ray sets"):
        join_slices([{**note, "rays": []}, {"note": "n", "of_rays": 8, "rays": []}])
