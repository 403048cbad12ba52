"""The committed sNB speed table is what `validation.snb_speed` computes from the committed data."""

import csv
import math

import pytest

from validation import snb_speed


def _read(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _assert_same_table(committed, fresh, keys, ids=("series", "C0", "n")):
    """The committed rows are the fresh ones: same ids, values to the 6 digits a table keeps
    (NaN where the fresh value is NaN)."""
    kinds = {"series": str, "C0": float, "n": int, "points": int}
    assert [tuple(kinds[k](r[k]) for k in ids) for r in committed] == [
        tuple(r[k] for k in ids) for r in fresh
    ]
    for old, new in zip(committed, fresh, strict=True):
        for key in keys:
            a, b = float(old[key]), new[key]
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-5), key


def test_committed_table_is_recomputed_from_the_committed_members():
    table = snb_speed.DATA / "table.csv"
    members = sorted(snb_speed.DATA.glob("*_C0=*_e*.csv"))
    assert members, "no member data committed"
    fresh = snb_speed.table(snb_speed.DATA)
    keys = ("V", "V_se", "V_over_vstar", "V_mid_over_vstar", "lambda_dx")
    _assert_same_table(_read(table), fresh, keys)
    assert sum(r["n"] for r in fresh) == len(members)


def test_member_speed_is_the_late_slope():
    # the slope of a straight line is recovered exactly over its last third
    import numpy as np

    t = np.linspace(0, 30, 31)
    assert snb_speed.speed_of(t, 0.7 * t + 2.0) == pytest.approx(0.7)
    # and a front that speeds up is measured at its late speed, not its mean
    x = 0.5 * t + 0.01 * t**2
    assert snb_speed.speed_of(t, x) == pytest.approx(0.5 + 0.02 * 25.0, rel=1e-9)
    assert snb_speed.speed_of(t, x, third=2) == pytest.approx(0.5 + 0.02 * 15.0, rel=1e-9)


def test_committed_roughness_table_is_recomputed_from_the_committed_members():
    keys = ("sigma_end", "sigma_end_se", "sigma_end_c13", "beta", "beta_se")
    committed = _read(snb_speed.DATA / "roughness.csv")
    _assert_same_table(committed, snb_speed.roughness_table(snb_speed.DATA), keys)


def test_ensemble_roughness_is_the_rms_over_members(tmp_path):
    # two members with σ_h = 3 and 4 at the end: the ensemble σ_h is √((9 + 16)/2)
    for e, s in enumerate((3.0, 4.0)):
        with open(tmp_path / f"snb_C0=1_e{e:02d}.csv", "w") as fh:
            fh.write("t,front_position,roughness\n")
            for t in (1.0, 2.0, 4.0):
                fh.write(f"{t},{t},{s * t / 4.0}\n")
    (row,) = snb_speed.roughness_table(tmp_path)
    assert row["n"] == 2
    assert row["sigma_end"] == pytest.approx(math.sqrt(12.5))
    assert row["beta"] == pytest.approx(1.0)  # σ_h ∝ t over the second half
    assert row["sigma_end_se"] == pytest.approx(0.5)


def test_committed_scaling_fits_are_recomputed_from_the_committed_members():
    committed = _read(snb_speed.DATA / "fits.csv")
    fresh = snb_speed.scaling_fits(snb_speed.DATA)
    assert len(committed) == len(fresh)
    _assert_same_table(committed, fresh, ("exponent", "exponent_se"), ids=("series", "points"))


def test_scaling_fit_recovers_a_power_law(tmp_path):
    # fronts x = V t with V = 0.1 C0^0.7, two members per C0: the fit gives 0.7 exactly
    for C0 in (1.0, 2.0, 4.0):
        for e in range(2):
            with open(tmp_path / f"snb_C0={C0:g}_e{e:02d}.csv", "w") as fh:
                fh.write("t,front_position,roughness\n")
                for t in range(10):
                    fh.write(f"{t},{0.1 * C0**0.7 * t + e},0.0\n")
    fits = [f for f in snb_speed.scaling_fits(tmp_path) if f["C0_max"] == 4.0]
    assert fits and all(f["exponent"] == pytest.approx(0.7, abs=1e-9) for f in fits)


def test_scaling_fit_of_three_points_has_no_standard_error(tmp_path):
    for C0 in (3.0, 6.0, 8.0):
        with open(tmp_path / f"snbnl_C0={C0:g}_e00.csv", "w") as fh:
            fh.write("t,front_position,roughness\n")
            for t in range(10):
                fh.write(f"{t},{0.2 * C0 * t},0.0\n")
    fits = snb_speed.scaling_fits(tmp_path)
    assert len(fits) == 2  # C0 >= 3 and all C0: the same three points here
    for fit in fits:
        assert fit["exponent"] == pytest.approx(1.0, abs=1e-9) and math.isnan(fit["exponent_se"])
