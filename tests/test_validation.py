"""The validation scripts at --quick size, with the checks their data support.

Tolerances come from theory (next term of the pulled-front expansion), from the data's own
systematic spread (fit windows), or from the ensemble's standard errors.
"""

import math
from itertools import pairwise

import pytest

from validation import (
    bramson,
    brunet_derrida,
    front_speed,
    morphology,
    roughness,
    work_precision,
)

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
    noisy = [r for r in rows if r["model"] in ("sNB", "sNBNL")]
    k = _k(noisy[0]["n"])  # Student-t for the seed count (4 seeds: 5.84)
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


def test_roughness_quick(tmp_path):
    rows = {(r["model"], r["C0"]): r for r in roughness.run(quick=True, out=tmp_path)}
    assert (tmp_path / "roughness.png").is_file()
    lo, hi = rows[("sNBNL", 0.5)], rows[("sNBNL", 4.0)]
    # the sNBNL transition: fronts roughen fast at small C0 and saturate at large C0
    gap = lo["beta_mean"] - hi["beta_mean"]
    assert gap > 3 * math.hypot(lo["beta_se"], hi["beta_se"])
    assert lo["beta_mean"] > 0.5


def _gap(hi, lo, key):
    """hi[key] − lo[key] in units of their combined standard error."""
    return (hi[key] - lo[key]) / math.hypot(hi[key + "_se"], lo[key + "_se"])


def _k(n):
    """One-sided 99.5% Student-t factor for a standard error from n members (3 SE for large n)."""
    from scipy.stats import t

    return float(t.ppf(0.995, n - 1))


def test_morphology_quick(tmp_path):
    rows = morphology.run(quick=True, out=tmp_path)
    assert (tmp_path / "morphology.png").is_file() and (tmp_path / "morphology.csv").is_file()
    # every panel is compared at comparable colony size
    assert all(r["reached"] == r["n_seeds"] for r in rows)
    k = _k(rows[0]["n_seeds"])
    a = sorted((r for r in rows if r["row"] == "a"), key=lambda r: r["D_B"])
    c = sorted((r for r in rows if r["row"] == "c"), key=lambda r: r["C0"])
    # (a) the front narrows as D_B decreases
    for narrow, wide in pairwise(a):
        assert _gap(wide, narrow, "front_width") > k
    # (c) sNBNL: jagged fronts at small C0, smooth at large C0 (contour length over width)
    assert _gap(c[0], c[-1], "perimeter_ratio") > k
    # nonlinear diffusion, not the noise alone, makes the front jagged (same C0 and D_B)
    snb = next(r for r in rows if r["model"] == "sNB" and r["C0"] == c[0]["C0"]
               and r["D_B"] == c[0]["D_B"])  # fmt: skip
    assert _gap(c[0], snb, "perimeter_ratio") > k


def test_brunet_derrida_quick(tmp_path):
    rows = sorted(brunet_derrida.run(quick=True, out=tmp_path), key=lambda r: r["N"])
    assert (tmp_path / "brunet_derrida.png").is_file()
    k = _k(rows[0]["n"])
    for r in rows:
        se = r["deficit_se"]
        # noise slows the front, by the Brunet–Derrida amount up to the next order of 1/ln N
        assert r["deficit"] > k * se
        assert abs(r["deficit"] - r["bd_deficit"]) <= k * se + r["next_order"]
        # sharper: between the leading form (L = ln N) and the resummed L = ln N + 3 ln ln N
        assert r["bd_resummed"] - k * se <= r["deficit"] <= r["bd_deficit"] + k * se
    for strong, weak in pairwise(rows):
        # the deficit shrinks as N grows
        assert _gap(strong, weak, "deficit") > k


def test_work_precision_quick(tmp_path):
    res = work_precision.run(quick=True, out=tmp_path)
    for name in ("", "_nb", "_snb", "_agents", "_colony"):
        suffix = ".png" if not name else ".csv"
        assert (tmp_path / f"work_precision{name}{suffix}").is_file()
    from pdebact import theory

    snb = res["snb"]
    ref = next(r for r in snb if r["strategy"] == "reference")
    grid = {(r["dx"], r["dt"]): r for r in snb if r["strategy"].startswith("spectral, 1")}
    k = _k(min(r["n"] for r in grid.values()))
    # the noise slows the front below the mean-field speed of the same lattice (with Bramson's lag)
    t1, t2 = work_precision.SNB["t_end"] / 2, work_precision.SNB["t_end"]
    vd, ld = theory.discrete_front_speed(1.0, work_precision.SNB["D_B"], ref["dx"], ref["dt"])
    assert ref["speed"] < theory.bramson_mean_speed(vd, ld, t1, t2) - _k(ref["n"]) * ref["speed_se"]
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
        assert r["tight_abs_error"] <= _k(r["n"]) * r["tight_error_se"]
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
