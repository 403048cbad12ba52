"""The committed work–precision tables of `validation.time_order` are what its analysis gives
from the committed errors and costs; the interpolation it rests on is exact on power laws."""

import math

import pytest

from validation import time_order


def _folders():
    return sorted(d for d in time_order.DATA.glob("dx*") if (d / "table.csv").is_file())


def test_both_grids_are_committed():
    assert [d.name for d in _folders()] == ["dx0.01", "dx0.02"]


@pytest.mark.parametrize("folder", _folders(), ids=lambda d: d.name)
def test_committed_table_is_recomputed_from_the_committed_errors_and_costs(folder):
    errors = time_order.read_rows(folder / "errors.csv")
    costs = time_order.read_rows(folder / "costs.csv")
    committed = time_order.read_rows(folder / "table.csv")
    fresh = time_order.work_table(errors, costs)
    assert [(r["target"], r["code"]) for r in committed] == [
        (r["target"], r["code"]) for r in fresh
    ]
    for old, new in zip(committed, fresh, strict=True):
        for key in ("dt", "s_per_unit_time", "over_spectral_2"):
            assert old[key] == pytest.approx(new[key], rel=1e-6), (old["code"], key)
    # every code reached every target it was measured for except where its steps stop
    assert {r["code"] for r in fresh} >= {"spectral-1", "spectral-2", "py-pde"}


def test_target_step_is_exact_on_a_power_law():
    # errors C dt^q at dt = 0.2 / 2^k: the interpolated Δt of a target is (target / C)^(1/q)
    for q, C in ((1, 0.26), (2, 1.2)):
        errors = [{"code": f"spectral-{q}", "dt": 0.2 / 2**k, "error": C * (0.2 / 2**k) ** q}
                  for k in range(12)]  # fmt: skip
        for target in (1e-2, 1e-3, 1e-4):
            dt = time_order.target_dt(f"spectral-{q}", target, errors)
            assert dt == pytest.approx((target / C) ** (1 / q), rel=1e-12)


def test_pypde_runs_at_its_limit_when_that_is_accurate_enough():
    pp = [{"code": "py-pde", "dt": 1e-3, "error": 1.7e-4},
          {"code": "py-pde", "dt": 5e-4, "error": 8.5e-5},
          {"code": "py-pde", "dt": 5e-5, "error": 8.5e-6}]  # fmt: skip
    assert time_order.target_dt("py-pde", 1e-2, pp) == 1e-3
    assert time_order.target_dt("py-pde", 1e-4, pp) == 5e-4
    assert time_order.target_dt("py-pde", 1e-5, pp) == 5e-5
    assert time_order.target_dt("py-pde", 1e-6, pp) is None


def test_work_table_is_cost_per_step_over_the_step_of_the_target():
    # spectral-2 with error 0.625 dt²: 1e-4 at dt = 0.004 √10; py-pde at 5e-4 (its error 8.5e-5)
    dt2 = 0.004 * math.sqrt(10.0)
    errors = [{"code": "spectral-2", "dt": 0.04, "error": 1e-3},
              {"code": "spectral-2", "dt": 0.004, "error": 1e-5},
              {"code": "py-pde", "dt": 1e-3, "error": 1.7e-4},
              {"code": "py-pde", "dt": 5e-4, "error": 8.5e-5}]  # fmt: skip
    costs = [{"code": "spectral-2", "dt": d, "s_per_step": 0.02} for d in (0.04, dt2, 0.004)]
    costs += [{"code": "py-pde", "dt": d, "s_per_step": 2e-3} for d in (1e-3, 5e-4)]
    by = {(r["target"], r["code"]): r for r in time_order.work_table(errors, costs)}
    assert by[(1e-4, "spectral-2")]["dt"] == pytest.approx(dt2)
    assert by[(1e-4, "spectral-2")]["s_per_unit_time"] == pytest.approx(0.02 / dt2)
    assert by[(1e-4, "py-pde")]["s_per_unit_time"] == pytest.approx(2e-3 / 5e-4)
    assert by[(1e-4, "py-pde")]["over_spectral_2"] == pytest.approx((2e-3 / 5e-4) / (0.02 / dt2))
    assert by[(1e-3, "py-pde")]["dt"] == 1e-3  # its limit is accurate enough for 1e-3
    assert (1e-5, "py-pde") not in by  # not measured that far
    # a cost that was not measured at the target's step is an error, not a silent neighbour
    with pytest.raises(ValueError, match="no cost measured"):
        time_order.work_table(errors, costs[1:])
