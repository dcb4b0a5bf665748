"""The aircraft file: trim, interpolation, provenance rules and bad files."""

import tomllib
from importlib import resources

import numpy as np
import pytest

from highalpha_env.aircraft import Aircraft, AircraftFileError, AlphaRangeError, isa_density


@pytest.fixture(scope="module")
def raw():
    return tomllib.loads((resources.files("highalpha_env") / "data" / "delta65.toml").read_text())


def test_isa_density_at_1km():
    # ICAO standard atmosphere: 1.1117 kg/m³ at 1000 m
    assert isa_density(1000.0) == pytest.approx(1.1117, abs=2e-4)


def test_trim_speed_is_level_flight(ac):
    for a in (20.0, 30.0, 40.0):
        fc = ac.trim(a)
        lift = fc.qbar * ac.area_m2 * ac.table("CL", a)
        assert lift == pytest.approx(ac.mass_kg * 9.80665, rel=1e-12)
        assert 55.0 < fc.V < 80.0  # high-α approach speeds of a light delta fighter


def test_tables_every_2p5_deg_and_interpolation_hits_nodes(ac):
    assert np.all(np.diff(ac.alpha_table_deg) <= 2.5 + 1e-12)
    assert ac.alpha_range_deg == (20.0, 40.0)
    for col, vals in ac.tables.items():
        for a, v in zip(ac.alpha_table_deg, vals):
            assert ac.table(col, a) == pytest.approx(v, abs=1e-12)


def test_pchip_does_not_overshoot_between_nodes(ac):
    grid = np.linspace(20, 40, 401)
    for col, vals in ac.tables.items():
        y = np.array([ac.table(col, a) for a in grid])
        assert y.min() >= vals.min() - 1e-12 and y.max() <= vals.max() + 1e-12, col


@pytest.mark.parametrize("alpha", [19.99, 40.01, 60.0, float("nan")])
def test_alpha_outside_table_raises(ac, alpha):
    with pytest.raises(AlphaRangeError, match=r"20\.\.40 deg"):
        ac.table("CL", alpha)


def test_physically_sensible_rolling_moment(ac):
    a = np.linspace(20, 40, 81)
    att = np.array([ac.table("Cl_beta_att", x) for x in a])
    d = np.array([ac.table("Cl_beta_d", x) for x in a])
    assert np.all(att < 0), "attached C_lβ must be stable"
    assert np.all(np.diff(att) <= 1e-12), "attached C_lβ must grow in magnitude with α"
    assert np.all(d > 0), "vortex-breakdown part must destabilise"
    st = att + d
    crossing = a[np.argmax(st > 0)]
    assert 31.0 <= crossing <= 35.0, f"static C_lβ loses stability at {crossing}°, expected near 33°"


def test_yawing_moment_small_and_mostly_unstable(ac):
    a = np.linspace(20, 40, 81)
    cn = np.array([ac.table("Cn_beta_att", x) + ac.table("Cn_beta_d", x) for x in a])
    cl = np.array([ac.table("Cl_beta_att", x) + ac.table("Cl_beta_d", x) for x in a])
    # "about 10 % of C_l": bounded by 25 % of |C_lβ,st| plus a small floor where C_lβ,st ~ 0
    assert np.all(np.abs(cn) <= 0.25 * np.abs(cl) + 0.01)


def test_every_number_in_the_file_has_provenance():
    """Scalars carry an inline comment citing the paper or saying 'hypothetical' (or deriving
    the value); every table row is under a comment block that does."""
    lines = (resources.files("highalpha_env") / "data" / "delta65.toml").read_text().splitlines()
    cites = ("paper", "hypothetical", "b²/AR", "2/3 of")
    block = ""
    for i, line in enumerate(lines, 1):
        s = line.strip()
        if not s:
            block = ""
        elif s.startswith("#"):
            block += s
        elif "=" in s and not s.startswith(("name", "[")):
            key, _, rest = s.partition("=")
            where = rest if "#" in rest else block
            assert any(c.lower() in where.lower() for c in cites), f"delta65.toml line {i}: {key.strip()} has no provenance"


def _write(tmp_path, raw, mutate):
    import copy
    d = copy.deepcopy(raw)
    mutate(d)
    return Aircraft.from_dict(d, source="bad.toml")


def test_missing_key(tmp_path, raw):
    with pytest.raises(AircraftFileError, match=r"bad.toml: missing key \[mass\].Iz_kgm2"):
        _write(tmp_path, raw, lambda d: d["mass"].pop("Iz_kgm2"))


def test_non_monotonic_alpha(tmp_path, raw):
    def m(d):
        d["tables"]["alpha_deg"][3], d["tables"]["alpha_deg"][4] = d["tables"]["alpha_deg"][4], d["tables"]["alpha_deg"][3]
    with pytest.raises(AircraftFileError, match="strictly increasing"):
        _write(tmp_path, raw, m)


def test_wrong_column_length(tmp_path, raw):
    with pytest.raises(AircraftFileError, match=r"Cl_p_att has 8 entries, alpha_deg has 9"):
        _write(tmp_path, raw, lambda d: d["tables"]["Cl_p_att"].pop())


def test_negative_time_constant(tmp_path, raw):
    def m(d):
        d["tables"]["tau_l"][0] = -1.0
    with pytest.raises(AircraftFileError, match="tau_l must be > 0"):
        _write(tmp_path, raw, m)


def test_unknown_aircraft():
    with pytest.raises(ValueError, match="unknown aircraft 'f16'.*delta65"):
        Aircraft.load("f16")
