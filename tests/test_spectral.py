"""`pdebact.spectral`: one step equals one FiPy step (LU reference), exactness, mass, PCG."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from pdebact import fvm
from pdebact.spectral import ConstantSolver, SpectralEquation

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", category=DeprecationWarning)
    import fipy as fp
    from fipy.solvers.scipy import LinearLUSolver

DT = 0.3


def fipy_step(grid, f_old, dt, D, weight=None, sink=None, source=None):
    """One backward-Euler step built with FiPy directly and solved by LU."""
    var = fp.CellVariable(mesh=grid.mesh, value=f_old)
    coeff = D
    if weight is not None:
        coeff = D * fp.CellVariable(mesh=grid.mesh, value=weight).faceValue
    rhs = fp.DiffusionTerm(coeff=coeff, var=var)
    if sink is not None:
        rhs = rhs - fp.ImplicitSourceTerm(
            coeff=fp.CellVariable(mesh=grid.mesh, value=sink), var=var
        )
    if source is not None:
        rhs = rhs + fp.CellVariable(mesh=grid.mesh, value=source)
    (fp.TransientTerm(var=var) == rhs).solve(var=var, dt=dt, solver=LinearLUSolver())
    return np.array(var.value, dtype=float)


def make_fields(grid, seed=0):
    rng = np.random.default_rng(seed)
    n = grid.n_cells
    y = np.repeat(grid.y_centres(), grid.nx) / grid.Ly
    front = 0.5 * (1.0 - np.tanh(12.0 * (y - 0.45)))  # bacteria-like: 1 behind, 0 ahead
    return {
        "f": front + 0.2 * rng.random(n),
        "k": 2.0 * front * (1.0 + 0.3 * rng.random(n)),  # consumption rate γ ρ_B
        "s": 0.5 * rng.random(n),
        "c": np.where(front > 0.5, 0.0, 1.0 - front) * (1.0 + 0.2 * rng.random(n)),  # zero region
    }


def rel(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


# dx != dy everywhere; with "lines", nx = 12 (and periodic nx = 80: 41 modes) solve the y systems
# per mode with LAPACK, Neumann nx = 80 by the row-by-row vectorised Thomas sweep; nx = 1 strips
GRIDS = [(1.2, 2.0, 12, 16), (8.0, 1.0, 80, 8), (0.25, 3.0, 1, 24)]


@pytest.fixture(scope="module", params=GRIDS + [(g, "periodic") for g in GRIDS[:2]], ids=str)
def grid(request):
    p = request.param
    if p[-1] == "periodic":
        return fvm.rectangle(*p[0], periodic_x=True)
    return fvm.rectangle(*p)


@pytest.mark.parametrize("transform", ["lines", "dct"])
@pytest.mark.parametrize("with_source", [False, True])
def test_constant_diffusion_equals_fipy(grid, transform, with_source):
    F = make_fields(grid)
    s = F["s"] if with_source else None
    ref = fipy_step(grid, F["f"], DT, 0.7, source=s)
    eq = SpectralEquation(
        grid, 0.7, source=(lambda: s) if with_source else None, transform=transform
    )
    new = eq.solve(F["f"], DT)
    assert eq.last_method == "direct" and eq.last_iterations == 0
    assert rel(new, ref) < 1e-12


def test_constant_sink_is_direct(grid):
    F = make_fields(grid)
    ref = fipy_step(grid, F["f"], DT, 0.7, sink=np.full(grid.n_cells, 0.4), source=F["s"])
    eq = SpectralEquation(grid, 0.7, sink=lambda: 0.4, source=lambda: F["s"])
    new = eq.solve(F["f"], DT)
    assert eq.last_method == "direct"
    assert rel(new, ref) < 1e-12


def check_against_fipy(grid, eq, F, ref, tol):
    """The PCG answer is within the tolerance (relative to the step's change) of FiPy's LU."""
    new = eq.solve(F["f"], DT)
    change = np.max(np.abs(ref - F["f"]))
    if grid.nx == 1:
        assert eq.last_method == "tridiagonal"
        assert rel(new, ref) < 1e-12
    else:
        assert eq.last_method == "pcg"
        assert np.max(np.abs(new - ref)) < 100 * tol * change  # measured ≤ 25 tol
    return new


@pytest.mark.parametrize("pc", ["auto", "jacobi", "spectral"])
@pytest.mark.parametrize("D", [0.7, 0.004])  # σ_max ≈ 50 (spectral) and ≈ 0.3 (auto: jacobi)
def test_variable_sink_equals_fipy(grid, pc, D):
    """The nutrient equation: constant D, implicit consumption k(x), here with a source too."""
    F = make_fields(grid)
    ref = fipy_step(grid, F["f"], DT, D, sink=F["k"], source=F["s"])
    tol = 1e-12
    eq = SpectralEquation(
        grid, D, sink=lambda: F["k"], source=lambda: F["s"], tolerance=tol, preconditioner=pc
    )
    check_against_fipy(grid, eq, F, ref, tol)
    if pc == "auto" and grid.nx > 1:
        assert eq.last_preconditioner == ("spectral" if D > 0.1 else "jacobi")


@pytest.mark.parametrize("pc", ["auto", "jacobi", "spectral", "blend"])
@pytest.mark.parametrize("D", [0.7, 0.004])
def test_nonlinear_diffusion_equals_fipy(grid, pc, D):
    """Γ_f = D_B · mean(c) of the two cells (FiPy's c.faceValue), c = 0 on a region."""
    F = make_fields(grid)
    assert np.any(F["c"] == 0) and np.any(F["c"] > 0)
    ref = fipy_step(grid, F["f"], DT, D, weight=F["c"], source=F["s"])
    tol = 1e-12
    eq = SpectralEquation(
        grid, D, weight=lambda: F["c"], source=lambda: F["s"], tolerance=tol, preconditioner=pc
    )
    check_against_fipy(grid, eq, F, ref, tol)
    if pc == "auto" and grid.nx > 1:
        assert eq.last_preconditioner == ("blend" if D > 0.1 else "jacobi")


def test_nonlinear_diffusion_with_sink_equals_fipy(grid):
    F = make_fields(grid)
    ref = fipy_step(grid, F["f"], DT, 0.7, weight=F["c"], sink=F["k"])
    eq = SpectralEquation(grid, 0.7, weight=lambda: F["c"], sink=lambda: F["k"], tolerance=1e-12)
    check_against_fipy(grid, eq, F, ref, 1e-12)


def test_zero_weight_is_diagonal_and_equals_fipy(grid):
    """c ≡ 0: no diffusion at all; FiPy's zero DiffusionTerm gives the same diagonal solve."""
    F = make_fields(grid)
    zero = np.zeros(grid.n_cells)
    ref = fipy_step(grid, F["f"], DT, 0.7, weight=zero, sink=F["k"], source=F["s"])
    eq = SpectralEquation(
        grid, 0.7, weight=lambda: zero, sink=lambda: F["k"], source=lambda: F["s"]
    )
    new = eq.solve(F["f"], DT)
    assert eq.last_method == "diagonal"
    assert rel(new, ref) < 1e-13
    assert rel(new, (F["f"] + DT * F["s"]) / (1 + DT * F["k"])) < 1e-15


def test_uniform_weight_is_direct(grid):
    F = make_fields(grid)
    c = np.full(grid.n_cells, 0.8)
    ref = fipy_step(grid, F["f"], DT, 0.7, weight=c)
    eq = SpectralEquation(grid, 0.7, weight=lambda: c)
    new = eq.solve(F["f"], DT)
    assert eq.last_method == "direct"
    assert rel(new, ref) < 1e-12


def test_zero_field_and_no_diffusion():
    grid = fvm.rectangle(1.0, 1.0, 8, 8)
    eq = SpectralEquation(grid, 0.5, sink=lambda: np.ones(64))
    new = eq.solve(np.zeros(64), 0.1)
    assert eq.last_method == "zero" and not np.any(new) and eq.solves == 0
    f = np.linspace(0, 1, 64)
    eq = SpectralEquation(grid, None, sink=lambda: 2.0, source=lambda: 1.0)
    assert eq.terms == ("sink", "source")
    np.testing.assert_allclose(eq.solve(f, 0.1), (f + 0.1) / 1.2, rtol=1e-15)
    assert eq.last_method == "diagonal"


def test_terms_and_counters():
    grid = fvm.rectangle(1.0, 1.0, 16, 16)
    k = np.linspace(0.0, 1.0, 256)
    eq = SpectralEquation(grid, 0.5, sink=lambda: k, source=lambda: k)
    assert eq.terms == ("diffusion", "sink", "source")
    assert SpectralEquation(grid, 0.5).terms == ("diffusion",)
    f = np.random.default_rng(1).random(256)
    eq.solve(f, 0.1)
    eq.solve(f, 0.1)
    assert eq.solves == 2 and eq.iterations >= 2


# ---------------------------------------------------------------- exactness and mass


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("transform", ["lines", "dct"])
@pytest.mark.parametrize("shape", [(64, 48), (5, 40), (1, 50), (40, 1)])
def test_direct_solve_inverts_the_operator(periodic, transform, shape):
    """Apply the matrix-free operator to the solution: the right-hand side comes back."""
    nx, ny = shape
    grid = fvm.rectangle(nx * 0.1, ny * 0.07, nx, ny, periodic_x=periodic)
    rng = np.random.default_rng(2)
    f = rng.random(grid.n_cells)
    s = rng.random(grid.n_cells)
    for D, sink in [(0.3, None), (2.0, 0.7)]:
        eq = SpectralEquation(
            grid,
            D,
            sink=None if sink is None else (lambda k=sink: k),
            source=lambda: s,
            transform=transform,
        )
        new = eq.solve(f, 0.2)
        assert eq.last_method == "direct"
        assert rel(eq.apply(new, 0.2), f + 0.2 * s) < 1e-12


def test_constant_solver_modes_agree():
    """Rows (Thomas sweep), columns (LAPACK per mode) and the 2D DCT give the same solution."""
    for periodic in (False, True):
        grid = fvm.rectangle(4.0, 3.0, 40, 30, periodic_x=periodic)
        b = np.random.default_rng(3).random((30, 40))
        sols = []
        for transform, columns in [("lines", False), ("lines", True), ("dct", False)]:
            cs = ConstantSolver(grid, transform)
            cs.columns = columns
            cs.prepare(1.3, 0.02)
            sols.append(cs.solve(b))
        assert rel(sols[1], sols[0]) < 1e-13 and rel(sols[2], sols[0]) < 1e-13


@pytest.mark.parametrize("periodic", [False, True])
@pytest.mark.parametrize("transform", ["lines", "dct"])
def test_mass_conserved_to_round_off(periodic, transform):
    grid = fvm.rectangle(6.4, 4.8, 64, 48, periodic_x=periodic)
    y = np.repeat(grid.y_centres(), grid.nx)
    f = np.exp(-3.0 * (y - 1.0) ** 2) * (1.0 + 0.5 * np.random.default_rng(4).random(grid.n_cells))
    eq = SpectralEquation(grid, 1.0, transform=transform)
    total = f.sum()
    for _ in range(20):
        f = eq.solve(f, 0.5)
    assert abs(f.sum() - total) <= 1e-13 * total


@pytest.mark.parametrize("pc", ["jacobi", "spectral", "blend"])
def test_pcg_mass_defect_within_tolerance(pc):
    """Variable Γ, no sink: Σf changes only by the final residual's sum (≤ tolerance level).

    (With the "spectral" preconditioner, whose P conserves mass, the Krylov recursion keeps
    Σr = 0 and the defect is round-off; `restore_total` in the model removes it anyway.)
    """
    grid = fvm.rectangle(3.2, 3.2, 32, 32, periodic_x=True)
    F = make_fields(grid)
    tol = 1e-8
    eq = SpectralEquation(grid, 0.7, weight=lambda: F["c"], tolerance=tol, preconditioner=pc)
    new = eq.solve(F["f"], DT)
    assert eq.last_method == "pcg"
    total = F["f"].sum()
    assert abs(new.sum() - total) <= (1e-11 if pc == "spectral" else tol) * total


# ---------------------------------------------------------------- PCG regression checks


def front_fields(N, L):
    grid = fvm.rectangle(L, L, N, N)
    X, Y = np.meshgrid(grid.x_centres(), grid.y_centres())
    rng = np.random.default_rng(0)
    front = 0.4 * L + 0.06 * L * np.sin(6 * np.pi * X / L) + 0.01 * L * rng.standard_normal(X.shape)
    rho = (0.5 * (1.0 - np.tanh(20.0 * (Y - front)))).ravel()
    return grid, rho, 1.0 - rho


def test_pcg_iterations_nutrient_256():
    """The nutrient equation at 256², D dt/dx² ≈ 13 (paper D = 0.1, dt = 0.05, L = 5)."""
    grid, rho, c = front_fields(256, 5.0)
    dt = 0.05
    assert 12 < 0.1 * dt / grid.dx**2 < 14
    eq = SpectralEquation(grid, 0.1, sink=lambda: rho, tolerance=1e-10)
    eq.solve(c, dt)
    assert eq.last_preconditioner == "spectral"
    assert eq.last_iterations <= 10  # measured 5 (plain CG needs ~100)


def test_pcg_iterations_nonlinear_256():
    """sNBNL bacteria at 256², Γ = D_B c with c = 0 behind the front, D_B C0 dt/dx² ≈ 2."""
    grid, rho, c = front_fields(256, 5.0)
    dt = 0.05
    c[c < 1e-3] = 0.0
    eq = SpectralEquation(grid, 2.0 * grid.dx**2 / dt, weight=lambda: c, tolerance=1e-10)
    eq.solve(rho, dt)
    assert eq.last_preconditioner == "blend"
    assert eq.last_iterations <= 30  # measured 17 (Jacobi 44, constant-Γ preconditioner 41)


def test_max_iterations_raises():
    grid, rho, c = front_fields(32, 1.0)
    eq = SpectralEquation(grid, 0.1, sink=lambda: 50.0 * rho, max_iterations=1)
    with pytest.raises(RuntimeError, match="did not reach tolerance") as info:
        eq.solve(c, 0.05)
    assert "\n" not in str(info.value)


def test_bad_arguments():
    grid = fvm.rectangle(1.0, 1.0, 4, 4)
    with pytest.raises(ValueError):
        SpectralEquation(grid, None, weight=lambda: np.ones(16))
    with pytest.raises(ValueError):
        SpectralEquation(grid, 1.0, transform="fft")
    with pytest.raises(ValueError):
        SpectralEquation(grid, 1.0).solve(np.ones(15), 0.1)


# ---------------------------------------------------------------- pulled-front accuracy


def test_lines_keep_relative_accuracy_ahead_of_a_front():
    """f = exp(−y) down to 1e-44: the x-transform + y-elimination solve keeps every cell's
    relative accuracy (as LU does); the 2D DCT leaves ~1e-17 absolute errors, of both signs."""
    grid = fvm.rectangle(16 * 0.25, 400 * 0.25, 16, 400)
    f = np.exp(-np.repeat(grid.y_centres(), grid.nx))
    dt = 0.0625  # D dt/dx² = 1
    lines = SpectralEquation(grid, 1.0).solve(f, dt)
    dct = SpectralEquation(grid, 1.0, transform="dct").solve(f, dt)
    ref = fipy_step(grid, f, dt, 1.0)
    ahead = ref < 1e-20
    assert ahead.sum() > 3000
    assert np.max(np.abs(lines - ref)[ahead] / ref[ahead]) < 1e-13
    assert np.all(lines > 0)
    assert np.max(np.abs(dct - ref)[ahead] / ref[ahead]) > 1.0  # documents the limitation
