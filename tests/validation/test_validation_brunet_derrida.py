"""`validation.brunet_derrida` at --quick size:
the noise deficit against Brunet–Derrida."""

from itertools import pairwise

import pytest

from tests.helpers import gap_in_se, run_notebook_cells, student_k
from validation import brunet_derrida

pytestmark = pytest.mark.slow


def test_brunet_derrida_quick(tmp_path):
    res = brunet_derrida.run(quick=True, out=tmp_path)
    run_notebook_cells("brunet_derrida", res, tmp_path)  # its notebook, on this result
    rows = sorted(res, key=lambda r: r["N"])
    assert (tmp_path / "brunet_derrida.png").is_file()
    k = student_k(rows[0]["n"])
    for r in rows:
        se = r["deficit_se"]
        # noise slows the front, by the Brunet–Derrida amount up to the next order of 1/ln N
        assert r["deficit"] > k * se
        assert abs(r["deficit"] - r["bd_deficit"]) <= k * se + r["next_order"]
        # sharper: between the leading form (L = ln N) and the resummed L = ln N + 3 ln ln N
        assert r["bd_resummed"] - k * se <= r["deficit"] <= r["bd_deficit"] + k * se
    for strong, weak in pairwise(rows):
        # the deficit shrinks as N grows
        assert gap_in_se(strong, weak, "deficit") > k
