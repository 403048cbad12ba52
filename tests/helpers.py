"""Small scene factories and statistics shared by the tests.

The validation tests' tolerances come from theory (the next term of the pulled-front expansion),
from the data's own systematic spread (fit windows), or from the ensemble's standard errors
(`gap_in_se`, `student_k`); one test file per validation script, so that the test run's workers
share them out.
"""

from __future__ import annotations

import math

import pdebact


def strip_scene(
    D_B=1.0,
    C0=1.0,
    dx=0.25,
    dt=0.05,
    t_end=40.0,
    Ly=110.0,
    nonlinear=False,
    D=0.5,
    b=5.0,
    every=0.5,
    nx=1,
    noise=None,
    method="auto",
    **extra,
):
    """A planar front in a strip of ``nx`` columns (front along y)."""
    effects = {
        "nutrient_diffusion": {"D": D},
        "bacteria_diffusion": {"D_B": D_B, "nonlinear": nonlinear},
        "growth": {"gamma": 1.0},
    }
    if noise is not None:
        effects["noise"] = {"mu": noise}
    data = {
        "scene": {"kind": "continuum", "t_end": t_end, "dt": dt, "seed": 11},
        "domain": {"Lx": nx * dx, "Ly": Ly, "nx": nx, "ny": int(round(Ly / dx))},
        "initial": {"C0": C0, "a": 20.0, "b": b},
        "effects": effects,
        "output": {"every": every},
        "solver": {"method": method},
    }
    return pdebact.scene_from_dict(data, overrides=extra or None)


def small_scene(effects, n=32, L=2.0, t_end=2.0, dt=0.05, C0=1.0, **overrides):
    """A small square continuum scene with the given effect tables."""
    data = {
        "scene": {"kind": "continuum", "t_end": t_end, "dt": dt, "seed": 5},
        "domain": {"Lx": L, "Ly": L, "nx": n, "ny": n},
        "initial": {"C0": C0, "a": 20.0, "b": 0.5},
        "effects": effects,
        "output": {"every": t_end / 4},
    }
    return pdebact.scene_from_dict(data, overrides=overrides or None)


def assert_raw_conservation(model) -> None:
    """The raw solves' conservation errors of the last step against what their tolerance allows.

    A solve of a conserving operator leaks at most √n‖r‖/Σb of its total, ‖r‖ within the
    tolerance it stopped at: half the fix-up's budget
    (`pdebact.solvers.reports.SolveReport.mass_budget`). The fix-up then restores the total; this
    checks the solve *before* it did.
    """
    assert model.fixup.last, "no fix-up was recorded"
    for name, last in model.fixup.last.items():
        assert last["raw_error"] <= 0.5 * last["budget"], (name, last)


def gap_in_se(hi, lo, key):
    """hi[key] − lo[key] in units of their combined standard error."""
    return (hi[key] - lo[key]) / math.hypot(hi[key + "_se"], lo[key + "_se"])


def student_k(n):
    """One-sided 99.5% Student-t factor for a standard error from n members (3 SE for large n)."""
    from scipy.stats import t

    return float(t.ppf(0.995, n - 1))


def run_notebook_cells(name: str, res, out) -> dict:
    """Execute the code cells of ``validation/notebooks/NAME.ipynb`` (as `validation.make_notebooks`
    writes them) in this process, with ``module.run`` returning ``res`` (the result the calling
    test has computed) instead of computing it again: the cells that pick columns from it and
    show its picture run as in a kernel. Returns the cells' namespace."""
    import os
    from pathlib import Path
    from types import SimpleNamespace

    import nbformat

    path = Path(__file__).resolve().parents[1] / "validation" / "notebooks" / f"{name}.ipynb"
    cells = [c.source for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
    ns: dict = {}
    old = os.environ.get("PDEBACT_VALIDATION_OUT")
    os.environ["PDEBACT_VALIDATION_OUT"] = str(out)
    try:
        exec(compile(cells[0], f"{name}.ipynb[0]", "exec"), ns)
        assert ns["module"].__name__ == f"validation.{name}"
        ns["module"] = SimpleNamespace(run=lambda **kw: res)
        for i, src in enumerate(cells[1:], 1):
            exec(compile(src, f"{name}.ipynb[{i}]", "exec"), ns)
    finally:
        if old is None:
            os.environ.pop("PDEBACT_VALIDATION_OUT")
        else:
            os.environ["PDEBACT_VALIDATION_OUT"] = old
    return ns


def warm_numba_caches() -> None:
    """Compile the package's numba kernels once, in this process, so that the test workers
    load them from numba's cache instead of each compiling them again (the cold compile of
    the kernels is minutes of CPU on a fresh machine). Tiny runs of each built-in model kind
    on the spectral layer, both time orders and both noise generators, and an agent colony."""
    import pdebact

    small = {"domain.nx": 8, "domain.ny": 16, "domain.Lx": 0.16, "domain.Ly": 0.32,
             "initial.b": 0.1, "output.png": False}  # fmt: skip
    for name in ("fisher-front", "snb-front", "snbnl-fingers"):
        for order in (1, 2):
            for gen in ("sequential", "keyed") if name != "fisher-front" else ("sequential",):
                over = {**small, "solver.time_order": order, "solver.backend": "spectral"}
                if name != "fisher-front":
                    over["effects.noise.generator"] = gen
                m = pdebact.build(pdebact.load_scene(name, overrides=over))
                for _ in range(2):
                    m.step(m.scene.dt)
    agents = {"domain.Lx": 20.0, "domain.Ly": 40.0, "domain.nx": 20, "domain.ny": 40,
              "initial.n_cells": 20, "output.png": False}  # fmt: skip
    m = pdebact.build(pdebact.load_scene("agents-line", overrides=agents))
    m.advance(0.2)
