"""Which FiPy solver suite this process uses.

FiPy picks its suite once, when it is first imported (``FIPY_SOLVERS``, else the first of
PETSc, Trilinos, SciPy that imports), and the suite fixes the matrix type of every equation
and the communicator of every mesh. pdebact asks for it before FiPy is imported
(`pdebact.build` calls `request` with the scene's ``solver.backend``):

* ``"petsc"``: FiPy's PETSc suite; meshes are split over the MPI ranks the process was started
  among (``mpiexec -n P``), one rank being a one-rank run;
* any other backend: SciPy, so that a serial run is the same on a machine that also has
  petsc4py (unless ``FIPY_SOLVERS`` is set in the environment).

`pdebact.solvers.fvm` imports FiPy inside `importing_fipy`, which sets ``FIPY_SOLVERS`` for that
import only (child processes keep the environment they would have had). Nothing here imports FiPy.
"""

from __future__ import annotations

import contextlib
import os
import sys

from ..errors import SceneError

__all__ = ["active", "importing_fipy", "request"]

_wanted: str | None = None  # the suite asked for before FiPy was imported


@contextlib.contextmanager
def importing_fipy():
    """Around FiPy's first import: ``FIPY_SOLVERS`` = the suite asked for (default: the
    environment's, else SciPy), restored afterwards."""
    old = os.environ.get("FIPY_SOLVERS")
    os.environ["FIPY_SOLVERS"] = _wanted or old or "scipy"
    try:
        yield
    finally:
        if old is None:
            os.environ.pop("FIPY_SOLVERS", None)
        else:
            os.environ["FIPY_SOLVERS"] = old


def active() -> str | None:
    """The suite FiPy was imported with (``"scipy"``, ``"petsc"``, …), or None if not yet."""
    if "fipy" not in sys.modules:
        return None
    from fipy.solvers import solver_suite

    return str(solver_suite)


def request(backend: str) -> None:
    """Make FiPy use the suite that ``solver.backend = backend`` needs.

    Raises
    ------
    SceneError
        ``backend == "petsc"`` but petsc4py does not import, or FiPy was already imported with
        another suite in this process (the suite cannot change once chosen).
    """
    global _wanted
    current = active()
    if backend != "petsc":
        return
    if current is None:
        try:
            import petsc4py.PETSc  # noqa: F401 - initialises PETSc (and MPI) as FiPy would
        except ImportError as exc:
            raise SceneError(
                "solver.backend",
                f'"petsc" needs petsc4py (FiPy\'s PETSc suite), which does not import here '
                f"({exc}); docs/scale-out.md says how to get it",
            ) from None
        _wanted = "petsc"
    elif current != "petsc":
        raise SceneError(
            "solver.backend",
            f'"petsc" needs FiPy\'s PETSc suite, but FiPy was imported with its {current!r} '
            "suite in this process; run it in a new process (the pdebact command does)",
        )
