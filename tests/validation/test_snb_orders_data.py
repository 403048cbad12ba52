"""The committed sNB time-order ensembles (`python -m validation.work_precision --snb-orders`):
their errors are what the speeds and SEs give, and they carry what `validation/README.md` says
of them."""

import csv
import math

import pytest

from validation.common import HERE
from validation.work_precision import SNB_ORDERS

DATA = HERE / "data" / "work_precision" / "snb_orders.csv"


def _rows():
    with open(DATA) as fh:
        rows = list(csv.DictReader(fh))
    return [{k: (v if k in ("strategy", "backend", "method") else float(v)) for k, v in r.items()}
            for r in rows]  # fmt: skip


def _ref(rows, name):
    (r,) = [r for r in rows if r["strategy"] == name]
    return r


def test_errors_are_the_speeds_against_the_references():
    rows = _rows()
    for prefix, ref in (
        ("", _ref(rows, "orders reference")),
        ("total_", _ref(rows, "fine reference")),
    ):
        for r in rows:
            e = r["speed"] / ref["speed"] - 1.0
            se = (
                math.hypot(r["speed_se"], r["speed"] * ref["speed_se"] / ref["speed"])
                / ref["speed"]
            )
            assert r[prefix + "error"] == pytest.approx(e, rel=1e-9, abs=1e-15)
            assert r[prefix + "error_se"] == pytest.approx(se, rel=1e-9)


def test_the_plan_of_the_committed_run():
    rows = _rows()
    cases = [r for r in rows if r["strategy"].startswith("order ")]
    assert sorted({r["dt"] for r in cases}, reverse=True) == list(SNB_ORDERS["dts"])
    assert all(r["n"] == SNB_ORDERS["n"] and r["dx"] == SNB_ORDERS["dx"] for r in rows[:-1])
    assert _ref(rows, "fine reference")["dx"] == SNB_ORDERS["fine_dx"]


def test_second_order_removes_the_resolved_dt_error_and_reaches_one_percent_at_dt_02():
    rows = _rows()
    case = {(int(r["time_order"]), r["dt"]): r for r in rows if r["strategy"].startswith("order ")}
    # order 1 at dt = 0.2 is resolved and slow; order 2's dt error is within 2 SE at every dt
    r1 = case[(1, 0.2)]
    assert r1["error"] < -2 * r1["error_se"]
    assert all(abs(r["error"]) < 2 * r["error_se"] for (o, _), r in case.items() if o == 2)
    # the 1% level (|total error| + 2 SE) at dt = 0.2, 8× fewer steps than order 1's dt = 0.025
    assert case[(2, 0.2)]["total_error_upper"] <= 0.01
