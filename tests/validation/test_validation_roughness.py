"""`validation.roughness` at --quick size:
the sNBNL roughening transition."""

import math

import pytest

from tests.helpers import run_notebook_cells
from validation import roughness

pytestmark = pytest.mark.slow


def test_roughness_quick(tmp_path):
    res = roughness.run(quick=True, out=tmp_path)
    run_notebook_cells("roughness", res, tmp_path)  # its notebook, on this result
    rows = {(r["model"], r["C0"]): r for r in res}
    assert (tmp_path / "roughness.png").is_file()
    lo, hi = rows[("sNBNL", 0.5)], rows[("sNBNL", 4.0)]
    # the sNBNL transition: fronts roughen fast at small C0 and saturate at large C0
    gap = lo["beta_mean"] - hi["beta_mean"]
    assert gap > 3 * math.hypot(lo["beta_se"], hi["beta_se"])
    assert lo["beta_mean"] > 0.5
