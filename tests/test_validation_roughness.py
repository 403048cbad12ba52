"""`validation.roughness` at --quick size, with the checks its data support.

Tolerances come from theory (next term of the pulled-front expansion), from the data's own
systematic spread (fit windows), or from the ensemble's standard errors. (One file per validation
script, so that the test run's workers share them out.)
"""

import math

import pytest

from validation import roughness

pytestmark = pytest.mark.slow


def test_roughness_quick(tmp_path):
    rows = {(r["model"], r["C0"]): r for r in roughness.run(quick=True, out=tmp_path)}
    assert (tmp_path / "roughness.png").is_file()
    lo, hi = rows[("sNBNL", 0.5)], rows[("sNBNL", 4.0)]
    # the sNBNL transition: fronts roughen fast at small C0 and saturate at large C0
    gap = lo["beta_mean"] - hi["beta_mean"]
    assert gap > 3 * math.hypot(lo["beta_se"], hi["beta_se"])
    assert lo["beta_mean"] > 0.5
