"""The thin snake_case layer over FiPy: meshes, cell fields, implicit equations, the linear solver.

Nothing outside this module touches FiPy's camelCase API, its ``hasOld``/``updateOld``
bookkeeping or its solver classes. The linear solver is chosen in one place,
`make_linear_solver`, so that a faster solver layer can replace it.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from .reports import SolveReport, SolveStats, not_converged
from .suite import importing_fipy

# FiPy's solver suite is fixed at its first import (`pdebact.solvers.suite`): SciPy unless a run
# asked for PETSc (``solver.backend = "petsc"``) or the user set FIPY_SOLVERS.
with importing_fipy(), warnings.catch_warnings():
    # FiPy 4.0.3 imports numpy.core, deprecated in numpy 2: silence that one warning only.
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    import fipy as fp
    from fipy.solvers import solver_suite
    from fipy.solvers.convergence import Convergence as _FipyConverged
    from fipy.tools import parallelComm, serialComm

#: the FiPy solver suite of this process: "scipy", or "petsc" for partitioned runs
SUITE = str(solver_suite)


class _Measured:
    """Mixin for FiPy's solver classes: before each solve, note Σb, ‖b‖, ‖b − A x₀‖ and ‖A‖∞ of
    the system FiPy hands to the suite (scipy or PETSc), so that `ImplicitEquation` can report
    the solve (`SolveReport`) in its own scaling. FiPy 4 reports the end of a solve in
    ``solver.convergence``: a ``Convergence`` subclass when it met its criterion, a
    ``Divergence`` subclass (e.g. ``IterationDivergence``: the iteration limit) when not, with
    ``iterations`` and the true final ``residual`` ‖b − A x‖₂."""

    def _solve_(self, L, x, b):
        self.measured = {
            "rhs_sum": float(b.sum()),
            "r0": float(self._residualNorm(L, x, b)),
            "norm_A": float(self._matrixNorm(L, x, b)),
        }
        return super()._solve_(L, x, b)


class LinearCGSolver(_Measured, fp.LinearCGSolver):
    """FiPy's conjugate-gradient solver of this process's suite, measured (`_Measured`)."""


class LinearLUSolver(_Measured, fp.LinearLUSolver):
    """FiPy's LU solver of this process's suite, measured (`_Measured`)."""


@dataclass(frozen=True)
class Grid:
    """A rectangular grid of ``nx × ny`` cells over ``[0, Lx] × [0, Ly]`` and its FiPy mesh.

    Cell arrays are flat in FiPy's order, x fastest: ``field.reshape(ny, nx)[j, i]`` is the cell
    at ``x = (i + ½) dx``, ``y = (j + ½) dy``.
    """

    Lx: float
    Ly: float
    nx: int
    ny: int
    periodic_x: bool
    mesh: object
    periodic_y: bool = False

    @property
    def dx(self) -> float:
        return self.Lx / self.nx

    @property
    def dy(self) -> float:
        return self.Ly / self.ny

    @property
    def cell_volume(self) -> float:
        """Area of one cell (all cells are equal)."""
        return self.dx * self.dy

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    def x_centres(self) -> np.ndarray:
        return (np.arange(self.nx) + 0.5) * self.dx

    def y_centres(self) -> np.ndarray:
        return (np.arange(self.ny) + 0.5) * self.dy


def rectangle(
    Lx: float,
    Ly: float,
    nx: int,
    ny: int,
    periodic_x: bool = False,
    periodic_y: bool = False,
    partitioned: bool = False,
) -> Grid:
    """A uniform rectangular grid: no-flux (Neumann) sides, periodic left-right, or periodic.

    ``partitioned``: the FiPy mesh is split over the MPI ranks (FiPy's parallel communicator;
    slabs of whole rows with two ghost rows, see `local_block`); otherwise it is whole on this
    process. The `Grid` describes the whole grid either way.
    """
    dx, dy = Lx / nx, Ly / ny
    comm = parallelComm if partitioned else serialComm
    if periodic_x and periodic_y:
        cls = fp.PeriodicGrid2D
    elif periodic_y:
        cls = fp.PeriodicGrid2DTopBottom
    elif periodic_x:
        cls = fp.PeriodicGrid2DLeftRight
    else:
        cls = fp.Grid2D  # a UniformGrid2D for scalar dx, dy
    mesh = cls(dx=dx, dy=dy, nx=nx, ny=ny, communicator=comm)
    return Grid(float(Lx), float(Ly), int(nx), int(ny), bool(periodic_x), mesh, bool(periodic_y))


@dataclass(frozen=True)
class DiskGrid:
    """An unstructured triangular mesh of the disk of ``radius`` centred at the origin.

    Cell arrays are flat in the mesh's cell order; ``volumes``, ``x`` and ``y`` give each cell's
    area and centroid. ``cell_size`` is the target edge length the mesh was made with.
    """

    radius: float
    cell_size: float
    mesh: object
    volumes: np.ndarray
    x: np.ndarray
    y: np.ndarray
    periodic_x: bool = False
    periodic_y: bool = False

    @property
    def n_cells(self) -> int:
        return int(self.volumes.size)

    @property
    def area(self) -> float:
        """Area of the meshed polygon (slightly less than πR²)."""
        return float(self.volumes.sum())

    @property
    def cell_volume(self) -> float:
        """Mean cell area."""
        return self.area / self.n_cells


#: the Gmsh geometry of a disk: four quarter circles about the origin, target edge length h
_DISK_GEO = """\
h = {h!r};
R = {R!r};
Point(1) = {{0, 0, 0, h}};
Point(2) = {{R, 0, 0, h}};
Point(3) = {{0, R, 0, h}};
Point(4) = {{-R, 0, 0, h}};
Point(5) = {{0, -R, 0, h}};
Circle(6) = {{2, 1, 3}};
Circle(7) = {{3, 1, 4}};
Circle(8) = {{4, 1, 5}};
Circle(9) = {{5, 1, 2}};
Curve Loop(10) = {{6, 7, 8, 9}};
Plane Surface(11) = {{10}};
"""


def _gmsh_command() -> None:
    """Make sure FiPy finds the ``gmsh`` command: PyPI's gmsh wheel installs it beside the
    Python that runs pdebact, which is not on PATH when a virtual environment is used without
    activating it."""
    import os
    import shutil
    import sys
    import sysconfig

    if shutil.which("gmsh"):
        return
    scripts = sysconfig.get_path("scripts")
    here = os.path.dirname(sys.executable)
    for folder in (scripts, here):
        if folder and os.path.exists(os.path.join(folder, "gmsh")):
            # the wheel's gmsh script starts "#!/usr/bin/env python": this folder's python first
            os.environ["PATH"] = folder + os.pathsep + os.environ.get("PATH", "")
            return
    from ..errors import SceneError

    raise SceneError(
        "domain.shape", '"disk" needs Gmsh: pip install "pdebact[dish]" (the gmsh wheel)'
    )


def disk(radius: float, cell_size: float) -> DiskGrid:
    """A disk of ``radius`` meshed by Gmsh into triangles of edge about ``cell_size``, as FiPy's
    ``Gmsh2D`` (no-flux boundary; the same mesh for the same Gmsh version and arguments)."""
    _gmsh_command()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Gmsh's and FiPy's chatter about versions
        mesh = fp.Gmsh2D(_DISK_GEO.format(h=float(cell_size), R=float(radius)))
    x, y = (np.array(a, dtype=float) for a in mesh.cellCenters.value)
    vol = np.array(mesh.cellVolumes, dtype=float)
    return DiskGrid(float(radius), float(cell_size), mesh, vol, x, y)


def local_block(grid: Grid) -> tuple[np.ndarray, slice]:
    """This process's cells of a (partitioned) grid.

    Returns
    -------
    gids : ndarray of int64
        The global ids (``j * nx + i``) of the local cells, ghosts included, in the order of the
        local field arrays (FiPy's ``_globalOverlappingCellIDs``).
    owned : slice
        The local cells this process owns (no ghosts): a contiguous range of the local arrays,
        since FiPy splits a grid into slabs of whole rows.
    """
    mesh = grid.mesh
    gids = np.asarray(mesh._globalOverlappingCellIDs, dtype=np.int64)
    own = np.asarray(mesh._localNonOverlappingCellIDs, dtype=np.int64)
    lo = int(own[0]) if own.size else 0
    if own.size and not np.array_equal(own, np.arange(lo, lo + own.size)):
        raise ValueError("the local cells of the partitioned mesh are not one contiguous range")
    return gids, slice(lo, lo + own.size)


class LatticeMesh:
    """The geometry of a whole `Grid` without a FiPy mesh (for writing a partitioned run).

    Has the attributes `pdebact.io.vtk.mesh_geometry` reads of a FiPy ``Grid2D``:
    ``vertexCoords`` (the ``(nx + 1) (ny + 1)`` lattice, x fastest), ``cellCenters`` and
    ``numberOfCells``.
    """

    def __init__(self, grid: Grid) -> None:
        xv = np.arange(grid.nx + 1) * grid.dx
        yv = np.arange(grid.ny + 1) * grid.dy
        self.vertexCoords = np.array([np.tile(xv, grid.ny + 1), np.repeat(yv, grid.nx + 1)])
        self.cellCenters = np.array(
            [np.tile(grid.x_centres(), grid.ny), np.repeat(grid.y_centres(), grid.nx)]
        )
        self.numberOfCells = grid.n_cells


def cell_field(grid: Grid, name: str, value: np.ndarray | float) -> object:
    """A FiPy cell variable on ``grid`` holding ``value``."""
    return fp.CellVariable(mesh=grid.mesh, name=name, value=value)


def values(var: object) -> np.ndarray:
    """The cell values of a FiPy variable as a float64 numpy array (a copy)."""
    return np.array(var.value, dtype=float)


def set_values(var: object, array: np.ndarray) -> None:
    """Overwrite the cell values of a FiPy variable."""
    var.setValue(array)


def restore_total(new: np.ndarray, target: float, weights: np.ndarray | None = None) -> float:
    """Clip negatives to 0, scale so that ``sum(new·(1 + weights)) == target``; return k.

    After an iterative solve of an operator that conserves its field, this removes the mass the
    solver's residual leaked (a relative change of the order of the tolerance) and the values it
    left slightly negative, so the total is conserved to round-off and the field is ≥ 0. The
    caller records k (`pdebact.solvers.reports.FixUpLog`), which stops the run when |k − 1| is more
    than the solve's residual allows: the restore never hides a failed solve.
    """
    np.maximum(new, 0.0, out=new)
    total = new.sum() if weights is None else (new * (1.0 + weights)).sum()
    if total > 0.0 and target > 0.0:
        k = target / total
        new *= k
        return k
    return 1.0


@dataclass(frozen=True)
class SolverConfig:
    """Linear-solver settings: conjugate gradients to ``tolerance`` × the initial residual."""

    tolerance: float = 1e-10
    max_iterations: int = 5000
    method: str = "cg"


def make_linear_solver(config: SolverConfig) -> object:
    """The one place where the FiPy linear solver is chosen.

    Every implicit system here is symmetric positive definite (5-point diffusion with symmetric
    face coefficients plus a non-negative diagonal), so conjugate gradients apply. The criterion
    is the residual relative to the initial residual, with an explicit tolerance: FiPy 4's default
    (tolerance 1e-5 relative to the right-hand side) stops after one or two iterations on these
    systems, unconverged, and its default LU solver costs ≈ 24 s per solve at 1024².
    """
    if config.method == "lu":
        return LinearLUSolver()
    return LinearCGSolver(
        tolerance=config.tolerance, criterion="initial", iterations=config.max_iterations
    )


def describe_linear_solver(method: str, ranks: int = 1) -> str:
    """One line naming the FiPy linear solver `make_linear_solver` gives for ``method``."""
    if SUITE == "petsc":
        return {
            "lu": f"PETSc LU (FiPy LinearLUSolver), {ranks} MPI rank(s)",
            "cg": f"PETSc conjugate gradients (FiPy LinearCGSolver), criterion 'initial', "
            f"{ranks} MPI rank(s)",
        }[method]
    if SUITE != "scipy":  # FIPY_SOLVERS set by the user
        return f"FiPy's {SUITE} suite, {method.upper()} solver"
    return {
        "lu": "scipy SuperLU (FiPy LinearLUSolver)",
        "cg": "scipy conjugate gradients (FiPy LinearCGSolver), criterion 'initial'",
    }[method]


class ImplicitEquation:
    r"""One backward-Euler step of :math:`\partial_t f = \nabla\cdot(\Gamma\nabla f) - k f + s`.

    Parameters
    ----------
    var : FiPy cell variable
        The unknown f; it holds the old value before `solve` and the new one after.
    diffusion : float or FiPy face variable or None
        :math:`\Gamma` (a number for linear diffusion, a face variable for nonlinear diffusion).
        ``None``: no diffusion term is built, and the step is the diagonal solve
        :math:`f^{new} = (f^{old} + \Delta t\,s)/(1 + \Delta t\,k)`, done in numpy.
    sink : FiPy cell variable or expression or None
        The implicit loss rate k (≥ 0).
    source : FiPy cell variable or None
        The explicit source s.
    solver : SolverConfig
    """

    def __init__(self, var, diffusion=None, sink=None, source=None, solver: SolverConfig = None):
        self.var = var
        self.diffusion = diffusion
        self.sink = sink
        self.source = source
        self.config = solver or SolverConfig()
        self.name = str(getattr(var, "name", "") or "f")
        self.stats = SolveStats()  # solves, iterations, residuals so far
        self.report: SolveReport | None = None  # how the last solve ended
        self.fallbacks = 0  # steps solved by LU after CG broke down
        self._solver = None
        self._equation = None
        # the mean cell volume: FiPy's system in the model's scaling, exactly on a uniform grid;
        # on an unstructured mesh the relative residual and mass budget are scale-free anyway
        self._volume = float(np.mean(np.asarray(var.mesh.cellVolumes)))
        if diffusion is not None:
            rhs = fp.DiffusionTerm(coeff=diffusion, var=var)
            if sink is not None:
                rhs = rhs - fp.ImplicitSourceTerm(coeff=sink, var=var)
            if source is not None:
                rhs = rhs + source
            self._equation = fp.TransientTerm(var=var) == rhs
            self._solver = make_linear_solver(self.config)

    @property
    def terms(self) -> tuple[str, ...]:
        """Names of the terms built: ``"diffusion"``, ``"sink"``, ``"source"``."""
        names = [("diffusion", self.diffusion), ("sink", self.sink), ("source", self.source)]
        return tuple(n for n, t in names if t is not None)

    iterations = property(lambda self: self.stats.iterations)
    solves = property(lambda self: self.stats.solves)

    def solve(self, dt: float) -> np.ndarray:
        """Advance the unknown by ``dt``; return its new cell values (also stored in ``var``).

        Sets `report`. Raises `pdebact.errors.SolverError` when the iterative solve did not
        converge (FiPy's ``solver.convergence`` is a ``Divergence``: iteration limit, breakdown).
        """
        n = int(self.var.mesh.globalNumberOfCells)
        if self._equation is None:
            new = values(self.var)
            if self.source is not None:
                new += dt * np.asarray(self.source.value)
            rhs, k_max = float(new.sum()), 0.0  # Σb, b = f_old + dt s
            if self.sink is not None:
                k = np.asarray(self.sink.value)
                new /= 1.0 + dt * k
                k_max = float(np.max(k)) if k.size else 0.0
            set_values(self.var, new)
            self._report(SolveReport("diagonal", rhs_sum=rhs, norm_A=1.0 + dt * k_max, n=n))
            return new
        comm = self.var.mesh.communicator  # all ranks take the same branches (collective)
        if self.source is None and not comm.any(np.asarray(self.var.value) != 0):
            self._report(SolveReport("zero", n=n))
            return values(self.var)  # a zero field stays zero (FiPy's criterion would divide 0/0)
        old = values(self.var)
        report = self._fipy_solve(dt, self._solver, self.config.method, n)
        new = values(self.var)
        if self.config.method != "lu" and not comm.all(np.isfinite(new)):
            # CG breaks down (0/0) when its start is already the solution, e.g. a diffusion
            # coefficient that vanishes everywhere: solve that step directly instead.
            set_values(self.var, old)
            report = self._fipy_solve(dt, LinearLUSolver(), "lu", n)
            self.fallbacks += 1
            new = values(self.var)
        self._report(report)
        if not report.converged:
            raise not_converged(
                self.name, report, self.config.tolerance, self.config.max_iterations
            )
        return new

    def _fipy_solve(self, dt: float, solver, method: str, n: int) -> SolveReport:
        """One FiPy solve; its `SolveReport` in the model's scaling (FiPy's system is that one
        multiplied by V/dt, V the cell area)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # FiPy's DivergenceWarning: judged below instead
            self._equation.solve(var=self.var, dt=dt, solver=solver)
        conv = solver.convergence
        got = solver.measured
        scale = dt / self._volume  # FiPy's rows are V_i/dt times the model's
        direct = method == "lu"
        r0 = got["r0"]
        residual, allowed = None, 0.0
        if not direct:
            res = float(conv.residual)  # FiPy's true final ‖b − A x‖ (scipy stops on its own)
            residual = res / r0 if r0 > 0 and np.isfinite(res) else None
            allowed = max(self.config.tolerance * r0, res if np.isfinite(res) else 0.0)
        return SolveReport(
            method,
            converged=direct or (isinstance(conv, _FipyConverged) and residual is not None),
            iterations=int(getattr(conv, "iterations", 0) or 0),
            residual=residual,
            allowed=allowed * scale,
            rhs_sum=got["rhs_sum"] * scale,
            norm_A=got["norm_A"] * scale,
            n=n,
        )

    def _report(self, report: SolveReport) -> None:
        self.report = report
        self.stats.add(report)


class FipyEquation:
    """Adapter: an `ImplicitEquation` fed from the model's numpy fields.

    ``sync`` copies the fields the FiPy terms depend on (ρ_B for the sink, c for the face
    coefficient, the transfer) into their FiPy variables before the solve.
    """

    def __init__(self, equation: ImplicitEquation, sync) -> None:
        self.equation = equation
        self.sync = sync

    terms = property(lambda self: self.equation.terms)
    iterations = property(lambda self: self.equation.iterations)
    solves = property(lambda self: self.equation.solves)
    fallbacks = property(lambda self: self.equation.fallbacks)
    stats = property(lambda self: self.equation.stats)
    report = property(lambda self: self.equation.report)

    def solve(self, f_old: np.ndarray, dt: float) -> np.ndarray:
        self.sync()
        set_values(self.equation.var, f_old)
        return self.equation.solve(dt)
