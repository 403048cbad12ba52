r"""The agent-based colony: rod-shaped cells (package `particles`) on a nutrient grid.

Cells grow :math:`dl/dt = \phi (A/\bar A) f(c)`, :math:`f(c) = c/(1+c)`, divide at rate
:math:`k_{div}` once at :math:`l_{max}`, push each other with Hertz contacts (overdamped), and
consume the nutrient, which diffuses on a doubly periodic grid over the box (the finite-volume
discretisation FiPy defines, solved by the spectral layer or, with ``solver.backend = "fipy"``,
by FiPy):

.. math:: \partial_t c = D\nabla^2 c - k_c \sum_i A_i f(c(\bm r_i))\,\delta(\bm r - \bm r_i).

One coupling step of length :math:`\Delta t` (scene ``dt``), in this order; each part exists only
if its effect is in the scene:

1. **read c** at every cell centre by bilinear interpolation of the grid field
   (`particles.interpolate`);
2. **growth** (``growth``): the exact integral of the growth law over :math:`\Delta t` at that c,
   clamped at :math:`l_{max}`; then **division** of every ready cell with probability
   :math:`1 - e^{-k_{div}\Delta t}` (`particles.grow`, `particles.divide`);
3. **mechanics** (``mechanics``): the overdamped Hertz dynamics over :math:`\Delta t` in
   error-controlled stabilised explicit steps (`particles.relax`, first step the last call's
   proposal; every call starts with no cell capped: carrying the chatter caps from one call to
   the next saves a third of the force evaluations but stops the error from falling with the
   ``tolerance``, README Performance); the nutrient is not sub-cycled: it is solved once per
   coupling step, while the mechanics takes as many steps as its ``tolerance`` requires;
4. **nutrient** (``consumption`` and/or ``nutrient_diffusion``): each cell's uptake is linearised,
   :math:`k_c A_i f(c) \approx k_c A_i c/(1 + c_i)` with :math:`c_i` read at its new position, and
   deposited onto the grid with the same bilinear weights (`particles.deposit`), giving a sink rate
   :math:`a(\bm x)` per unit area; then one implicit step (spectral layer, or FiPy with
   ``solver.backend = "fipy"``)
   :math:`(c - c^{old})/\Delta t = D\nabla^2 c - a c` (c ≥ 0 for any step). The total is restored
   after the solve, so the nutrient lost equals :math:`\Delta t\sum V a c` to round-off and never
   increases; a solve that did not converge, or a restore larger than its residual allows, ends
   the run (`pdebact.solvers.reports.FixUpLog`).

Random numbers (inoculum, division decisions and kicks) come from streams of the scene seed.

A point inoculum (``initial.inoculum = "point"``) grows a colony about ``(x0, y0)`` in the
periodic box; the scene is refused when the colony could reach its periodic images before
``t_end`` (`pdebact.scene.schema.point_colony_reach`), and the run stops (`check_state`) when a
cell centre comes within ``seam_margin`` of the box edges half a box from the centre. Its
``observables.csv`` adds the radial columns of `pdebact.models.radial`.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

import particles
from particles import raster

from ..errors import DivergenceError
from ..io.writers import Every, StateWriter, atomic_write_text
from ..scene.effects import AgentGrowth
from ..scene.schema import Scene, seam_margin
from ..solvers import fvm
from ..solvers.backends import choose_solver, describe_solver
from ..solvers.equations import make_equation
from ..solvers.reports import FixUpLog
from . import stepping
from .agent_observables import AgentSampler

#: stream indices of `Scene.rng_streams` (fixed, so a seed means the same run)
STREAM_DIVISION, STREAM_INOCULUM = 1, 2


class AgentSpec:
    """Which agent effects a scene has, and their parameters (``None`` when absent)."""

    def __init__(self) -> None:
        self.mechanics: dict | None = None
        self.growth: dict | None = None
        self.consumption: dict | None = None
        self.nutrient_diffusion: dict | None = None


def cell_params(scene: Scene, spec: AgentSpec) -> particles.CellParams:
    """`particles.CellParams` from the scene (defaults where an effect is absent)."""
    g = spec.growth or {}
    m = spec.mechanics or {}
    d0 = scene.initial.d0
    return particles.CellParams(
        d0=d0,
        l_max=g.get("l_max", max(L_MAX_DEFAULT, 2.0 * scene.initial.length + d0 + 1e-9)),
        phi=g.get("phi", 0.0),
        k_div=g.get("k_div", 0.0),
        kick=g.get("kick", 0.0),
        **{k: m[k] for k in MECHANICS_KEYS if k in m},
    )


#: the cells' division length without the growth effect: the growth effect's default, or
#: longer if the scene's cells are (they then never grow)
L_MAX_DEFAULT = AgentGrowth.params["l_max"].default

#: the ``effects.mechanics`` keys that are `particles.CellParams` fields of the same name (the
#: scene schema fills in their defaults; without the effect CellParams' own defaults hold)
MECHANICS_KEYS = ("E", "zeta", "tolerance", "max_move", "line_contact")


def inoculum(scene: Scene, rng: np.random.Generator) -> particles.CellState:
    """The initial cells: the paper's line inoculum, a point inoculum, or the scene's explicit
    list.

    A point inoculum places ``n_cells`` cells of length ``initial.length`` uniformly in the disk
    of radius ``initial.spread`` (µm) about ``(x0, y0)`` (one cell with the default spread 0:
    at the centre), with orientations uniform in [0, π); positions first, then orientations,
    from ``rng``.
    """
    ini = scene.initial
    if ini.inoculum == "cells":
        rows = np.array(ini.cells, dtype=float).reshape(-1, 4)
        return particles.CellState.from_arrays(rows[:, 0], rows[:, 1], rows[:, 2], rows[:, 3])
    n = ini.n_cells
    Lx, Ly = scene.domain.Lx, scene.domain.Ly
    if ini.inoculum == "point":
        rad = ini.spread * np.sqrt(rng.random(n))  # uniform in the disk: P(ρ < s) = (s/R)²
        phi = rng.uniform(0.0, 2.0 * np.pi, n)
        theta = rng.uniform(0.0, np.pi, n)
        x, y = particles.Box(Lx, Ly).wrap(ini.x0 + rad * np.cos(phi), ini.y0 + rad * np.sin(phi))
        return particles.CellState.from_arrays(x, y, theta, np.full(n, ini.length))
    x = rng.uniform(0.0, Lx, n)
    y = ini.y0 + rng.uniform(-0.5 * ini.strip, 0.5 * ini.strip, n)
    theta = rng.uniform(0.0, np.pi, n)
    y = np.mod(y, Ly)
    return particles.CellState.from_arrays(x, y, theta, np.full(n, ini.length))


class AgentModel:
    """An agent-based colony built from a scene (use `pdebact.build`).

    Attributes
    ----------
    cells : particles.CellState
        The cells (µm, rad).
    c : ndarray
        Nutrient on the grid, flat in FiPy order (a copy).
    params : particles.CellParams
    grid : fvm.Grid
        The periodic nutrient grid over the box.
    t, steps : float, int
        Time (h) and coupling steps taken.

    The per-step order is in the module docstring.
    """

    def __init__(self, scene: Scene, spec: AgentSpec) -> None:
        self.scene = scene
        self.spec = spec
        d = scene.domain
        self.box = particles.Box(d.Lx, d.Ly)
        self.grid = fvm.rectangle(d.Lx, d.Ly, d.nx, d.ny, periodic_x=True, periodic_y=True)
        self.params = cell_params(scene, spec)
        streams = scene.rng_streams(3)
        self._rng = np.random.default_rng(streams[STREAM_DIVISION])
        self.cells = inoculum(scene, np.random.default_rng(streams[STREAM_INOCULUM]))
        # the nutrient and the cells' uptake rate per unit area: flat numpy arrays (FiPy order)
        self._cc = np.full(self.grid.n_cells, float(scene.initial.C0))
        self._rate = np.zeros(self.grid.n_cells)
        self.t = 0.0
        self.steps = 0
        self.mechanics_substeps = 0  # mechanics steps (accepted and rejected)
        self.mechanics_evals = 0  # force evaluations (the work)
        self.max_overlap = 0.0
        self._mech_dt = 0.0  # the mechanics step proposed by the last call (0: none yet)
        self.backend, self.linear_method = choose_solver(
            scene.solver.backend, scene.solver.method, pulled=False
        )
        self.nutrient = None
        if spec.consumption is not None or spec.nutrient_diffusion is not None:
            self.nutrient = self._nutrient_equation(scene, spec)
        self.consumed = 0.0  # total nutrient taken up so far (amount = concentration × area)
        self.fixup = FixUpLog()  # what the restore after each nutrient solve did

    def _nutrient_equation(self, scene: Scene, spec: AgentSpec):
        """The implicit nutrient step on the model's solver layer, with the cells' uptake rate
        per unit area as its sink (`pdebact.solvers.equations.make_equation`)."""
        D = spec.nutrient_diffusion["D"] if spec.nutrient_diffusion else None
        return make_equation(
            self.backend, self.grid, "c", diffusion=D,
            sink=(lambda: self._rate) if spec.consumption is not None else None,
            tolerance=scene.solver.tolerance, max_iterations=scene.solver.max_iterations,
            method=self.linear_method,
        )  # fmt: skip

    # ------------------------------------------------------------------ state

    @property
    def c(self) -> np.ndarray:
        """Nutrient on the grid, flat in FiPy order (a copy)."""
        return self._cc.copy()

    @property
    def rng(self) -> np.random.Generator:
        return self._rng

    def c_at_cells(self) -> np.ndarray:
        """Nutrient at every cell centre (bilinear, periodic)."""
        g, st = self.grid, self.cells
        if st.n == 0:
            return np.zeros(0)
        return particles.interpolate(self.c, st.x, st.y, g.nx, g.ny, g.Lx, g.Ly)

    def growth_rates(self) -> np.ndarray:
        """dl/dt of every cell (µm/h); 0 for ready cells and without the growth effect."""
        st = self.cells
        if self.spec.growth is None or st.n == 0:
            return np.zeros(st.n)
        rate = particles.growth_rate(st.length, self.c_at_cells(), self.params)
        return np.where(st.ready, 0.0, rate)

    def areas(self) -> np.ndarray:
        """Cell areas A = π r0² + 2 r0 l (µm²)."""
        return self.params.area(self.cells.length)

    def solver_stats(self) -> dict[str, Any]:
        stats = {"mechanics": {"substeps": self.mechanics_substeps, "evals": self.mechanics_evals}}
        if self.nutrient is not None:
            fix = self.fixup.as_dict().get("c", {})
            stats["c"] = {**self.nutrient.stats.as_dict(), "fixup": fix}
        return stats

    def checkpoint_arrays(self) -> dict[str, np.ndarray]:
        """The full state as plain arrays (no pickle)."""
        st = self.cells
        return {
            "x": st.x.copy(),
            "y": st.y.copy(),
            "theta": st.theta.copy(),
            "length": st.length.copy(),
            "ready": st.ready.copy(),
            "id": st.id.copy(),
            "next_id": np.int64(st.next_id),
            "c": self.c,
            "t": np.float64(self.t),
            "steps": np.int64(self.steps),
            "consumed": np.float64(self.consumed),
            "substeps": np.int64(self.mechanics_substeps),
            "mech_evals": np.int64(self.mechanics_evals),
            "mech_dt": np.float64(self._mech_dt),
            "rng_state": np.str_(json.dumps(self._rng.bit_generator.state)),
        }

    def restore(self, arrays: Mapping[str, np.ndarray]) -> None:
        """Set the state from `checkpoint_arrays` output (same scene)."""
        c = np.asarray(arrays["c"], float)
        if c.shape != (self.grid.n_cells,):
            raise ValueError(f"nutrient has shape {c.shape}, the grid has {self.grid.n_cells}")
        self.cells = particles.CellState.from_arrays(
            arrays["x"], arrays["y"], arrays["theta"], arrays["length"],
            ready=arrays["ready"], ids=arrays["id"], next_id=int(arrays["next_id"]),
        )  # fmt: skip
        self._cc = c.copy()
        self.t = float(arrays["t"])
        self.steps = int(arrays["steps"])
        self.consumed = float(arrays["consumed"])
        self.mechanics_substeps = int(arrays["substeps"])
        self._rng.bit_generator.state = json.loads(str(arrays["rng_state"]))
        # a checkpoint written before the error-controlled mechanics has no step proposal (the
        # next call chooses its first step afresh); its resting-cell arrays are not used
        self.mechanics_evals = int(arrays["mech_evals"]) if "mech_evals" in arrays else 0
        self._mech_dt = float(arrays["mech_dt"]) if "mech_dt" in arrays else 0.0
        # chatter caps that a checkpoint may carry (``mech_chatter``, from versions that carried
        # them between calls) are not used: every call starts with no cell capped

    # ------------------------------------------------------------------ stepping

    def step(self, dt: float) -> None:
        """One coupling step of length ``dt`` hours (order in the module docstring)."""
        spec, g = self.spec, self.grid
        if spec.growth is not None and self.cells.n:
            particles.grow(self.cells, self.c_at_cells(), self.params, dt)
            self.cells, _ = particles.divide(self.cells, self.params, self.box, dt, self._rng)
        if spec.mechanics is not None and self.cells.n:
            self.cells, info = particles.relax(
                self.cells, self.params, self.box, dt, dt0=self._mech_dt
            )
            self.mechanics_substeps += info.n_steps
            self.mechanics_evals += info.n_evals
            self.max_overlap = info.final_overlap
            self._mech_dt = info.dt_next
        if self.nutrient is not None:
            c_old = self.c
            old_total = c_old.sum()
            weights = None
            if spec.consumption is not None and self.cells.n:
                st = self.cells
                c_i = particles.interpolate(c_old, st.x, st.y, g.nx, g.ny, g.Lx, g.Ly)
                w = spec.consumption["k_c"] * self.areas() / (1.0 + np.maximum(c_i, 0.0))
                rate = particles.deposit(st.x, st.y, w, g.nx, g.ny, g.Lx, g.Ly)
                self._rate = rate
                weights = dt * rate
            elif spec.consumption is not None:
                self._rate = np.zeros(g.n_cells)
            c_new = self.nutrient.solve(c_old, dt)
            raw = float(c_new.sum() if weights is None else (c_new * (1.0 + weights)).sum())
            k = fvm.restore_total(c_new, old_total, weights)
            self.fixup.record("c", raw, k, old_total, self.nutrient.report)  # may stop the run
            self._cc = c_new
            if weights is not None:
                self.consumed += float((weights * c_new).sum() * g.cell_volume)
        self.t += dt
        self.steps += 1

    def advance(self, t_target: float, dt: float | None = None, on_step=None) -> None:
        """Step to ``t_target`` exactly, in equal steps no longer than ``dt`` (scene dt)."""
        stepping.advance(self, t_target, self.scene.dt if dt is None else dt, on_step)

    # ------------------------------------------------------------------ outputs

    #: agents live in the lab frame (no window), in one process
    frame_y0 = 0.0
    partitioned = False

    def run_info(self) -> dict[str, Any]:
        """Entries this model adds to ``run.json`` (none)."""
        return {}

    def output_state(self) -> AgentModel:
        """What the writers read: the model itself (agents run in one process)."""
        return self

    @property
    def centre(self) -> tuple[float, float] | None:
        """The inoculum centre ``(x0, y0)`` (µm) of a point inoculum, else ``None``."""
        ini = self.scene.initial
        return (float(ini.x0), float(ini.y0)) if ini.inoculum == "point" else None

    def centred(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell centres relative to the inoculum centre, by minimum image (µm; point inoculum):
        each in ``[-Lx/2, Lx/2] × [-Ly/2, Ly/2]``."""
        x0, y0 = self.centre
        st = self.cells
        return self.box.min_image(st.x - x0, st.y - y0)

    def make_sampler(self) -> AgentSampler:
        """The row sampler of ``observables.csv`` (`pdebact.models.agent_observables`): with
        the radial columns for a point inoculum."""
        return AgentSampler(radial=self.centre is not None)

    def checked_fields(self) -> tuple[tuple[str, np.ndarray], ...]:
        """The fields that must stay finite and ≥ 0 (`pdebact.models.guard.Guard`)."""
        return (("c", self.c),)

    def invariant(self) -> tuple[str, str, float]:
        r"""(name, rule, value) of the guarded total: :math:`\sum c`, never increasing."""
        return "total nutrient", "non-increasing", float(self._cc.sum())

    def check_state(self) -> None:
        """The cells' invariants: finite coordinates and lengths, lengths in [0, l_max], unique
        ids, and (line and point inocula) no cell within ``seam_margin`` of the box's periodic
        seam (point: of the box edges half a box from the inoculum centre; line: unless
        ``domain.fill``). The
        nutrient's own checks are the guard's (`checked_fields`)."""
        t, st = self.t, self.cells
        for name in ("x", "y", "theta", "length"):
            a = getattr(st, name)
            if not np.isfinite(a).all():
                n = int((~np.isfinite(a)).sum())
                raise DivergenceError(
                    f"cell {name} is not finite for {n} cells at t = {t:.6g}; "
                    "rerun with a smaller effects.mechanics.tolerance or scene.dt"
                )
        l_max = self.params.l_max
        if st.n and (st.length.min() < 0 or st.length.max() > l_max * (1 + 1e-12)):
            raise DivergenceError(f"a cell length left [0, l_max = {l_max}] at t = {t:.6g}")
        if np.unique(st.id).size != st.n:
            raise DivergenceError(f"cell ids are not unique at t = {t:.6g}")
        Lx, Ly = self.box.Lx, self.box.Ly
        seam = seam_margin(l_max, self.params.d0)
        if not self.scene.domain.fill and self.at_seam():
            raise DivergenceError(
                f"the colony reached the box's periodic seam y = 0 = Ly at t = {t:.6g} (a cell "
                f"centre within l_max + d0 = {seam:g} µm of it): past this its fronts would "
                "measure the box; rerun with a taller box (domain.Ly, domain.ny), a shorter "
                "scene.t_end, or domain.fill = true to let the colony fill the box"
            )
        if self.centre is not None and st.n:
            dx, dy = self.centred()
            if np.abs(dx).max() > 0.5 * Lx - seam or np.abs(dy).max() > 0.5 * Ly - seam:
                raise DivergenceError(
                    f"the colony reached the box's periodic seam, half a box from its centre, at "
                    f"t = {t:.6g} (a cell centre within l_max + d0 = {seam:g} µm of it): past "
                    "this it would meet its periodic images; rerun with a larger box (domain.Lx, "
                    "domain.Ly, domain.nx, domain.ny) or a shorter scene.t_end"
                )

    def at_seam(self) -> bool:
        """Whether a colony grown from a line has a cell centre within ``seam_margin`` of the
        box's periodic seam y = 0 = L_y, where its upper and lower fronts meet: the run stops
        there (`check_state`) unless ``domain.fill``, and the front columns are NaN from then on
        (`pdebact.models.agent_observables.AgentSampler`)."""
        st = self.cells
        if self.scene.initial.inoculum != "line" or not st.n:
            return False
        seam = seam_margin(self.params.l_max, self.params.d0)
        return bool(st.y.min() < seam or st.y.max() > self.box.Ly - seam)

    def vtk_fields(self) -> dict[str, np.ndarray]:
        """The cell fields of ``fields.pvd``: c and the cells' area fraction per grid cell."""
        g, st = self.grid, self.cells
        area = particles.deposit(st.x, st.y, self.areas(), g.nx, g.ny, g.Lx, g.Ly)
        return {"c": self.c, "cell_area_fraction": area}

    def save_picture(self, path, title: str = "") -> None:
        """A PNG of the colony over the nutrient."""
        from ..io.pictures import save_colony_png

        g, st = self.grid, self.cells
        save_colony_png(
            path, st.x, st.y, st.theta, st.length, self.params.d0, self.growth_rates(),
            self.c.reshape(g.ny, g.nx), g.Lx, g.Ly, self.t, title=title,
        )  # fmt: skip

    def write_final(self, out_dir) -> None:
        """``final_cells.csv``: x, y, theta, length of every cell at the end (µm, rad)."""
        st = self.cells
        lines = ["x,y,theta,length"] + [
            f"{a!r},{b!r},{c!r},{d!r}"
            for a, b, c, d in zip(
                st.x.tolist(), st.y.tolist(), st.theta.tolist(), st.length.tolist(), strict=True
            )
        ]
        atomic_write_text(out_dir / "final_cells.csv", "\n".join(lines) + "\n")

    def solver_description(self) -> str:
        """One line for ``run.json``: the nutrient's linear solver."""
        return describe_solver(self.backend, self.linear_method)

    def output_writers(self, out_dir, resume: bool = False) -> list:
        """The writers of this model's own files: the VTK series of the nutrient field
        (``fields.pvd``) and of the cells (``cells.pvd``), when ``output.vtk``."""
        if not self.scene.output.vtk:
            return []
        from ..io.vtk import CellSeries, FieldSeries, FieldWriter

        if resume:
            fields = FieldSeries.resume(out_dir, self.grid.mesh, t_max=self.t)
            cells = CellSeries.resume(out_dir, t_max=self.t)
        else:
            fields, cells = FieldSeries(out_dir, self.grid.mesh), CellSeries(out_dir)
        return [FieldWriter(fields), CellWriter(cells)]

    # ------------------------------------------------------------------ measurements

    def covered_area(self) -> float:
        """Area (µm²) of the union of the cells, rasterised at d0/4."""
        st = self.cells
        d0 = self.params.d0
        return raster.covered_area(
            st.x, st.y, st.theta, st.length, d0, *self._box_lengths(), d0 / 4
        )

    def _box_lengths(self) -> tuple[float, float]:
        return self.box.Lx, self.box.Ly


def build_agents(scene: Scene, effects: list, ranks=None) -> AgentModel:
    """Assemble an agent model from the scene's effect objects (agents run in one process;
    ``ranks`` is not used)."""
    spec = AgentSpec()
    for effect in effects:
        effect.contribute(spec)
    return AgentModel(scene, spec)


class CellWriter(StateWriter):
    """Drives a `pdebact.io.vtk.CellSeries` from the run loop: the cells at every output time,
    with their growth rate, id and readiness to divide."""

    def __init__(self, series) -> None:
        self.series = series
        self.trigger = Every(0.0)

    def _write(self, m: AgentModel) -> None:
        st = m.cells
        self.series.write(
            m.t, st.x, st.y, st.theta, st.length, m.params.d0,
            {"growth_rate": m.growth_rates(), "id": st.id.copy(),
             "ready": st.ready.astype(np.uint8)},
        )  # fmt: skip
