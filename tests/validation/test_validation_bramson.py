"""`validation.bramson` at --quick size:
the Bramson lag and the discrete dispersion relation."""

import math

import pytest

from validation import bramson

pytestmark = pytest.mark.slow


def test_bramson_quick(tmp_path):
    res = bramson.run(quick=True, out=tmp_path)
    assert (tmp_path / "bramson.png").is_file() and (tmp_path / "bramson_lag.csv").is_file()
    early, late = res["lag"]
    expected = late["expected_3_over_2lambda"]
    # the window drift measures the slower corrections: the late fit is within it of 3/(2λ)
    drift = abs(early["lag_coefficient"] - late["lag_coefficient"])
    assert abs(late["lag_coefficient"] - expected) <= drift + 3 * late["lag_se"]
    for d in res["dispersion"]:
        # measured vs discrete theory + Bramson: within the t^{-3/2} term's window average
        t1, t2 = 15.0, 30.0
        evs = 3 * math.sqrt(math.pi) / 2 * 2 * (t1**-0.5 - t2**-0.5) / (t2 - t1)
        assert abs(d["v_measured"] - d["v_predicted"]) <= evs
