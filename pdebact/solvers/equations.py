r"""One implicit step of one field's equation, on whichever solver layer: `make_equation`.

Every model builds its equations here, so a solver layer is added in this package only (its
branch below, its choice in `pdebact.solvers.backends`). The step is

.. math:: \frac{f - f^{old}}{\Delta t} = \nabla\cdot(D\,w_f\nabla f) - k f + s,

on the grid's finite-volume discretisation (FiPy's; the spectral layer solves the same
discrete system): D a constant, :math:`w_f` the arithmetic mean over each face of a cell array
w (absent: 1), k and s cell arrays (or numbers). The model hands the arrays over as
callables, read before each solve. The equation returned has ``solve(f_old, dt)`` (the new
field, a new array or ``out``), ``report`` (how the last solve ended, `pdebact.solvers.reports`),
``stats`` and ``terms`` (the names of the terms built).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["make_equation"]

Field = Callable[[], "np.ndarray | float"]


def make_equation(
    backend: str,
    grid: Any,
    name: str,
    *,
    diffusion: float | None = None,
    weight: Field | None = None,
    sink: Field | None = None,
    source: Field | None = None,
    tolerance: float = 1e-10,
    max_iterations: int = 5000,
    method: str = "cg",
) -> Any:
    """The implicit step of the module docstring on ``backend`` (resolved: ``"spectral"``,
    ``"fipy"`` or ``"petsc"``).

    Parameters
    ----------
    backend : str
        The solver layer (`pdebact.solvers.backends.choose_solver`).
    grid : pdebact.solvers.fvm.Grid
    name : str
        The field's name (in reports and error messages).
    diffusion : float, optional
        D (length²/time); None: no diffusion term.
    weight, sink, source : callable, optional
        Each returns the cell array (or number) of w, k (1/time) and s (field/time), read before
        every solve.
    tolerance, max_iterations : float, int
        Iterative solves: residual relative to the initial one, and the iteration limit.
    method : {"cg", "lu"}
        FiPy's linear solver (the spectral layer chooses its own, `pdebact.solvers.spectral`).
    """
    if weight is not None and diffusion is None:
        raise ValueError("a diffusion weight needs a diffusion coefficient")
    if backend == "spectral":
        from .spectral import SpectralEquation

        return SpectralEquation(
            grid, diffusion=diffusion, weight=weight, sink=sink, source=source,
            tolerance=tolerance, max_iterations=max_iterations, name=name,
        )  # fmt: skip
    from . import fvm

    inputs: list[tuple[Any, Field]] = []

    def fed(fn: Field | None, label: str):
        if fn is None:
            return None
        var = fvm.cell_field(grid, f"{name}_{label}", 0.0)
        inputs.append((var, fn))
        return var

    coeff: Any = diffusion
    if diffusion is not None and weight is not None:
        coeff = diffusion * fed(weight, "weight").faceValue
    var = fvm.cell_field(grid, name, 0.0)
    eq = fvm.ImplicitEquation(
        var, diffusion=coeff, sink=fed(sink, "sink"), source=fed(source, "source"),
        solver=fvm.SolverConfig(tolerance, max_iterations, method),
    )  # fmt: skip

    def sync() -> None:
        for v, fn in inputs:
            fvm.set_values(v, fn())

    return fvm.FipyEquation(eq, sync)
