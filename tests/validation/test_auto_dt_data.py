"""`scene.dt = "auto"`: the committed step-error data (``python -m validation.auto_dt``) give
the committed table and the error law the scene uses, and the rule keeps the measured error
within the tolerance."""

from __future__ import annotations

import csv

import pytest

import pdebact
from pdebact.scene.schema import DT_ERROR
from validation import auto_dt


def _read(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_committed_table_and_law_follow_from_the_committed_data():
    rows = auto_dt.read_rows()
    want = _read(auto_dt.DATA / "table.csv")
    got = auto_dt.table(rows)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        for k, v in w.items():
            assert g[k] == pytest.approx(float(v), rel=1e-12), k
    assert auto_dt.constants(rows) == DT_ERROR


def test_the_law_bounds_every_measured_error():
    for r in auto_dt.read_rows():
        a, q = DT_ERROR[r["order"]]
        assert r["error"] <= a * r["gamma_C0_dt"] ** q
        # the reference's own error, ≈ its check / (2^q − 1) (a halved step), is under 1%
        assert r["reference_check"] / (2.0 ** DT_ERROR[2][1] - 1.0) < 1e-2 * r["error"]


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("tol", [1e-2, 1e-3])
def test_auto_dt_is_the_law_solved_for_the_tolerance(order, tol):
    scene = pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": 10.0, "dt": "auto"},
        "domain": {"Lx": 1.0, "Ly": 4.0, "nx": 4, "ny": 40},
        "initial": {"C0": 2.0},
        "effects": {"bacteria_diffusion": {"D_B": 1e-3}, "growth": {"gamma": 0.5}},
        "solver": {"time_order": order, "dt_tolerance": tol},
    })  # fmt: skip
    a, q = DT_ERROR[order]
    assert scene.dt == pytest.approx((tol / a) ** (1.0 / q) / (0.5 * 2.0))
