"""The benchmark's measurement functions report consistent rows (timings are not asserted)."""

import math

import pytest

from pdebact.runs.bench import continuum_scene, time_continuum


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


def test_interleaved_rows_and_ratio(tmp_path):
    from pdebact.runs.bench import bench, time_interleaved

    rows = time_interleaved("sNB", 16, ("spectral", "fipy"), steps=2)
    assert [r["backend"] for r in rows] == ["spectral", "fipy"]
    spectral, fipy = rows
    assert spectral["ratio_to_spectral"] == 1.0
    assert math.isclose(fipy["ratio_to_spectral"], fipy["s_per_step"] / spectral["s_per_step"])
    out = tmp_path / "b.csv"
    rows = bench(out=out, sizes=[16], models=["NB"], backends=("spectral",), steps=1,
                 agents=False, echo=lambda s: None)  # fmt: skip
    assert len(rows) == 1 and rows[0]["backend"] == "spectral" and out.exists()
    assert "ratio_to_spectral" in out.read_text().splitlines()[0]


def test_cli_bench_takes_the_subset_options(tmp_path, capsys):
    from pdebact.cli import main

    out = tmp_path / "cli.csv"
    argv = ["bench", "--sizes", "16", "--models", "sNB", "--backends", "spectral",
            "--steps", "1", "--no-agents", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 2 and ",spectral,256," in lines[1]
    assert "sNB" in capsys.readouterr().out


def test_both_time_orders_are_timed_side_by_side():
    from pdebact.runs.bench import time_interleaved

    rows = time_interleaved("NB", 16, ("spectral", "fipy"), steps=1, orders=(1, 2))
    assert [(r["time_order"], r["backend"]) for r in rows] == [
        (1, "spectral"), (1, "fipy"), (2, "spectral"), (2, "fipy")]  # fmt: skip
    s1, f1, s2, f2 = rows
    # FiPy against the spectral layer of the same order; each against its own layer's order 1
    assert math.isclose(f2["ratio_to_spectral"], f2["s_per_step"] / s2["s_per_step"])
    assert math.isclose(s2["ratio_to_order1"], s2["s_per_step"] / s1["s_per_step"])
    assert math.isclose(f2["ratio_to_order1"], f2["s_per_step"] / f1["s_per_step"])
    assert s1["ratio_to_order1"] == 1.0 and f1["ratio_to_spectral"] > 0


def test_cli_bench_takes_the_time_orders(tmp_path):
    from pdebact.cli import main

    out = tmp_path / "orders.csv"
    argv = ["bench", "--sizes", "16", "--models", "sNB", "--backends", "spectral", "--steps",
            "1", "--no-agents", "--time-orders", "1", "2", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    lines = out.read_text().splitlines()
    assert len(lines) == 3 and "time_order" in lines[0]
