"""The validation scripts at --quick size, with the checks their data support.

Tolerances come from theory (next term of the pulled-front expansion), from the data's own
systematic spread (fit windows), or from the ensemble's standard errors.
"""

import math

import pytest

from validation import bramson, front_speed, roughness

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


def test_front_speed_quick(tmp_path):
    rows = front_speed.run(quick=True, out=tmp_path)
    assert (tmp_path / "front_speed.png").is_file()
    for r in rows:
        if r["model"] in ("NB", "NBNL"):
            assert r["speed"] == pytest.approx(r["v_bramson"], rel=0.02)
        else:  # demographic noise slows the front below the mean-field speed
            assert r["speed"] + 3 * r["speed_se"] < r["v_star"]


def test_roughness_quick(tmp_path):
    rows = {(r["model"], r["C0"]): r for r in roughness.run(quick=True, out=tmp_path)}
    assert (tmp_path / "roughness.png").is_file()
    lo, hi = rows[("sNBNL", 0.5)], rows[("sNBNL", 4.0)]
    # the sNBNL transition: fronts roughen fast at small C0 and saturate at large C0
    gap = lo["beta_mean"] - hi["beta_mean"]
    assert gap > 3 * math.hypot(lo["beta_se"], hi["beta_se"])
    assert lo["beta_mean"] > 0.5
