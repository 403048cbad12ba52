"""The committed sNB speed table is what `validation.snb_speed` computes from the committed data."""

import csv
import math

import pytest

from validation import snb_speed


def _read(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_committed_table_is_recomputed_from_the_committed_members():
    table = snb_speed.DATA / "table.csv"
    members = sorted(snb_speed.DATA.glob("*_C0=*_e*.csv"))
    assert members, "no member data committed"
    committed = _read(table)
    fresh = snb_speed.table(snb_speed.DATA)
    assert [(r["series"], float(r["C0"]), int(r["n"])) for r in committed] == [
        (r["series"], r["C0"], r["n"]) for r in fresh
    ]
    for old, new in zip(committed, fresh, strict=True):
        for key in ("V", "V_se", "V_over_vstar", "V_mid_over_vstar", "lambda_dx"):
            a, b = float(old[key]), new[key]
            if math.isnan(b):
                assert math.isnan(a)
            else:
                assert a == pytest.approx(b, rel=1e-5), key  # the table keeps 6 digits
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
