"""Measurement loading: every bad file gets a one-line error naming file, line or run, and column."""

import math

import numpy as np
import pytest

from highalpha_env.sysid.data import MeasurementError, load_csv, write_csv
from highalpha_env.sysid.fit import FitError, fit
from highalpha_env.sysid.synth import kinematics

SPAN, V = 0.9, 30.0


def run_columns(name, axis="roll", alpha0=35.0, amp=10.0, k=0.05, n=60):
    """A forced oscillation with exact kinematics (deg, deg/s) and a made-up Cl, Cn."""
    om = 2 * V * k / SPAN
    t = np.linspace(0, 2 * 2 * math.pi / om, n)
    a, b, p, r, _, _ = kinematics(axis, math.radians(alpha0), math.radians(amp), om, t)
    return {"run": name, "t": t, "alpha": np.degrees(a), "beta": np.degrees(b), "p": np.degrees(p),
            "r": np.degrees(r), "V": np.full(n, V), "Cl": -0.1 * b, "Cn": 0.01 * b}


def write(tmp_path, runs, span=SPAN, name="m.csv"):
    return write_csv(tmp_path / name, runs, span)


def lines_of(path):
    return path.read_text().splitlines()


def rewrite(path, fn):
    L = lines_of(path)
    path.write_text("\n".join(fn(L)) + "\n")
    return path


@pytest.fixture
def good(tmp_path):
    return write(tmp_path, [run_columns("R1"), run_columns("R2", "yaw"), run_columns("R3", alpha0=25.0)])


def test_good_file_loads_with_derived_signals(good):
    m = load_csv(good)
    assert m.span_m == SPAN and m.coefficients == ("Cl", "Cn") and [r.name for r in m.runs] == ["R1", "R2", "R3"]
    assert m.n == 180 and all(r.n == 60 for r in m.runs)
    s = m.runs[0].rows
    # t̂ = 2tV/b and p̂ = pb/2V with p in rad/s
    np.testing.assert_allclose(m.t_hat[s], 2 * m.columns["t"][s] * V / SPAN, rtol=1e-12)
    np.testing.assert_allclose(m.p_hat[s], np.radians(m.columns["p"][s]) * SPAN / (2 * V), rtol=1e-12)
    np.testing.assert_allclose(m.rad("beta"), np.radians(m.columns["beta"]))


def test_groups_use_alpha_at_zero_sideslip(tmp_path):
    # at 30° amplitude the yaw run's mean α is ~1.5° above α0 and the roll run's ~2° below;
    # both are α0 at β = 0, so they form one group at α0
    runs = [run_columns("roll", "roll", 35.0, 30.0, n=400), run_columns("yaw", "yaw", 35.0, 30.0, n=400),
            run_columns("low", "roll", 30.0, 30.0, n=400)]
    means = [float(np.mean(r["alpha"])) for r in runs]
    assert means[0] < 34.0 and means[1] > 35.5
    m = load_csv(write(tmp_path, runs))
    g = m.groups()
    assert [len(x.runs) for x in g] == [1, 2]
    assert g[1].alpha_deg == pytest.approx(35.0, abs=0.05) and g[0].alpha_deg == pytest.approx(30.0, abs=0.05)


def test_roundtrip_keeps_values(tmp_path):
    r = run_columns("R1")
    m = load_csv(write(tmp_path, [r]))
    for c in ("t", "alpha", "beta", "p", "r", "V", "Cl", "Cn"):
        np.testing.assert_allclose(m.columns[c], r[c], rtol=1e-9, atol=1e-12)


def test_unknown_column(good):
    rewrite(good, lambda L: [l.replace(",beta,", ",sideslip,", 1) if l.startswith("run,") else l for l in L])
    with pytest.raises(MeasurementError, match=r"m\.csv line 2: unknown column 'sideslip'; allowed: run, t, alpha"):
        load_csv(good)


def test_wrong_number_of_fields(good):
    rewrite(good, lambda L: L[:6] + [L[6] + ",1.0"] + L[7:])
    with pytest.raises(MeasurementError, match=r"m\.csv line 7: 10 fields, the header \(line 2\) has 9"):
        load_csv(good)


def test_duplicate_column(good):
    rewrite(good, lambda L: [l + ",Cl" if l.startswith("run,") else l + ",0" if l[0] != "#" else l for l in L])
    with pytest.raises(MeasurementError, match=r"line 2: column 'Cl' appears twice"):
        load_csv(good)


def test_missing_required_column(tmp_path):
    r = run_columns("R1")
    del r["p"]
    path = write(tmp_path, [r])
    with pytest.raises(MeasurementError, match=r"m\.csv line 2: missing required column 'p' \(required: run, t, alpha"):
        load_csv(path)


def test_no_coefficient_column(tmp_path):
    r = run_columns("R1")
    del r["Cl"], r["Cn"]
    with pytest.raises(MeasurementError, match="no coefficient column; need at least one of Cl, Cn, Cy"):
        load_csv(write(tmp_path, [r]))


@pytest.mark.parametrize("bad, match", [("abc", r"line 10, column 'beta': 'abc' is not a number"),
                                        ("nan", r"line 10, column 'beta': 'nan' is not a finite number"),
                                        ("", r"line 10, column 'beta': '' is not a number \(empty field\)")])
