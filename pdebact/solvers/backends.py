"""Which solver a continuum scene runs on, and how much memory that takes (no FiPy import).

`choose_linear_method` and `choose_backend` resolve ``solver.method`` and ``solver.backend =
"auto"``; `bytes_per_cell` is the measured memory of each backend and model, which the scene
check (`pdebact.scene.schema`) charges before any work starts. Nothing here imports FiPy: FiPy's
solver suite is fixed at its first import (`pdebact.solvers.suite`), after the scene is checked.
"""

from __future__ import annotations

#: Resident bytes per grid cell of a continuum model (fields, equations, solver work arrays), as
#: charged: the measured growth of the peak resident set over `pdebact.build` and three steps,
#: per backend, model and time order, plus a margin of 10–20 % (README "Performance" gives the
#: measurements and the command, ``python -m validation.memory_per_cell``).
BYTES_PER_CELL = {
    ("fipy", "cg"): 2500,
    ("fipy", "lu"): 4000,
    ("spectral", False): 160,
    ("spectral", True): 224,
    ("spectral", False, 2): 200,
    ("spectral", True, 2): 280,
}


def bytes_per_cell(backend: str, method: str, nonlinear: bool, time_order: int = 1) -> int:
    r"""Memory per grid cell of a continuum model.

    Parameters
    ----------
    backend : {"spectral", "fipy", "petsc"}
        Resolved (``"petsc"`` holds FiPy's objects on each rank).
    method : {"cg", "lu"}
        The resolved linear method (FiPy's LU keeps its factors).
    nonlinear : bool
        Bacteria diffusion :math:`D_B\nabla\cdot(c\nabla\rho_B)` (NBNL, sNBNL).
    time_order : {1, 2}
        ``solver.time_order`` (its stage arrays; FiPy's charge covers them).
    """
    if backend == "spectral":
        if time_order == 2:
            return BYTES_PER_CELL[("spectral", bool(nonlinear), 2)]
        return BYTES_PER_CELL[("spectral", bool(nonlinear))]
    return BYTES_PER_CELL[("fipy", method)]


def choose_linear_method(method: str, tolerance: float, sigma: float | None, dt: float) -> str:
    r"""Resolve ``solver.method = "auto"`` to ``"lu"`` (direct) or ``"cg"`` (conjugate gradients).

    An iterative solve leaves an error of about ``tolerance`` × the solution's norm in every
    cell, of either sign. Ahead of a pulled front the true :math:`\rho_B` is exponentially small,
    and the positive errors are seeds that grow at the rate :math:`\gamma C_0`: in a mean-field
    run they ignite the plate ahead of the front (measured: a front speed 3.16 instead of 1.95 at
    dx = 0.125, CG at tolerance 1e-10). A direct LU solve of these M-matrices with non-negative
    right-hand sides adds and divides only non-negative numbers, so every cell keeps its relative
    accuracy. With noise, the Dornic step removes any bacteria fraction far below its cut-off
    :math:`1/\lambda = \sigma^2\Delta t/2` in the same step, so CG is safe when that cut-off is at
    least 1000 × the tolerance. ``"auto"`` picks CG exactly then, and LU otherwise.
    """
    if method != "auto":
        return method
    if sigma is not None and 0.5 * sigma**2 * dt >= 1e3 * tolerance:
        return "cg"
    return "lu"


def choose_backend(backend: str, method: str, nonlinear: bool, nx: int) -> str:
    """Resolve ``solver.backend = "auto"``: the fast spectral layer wherever it is accurate.

    `pdebact.solvers.spectral` solves the same discrete equations as FiPy builds, per step ≈ 50×
    faster than FiPy's CG for sNB and ≈ 30× for sNBNL at 1024² (`pdebact bench`). Its direct solve
    of constant-coefficient diffusion (a DCT or FFT along x, tridiagonal solves along y) keeps every
    cell's relative accuracy ahead of a front that is planar along y, as LU does; its
    preconditioned CG (nutrient, nonlinear diffusion) has the same absolute errors as FiPy's
    CG. So "auto" is "spectral" unless the run needs LU for a pulled field solved by CG: a
    mean-field (``method`` resolved to "lu") nonlinear bacteria diffusion on more than one column.
    """
    if backend != "auto":
        return backend
    if method == "lu" and nonlinear and nx > 1:
        return "fipy"
    return "spectral"


def choose_solver(
    backend: str,
    method: str,
    *,
    pulled: bool,
    tolerance: float = 0.0,
    sigma: float | None = None,
    dt: float = 0.0,
    nonlinear: bool = False,
    nx: int = 1,
) -> tuple[str, str]:
    """Resolve ``solver.backend`` and ``solver.method`` for the equations of one model: the one
    selection rule of the package.

    ``pulled``: the model has a field whose accuracy exponentially far ahead of a pulled front
    matters (the continuum models): `choose_linear_method` and then `choose_backend`. Otherwise
    (the agents' nutrient: c is of order C0 everywhere, with no exponentially small tail, on a
    doubly periodic grid that the spectral layer solves by FFT and PCG) ``"auto"`` is CG on the
    spectral layer. Returns ``(backend, method)``.
    """
    if not pulled:
        return (
            "spectral" if backend == "auto" else backend,
            "cg" if method == "auto" else method,
        )
    method = choose_linear_method(method, tolerance, sigma, dt)
    return choose_backend(backend, method, nonlinear, nx), method


def describe_solver(backend: str, method: str, ranks: int = 1) -> str:
    """One line for ``run.json`` naming the linear solver of a resolved backend and method."""
    if backend == "spectral":
        from .spectral import DESCRIPTION

        return DESCRIPTION
    from .fvm import describe_linear_solver

    return describe_linear_solver(method, ranks)
