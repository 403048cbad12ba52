r"""Fast implicit solves on uniform grids: the same discrete equations FiPy builds, without FiPy.

On a uniform rectangular grid (`pdebact.fvm.rectangle`: no-flux walls, or periodic in x) FiPy turns
``TransientTerm(f) == DiffusionTerm(Γ) - ImplicitSourceTerm(k) + s`` into the cell-volume multiple
of the 5-point system

.. math:: (1 + \Delta t\,k_P) f_P + \Delta t \sum_{faces} \frac{\Gamma_f}{h_f^2} (f_P - f_N)
          = f_P^{old} + \Delta t\,s_P ,

with no flux through the walls, the periodic neighbour across the left/right sides for periodic-x,
and a face coefficient :math:`\Gamma_f` that is a constant (linear diffusion) or
:math:`D\,(w_P + w_N)/2` (FiPy's ``faceValue`` is the arithmetic mean of the two cells; nonlinear
diffusion ``D * max(c, 0).faceValue``). This was checked against FiPy 4.0.3's assembled matrix
(``eq.matrix``) to round-off, including dx ≠ dy, periodic-x and nx = 1. `SpectralEquation` solves
that system; the matrix is symmetric positive definite (an M-matrix).

How each case is solved (``SpectralEquation.last_method`` names the one used):

``"zero"``       f_old = 0 and no source: f_new = 0.
``"diagonal"``   no diffusion term, or Γ ≡ 0: f_new = (f_old + Δt s)/(1 + Δt k).
``"direct"``     constant Γ and a constant (or no) sink: exact. With ``transform="lines"`` (default)
                 a DCT-II in x (FFT for periodic-x) diagonalises the x part and each x mode is a
                 symmetric tridiagonal M-matrix system in y, solved by Gaussian elimination
                 (vectorised Thomas algorithm, or LAPACK ``dptsv`` per mode when there are few
                 modes). With ``transform="dct"`` the 2D operator is diagonalised by a DCT-II in
                 both directions (FFT in x + DCT-II in y for periodic-x); eigenvalues
                 :math:`4\sin^2(\pi m/2n)/h^2` (Neumann), :math:`4\sin^2(\pi m/n)/h^2` (periodic).
``"tridiagonal"`` nx = 1 with variable coefficients: the system is tridiagonal, solved directly
                 by LAPACK ``dptsv`` (no iteration).
``"pcg"``        variable sink and/or variable Γ: conjugate gradients on the SPD system with a
                 matrix-free 5-point operator, preconditioned by the exact (``"direct"``) solve of
                 the constant-coefficient operator with :math:`\bar\Gamma` = mean of the face
                 coefficients and :math:`\bar k` = mean of k. Initial guess f_old and the stopping
                 rule ``||r|| <= tolerance * ||r0||`` are those of FiPy's CG with
                 ``criterion="initial"``.

Accuracy far below the maximum (pulled fronts). A global transform or an iterative solve leaves an
absolute error of about ``eps`` (or the tolerance) × max|f| in every cell, of either sign, while a
Gaussian elimination of an M-matrix with a non-negative right-hand side only adds non-negative
numbers, so each cell keeps its relative accuracy. The ``"lines"`` transform mixes cells only
along x: a profile that varies along y (a planar front moving in y) keeps componentwise relative
accuracy in y, also exponentially far ahead of the front (measured: relative error ~1e-15 in cells
with f < 1e-20, where the 2D DCT's error is ~1e+20). With a rough front the error in a cell is
≈ eps × the largest value in its row. The PCG path has the usual absolute error ~ tolerance.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import scipy.fft as sfft
from scipy.linalg import blas, lapack

if TYPE_CHECKING:  # the grid type only; importing fvm would import FiPy
    from .fvm import Grid

__all__ = ["SpectralEquation", "ConstantSolver"]

_TRANSFORMS = ("lines", "dct")
# Below this many (real) x modes the y systems are solved one mode at a time with LAPACK dptsv
# (per-call overhead ~10 µs) instead of the row-by-row vectorised Thomas sweep (~1 µs per numpy
# call, 4 calls per row): measured crossover on this machine.
_COLUMN_MODES = 24


def _laplacian_eigenvalues(n: int, h: float, periodic: bool) -> np.ndarray:
    """Eigenvalues of the 1D 5-point second difference (sign: positive) for the transform modes."""
    if periodic:  # rfft modes m = 0 .. n//2: 2 - 2cos(2πm/n) = 4 sin²(πm/n)
        m = np.arange(n // 2 + 1)
        return 4.0 * np.sin(np.pi * m / n) ** 2 / h**2
    m = np.arange(n)  # DCT-II modes: 2 - 2cos(πm/n) = 4 sin²(πm/2n)
    return 4.0 * np.sin(0.5 * np.pi * m / n) ** 2 / h**2


def _neighbour_counts(n: int) -> np.ndarray:
    """Number of neighbours along a no-flux line of n cells (1 at the ends, 2 inside)."""
    counts = np.full(n, 2.0)
    counts[0] -= 1.0
    counts[-1] -= 1.0
    return counts


class ConstantSolver:
    r"""Exact solve of :math:`(a + G(L_x + L_y)) f = b` on a uniform grid, for scalars a > 0, G ≥ 0.

    :math:`L_x, L_y` are the positive 5-point second differences (no-flux walls; periodic in x with
    ``grid.periodic_x``). Arrays are 2D ``(ny, nx)`` views of FiPy's flat cell order.
    `prepare` caches the factorisation (or eigenvalue reciprocals) for one ``(a, G)``.
    """

    def __init__(self, grid: Grid, transform: str = "lines", workers: int = 1) -> None:
        if transform not in _TRANSFORMS:
            raise ValueError(f"transform must be one of {_TRANSFORMS}, not {transform!r}")
        self.nx, self.ny = int(grid.nx), int(grid.ny)
        self.dx, self.dy = float(grid.dx), float(grid.dy)
        self.periodic = bool(grid.periodic_x)
        self.transform = transform
        self.workers = int(workers)
        self.lam_x = _laplacian_eigenvalues(self.nx, self.dx, self.periodic)
        self.lam_y = _laplacian_eigenvalues(self.ny, self.dy, False)
        self.n_modes = self.lam_x.size  # x modes (complex ones for periodic-x)
        # width of a transformed row in float64 numbers (a complex mode is two)
        width = self.n_modes * (2 if self.periodic and self.nx > 1 else 1)
        self.columns = transform == "lines" and width <= _COLUMN_MODES
        self._counts = _neighbour_counts(self.ny)
        self._key: tuple[float, float] | None = None
        self._inv: np.ndarray | None = None  # dct: 1/eigenvalue; lines (rows): 1/pivot
        self._g: np.ndarray | None = None  # lines (rows): G/dy² / pivot

    # ------------------------------------------------------------------ set-up

    def prepare(self, a: float, G: float) -> None:
        """Factorise for ``a + G (L_x + L_y)`` (kept until called with other values)."""
        key = (float(a), float(G))
        if key == self._key:
            return
        self._key = key
        if self.transform == "dct":
            inv = np.add.outer(G * self.lam_y, a + G * self.lam_x)
            np.reciprocal(inv, out=inv)
            self._inv = inv
        elif not self.columns:
            self._factor_rows(*key)

    def _factor_rows(self, a: float, G: float) -> None:
        """Pivots of the Thomas algorithm for every x mode at once (loop over rows)."""
        ny = self.ny
        diag = a + G * self.lam_x  # (n_modes,)
        c = G / self.dy**2
        d = np.empty((ny, self.n_modes))
        g = np.zeros((ny, self.n_modes))
        d[0] = diag + c * self._counts[0]
        for j in range(1, ny):
            np.divide(c, d[j - 1], out=g[j - 1])
            np.multiply(g[j - 1], -c, out=d[j])
            d[j] += diag
            d[j] += c * self._counts[j]
        np.reciprocal(d, out=d)
        if self.periodic and self.nx > 1:  # act on the float view of complex rows: re, im pairs
            d, g = np.repeat(d, 2, axis=1), np.repeat(g, 2, axis=1)
        self._inv, self._g = d, g

    # ------------------------------------------------------------------ solve

    def solve(self, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The solution for the 2D right-hand side ``b``; written into ``out`` if given.

        ``b`` is left unchanged unless it is ``out``. Call `prepare` first.
        """
        if out is None:
            out = b.copy()
        elif out is not b:
            np.copyto(out, b)
        if self.transform == "dct":
            return self._solve_dct(out)
        return self._solve_lines(out)

    def _solve_dct(self, x: np.ndarray) -> np.ndarray:
        w = self.workers
        if self.periodic:
            y = sfft.rfft(x, axis=1, workers=w)
            y = sfft.dct(y, type=2, axis=0, overwrite_x=True, workers=w)
            y *= self._inv
            y = sfft.idct(y, type=2, axis=0, overwrite_x=True, workers=w)
            x[...] = sfft.irfft(y, n=self.nx, axis=1, workers=w)
            return x
        sfft.dctn(x, type=2, overwrite_x=True, workers=w)  # in place (scipy.fft r2r)
        x *= self._inv
        sfft.idctn(x, type=2, overwrite_x=True, workers=w)
        return x

    def _solve_lines(self, x: np.ndarray) -> np.ndarray:
        w = self.workers
        if self.nx == 1:
            self._tridiagonal(x)
        elif self.periodic:
            y = sfft.rfft(x, axis=1, workers=w)
            self._tridiagonal(y)
            x[...] = sfft.irfft(y, n=self.nx, axis=1, workers=w)
        else:
            sfft.dct(x, type=2, axis=1, overwrite_x=True, workers=w)  # in place
            self._tridiagonal(x)
            sfft.idct(x, type=2, axis=1, overwrite_x=True, workers=w)
        return x

    def _tridiagonal(self, y: np.ndarray) -> None:
        """Solve the y systems of all x modes in place (``y``: (ny, n_modes), real or complex)."""
        a, G = self._key
        if self.ny == 1:  # no y coupling: one diagonal value per mode
            y /= a + G * self.lam_x
            return
        if self.columns:
            c = G / self.dy**2
            off = np.full(self.ny - 1, -c)
            base = c * self._counts
            for m in range(self.n_modes):
                diag = base + (a + G * self.lam_x[m])
                col = y[:, m]
                cplx = np.iscomplexobj(y)
                rhs = np.column_stack((col.real, col.imag)) if cplx else col[:, None]
                _, _, sol, info = lapack.dptsv(diag, off, rhs)
                if info != 0:
                    raise RuntimeError(f"LAPACK dptsv failed (info={info})")
                col[...] = (sol[:, 0] + 1j * sol[:, 1]) if cplx else sol[:, 0]
            return
        v = y.view(np.float64) if np.iscomplexobj(y) else y
        g, inv = self._g, self._inv
        tmp = np.empty(v.shape[1])
        for j in range(1, self.ny):  # forward elimination
            np.multiply(v[j - 1], g[j - 1], out=tmp)
            v[j] += tmp
        v *= inv
        for j in range(self.ny - 2, -1, -1):  # back substitution
            np.multiply(v[j + 1], g[j], out=tmp)
            v[j] += tmp


