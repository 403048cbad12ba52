"""`validation.front_speed` at --quick size:
V against C0 for the four models."""

import pytest

from tests.helpers import run_notebook_cells, student_k
from validation import front_speed

pytestmark = pytest.mark.slow


def test_front_speed_quick(tmp_path):
    rows = front_speed.run(quick=True, out=tmp_path)
    run_notebook_cells("front_speed", rows, tmp_path)  # its notebook, on this result
    assert (tmp_path / "front_speed.png").is_file()
    for r in rows:
        if r["model"] in ("NB", "NBNL"):
            assert r["speed"] == pytest.approx(r["v_bramson"], rel=0.02)
    noisy = [r for r in rows if r["model"] in ("sNB", "sNBNL")]
    k = student_k(noisy[0]["n"])  # Student-t for the seed count (4 seeds: 5.84)
    for r in noisy:
        # demographic noise never speeds the front up: measured against the mean-field front
        # of the same plate (lattice and transient included), not against v*
        assert r["speed"] <= r["v_mean_field"] + k * r["speed_se"]
    # and it slows it, by more than k SE, where the quick plate resolves the deficit: sNB at the
    # largest C0 (measured 0.51 v* ± 0.014 against 0.69 v*; at small C0 the quick plate's fronts
    # are dominated by the lattice, 0.43 v* with and without noise). The mean-field front of
    # the same plate fails this bound by construction (speed = v_mean_field, SE = 0).
    top = max((r for r in noisy if r["model"] == "sNB"), key=lambda r: r["C0"])
    assert top["speed"] + k * top["speed_se"] < top["v_mean_field"]
