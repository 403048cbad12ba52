r"""Continuum nutrient–bacteria models (NB, NBNL, sNB, sNBNL) on a finite-volume grid.

The discretisation is FiPy's (`pdebact.solvers.fvm`); the spectral layer
(`pdebact.solvers.spectral`, the default where it is accurate) solves the same discrete
equations faster.

Fields: bacteria :math:`\rho_B`, nutrient c, total :math:`\rho = \rho_B + c`. The model is
assembled from the scene's effects (`pdebact.scene.effects`) into a `ContinuumSpec`; a term exists
only if its effect is in the scene.

One step of length :math:`\Delta t` (operator splitting), in this order:

1. **noise** (only with the ``noise`` effect): the exact Dornic step of
   :math:`du/dt = \sigma\sqrt{u(1-u)}\,\eta` for :math:`u = \rho_B/\rho`, with :math:`\rho` fixed
   (`pdebact.noise.stream.demographic_step`, or `pdebact.noise.keyed.keyed_demographic_step` with
   ``generator = "keyed"``, keyed by the step number). Both fields stay ≥ 0 and :math:`\rho` is
   untouched.
2. **nutrient**, implicit: :math:`(c - c^{old})/\Delta t = D\nabla^2 c - \gamma\rho_B^{old} c`.
   The consumption is implicit, so c ≥ 0 for any step. Values the linear solver leaves
   slightly negative (at its tolerance) are set to 0 and the total is restored, so that
   :math:`\sum V c + \Delta t\sum V\gamma\rho_B c = \sum V c^{old}` holds to round-off.
3. **bacteria**, implicit diffusion with the explicit gain
   :math:`T = \gamma\rho_B^{old} c^{new}` (exactly what step 2 removed):
   :math:`(\rho_B - \rho_B^{old})/\Delta t = D_B\nabla^2\rho_B + T`, or
   :math:`\nabla\cdot(D_B\,\max(c^{new}, 0)_{face}\nabla\rho_B) + T` with nonlinear diffusion.
   The total is restored to :math:`\sum V(\rho_B^{old} + \Delta t\,T)` in the same way.

With no-flux or periodic boundaries the diffusion operators conserve their field, so
:math:`\int(\rho_B + c)\,d\Omega` is conserved to round-off whatever the solver tolerance. The
restore never hides a failed solve: every solve reports whether it converged (a solve that did
not ends the run, `pdebact.errors.SolverError`), and each restore's factor k, its raw
conservation error and the mass clipped are recorded (``fixup``,
`pdebact.solvers.reports.FixUpLog`); a |k − 1| beyond what the solve's residual allows ends the run
too.

4. **window** (only with ``domain.window = true``): if the front has moved on, the bottom rows
   are retired and far-field rows added at the top (`pdebact.models.window`); the noise of step 1 is
   keyed by the lab-frame cell.

**Second order** (``solver.time_order = 2``). Steps 1-3 are a Lie splitting, first order in
time with a large constant (the ρ_B error near a front is ≈ 0.26·Δt at the paper's
parameters). The second-order step is a Strang splitting of reaction and diffusion around the
same implicit solves:

1. **noise** over Δt/2 (with the noise effect; keyed by 2 × step);
2. **reaction** over Δt/2, exact: in every cell :math:`\rho_B' = \gamma\rho_B c`,
   :math:`c' = -\gamma\rho_B c` conserve :math:`s = \rho_B + c`, so
   :math:`\rho_B \leftarrow s\rho_B/(cq + \rho_B)`, :math:`c \leftarrow s\,cq/(cq + \rho_B)`,
   :math:`q = e^{-\gamma s\Delta t/2}` (`pdebact.solvers.kernels.logistic_transfer`): both ≥ 0 for
   any Δt, c is never driven below 0, :math:`\rho_B + c` is kept per cell to a few ε;
3. **diffusion** over Δt, c first, then ρ_B. The nutrient by the two-stage L-stable SDIRK2,
   :math:`\gamma_s = 1 - 1/\sqrt2`: :math:`(1 - \gamma_s\Delta t L)U_1 = c`,
   :math:`(1 - \gamma_s\Delta t L)U_2 = c + (1 + \sqrt2)(U_1 - c)`, c ← U_2,
   :math:`L = D\nabla^2`. If the second stage's right-hand side has a negative entry (then U_2
   may be negative), the nutrient's diffusion over this step is taken by MPRK22 instead
   (`ContinuumModel._mprk22`: backward Euler over Δt, then a Patankar-weighted Heun step, one
   symmetric M-matrix solve; non-negative and conservative for any Δt, second order), counted
   as ``positivity_fallbacks`` in `solver_stats`. With noise the nutrient always takes MPRK22
   (counted too): the noise leaves grid-scale spikes in c, and on the paper's sNB plate (128²,
   dt = 0.05) every step needed the fallback. The bacteria by the implicit midpoint rule:
   :math:`(1 - \tfrac{\Delta t}2 L)U = \rho_B`, :math:`\rho_B \leftarrow 2U - \rho_B`
   (Crank–Nicolson for a linear L), :math:`L = D_B\nabla^2`, or
   :math:`D_B\nabla\cdot(\max(c,0)_{face}\nabla)` with c at t + Δt/2,
   :math:`(c^{old} + c^{new})/2`; where 2U − ρ_B has a negative entry, MPRK22 with the same
   weight instead (counted as the bacteria's ``positivity_fallbacks``). Every solve is a
   backward-Euler solve of the kind steps 2-3 make (same operator, no source, a sink only in
   MPRK22's second stage; with constant coefficients the direct solve, factorised once),
   followed by the same clip, restore of Σf and fix-up record;
4. **reaction** over Δt/2, exact; 5. **noise** over Δt/2 (keyed by 2 × step + 1).

Without noise and window, step 4 of one step and step 2 of the next are one exact reaction over
Δt (the reaction's flow is a semigroup), so step 4 is deferred and taken with the next step's
step 2, or applied when the fields are read (`ContinuumModel._settle`: the properties
``rho_b``, ``c`` and ``output_state`` do): between two outputs one exact reaction per step,
not two; the results are those of the separate half steps to round-off.

Why this scheme. Each sub-flow is second order (the reaction exact; SDIRK2, MPRK22 and the
midpoint rule of local error O(Δt³)) and the composition is symmetric, so the step is second
order (tests: the observed order on a strip, the exact reaction, the exact amplification factors
of a cosine mode, :math:`R(z) = (1 + (1 - 2\gamma_s)z)/(1 - \gamma_s z)^2` (SDIRK2) and
:math:`(1 + z/2)/(1 - z/2)` (midpoint), :math:`z = -\Delta t\lambda`, MPRK22 against its formulas
in dense matrices). L-stability (:math:`R(-\infty) = 0`) matters for the nutrient, whose
:math:`D\Delta t/\Delta x^2` is ≫ 1 at the paper's steps: the midpoint rule (Crank–Nicolson, or a
trapezoidal first stage as in TR-BDF2) would keep its grid-scale modes at an amplification
≈ −1. For the bacteria :math:`D_B\Delta t/\Delta x^2` is small (0.06 at the paper's dt = 0.05,
dx = 0.02), so the midpoint rule, one solve instead of two, is enough. Local extrapolation of the
first-order step costs three steps per step and can go negative too; BDF2 needs the previous
step (state beyond the fields). Taking the reaction out of the solves also makes the nutrient's
solve a constant-coefficient one (direct instead of preconditioned CG). MPRK22 alone would do
for c, but it is less accurate in the stiff regime (measured on the front of
`tests/models/test_time_order.py` at D Δt/Δx² = 25 … 3: 1.3-3.4× SDIRK2's error of ρ_B, an observed
order of 1.3-1.6 there), hence only the fallback. No second-order linear scheme is non-negative
for every Δt (Bolley–Crouzeix): here the reaction, MPRK22 (a nonlinear scheme) and SDIRK2's
first stage are; SDIRK2's second stage is where :math:`(\sqrt2 - 1)\Delta t\,\max_P
\sum_{faces}\Gamma_f/h_f^2 \le 1` and the midpoint rule where :math:`\tfrac{\Delta t}2\max_P
\sum_{faces}\Gamma_f/h_f^2 \le 1` (for ρ_B at the paper's D_B = 5e-4, dx = 0.02 up to
Δt = 0.4; NBNL: D_B max c in place of D_B, so Δt = 0.025 at C0 = 16). Where they would go
negative the step is MPRK22's, counted: a negative value is never clipped silently (a clip
beyond the solve's residual still ends the run, `pdebact.solvers.reports.FixUpLog`). With noise, the
noise's half steps are placed symmetrically around the deterministic step.

With ``solver.backend = "petsc"`` the grid is split over the MPI ranks (FiPy's PETSc suite):
each rank holds and steps its slab of rows plus two ghost rows, the totals of steps 2–3 are sums
over the owned cells of all ranks, and the keyed noise gives a ghost the same draw as its owner,
so every rank computes the same step as one process would, to the solver tolerance.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import SceneError
from ..noise.keyed import keyed_demographic_step
from ..noise.stream import demographic_step, noise_sigma
from ..parallel.comm import SerialComm
from ..parallel.ranks import Ranks, ranks_for
from ..scene.schema import Scene, continuum_solver, window_sizes
from ..scene.terms import Consumption, ContinuumSpec, Diffusion, Transfer
from ..solvers import fvm, kernels
from ..solvers.backends import describe_solver
from ..solvers.equations import make_equation
from ..solvers.reports import FixUpLog
from . import stepping
from .observables import ContinuumSampler, DiskSampler, bacteria_fraction, continuum_fields
from .window import Window


def initial_fields(
    grid: fvm.Grid, C0: float, a: float, b: float, gids: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    r"""The paper's initial condition, flat in FiPy order (of the cells ``gids``, default all).

    :math:`\rho_B = \tfrac12[1 - \tanh(a(y - b))]`, :math:`c = C_0(1 - \rho_B)`.
    """
    if gids is None:
        y = np.repeat(grid.y_centres(), grid.nx)
    else:
        y = (gids // grid.nx + 0.5) * grid.dy
    rho_b = 0.5 * (1.0 - np.tanh(a * (y - b)))
    return rho_b, C0 * (1.0 - rho_b)


def disk_initial_fields(
    grid: fvm.DiskGrid, C0: float, a: float, r0: float
) -> tuple[np.ndarray, np.ndarray]:
    r"""A round colony of radius ``r0`` at the centre of a disk, in the mesh's cell order.

    :math:`\rho_B = \tfrac12[1 - \tanh(a(r - r_0))]`, :math:`c = C_0(1 - \rho_B)`,
    :math:`r = |\bm x|` at the cell centroids.
    """
    rho_b = 0.5 * (1.0 - np.tanh(a * (np.hypot(grid.x, grid.y) - r0)))
    return rho_b, C0 * (1.0 - rho_b)


_EMPTY = np.empty(0)  # "no weights" for `kernels.clip_sum`
_SDIRK_GAMMA = 1.0 - 1.0 / np.sqrt(2.0)  # the L-stable two-stage SDIRK2 (`ContinuumModel._sdirk2`)
_SDIRK_R = (1.0 - _SDIRK_GAMMA) / _SDIRK_GAMMA  # = 1 + √2


class WholeGrid:
    """The cells of a model held whole by one process: totals are plain sums (`kernels`)."""

    gids = None
    partitioned = False

    def __init__(self) -> None:
        self.comm = SerialComm()

    def total(self, f: np.ndarray) -> float:
        """Σ f over the grid."""
        return float(f.sum())

    def clip_sum(self, f: np.ndarray, w: np.ndarray, wscale: float) -> float:
        """Clip f to ≥ 0 in place; Σ f (1 + wscale w) over the grid (`kernels.clip_sum`)."""
        return kernels.clip_sum(f, w, wscale)

    def weighted_total(self, f: np.ndarray, w: np.ndarray, wscale: float) -> float:
        """Σ f (1 + wscale w) over the grid, f unchanged (`kernels.weighted_total`)."""
        return kernels.weighted_total(f, w, wscale)

    def any_negative(self, local: float) -> bool:
        """Whether a sum of negative parts (this process's, ≤ 0) is < 0 on any process."""
        return local < 0.0

    def maximum(self, f: np.ndarray) -> float:
        """max f over the grid."""
        return float(f.max())

    def raw_and_clip_sum(self, f: np.ndarray) -> tuple[float, float]:
        """(Σ f, Σ f after clipping f to ≥ 0 in place) over the grid (`kernels.clip_sums`)."""
        raw, total = kernels.clip_sums(f)
        return float(raw), float(total)

    def scale_gain(self, f, k, w, wscale, gain_out, divisor) -> float:
        """`kernels.scale_gain` over the grid."""
        return kernels.scale_gain(f, k, w, wscale, gain_out, divisor)


class MeshCells(WholeGrid):
    r"""The cells of an unstructured mesh held whole by one process (a disk): every total is
    weighted by the cell volumes V, :math:`\sum_i V_i f_i`, the quantity the finite-volume
    operators conserve. Vectorised numpy; the uniform grids keep the compiled `kernels`."""

    def __init__(self, volumes: np.ndarray) -> None:
        super().__init__()
        self.volumes = np.asarray(volumes, dtype=float)

    def total(self, f: np.ndarray) -> float:
        return float(np.dot(self.volumes, f))

    def weighted_total(self, f: np.ndarray, w: np.ndarray, wscale: float) -> float:
        """Σ V f (1 + wscale w), without a temporary array per call."""
        total = float(np.dot(self.volumes, f))
        if w.size:
            total += wscale * float(np.einsum("i,i,i->", self.volumes, w, f))
        return total

    def clip_sum(self, f: np.ndarray, w: np.ndarray, wscale: float) -> float:
        np.maximum(f, 0.0, out=f)
        return self.weighted_total(f, w, wscale)

    def raw_and_clip_sum(self, f: np.ndarray) -> tuple[float, float]:
        raw = float(np.dot(self.volumes, f))
        np.maximum(f, 0.0, out=f)
        return raw, float(np.dot(self.volumes, f))

    def scale_gain(self, f, k, w, wscale, gain_out, divisor) -> float:
        f *= k
        np.multiply(w, f, out=gain_out)
        gain_out *= wscale
        total = float(np.dot(self.volumes, gain_out))
        gain_out /= divisor
        return total


class RankBlock(WholeGrid):
    """This rank's slab of a grid split over MPI ranks (``solver.backend = "petsc"``).

    The local arrays hold the owned cells (``owned``, a contiguous range) and the ghosts next to
    them, in FiPy's local order; ``gids`` are their global ids. Every elementwise operation is
    done on all local cells (a ghost holds its owner's value, so it gets the same result);
    totals are taken over the owned cells and summed over the ranks.
    """

    partitioned = True

    def __init__(self, comm, gids: np.ndarray, owned: slice) -> None:
        self.comm, self.gids, self.owned = comm, gids, owned
        self._ghosts = (slice(0, owned.start), slice(owned.stop, gids.size))

    def total(self, f: np.ndarray) -> float:
        return float(self.comm.allreduce(float(f[self.owned].sum())))

    def clip_sum(self, f: np.ndarray, w: np.ndarray, wscale: float) -> float:
        o = self.owned
        s = kernels.clip_sum(f[o], w[o] if w.size else w, wscale)
        for g in self._ghosts:
            np.maximum(f[g], 0.0, out=f[g])
        return float(self.comm.allreduce(s))

    def weighted_total(self, f: np.ndarray, w: np.ndarray, wscale: float) -> float:
        o = self.owned
        s = kernels.weighted_total(f[o], w[o] if w.size else w, wscale)
        return float(self.comm.allreduce(s))

    def any_negative(self, local: float) -> bool:
        return float(self.comm.allreduce(min(local, 0.0))) < 0.0

    def maximum(self, f: np.ndarray) -> float:
        o = self.owned
        return max(self.comm.allgather(float(f[o].max()) if f[o].size else -np.inf))

    def raw_and_clip_sum(self, f: np.ndarray) -> tuple[float, float]:
        o = self.owned
        raw, total = kernels.clip_sums(f[o])
        for g in self._ghosts:
            np.maximum(f[g], 0.0, out=f[g])
        return float(self.comm.allreduce(raw)), float(self.comm.allreduce(total))

    def scale_gain(self, f, k, w, wscale, gain_out, divisor) -> float:
        o = self.owned
        s = kernels.scale_gain(f[o], k, w[o], wscale, gain_out[o], divisor)
        for g in self._ghosts:
            kernels.scale_gain(f[g], k, w[g], wscale, gain_out[g], divisor)
        return float(self.comm.allreduce(s))

    def gather(self, f: np.ndarray, n_cells: int) -> np.ndarray | None:
        """The whole field on rank 0 (None elsewhere); collective."""
        o = self.owned
        parts = self.comm.gather((self.gids[o], f[o]), root=0)
        if self.comm.rank != 0:
            return None
        out = np.empty(n_cells)
        for ids, vals in parts:
            out[ids] = vals
        return out

    def allgather(self, f: np.ndarray, n_cells: int) -> np.ndarray:
        """The whole field on every rank; collective."""
        o = self.owned
        out = np.empty(n_cells)
        for ids, vals in self.comm.allgather((self.gids[o], f[o])):
            out[ids] = vals
        return out


#: the terms the continuum model builds, per field: (term type, at most this many)
BUILDABLE = {
    "c": {Diffusion: 1, Consumption: 1},
    "rho_b": {Diffusion: 1, Transfer: 1},
}


def check_buildable(spec: ContinuumSpec) -> None:
    """Refuse a spec with a term the continuum model would not build (`BUILDABLE`): every term
    an effect adds is built, or the scene is refused before any work starts."""
    for name, terms in spec.terms.items():
        allowed = BUILDABLE.get(name, {})
        for kind in {type(t) for t in terms}:
            n = sum(isinstance(t, kind) for t in terms)
            if kind not in allowed:
                raise SceneError(
                    "effects", f"the continuum model has no {kind.__name__} term for {name}"
                )
            if n > allowed[kind]:
                raise SceneError(
                    "effects",
                    f"{n} {kind.__name__} terms act on {name}; the continuum model builds "
                    f"{allowed[kind]}",
                )
        for t in terms:
            if isinstance(t, Diffusion) and t.weight not in (None, "c"):
                raise SceneError("effects", f"diffusion of {name} weighted by {t.weight!r}")
            if isinstance(t, Diffusion) and t.weight is not None and name != "rho_b":
                raise SceneError("effects", f"weighted diffusion of {name}")
            if isinstance(t, Consumption) and t.by != "rho_b":
                raise SceneError("effects", f"consumption of {name} by {t.by!r}")
            if isinstance(t, Transfer) and t.source != "c":
                raise SceneError("effects", f"transfer to {name} from {t.source!r}")


class ContinuumOutputs:
    """What the run loop, the guard and the writers read of a continuum state.

    Shared by `ContinuumModel` and the gathered `FieldState`; both have ``scene``, ``grid``,
    ``t``, ``rho_b``, ``c`` and ``window`` (None without a co-moving window).
    """

    window: Window | None = None

    @property
    def frame_y0(self) -> float:
        """Lab-frame height of the grid's bottom edge (the window's offset; 0 without one)."""
        return self.window.y0 if self.window is not None else 0.0

    def make_sampler(self) -> ContinuumSampler | DiskSampler:
        """The row sampler of ``observables.csv`` (`pdebact.models.observables`): the planar
        columns, or on a disk the radial ones (`pdebact.models.radial`)."""
        if isinstance(self.grid, fvm.DiskGrid):
            return DiskSampler(self.grid)
        return ContinuumSampler(window=self.window is not None)

    def checked_fields(self) -> tuple[tuple[str, np.ndarray], ...]:
        """The fields that must stay finite and ≥ 0 (`pdebact.models.guard.Guard`)."""
        return (("rho_B", self.rho_b), ("c", self.c))

    def invariant(self) -> tuple[str, str, float]:
        r"""(name, rule, value) of the guarded total: :math:`\sum(\rho_B + c)`, conserved (with
        a window: the lab-frame plate, retired rows included and added far-field rows not)."""
        volumes = getattr(self.grid, "volumes", None)  # a disk's cells differ in size
        total = self.rho_b + self.c
        mass = float(total.sum()) if volumes is None else float(np.dot(volumes, total))
        if self.window is not None:
            mass += self.window.mass_outside()
        return "total mass", "conserved", mass

    def check_state(self) -> None:
        """Checks beyond fields and total (none for a continuum state)."""

    def vtk_fields(self) -> dict[str, np.ndarray]:
        """The cell fields of ``fields.pvd``: ρ_B, c, ρ, u (`observables.continuum_fields`)."""
        return continuum_fields(self.rho_b, self.c)

    def save_picture(self, path, title: str = "") -> None:
        """A PNG of u = ρ_B/ρ over the plate (lab-frame heights)."""
        from ..io.pictures import save_fraction_png

        g = self.grid
        u = bacteria_fraction(self.rho_b, self.c)
        if isinstance(g, fvm.DiskGrid):
            from ..io.pictures import save_mesh_fraction_png
            from ..io.vtk import mesh_geometry

            points, blocks = mesh_geometry(g.mesh)
            save_mesh_fraction_png(path, points, blocks[0][1], u, self.t, title=title)
            return
        u = u.reshape(g.ny, g.nx)
        save_fraction_png(path, u, g.Lx, g.Ly, self.t, title=title, y0=self.frame_y0)

    def write_final(self, out_dir) -> None:
        """Files a finished run adds beyond the pictures (none for a continuum state)."""


class ContinuumModel(ContinuumOutputs):
    """A continuum model built from a scene: its grid, fields, equations and noise.

    Use `pdebact.build` to make one. ``spec`` lists the terms the scene asked for;
    ``equations`` holds one `fvm.ImplicitEquation` per field that has terms (``"c"``,
    ``"rho_b"``); ``noise_sigma`` is ``None`` without the noise effect.

    The per-step order is in the module docstring.
    """

    def __init__(self, scene: Scene, spec: ContinuumSpec, ranks: Ranks | None = None) -> None:
        check_buildable(spec)
        self.scene = scene
        self.spec = spec
        d = scene.domain
        partitioned = scene.solver.backend == "petsc"
        ini = scene.initial
        #: a round plate (``domain.shape = "disk"``): a Gmsh mesh, totals weighted by volume
        self.disk = d.shape == "disk"
        if self.disk:
            self.grid = fvm.disk(d.radius, d.cell_size)
            self.block = MeshCells(self.grid.volumes)
            self._rb, self._cc = disk_initial_fields(self.grid, ini.C0, ini.a, ini.r0)
        else:
            self.grid = fvm.rectangle(
                d.Lx, d.Ly, d.nx, d.ny, periodic_x=d.boundary == "periodic-x",
                partitioned=partitioned,
            )  # fmt: skip
            if partitioned:
                ranks = ranks if ranks is not None else ranks_for("petsc")
                self.block = RankBlock(ranks.comm, *fvm.local_block(self.grid))
            else:
                self.block = WholeGrid()
            # the state: flat numpy arrays in FiPy order, of this process's cells (all of them
            # unless partitioned); FiPy variables exist on the FiPy path only
            self._rb, self._cc = initial_fields(self.grid, ini.C0, ini.a, ini.b, self.block.gids)
        self._transfer = np.zeros_like(self._rb)
        self._spare: dict[str, np.ndarray] = {}  # the spectral layer's output arrays
        self._scratch = np.zeros(0)  # γ ρ_B, then max(c, 0), for the spectral solves
        self.t = 0.0
        self.steps = 0
        self.window: Window | None = None
        if d.window:
            behind, ahead = window_sizes(d, scene.effects, ini.C0)
            self.window = Window(d.nx, d.ny, self.grid.dy, behind, ahead, ini.C0)
        #: σ of the noise step (an array on a disk, μ/√V per cell); None without noise
        self.noise_sigma: float | np.ndarray | None = None
        if spec.noise is not None:
            volume = self.grid.volumes if self.disk else self.grid.cell_volume
            self.noise_sigma = noise_sigma(spec.noise.mu, spec.noise.scaling, volume)
        sv = scene.solver
        self.backend, self.linear_method, _ = continuum_solver(d, sv, scene.effects, scene.dt)

        self.gamma = 0.0
        for term in spec.terms["c"]:
            if isinstance(term, Consumption):
                self.gamma = term.rate
        #: 1: the Lie step (module docstring, steps 1-3); 2: the Strang step (`step`)
        self.time_order = int(scene.solver.get("time_order", 1))
        self._stage: dict[str, tuple[np.ndarray, ...]] = {}  # stage work arrays
        # time_order = 2: each field's solve has a sink, 0 but in MPRK22's second stage
        self._sink: dict[str, float | np.ndarray] = {"c": 0.0, "rho_b": 0.0}
        self._sink_array: dict[str, np.ndarray] = {}
        #: time_order = 2: steps whose diffusion of c / ρ_B was MPRK22 (`_mprk22`)
        self.positivity_fallbacks = 0
        self.bacteria_fallbacks = 0
        #: time_order = 2, mean field: the reaction time still owed to the fields (the last
        #: half step, merged into the next step's first unless the state is read first)
        self._tail = 0.0
        self._diffusivity = {
            f: next((t.coeff for t in spec.terms[f] if isinstance(t, Diffusion)), 0.0)
            for f in ("c", "rho_b")
        }
        self._nonlinear = any(
            isinstance(t, Diffusion) and t.weight is not None for t in spec.terms["rho_b"]
        )
        self.equations: dict[str, Any] = {}
        self.fixup = FixUpLog()  # what the mass fix-up after each solve did (`_fix_up`)
        self._build_equations(spec)

        self._rng = None
        self._noise_key: int | None = None  # the keyed generator's key (a uint64)
        if spec.noise is not None:
            (noise_seq,) = scene.rng_streams(1)
            if spec.noise.generator == "keyed":
                self._noise_key = int(noise_seq.generate_state(1, np.uint64)[0])
            else:
                self._rng = np.random.default_rng(noise_seq)

    def _build_equations(self, spec: ContinuumSpec) -> None:
        """One implicit equation per field that has terms, on the model's solver layer
        (`pdebact.solvers.equations.make_equation`). At ``time_order = 2`` only diffusion is
        solved (the reaction is its own exact sub-step), with the Patankar diagonal of MPRK22's
        second stage as the sink (`_mprk22`)."""
        sv = self.scene.solver
        common = {"tolerance": sv.tolerance, "max_iterations": sv.max_iterations,
                  "method": self.linear_method}  # fmt: skip
        split = self.time_order == 2
        c_diff = [t for t in spec.terms["c"] if isinstance(t, Diffusion)]
        if spec.terms["c"] and not (split and not c_diff):
            sink = None
            if split:
                sink = lambda: self._sink["c"]  # noqa: E731
            elif self.gamma > 0:
                sink = self._nutrient_sink
            self.equations["c"] = make_equation(
                self.backend, self.grid, "c", diffusion=c_diff[0].coeff if c_diff else None,
                sink=sink, **common,
            )  # fmt: skip
        b_diff = [t for t in spec.terms["rho_b"] if isinstance(t, Diffusion)]
        if spec.terms["rho_b"] and not (split and not b_diff):
            weighted = bool(b_diff) and b_diff[0].weight is not None
            has_source = spec.has("rho_b", Transfer) and not split
            self.equations["rho_b"] = make_equation(
                self.backend, self.grid, "rho_B",
                diffusion=b_diff[0].coeff if b_diff else None,
                weight=self._bacteria_weight if weighted else None,
                sink=(lambda: self._sink["rho_b"]) if split else None,
                source=(lambda: self._transfer) if has_source else None,
                **common,
            )  # fmt: skip

    def _nutrient_sink(self) -> np.ndarray:
        """γ ρ_B, in an array kept between steps."""
        if self._scratch.shape != self._rb.shape:
            self._scratch = np.empty_like(self._rb)
        return np.multiply(self._rb, self.gamma, out=self._scratch)

    def _bacteria_weight(self) -> np.ndarray:
        """max(c, 0), the weight of the nonlinear bacteria diffusion, in an array kept between
        steps (shared with the sink: the nutrient solve is done when it is needed)."""
        if self._scratch.shape != self._cc.shape:
            self._scratch = np.empty_like(self._cc)
        return np.maximum(self._cc, 0.0, out=self._scratch)

    # ------------------------------------------------------------------ state

    @property
    def partitioned(self) -> bool:
        """Whether the grid is split over MPI ranks (``solver.backend = "petsc"``)."""
        return self.block.partitioned

    @property
    def rho_b(self) -> np.ndarray:
        """Bacteria density of the whole grid, flat in FiPy order (a copy).

        Partitioned: gathered from all ranks onto every rank, so every rank must ask (a
        collective); `output_state` gathers onto rank 0 only.
        """
        self._settle()
        return self._whole(self._rb)

    @property
    def c(self) -> np.ndarray:
        """Nutrient concentration of the whole grid, flat in FiPy order (a copy; see `rho_b`)."""
        self._settle()
        return self._whole(self._cc)

    def _whole(self, f: np.ndarray) -> np.ndarray:
        if self.block.partitioned:
            return self.block.allgather(f, self.grid.n_cells)
        return f.copy()

    def output_state(self) -> ContinuumModel | FieldState | None:
        """What the writers read: the model itself, or, partitioned, a `FieldState` gathered on
        rank 0 (None on the other ranks). Collective when partitioned."""
        self._settle()
        if not self.block.partitioned:
            return self
        n = self.grid.n_cells
        rb, cc = self.block.gather(self._rb, n), self.block.gather(self._cc, n)
        if rb is None:
            return None
        return FieldState(self.scene, self.grid, self.t, self.steps, rb, cc)

    @property
    def rng(self) -> np.random.Generator | None:
        """The noise generator (``None`` in a mean-field model)."""
        return self._rng

    def set_fields(self, rho_b: np.ndarray, c: np.ndarray) -> None:
        """Replace both fields (flat arrays of the whole grid, in FiPy order)."""
        rho_b, c = np.array(rho_b, dtype=float), np.array(c, dtype=float)
        if rho_b.shape != (self.grid.n_cells,) or c.shape != rho_b.shape:
            raise ValueError(f"fields must have shape ({self.grid.n_cells},)")
        if self.block.partitioned:
            rho_b, c = rho_b[self.block.gids], c[self.block.gids]
        self._rb, self._cc = rho_b, c
        self._tail = 0.0  # these are the state at t

    def checkpoint_arrays(self) -> dict[str, np.ndarray] | None:
        """The full state as plain arrays (no pickle): fields, time, step count, RNG state.

        Partitioned: collective; the arrays on rank 0, None on the other ranks.
        """
        state = self.output_state()
        if state is None:
            return None
        rng = json.dumps(self._rng.bit_generator.state) if self._rng is not None else ""
        arrays = {
            "rho_b": state.rho_b,
            "c": state.c,
            "t": np.float64(self.t),
            "steps": np.int64(self.steps),
            "rng_state": np.str_(rng),
        }
        if self.window is not None:
            arrays["window"] = self.window.state()
        return arrays

    def restore(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Set the state from `checkpoint_arrays` output (same scene)."""
        n = self.grid.n_cells
        rho_b, c = np.asarray(arrays["rho_b"], float), np.asarray(arrays["c"], float)
        if rho_b.shape != (n,) or c.shape != (n,):
            raise ValueError(f"checkpoint fields have shape {rho_b.shape}, the grid has {n} cells")
        self.set_fields(rho_b, c)
        self.t = float(arrays["t"])
        self.steps = int(arrays["steps"])
        if self.window is not None:
            if "window" not in arrays:
                raise ValueError("checkpoint has no window state (made without domain.window)")
            self.window.set_state(arrays["window"])
        rng = str(arrays["rng_state"])
        if self._rng is not None:
            if not rng:
                raise ValueError("checkpoint has no noise generator state")
            self._rng.bit_generator.state = json.loads(rng)

    def solver_description(self) -> str:
        """One line for ``run.json``: which linear solver this model's equations use."""
        return describe_solver(self.backend, self.linear_method, self.block.comm.size)

    def run_info(self) -> dict[str, Any]:
        """Entries this model adds to ``run.json``: the window's bookkeeping, if it has one."""
        return {"window": self.window.summary()} if self.window is not None else {}

    def output_writers(self, out_dir, resume: bool = False) -> list:
        """The writers of this model's own files: the VTK field series (``output.vtk``).

        On resume the series is reopened up to the model's time. A partitioned model writes the
        whole grid's geometry (rank 0 only calls this).
        """
        if not self.scene.output.vtk:
            return []
        from ..io.vtk import FieldSeries, FieldWriter

        mesh = fvm.LatticeMesh(self.grid) if self.partitioned else self.grid.mesh
        if resume:
            return [FieldWriter(FieldSeries.resume(out_dir, mesh, t_max=self.t))]
        return [FieldWriter(FieldSeries(out_dir, mesh))]

    def solver_stats(self) -> dict[str, Any]:
        """Per equation: linear solves, iterations, largest final residual (relative to the
        initial), unconverged solves (`pdebact.solvers.reports.SolveStats`), and what the mass
        fix-up did (``fixup``: `pdebact.solvers.reports.FixUpLog`)."""
        fix = self.fixup.as_dict()
        stats = {
            k: {**e.stats.as_dict(), "fixup": fix.get(k, {})} for k, e in self.equations.items()
        }
        if self.time_order == 2 and "c" in stats:
            stats["c"]["positivity_fallbacks"] = self.positivity_fallbacks
        if self.time_order == 2 and "rho_b" in stats:
            stats["rho_b"]["positivity_fallbacks"] = self.bacteria_fallbacks
        return stats

    # ------------------------------------------------------------------ stepping

    def step(self, dt: float) -> None:
        """Advance the fields by one step of length ``dt`` (order in the module docstring)."""
        if self.time_order == 2:
            # mean field without a window: nothing comes between one step's last reaction half
            # step and the next one's first, so the last waits to be merged with it
            defer = self.noise_sigma is None and self.window is None
            self._noise(0.5 * dt, 2 * self.steps)
            self._strang(dt, defer)
            self._noise(0.5 * dt, 2 * self.steps + 1)
        else:
            self._noise(dt, self.steps)
            self._lie(dt)
        self.t += dt
        self.steps += 1
        if self.window is not None:
            self.window.update(self._rb, self._cc, self.t)

    def _noise(self, dt: float, key: int) -> None:
        """The Dornic noise step over ``dt`` (nothing in a mean-field model); ``key`` keys the
        draws of the keyed generator (the step number, or twice it plus the half step)."""
        rb, cc = self._rb, self._cc
        if self._rng is not None:
            demographic_step(rb, cc, self.noise_sigma, dt, self._rng, out=(rb, cc))
        elif self._noise_key is not None:
            gids = self.block.gids if self.window is None else self.window.gids
            keyed_demographic_step(
                rb, cc, self.noise_sigma, dt, seed=self._noise_key, step=key,
                gids=gids, out=(rb, cc),
            )  # fmt: skip

    def _lie(self, dt: float) -> None:
        """The deterministic part of the first-order step (module docstring, steps 2-3)."""
        rb, cc, block = self._rb, self._cc, self.block
        gain_total = None  # Σ Δt·T, what the nutrient lost to the bacteria
        if "c" in self.equations:
            c_old_total = block.total(cc)
            c_new = self._solve("c", cc, dt)
            # clip negatives, restore Σ c_new (1 + Δt γ ρ_B) = Σ c_old (`fvm.restore_total`), and
            # hand the consumption Δt γ ρ_B c_new to the bacteria as T = γ ρ_B c_new
            wscale = dt * self.gamma
            w = rb if self.gamma > 0 else _EMPTY
            raw = block.weighted_total(c_new, w, wscale)
            total = block.clip_sum(c_new, w, wscale)
            k = c_old_total / total if total > 0.0 and c_old_total > 0.0 else 1.0
            self._fix_up("c", raw, k, c_old_total)
            if self.gamma > 0:
                gain_total = block.scale_gain(c_new, k, rb, wscale, self._transfer, dt)
            elif k != 1.0:
                kernels.scale(c_new, k)
            self._cc = c_new

        if "rho_b" in self.equations:
            target = block.total(rb)
            if gain_total is not None:
                target += gain_total
            rb_new = self._solve("rho_b", rb, dt)
            raw = block.weighted_total(rb_new, _EMPTY, 0.0)
            total = block.clip_sum(rb_new, _EMPTY, 0.0)  # restore the total (`restore_total`)
            if total > 0.0 and target > 0.0:
                self._fix_up("rho_b", raw, target / total, target)
                kernels.scale(rb_new, target / total)
            self._rb = rb_new

    def _strang(self, dt: float, defer: bool = False) -> None:
        r"""The deterministic part of the second-order step: reaction over dt/2 (exact), diffusion
        over dt (SDIRK2, or MPRK22 for a nutrient SDIRK2 could make negative; c first, so that
        NBNL's ρ_B stages can take c at their times as their weight), reaction over dt/2 (module
        docstring, "Second order"). With ``defer`` the last reaction half step is left owed
        (``_tail``): the next step's first takes it along, or `_settle` applies it when the
        fields are read."""
        if self.gamma > 0:  # with the previous step's deferred half step, if any
            tau, self._tail = 0.5 * dt + self._tail, 0.0
            kernels.logistic_transfer(self._rb, self._cc, tau * self.gamma)
        c_old = c_new = self._cc
        if "c" in self.equations:
            if self.noise_sigma is not None:  # noise leaves grid-scale spikes in c: see _mprk22
                self.positivity_fallbacks += 1
                c_new = self._mprk22("c", self._cc, dt)
            else:
                c_new = self._sdirk2("c", self._cc, dt, fallback=True)
        if "rho_b" in self.equations:
            weight = None
            if self._nonlinear:  # c at t + dt/2, to O(dt²)
                (weight,) = self._stage_buffers("c_mid", c_new, 1)
                kernels.extrapolate(c_old, c_new, 0.5, weight)
            self._midpoint("rho_b", self._rb, dt, weight)
        self._cc = c_new
        if self.gamma > 0:
            if defer:
                self._tail = 0.5 * dt
            else:
                kernels.logistic_transfer(self._rb, self._cc, 0.5 * dt * self.gamma)

    def _settle(self) -> None:
        """Apply the reaction time still owed to the fields (a deferred last half step of
        `_strang`), so that they are the state at ``t``: every read of the fields does."""
        if self._tail:
            kernels.logistic_transfer(self._rb, self._cc, self._tail * self.gamma)
            self._tail = 0.0

    def _sdirk2(self, name: str, f: np.ndarray, dt: float, fallback=False) -> np.ndarray:
        r"""Diffuse ``f`` over ``dt`` by the two-stage L-stable SDIRK2 (γ = 1 − 1/√2):
        :math:`(1 - \gamma\Delta t L)U_1 = f`, :math:`(1 - \gamma\Delta t L)U_2 = f + r(U_1 - f)`,
        :math:`r = (1 - \gamma)/\gamma = 1 + \sqrt2`; returns U_2 and makes it the field.

        After each stage the total is restored to Σf (the clip and rescale of the first-order
        step, recorded in `fixup`). The second stage's right-hand side may be negative (then
        U_2 may be): with ``fallback`` the step is then taken by `_mprk22` instead and counted
        (``positivity_fallbacks``).
        """
        h = _SDIRK_GAMMA * dt
        u1, rhs = self._stage_buffers(name, f)
        target = self.block.total(f)
        u1 = self._stage_solve(name, f, h, u1)
        self._restore(name, u1, target)
        negative = kernels.extrapolate(f, u1, _SDIRK_R, rhs)  # rhs = f + r (u1 - f)
        if fallback and self.block.any_negative(negative):
            self.positivity_fallbacks += 1
            return self._mprk22(name, f, dt)
        spare = self._spare_for(name, f)
        u2 = self._stage_solve(name, rhs, h, spare)
        self._restore(name, u2, target)
        self._spare[name] = f  # the old field's array is the next step's output
        self._set_field(name, u2)
        return u2

    def _spare_for(self, name: str, f: np.ndarray) -> np.ndarray:
        """The array the step of field ``name`` writes its result into: the one the previous
        step left free, or a new one the shape of ``f``."""
        spare = self._spare.get(name)
        return spare if spare is not None and spare.shape == f.shape else np.empty_like(f)

    def _set_field(self, name: str, value: np.ndarray) -> None:
        """Make ``value`` the model's field ``name`` (``"c"`` or ``"rho_B"``)."""
        if name == "c":
            self._cc = value
        else:
            self._rb = value

    def _midpoint(self, name: str, f: np.ndarray, dt: float, weight=None) -> np.ndarray:
        r"""Diffuse ``f`` over ``dt`` by the implicit midpoint rule, one backward-Euler solve of
        half the step and an extrapolation: :math:`(1 - \tfrac{\Delta t}2 L)U = f`,
        :math:`f \leftarrow 2U - f` (for a linear L the trapezoidal rule, Crank–Nicolson;
        ``weight``: NBNL's c at t + dt/2, set as the weight of the diffusion). Second order,
        A-stable; ≥ 0 where :math:`\tfrac{\Delta t}2 \max_P\sum_{faces}\Gamma_f/h_f^2 \le 1`
        (then U ≥ f/2). Where 2U − f has a negative entry the step is taken by `_mprk22`
        instead (same weight), counted as ``bacteria_fallbacks``. Returns the new field (also
        set)."""
        (u,) = self._stage_buffers(name, f, 1)
        target = self.block.total(f)
        if weight is not None:
            self._cc = weight
        u = self._stage_solve(name, f, 0.5 * dt, u)
        self._restore(name, u, target)
        spare = self._spare_for(name, f)
        negative = kernels.extrapolate(f, u, 2.0, spare)  # 2U - f
        if self.block.any_negative(negative):
            self.bacteria_fallbacks += 1
            return self._mprk22(name, f, dt, weight)
        self._restore(name, spare, target)
        self._spare[name] = f  # the old field's array is the next step's output
        self._set_field(name, spare)
        return spare

    def _mprk22(self, name: str, f: np.ndarray, dt: float, weight=None) -> np.ndarray:
        r"""Diffuse f over ``dt`` by MPRK22 (modified Patankar–Runge–Kutta, α = 1): non-negative
        and conservative for any dt, second order. Returns the new field (also set).

        Stage 1, backward Euler over dt: :math:`(1 - \Delta t L)f^{(1)} = f`. Stage 2, Heun's
        step with every flux weighted by the Patankar factor :math:`f^{n+1}_j / f^{(1)}_j` of
        the cell it leaves: :math:`f^{n+1} = f + \tfrac{\Delta t}2 L(w \odot f^{n+1})`,
        :math:`w = 1 + f/f^{(1)}`, i.e. :math:`(w^{-1} - \tfrac{\Delta t}2 L)\,y = f`,
        :math:`f^{n+1} = y/w`: a symmetric M-matrix, so f ≥ 0, and Σf is kept (L conserves).
        Since :math:`f_P \le (1 + \Delta t\sigma_P)f^{(1)}_P` (σ_P = Σ_faces Γ_f/h_f²),
        :math:`w \le w_{max} = 2 + \Delta t \max\sigma`; the system is solved in the form of
        every other solve, :math:`(1 + \tau k)y - \tau L y = w_{max} f` with
        :math:`\tau = w_{max}\Delta t/2`, :math:`k = (w_{max}/w - 1)/\tau \ge 0`. ``weight``
        (NBNL's ρ_B): c at t + dt/2, the diffusion's weight in both stages (the coefficient
        frozen at the midpoint keeps the second order), Γ ≤ D_B max c.
        """
        block = self.block
        D = self._diffusivity[name]
        if weight is not None:
            self._cc = weight
            D *= max(block.maximum(weight), 0.0)
        w_max = 2.0 + dt * 2.0 * D * (1.0 / self.grid.dx**2 + 1.0 / self.grid.dy**2)
        tau = 0.5 * w_max * dt
        f1, b = self._stage_buffers(name, f)
        target = block.total(f)
        self._sink[name] = 0.0
        f1 = self._stage_solve(name, f, dt, f1)
        self._restore(name, f1, target)
        k = self._sink_array.get(name)
        if k is None or k.shape != f.shape:
            k = self._sink_array[name] = np.empty_like(f)
        kernels.patankar_system(f, f1, w_max, tau, k, b)  # k, and b = w_max f
        self._sink[name] = k
        spare = self._spare_for(name, f)
        y = self._stage_solve(name, b, tau, spare)
        kernels.patankar_unscale(y, k, w_max, tau)  # f = y / w = y (1 + τ k)/w_max
        self._restore(name, y, target)
        self._sink[name] = 0.0
        self._spare[name] = f
        self._set_field(name, y)
        return y

    def _stage_buffers(self, name: str, f: np.ndarray, count: int = 2) -> tuple[np.ndarray, ...]:
        """``count`` work arrays shaped like f, kept between steps (per ``name``)."""
        bufs = self._stage.get(name)
        if bufs is None or len(bufs) < count or bufs[0].shape != f.shape:
            bufs = self._stage[name] = tuple(np.empty_like(f) for _ in range(count))
        return bufs[:count]

    def _stage_solve(self, name: str, b: np.ndarray, dt: float, out: np.ndarray) -> np.ndarray:
        """One backward-Euler solve of ``name``'s equation from ``b`` (into ``out`` on the
        spectral layer; FiPy returns a new array)."""
        eq = self.equations[name]
        if self.backend != "spectral":
            return eq.solve(b, dt)
        return eq.solve(b, dt, out=out)

    def _restore(self, name: str, f: np.ndarray, target: float) -> None:
        """Clip f's negatives, rescale its total to ``target`` and record it (`_fix_up`: a clip
        or rescale beyond what the last solve's residual allows ends the run)."""
        raw, total = self.block.raw_and_clip_sum(f)
        if total > 0.0 and target > 0.0:
            self._fix_up(name, raw, target / total, target)
            kernels.scale(f, target / total)

    def _fix_up(self, name: str, raw: float, k: float, target: float) -> None:
        """Record the fix-up of one solve's result (its raw total, the rescale k after the clip,
        the target); raises `pdebact.errors.SolverError` when |k − 1| is more than the solve's
        residual allows (`pdebact.solvers.reports.FixUpLog`)."""
        self.fixup.record(name, raw, k, target, self.equations[name].report)

    def _solve(self, name: str, f_old: np.ndarray, dt: float) -> np.ndarray:
        """One solve; the spectral layer writes into a spare array (two per field, swapped)."""
        eq = self.equations[name]
        if self.backend != "spectral":
            return eq.solve(f_old, dt)
        spare = self._spare.get(name)
        if spare is None or spare.shape != f_old.shape:
            spare = np.empty_like(f_old)
        new = eq.solve(f_old, dt, out=spare)
        self._spare[name] = f_old  # the old field's array is the next step's output
        return new

    def advance(self, t_target: float, dt: float | None = None, on_step=None) -> None:
        """Step to ``t_target`` exactly, in equal steps no longer than ``dt`` (scene dt)."""
        stepping.advance(self, t_target, self.scene.dt if dt is None else dt, on_step)


class FieldState(ContinuumOutputs):
    """A continuum state gathered on one process: what the samplers and writers read.

    Has the attributes of a `ContinuumModel` that they use: ``scene``, ``grid``, ``t``,
    ``steps``, ``rho_b``, ``c`` (whole-grid arrays in FiPy order); no window (a partitioned
    run has none).
    """

    def __init__(self, scene, grid, t, steps, rho_b, c) -> None:
        self.scene, self.grid, self.t, self.steps = scene, grid, t, steps
        self.rho_b, self.c = rho_b, c


def build_continuum(scene: Scene, effects: list, ranks: Ranks | None = None) -> ContinuumModel:
    """Assemble a continuum model from the scene's effect objects (on ``ranks``, split over them
    when partitioned; default: the ranks of the scene's backend)."""
    spec = ContinuumSpec()
    for effect in effects:
        effect.contribute(spec)
    return ContinuumModel(scene, spec, ranks)
