"""`validation.work_precision` at --quick size:
what accuracy costs, NB, sNB and agents."""

import math
from itertools import pairwise

import pytest

from tests.helpers import run_notebook_cells, student_k
from validation import work_precision

pytestmark = pytest.mark.slow


def test_work_precision_quick(tmp_path):
    res = work_precision.run(quick=True, out=tmp_path)
    run_notebook_cells("work_precision", res, tmp_path)  # its notebook, on this result
    for name in ("", "_nb", "_snb", "_agents", "_colony"):
        suffix = ".png" if not name else ".csv"
        assert (tmp_path / f"work_precision{name}{suffix}").is_file()
    from pdebact import theory

    # NB: FiPy solves the same equations; on the one-column strip both layers solve directly
    # (the tolerance does not enter), so the speeds agree to round-off (measured 2e-14)
    nb = res["nb"]
    spec = {(r["dx"], r["dt"]): r["speed"] for r in nb if r["backend"] == "spectral"}
    fipy_nb = [r for r in nb if r["backend"] == "fipy"]
    assert len({r["tolerance"] for r in fipy_nb}) == 2
    for r in fipy_nb:
        assert r["speed"] == pytest.approx(spec[(r["dx"], r["dt"])], rel=1e-9)
        assert r["cpu_s"] > 0
    snb = res["snb"]
    ref = next(r for r in snb if r["strategy"] == "reference")
    grid = {(r["dx"], r["dt"]): r for r in snb if r["strategy"].startswith("spectral, 1")}
    k = student_k(min(r["n"] for r in grid.values()))
    # the noise slows the front below the mean-field speed of the same lattice (with Bramson's lag)
    t1, t2 = work_precision.SNB["t_end"] / 2, work_precision.SNB["t_end"]
    vd, ld = theory.discrete_front_speed(1.0, work_precision.SNB["D_B"], ref["dx"], ref["dt"])
    assert (
        ref["speed"]
        < theory.bramson_mean_speed(vd, ld, t1, t2) - student_k(ref["n"]) * ref["speed_se"]
    )
    dxs = sorted({dx for dx, _ in grid})
    for dt in sorted({dt for _, dt in grid}):
        coarse, fine = grid[(dxs[-1], dt)], grid[(dxs[0], dt)]
        # refining dx reduces the error by more than the two ensembles' SE (the reference's SE is
        # common to both and drops out), in the direction of the mean-field dispersion relation
        se = math.hypot(coarse["speed_se"], fine["speed_se"]) / ref["speed"]
        sign = math.copysign(1.0, coarse["mf_error_estimate"] - fine["mf_error_estimate"])
        assert sign * (coarse["error"] - fine["error"]) > k * se
        # the coarse lattice's error is resolved
        assert coarse["abs_error"] > k * coarse["error_se"]
    # solver tolerance: looser PCG takes fewer iterations and moves the mean by less than its SE
    tol = sorted((r for r in snb if r["strategy"].startswith("spectral, 2")),
                 key=lambda r: r["tolerance"])  # fmt: skip
    for tight, loose in pairwise(tol):
        assert loose["cg_iterations_per_solve"] < tight["cg_iterations_per_solve"]
    for r in tol:
        assert r["tight_abs_error"] <= student_k(r["n"]) * r["tight_error_se"]
    # FiPy: the same trajectories as the spectral layer for the same seeds, far inside the SE
    fipy = next(r for r in snb if r["backend"] == "fipy")
    assert fipy["paired_max_rel_diff"] < 1e-3 * tol[0]["speed_se"] / tol[0]["speed"]
    assert fipy["cpu_s"] > tol[0]["cpu_s"]
    # agents, Hertz pair: second order with the error per step controlled: error ∝ tol^{2/3}
    pair = sorted(res["agents"], key=lambda r: -r["tolerance"])
    for big, small in pairwise(pair):
        assert small["error"] < big["error"] and small["substeps"] >= big["substeps"]
        if big["tolerance"] <= 1e-4:  # asymptotic: the ratio of successive errors is the order
            measured = big["error"] / small["error"]
            assert measured == pytest.approx(big["error_estimate"] / small["error_estimate"],
                                             rel=0.15)  # fmt: skip
    # agents, colony: the window is short enough that every run divides the same cells
    colony = res["colony"]
    assert all(r["ids_match"] for r in colony)
    ino = [r for r in colony if r["phase"] == "inoculum"]
    for h in sorted({r["horizon"] for r in ino}):
        rs = sorted((r for r in ino if r["horizon"] == h), key=lambda r: -r["tolerance"])
        # pushing the inoculum apart is set by the error control: the error falls with the
        # tolerance, and a tighter one costs more force evaluations
        for big, small in pairwise(rs):
            assert small["rms_dr"] < big["rms_dr"]
            assert small["substeps"] >= big["substeps"]
