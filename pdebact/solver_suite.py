"""Which FiPy solver suite this process uses.

FiPy picks its suite once, when it is first imported (``FIPY_SOLVERS``, else the first of
PETSc, Trilinos, SciPy that imports), and the suite fixes the matrix type of every equation
and the communicator of every mesh. pdebact asks for it before FiPy is imported
(`pdebact.build` calls `request` with the scene's ``solver.backend``):

* ``"petsc"``: FiPy's PETSc suite; meshes are split over the MPI ranks the process was started
  among (``mpiexec -n P``), one rank being a one-rank run;
* any other backend: SciPy, so that a serial run is the same on a machine that also has
  petsc4py (unless ``FIPY_SOLVERS`` is already set).

Nothing here imports FiPy unless it was imported already.
"""

from __future__ import annotations

import os
import sys

from .errors import SceneError

__all__ = ["active", "request"]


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
        ``backend == "petsc"`` but FiPy was already imported with another suite in this
        process (the suite cannot change once chosen).
    """
    current = active()
    if backend == "petsc":
        if current is None:
            os.environ["FIPY_SOLVERS"] = "petsc"
        elif current != "petsc":
            raise SceneError(
                "solver.backend",
                f'"petsc" needs FiPy\'s PETSc suite, but FiPy was imported with its {current!r} '
                "suite in this process; run it in a new process (the pdebact command does)",
            )
    elif current is None:
        os.environ.setdefault("FIPY_SOLVERS", "scipy")