def _field(value, n: int, name: str) -> np.ndarray | float:
    """A callable's result as a flat float64 array of n cells, or a float if it is a scalar."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        return float(arr)
    arr = arr.reshape(-1)
    if arr.size != n:
        raise ValueError(f"{name} has {arr.size} values, the grid has {n} cells")
    return arr


def _uniform(value) -> float | None:
    """The common value of a scalar or an array whose entries are all equal, else None."""
    if isinstance(value, float):
        return value
    first = value[0]
    if np.all(value == first):
        return float(first)
    return None


class SpectralEquation:
    r"""Backward-Euler step of ∂t f = ∇·(Γ∇f) − k f + s on a uniform grid, FiPy's discretisation.

    Parameters
    ----------
    grid : `pdebact.fvm.Grid`
        Uniform rectangle (``Lx, Ly, nx, ny, periodic_x, dx, dy``); no-flux walls, or periodic in x.
    diffusion : float or None
        The constant D. ``None`` (or 0): no diffusion term, the step is the diagonal solve
        ``(f_old + dt s)/(1 + dt k)``.
    weight : callable or None
        ``weight()`` returns the cell array w ≥ 0 (flat, FiPy order) so that the face coefficient
        is ``Γ_f = diffusion · (w_P + w_N)/2`` (nonlinear diffusion; FiPy's ``faceValue``).
    sink : callable or None
        ``sink()`` returns the implicit loss rate k ≥ 0 (cell array or scalar).
    source : callable or None
        ``source()`` returns the explicit source s (cell array or scalar).
    tolerance, max_iterations
        Conjugate-gradient stopping rule ``||r|| <= tolerance · ||r0||`` (r0 the residual of the
        initial guess f_old, as FiPy's ``criterion="initial"``) and iteration limit; a
        `RuntimeError` is raised when the limit is reached. Direct paths ignore them.
    transform : {"lines", "dct"}, keyword only
        Exact constant-coefficient solve: x transform + tridiagonal elimination in y (default;
        faster, and componentwise accurate along y), or the 2D DCT/FFT diagonalisation.
    workers : int, keyword only
        Threads for scipy.fft (1: the machine is shared).

    Attributes
    ----------
    terms : tuple of str
        ``"diffusion"``, ``"sink"``, ``"source"`` as present (as `fvm.ImplicitEquation.terms`).
    iterations, solves : int
        Totals of PCG iterations and of linear solves (direct solves count 0 iterations).
    last_method : str
        How the last step was solved (see the module docstring).
    """

    def __init__(
        self,
        grid: Grid,
        diffusion: float | None = None,
        weight: Callable[[], np.ndarray] | None = None,
        sink: Callable[[], np.ndarray] | None = None,
        source: Callable[[], np.ndarray] | None = None,
        tolerance: float = 1e-10,
        max_iterations: int = 500,
        *,
        transform: str = "lines",
        workers: int = 1,
    ) -> None:
        if weight is not None and diffusion is None:
            raise ValueError("a diffusion weight needs a diffusion coefficient")
        self.grid = grid
        self.nx, self.ny = int(grid.nx), int(grid.ny)
        self.n = self.nx * self.ny
        self.dx, self.dy = float(grid.dx), float(grid.dy)
        self.periodic = bool(grid.periodic_x)
        self.diffusion = None if diffusion is None else float(diffusion)
        self.weight = weight
        self.sink = sink
        self.source = source
        self.tolerance = float(tolerance)
        self.max_iterations = int(max_iterations)
        self.iterations = 0
        self.solves = 0
        self.last_method = ""
        self.last_iterations = 0
        self._constant = ConstantSolver(grid, transform, workers)
        self._work: dict[str, np.ndarray] | None = None  # PCG buffers, allocated on first use

    @property
    def terms(self) -> tuple[str, ...]:
        """Names of the terms present: ``"diffusion"``, ``"sink"``, ``"source"``."""
        names = [("diffusion", self.diffusion), ("sink", self.sink), ("source", self.source)]
        return tuple(name for name, term in names if term is not None)

    # ------------------------------------------------------------------ the step

    def solve(self, f_old: np.ndarray, dt: float) -> np.ndarray:
        """Advance ``f_old`` (flat cell array, FiPy order) by ``dt``; return f_new (a new array)."""
        dt = float(dt)
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, not {dt}")
        f_old = np.asarray(f_old, dtype=np.float64).reshape(-1)
        if f_old.size != self.n:
            raise ValueError(f"f_old has {f_old.size} values, the grid has {self.n} cells")
        s = None if self.source is None else _field(self.source(), self.n, "source")
        k = None if self.sink is None else _field(self.sink(), self.n, "sink")
        self.last_iterations = 0

        b = f_old.copy()  # right-hand side f_old + dt s, then the solution
        if s is not None:
            b += dt * s
        if (s is None or not np.any(s)) and not np.any(f_old):
            self.last_method = "zero"
            return b  # zeros (FiPy's relative criterion would divide 0 by 0)

        D = self.diffusion if self.diffusion else 0.0
        w = None
        if self.weight is not None and D:
            w = _field(self.weight(), self.n, "weight")
            w_const = _uniform(w)
            if w_const is not None:
                D, w = D * w_const, None
        if D == 0.0:
            self.last_method = "diagonal"
            if k is not None:
                b /= 1.0 + dt * k
            return b

        k_const = None if k is None else _uniform(k)
        self.solves += 1
        if w is None and (k is None or k_const is not None):
            self.last_method = "direct"
            self._constant.prepare(1.0 + dt * (k_const or 0.0), dt * D)
            b2 = b.reshape(self.ny, self.nx)
            self._constant.solve(b2, out=b2)
            return b

        if k is None:
            diag = 1.0
        elif k_const is not None:
            diag = 1.0 + dt * k_const
        else:
            diag = np.multiply(k, dt)
            diag += 1.0
        cx, cy = self._face_coefficients(D, w, dt)
        if self.nx == 1:
            self.last_method = "tridiagonal"
            return self._solve_column(b, diag, cy)
        self.last_method = "pcg"
        return self._pcg(f_old, b, diag, cx, cy)

    # ------------------------------------------------------------------ operator

    def _face_coefficients(self, D: float, w: np.ndarray | None, dt: float):
        """dt·Γ_f/h² on the x faces (ny, nx-1 or nx periodic) and y faces (ny-1, nx), or scalars."""
        sx, sy = dt * D / self.dx**2, dt * D / self.dy**2
        if w is None:
            return sx, sy
        W = w.reshape(self.ny, self.nx)
        nfx = self.nx if self.periodic else self.nx - 1
        cx = np.empty((self.ny, nfx))
        np.add(W[:, 1:], W[:, :-1], out=cx[:, : self.nx - 1])
        if self.periodic:
            np.add(W[:, 0], W[:, -1], out=cx[:, -1])
        cx *= 0.5 * sx
        cy = np.empty((self.ny - 1, self.nx))
        np.add(W[1:], W[:-1], out=cy)
        cy *= 0.5 * sy
        return cx, cy

    def apply(self, f: np.ndarray, dt: float) -> np.ndarray:
        """The system's matrix (divided by the cell volume, times dt) applied to ``f``.

        ``A f = (1 + dt k) f − dt ∇·(Γ∇f)`` with the current sink and weight; solving
        ``A f_new = f_old + dt s`` is the step. For checks; `solve` uses the same operator.
        """
        dt = float(dt)
        k = None if self.sink is None else _field(self.sink(), self.n, "sink")
        diag = 1.0 if k is None else 1.0 + dt * k
        D = self.diffusion or 0.0
        w = None
        if self.weight is not None and D:
            w = _field(self.weight(), self.n, "weight")
        out = np.empty(self.n)
        f = np.asarray(f, dtype=np.float64).reshape(-1)
        if D == 0.0:
            np.multiply(f, diag, out=out)
            return out
        cx, cy = self._face_coefficients(D, w, dt)
        self._apply(f, out, diag, cx, cy, self._buffers())
        return out

    def _buffers(self) -> dict[str, np.ndarray]:
        if self._work is None:
            ny, nx = self.ny, self.nx
            nfx = nx if self.periodic else nx - 1
            self._work = {
                "fx": np.empty((ny, nfx)),
                "fy": np.empty((ny - 1, nx)),
                **{name: np.empty(self.n) for name in ("r", "z", "p", "q")},
            }
        return self._work

    def _apply(self, f, out, diag, cx, cy, work) -> None:
        """out = diag·f + Σ_faces c_f (f_P − f_N), vectorised flux form (f, out flat)."""
        ny, nx = self.ny, self.nx
        F = f.reshape(ny, nx)
        O = out.reshape(ny, nx)
        np.multiply(F, diag if np.isscalar(diag) else diag.reshape(ny, nx), out=O)
        if nx > 1:
            fx = work["fx"]
            np.subtract(F[:, 1:], F[:, :-1], out=fx[:, : nx - 1])  # f_E − f_P on interior faces
            if self.periodic:
                np.subtract(F[:, 0], F[:, -1], out=fx[:, -1])
            fx *= cx
            O[:, : nx - 1] -= fx[:, : nx - 1]
            O[:, 1:] += fx[:, : nx - 1]
            if self.periodic:
                O[:, -1] -= fx[:, -1]
                O[:, 0] += fx[:, -1]
        if ny > 1:
            fy = work["fy"]
            np.subtract(F[1:], F[:-1], out=fy)
            fy *= cy
            O[:-1] -= fy
            O[1:] += fy

    # ------------------------------------------------------------------ solvers

    def _solve_column(self, b, diag, cy) -> np.ndarray:
        """nx = 1: the tridiagonal system in y, by LAPACK dptsv (componentwise accurate)."""
        ny = self.ny
        cy = np.broadcast_to(np.asarray(cy, dtype=np.float64).reshape(-1), (ny - 1,))
        d = np.broadcast_to(diag, (ny,)).astype(np.float64, copy=True)
        d[:-1] += cy
        d[1:] += cy
        if ny == 1:
            return b / d
        _, _, x, info = lapack.dptsv(d, -cy, b[:, None])
        if info != 0:
            raise RuntimeError(f"LAPACK dptsv failed (info={info})")
        return x[:, 0].copy()

    def _preconditioner_coefficients(self, diag, cx, cy) -> tuple[float, float]:
        """(a, G) of the constant operator ``a + G(L_x + L_y)`` used as preconditioner.

        a = mean of the diagonal 1 + dt k (k̄ = mean k); G = dt Γ̄ with Γ̄ the mean of the
        interior face coefficients (x and y faces together, each scaled back by its h²).
        """
        a = float(diag) if np.isscalar(diag) else float(np.mean(diag))
        if np.isscalar(cx):
            return a, float(cx) * self.dx**2
        total = float(cx.sum()) * self.dx**2 + float(cy.sum()) * self.dy**2
        count = cx.size + cy.size
        G = total / count if count else 0.0
        return a, G

    def _pcg(self, x0, b, diag, cx, cy) -> np.ndarray:
        work = self._buffers()
        r, z, p, q = work["r"], work["z"], work["p"], work["q"]
        a, G = self._preconditioner_coefficients(diag, cx, cy)
        solver = self._constant
        solver.prepare(a, G)
        shape = (self.ny, self.nx)

        x = x0.copy()
        self._apply(x, q, diag, cx, cy, work)
        np.subtract(b, q, out=r)
        rnorm0 = float(np.sqrt(np.dot(r, r)))
        if rnorm0 == 0.0:
            return x
        target = self.tolerance * rnorm0
        solver.solve(r.reshape(shape), out=z.reshape(shape))
        np.copyto(p, z)
        rz = float(np.dot(r, z))
        for it in range(1, self.max_iterations + 1):
            self._apply(p, q, diag, cx, cy, work)
            alpha = rz / float(np.dot(p, q))
            blas.daxpy(p, x, a=alpha)  # x += alpha p (in place)
            blas.daxpy(q, r, a=-alpha)  # r -= alpha q
            if float(np.sqrt(np.dot(r, r))) <= target:
                self.iterations += it
                self.last_iterations = it
                return x
            solver.solve(r.reshape(shape), out=z.reshape(shape))
            rz_new = float(np.dot(r, z))
            blas.daxpy(p, z, a=rz_new / rz)  # z += beta p, then z is the new direction
            p, z = z, p
            rz = rz_new
        self.iterations += self.max_iterations
        raise RuntimeError(
            f"spectral PCG did not reach tolerance {self.tolerance:g} in {self.max_iterations} "
            f"iterations (residual {np.sqrt(np.dot(r, r)) / rnorm0:.3g} of the initial)"
        )