def test_non_numeric_or_nan(good, bad, match):
    def edit(L):
        f = L[9].split(",")
        f[L[1].split(",").index("beta")] = bad
        L[9] = ",".join(f)
        return L
    rewrite(good, edit)
    with pytest.raises(MeasurementError, match=match):
        load_csv(good)


def test_time_not_increasing(good):
    def edit(L):
        f = L[20].split(",")
        g = L[19].split(",")
        f[1] = g[1]
        L[20] = ",".join(f)
        return L
    rewrite(good, edit)
    with pytest.raises(MeasurementError, match=r"line 21, run 'R1', column 't': t = .* is not greater than the previous"):
        load_csv(good)


def test_run_split_into_pieces(tmp_path):
    a, b = run_columns("A"), run_columns("B")
    a1 = {k: (v[:30] if isinstance(v, np.ndarray) else v) for k, v in a.items()}
    a2 = {k: (v[30:] if isinstance(v, np.ndarray) else v) for k, v in a.items()}
    path = write(tmp_path, [a1, b, a2])
    with pytest.raises(MeasurementError, match=r"line 93, column 'run': run 'A' starts again after run 'B' "
                                               r"\(it began on line 3\)"):
        load_csv(path)


def test_span_required_and_consistent(tmp_path, good):
    rewrite(good, lambda L: [l for l in L if not l.startswith("# span_m")])
    with pytest.raises(MeasurementError, match=r"m\.csv: no reference span: add a comment '# span_m = <b in m>' or pass --span"):
        load_csv(good)
    assert load_csv(good, span_m=0.9).span_m == 0.9
    other = write(tmp_path, [run_columns("R1")], name="o.csv")
    with pytest.raises(MeasurementError, match=r"--span 1.2 m disagrees with the file's span_m = 0.9 m"):
        load_csv(other, span_m=1.2)
    with pytest.raises(MeasurementError, match="must be a number > 0"):
        load_csv(good, span_m=-1)


@pytest.mark.parametrize("column, factor, match", [
    ("alpha", math.pi / 180, r"run 'R1', column 'alpha': values look like radians"),
    ("beta", math.pi / 180, r"run 'R1', column 'beta': values look like radians"),
    ("p", math.pi / 180, r"run 'R1', columns 'p', 'r': values look like rad/s"),
])
def test_radians_where_degrees_required(tmp_path, column, factor, match):
    r = run_columns("R1")
    r[column] = r[column] * factor
    with pytest.raises(MeasurementError, match=match):
        load_csv(write(tmp_path, [r]))


def test_radians_detected_in_yaw_runs_too(tmp_path):
    r = run_columns("Y", "yaw")
    r["beta"] = np.radians(r["beta"])
    with pytest.raises(MeasurementError, match=r"run 'Y', column 'beta': values look like radians"):
        load_csv(write(tmp_path, [r]))


def test_nonpositive_airspeed_and_out_of_range_angles(tmp_path):
    r = run_columns("R1")
    r["V"][5] = 0.0
    with pytest.raises(MeasurementError, match=r"line 8, column 'V': V = 0 m/s must be > 0"):
        load_csv(write(tmp_path, [r]))
    r = run_columns("R1")
    r["alpha"][3] = 95.0
    with pytest.raises(MeasurementError, match=r"line 6, column 'alpha': 95 deg is outside ±90 deg"):
        load_csv(write(tmp_path, [r]))


def test_fewer_samples_than_parameters(tmp_path):
    m = load_csv(write(tmp_path, [run_columns("R1", n=4), run_columns("R2", "yaw", n=4)]))
    fit(m, "static,rotary")  # 8 samples, 4 parameters: fine
    # the lag adds τ, C_β,d and one initial value per run: 4 + 2 + 2 = 8 parameters for 8 samples
    with pytest.raises(FitError, match=r"m\.csv: Cl at alpha 35.0 deg \(runs R1, R2\): 8 samples for 8 "
                                       r"parameters of static, rotary, lag; need more samples than parameters"):
        fit(m, "static,rotary,Cl:lag")


@pytest.mark.parametrize("axis", ["roll", "yaw"])
def test_synthetic_kinematics_are_exact_body_axis_rotations(axis):
    """α, β and bank from rotating the pitched model about its own x or z axis (scipy Rotation)."""
    from scipy.spatial.transform import Rotation

    a0, amp = math.radians(35.0), math.radians(30.0)
    t = np.linspace(0, 2, 41)
    alpha, beta, p, r, ang, phi = kinematics(axis, a0, amp, 3.0, t)
    for i in range(t.size):
        spin = Rotation.from_euler("x" if axis == "roll" else "z", ang[i])
        body_to_tunnel = Rotation.from_euler("y", a0) * spin
        u, v, w = body_to_tunnel.inv().apply([1.0, 0.0, 0.0])  # body velocity relative to the air
        assert alpha[i] == pytest.approx(math.atan2(w, u), abs=1e-12)
        assert beta[i] == pytest.approx(math.asin(v), abs=1e-12)
        yaw_e, pitch_e, bank_e = body_to_tunnel.as_euler("ZYX")
        assert phi[i] == pytest.approx(bank_e, abs=1e-12)
    rate = amp * 3.0 * np.cos(3.0 * t)
    np.testing.assert_allclose(p if axis == "roll" else r, rate)
    np.testing.assert_allclose(r if axis == "roll" else p, 0.0)
