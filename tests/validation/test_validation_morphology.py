"""`validation.morphology` at --quick size:
the snapshot rows and their scalar measures."""

from itertools import pairwise

import pytest

from tests.helpers import gap_in_se, run_notebook_cells, student_k
from validation import morphology

pytestmark = pytest.mark.slow


def test_morphology_quick(tmp_path):
    rows = morphology.run(quick=True, out=tmp_path)
    run_notebook_cells("morphology", rows, tmp_path)  # its notebook, on this result
    assert (tmp_path / "morphology.png").is_file() and (tmp_path / "morphology.csv").is_file()
    # every panel is compared at comparable colony size
    assert all(r["reached"] == r["n_seeds"] for r in rows)
    k = student_k(rows[0]["n_seeds"])
    a = sorted((r for r in rows if r["row"] == "a"), key=lambda r: r["D_B"])
    c = sorted((r for r in rows if r["row"] == "c"), key=lambda r: r["C0"])
    # (a) the front narrows as D_B decreases
    for narrow, wide in pairwise(a):
        assert gap_in_se(wide, narrow, "front_width") > k
    # (c) sNBNL: jagged fronts at small C0, smooth at large C0 (contour length over width)
    assert gap_in_se(c[0], c[-1], "perimeter_ratio") > k
    # nonlinear diffusion, not the noise alone, makes the front jagged (same C0 and D_B)
    snb = next(r for r in rows if r["model"] == "sNB" and r["C0"] == c[0]["C0"]
               and r["D_B"] == c[0]["D_B"])  # fmt: skip
    assert gap_in_se(c[0], snb, "perimeter_ratio") > k
