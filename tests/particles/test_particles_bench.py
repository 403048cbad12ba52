"""The throughput benchmark runs and reports each thread count against the first."""

from particles import bench


def test_bench_reports_cell_evaluations_per_thread_count(capsys):
    bench.main(["300", "--steps", "5", "--outer", "1", "--repeat", "1", "--threads", "1", "2"])
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "cell-evals/s=" in ln]
    assert len(lines) == 6  # relax, relax-shuffled, grow at each of the two thread counts
    assert sum("threads=1 " in ln and ln.endswith("x1.00") for ln in lines) == 3
    assert sum("threads=2 " in ln for ln in lines) == 3
