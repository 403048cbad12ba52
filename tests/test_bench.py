"""The benchmark's measurement functions report consistent rows (timings are not asserted)."""

import math

import pytest

from pdebact.bench import continuum_scene, time_continuum


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
def test_time_continuum_row(backend):
    r = time_continuum("sNBNL", 24, backend, steps=1)
    assert r["backend"] == backend and r["cells"] == 576
    assert math.isclose(r["us_per_cell_step"], 1e6 * r["s_per_step"] / 576)
    assert math.isclose(r["cell_steps_per_s"], 576 / r["s_per_step"])
    assert r["peak_bytes_per_cell"] > 0


def test_bench_scene_has_the_paper_parameters():
    sc = continuum_scene("sNB", 64, "auto")
    assert sc.effects.bacteria_diffusion.D_B == 5e-4 and sc.effects.noise.mu == 0.05
    assert sc.domain.Lx == pytest.approx(0.02 * 64)
