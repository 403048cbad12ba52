"""The run loop: build the model, step it to each output time, sample, write, checkpoint.

`run` is the Python entry point behind ``pdebact run``, `resume` the one behind
``pdebact resume``. *When* output happens is set by `output_times` (and the checkpoint
interval); *what* is measured by the sampler of the scene's kind (`pdebact.observables`);
*where* it goes by the writers (`pdebact.writers`, `pdebact.pictures`). Writers never change the
state of the model.

Order within a run: write ``scene.toml``; build; sample t = 0; then for each output interval
[t_{k-1}, t_k]: ``n = ceil((t_k - t_{k-1})/dt)`` equal steps of ``h = (t_k - t_{k-1})/n``, sample at
t_k, checkpoint when the checkpoint interval has passed. SIGINT or SIGTERM stops the run after the
step in progress, writes a checkpoint of that exact state (mid-interval: the step plan is stored
too) and raises `RunInterrupted`; `resume` continues it bit for bit.

Under MPI (``solver.backend = "petsc"``, ``mpiexec -n P``) every rank runs this loop on its
part of the grid; at each output time the fields are gathered on rank 0, which alone checks,
samples and writes; the guard's verdict, the sampled row and a stop request are shared with
every rank, so all ranks stop, fail or finish together and return the same `RunResult`.
"""

from __future__ import annotations

import contextlib
import json
import os
import platform
import signal
import sys
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .builder import build
from .errors import DivergenceError, SceneError, SolverError
from .guard import Guard
from .observables import ContinuumSampler, bacteria_fraction
from .pictures import save_colony_png, save_fraction_png, save_run_plot
from .scene import Scene, load_scene, scene_from_dict
from .stepping import steps_in
from .writers import CsvWriter, MemoryLog, atomic_path, atomic_write_text, read_csv

RUN_MARKERS = ("scene.toml", "observables.csv")
CHECKPOINT = "checkpoint.npz"


class RunInterrupted(RuntimeError):
    """A run stopped by SIGINT/SIGTERM after writing a checkpoint."""

    def __init__(self, out: Path | None, t: float) -> None:
        self.out, self.t = out, t
        where = f"; continue with: pdebact resume {out}" if out is not None else ""
        super().__init__(f"interrupted at t = {t:.6g}{where}")


@dataclass
class RunResult:
    """What a run returns.

    Attributes
    ----------
    scene : Scene
        The resolved scene.
    observables : dict of str to ndarray
        One array per column of ``observables.csv``.
    model : object
        The model in its final state (fields, time, solver statistics).
    out : Path or None
        The output folder, if one was written.
    wall_time : float
        Seconds.
    timings : dict
        Seconds spent building, stepping, sampling and writing.
    rank : int
        This process's MPI rank (0 unless the run is partitioned).
    """

    scene: Scene
    observables: dict[str, np.ndarray]
    model: Any
    out: Path | None
    wall_time: float
    timings: dict[str, float] = field(default_factory=dict)
    rank: int = 0


def output_times(t_end: float, every: float) -> np.ndarray:
    """0, every, 2·every, … up to t_end, with t_end itself always included."""
    n = int(np.floor(t_end / every + 1e-9))
    times = every * np.arange(n + 1, dtype=float)
    if t_end - times[-1] > 1e-9 * t_end:
        times = np.append(times, t_end)
    else:
        times[-1] = t_end
    return times


def prepare_out(out: str | os.PathLike, overwrite: bool = False) -> Path:
    """Create the output folder; refuse one that already holds a run unless ``overwrite``."""
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise SceneError(str(path), "the output path exists and is not a folder")
    if not overwrite and any((path / m).exists() for m in RUN_MARKERS):
        raise SceneError(str(path), "already holds a run (use --overwrite to replace it)")
    path.mkdir(parents=True, exist_ok=True)
    if overwrite:
        for name in (*RUN_MARKERS, CHECKPOINT, "run.json", "fields.pvd", "cells.pvd"):
            with contextlib.suppress(FileNotFoundError):
                (path / name).unlink()
    return path


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for dist in ("pdebact", "fipy", "numpy", "scipy", "numba"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _progress(total: float, enabled: bool | None, desc: str, initial: float = 0.0):
    from tqdm.auto import tqdm

    disable = (not sys.stderr.isatty()) if enabled is None else (not enabled)
    return tqdm(
        total=total,
        initial=initial,
        disable=disable,
        desc=desc,
        unit="t",
        bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} "
        "[{elapsed}<{remaining}]",
    )


@contextlib.contextmanager
def _stop_on_signals():
    """Turn the first SIGINT/SIGTERM into a stop request; a second one interrupts at once."""
    flag = {"stop": False}
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return

    def handler(signum, frame):
        if flag["stop"]:
            raise KeyboardInterrupt
        flag["stop"] = True

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield flag
    finally:
        for s, h in old.items():
            signal.signal(s, h)


def _sampler_for(scene: Scene):
    if scene.kind == "agents":
        from .agent_observables import AgentSampler

        return AgentSampler()
    return ContinuumSampler(window=bool(scene.domain.window))


def snapshot_png(path: Path, scene: Scene, model) -> None:
    """Picture of the current state: ρ_B/ρ (continuum) or the colony over the nutrient (agents)."""
    g = model.grid
    if scene.kind == "agents":
        st = model.cells
        save_colony_png(
            path, st.x, st.y, st.theta, st.length, model.params.d0, model.growth_rates(),
            model.c.reshape(g.ny, g.nx), g.Lx, g.Ly, model.t, title=scene.name,
        )  # fmt: skip
    else:
        u = bacteria_fraction(model.rho_b, model.c).reshape(g.ny, g.nx)
        win = getattr(model, "window", None)
        save_fraction_png(path, u, g.Lx, g.Ly, model.t, title=scene.name, y0=win.y0 if win else 0.0)


def _final_outputs(out_dir: Path, scene: Scene, model, observables) -> None:
    """What a run writes at its end: pictures, and for agents the final cells."""
    if scene.kind == "agents":
        st = model.cells
        lines = ["x,y,theta,length"] + [
            f"{a!r},{b!r},{c!r},{d!r}"
            for a, b, c, d in zip(
                st.x.tolist(), st.y.tolist(), st.theta.tolist(), st.length.tolist(), strict=True
            )
        ]
        atomic_write_text(out_dir / "final_cells.csv", "\n".join(lines) + "\n")
        if scene.output.png:
            snapshot_png(out_dir / "final.png", scene, model)
            save_run_plot(out_dir / "observables.png", scene, observables)
        return
    if scene.output.png:
        snapshot_png(out_dir / "final.png", scene, model)
        save_run_plot(out_dir / "observables.png", scene, observables)


def vtk_fields(model, kind: str) -> dict[str, np.ndarray]:
    """The cell fields written to ``fields.pvd``: continuum ρ_B, c, ρ, u; agents c, cell area."""
    if kind == "agents":
        import particles

        g, st = model.grid, model.cells
        area = particles.deposit(st.x, st.y, model.areas(), g.nx, g.ny, g.Lx, g.Ly)
        return {"c": model.c, "cell_area_fraction": area}
    rho_b, c = model.rho_b, model.c
    return {"rho_B": rho_b, "c": c, "rho": rho_b + c, "u": bacteria_fraction(rho_b, c)}


def _communicator(scene: Scene):
    """MPI's world for a partitioned run (``solver.backend = "petsc"``), else one rank.

    For ``"petsc"`` this also makes sure, before any folder is made, that FiPy's PETSc suite
    can be had (`pdebact.solver_suite.request`).
    """
    from . import solver_suite
    from .mpi import SerialComm, world

    if scene.kind == "continuum" and scene.solver.backend == "petsc":
        solver_suite.request("petsc")
        return world()
    return SerialComm()


def _on_root(comm, fn):
    """Run ``fn`` on rank 0 only; every rank returns its result or raises its error, so that
    all ranks leave a collective section together. An error raised this way is marked
    ``collective`` (every rank has it; `pdebact.cli` reports it once, without MPI_Abort)."""
    result, error = None, None
    if comm.rank == 0:
        try:
            result = fn()
        except Exception as exc:  # noqa: BLE001 - handed to every rank, re-raised below
            error = exc
    if comm.size > 1:
        if error is not None:
            import pickle

            try:
                pickle.dumps(error)
            except Exception:  # noqa: BLE001 - an error that does not pickle: its message
                error = RuntimeError(f"{type(error).__name__}: {error}")
        result, error = comm.bcast((result, error), root=0)
    if error is not None:
        error.collective = True
        raise error
    return result


def _solver_description(model) -> str:
    if getattr(model, "backend", "fipy") == "spectral":
        return (
            "pdebact.spectral: direct DCT/FFT-along-x + tridiagonal solves (2D FFT when doubly "
            "periodic) for constant coefficients, preconditioned CG (criterion 'initial', "
            "round-off floor) otherwise"
        )
    from .fvm import SUITE

    if SUITE == "petsc":
        ranks = model.block.comm.size if hasattr(model, "block") else 1
        return {
            "lu": f"PETSc LU (FiPy LinearLUSolver), {ranks} MPI rank(s)",
            "cg": f"PETSc conjugate gradients (FiPy LinearCGSolver), criterion 'initial', "
            f"{ranks} MPI rank(s)",
        }[model.linear_method]
    if SUITE != "scipy":  # FIPY_SOLVERS set by the user
        return f"FiPy's {SUITE} suite, {model.linear_method.upper()} solver"
    return {
        "lu": "scipy SuperLU (FiPy LinearLUSolver)",
        "cg": "scipy conjugate gradients (FiPy LinearCGSolver), criterion 'initial'",
    }[model.linear_method]


class _Run:
    """The state of one run loop: model, sampler, writers, position in the output plan."""

    def __init__(
        self, scene: Scene, out_dir: Path | None, progress: bool | None, comm=None
    ) -> None:
        self.scene = scene
        self.out_dir = out_dir
        self.comm = comm if comm is not None else _communicator(scene)
        self.root = self.comm.rank == 0
        self.progress = progress if self.root else False
        self.times = output_times(scene.t_end, scene.output.every)
        self.timings = {"build": 0.0, "step": 0.0, "sample": 0.0, "write": 0.0}
        t0 = time.perf_counter()
        self.model = build(scene)
        self.timings["build"] = time.perf_counter() - t0
        self.sampler = _sampler_for(scene)
        self.log = MemoryLog(self.sampler.columns)
        self.csv: CsvWriter | None = None
        self.vtk: list = []  # VTK series writers (output.vtk)
        self.guard = Guard()
        self.k = 1  # index of the output time being stepped to
        self.i = 0  # steps done inside the current interval
        self.last_checkpoint_t = 0.0
        self.last_snapshot_t = -1.0

    # -------------------------------------------------------------- output

    def view(self):
        """What the writers read (`ContinuumModel.output_state`): the model, or its gathered
        fields on rank 0 and None elsewhere (collective when partitioned)."""
        m = self.model
        return m.output_state() if hasattr(m, "output_state") else m

    def open_vtk(self, resume: bool = False) -> None:
        """Start (or, on resume, reopen up to the model's time) the VTK series of this run."""
        if self.out_dir is None or not self.scene.output.vtk or not self.root:
            return
        from .vtk import CellSeries, FieldSeries

        mesh = self.model.grid.mesh
        if getattr(self.model, "partitioned", False):
            from .fvm import LatticeMesh

            mesh = LatticeMesh(self.model.grid)  # the whole grid's geometry
        if resume:
            self.vtk = [FieldSeries.resume(self.out_dir, mesh, t_max=self.model.t)]
            if self.scene.kind == "agents":
                self.vtk.append(CellSeries.resume(self.out_dir, t_max=self.model.t))
        else:
            self.vtk = [FieldSeries(self.out_dir, mesh)]
            if self.scene.kind == "agents":
                self.vtk.append(CellSeries(self.out_dir))

    def write_vtk(self, m) -> None:
        if not self.vtk:
            return
        win = getattr(m, "window", None)
        self.vtk[0].write(m.t, vtk_fields(m, self.scene.kind), y0=win.y0 if win else 0.0)
        if len(self.vtk) > 1:
            st = m.cells
            self.vtk[1].write(
                m.t, st.x, st.y, st.theta, st.length, m.params.d0,
                {"growth_rate": m.growth_rates(), "id": st.id.copy(),
                 "ready": st.ready.astype(np.uint8)},
            )  # fmt: skip

    def write_snapshot(self, m) -> None:
        """A PNG of the state every ``output.png_every`` (at the output times, from t = 0)."""
        out = self.out_dir
        if out is None or not self.scene.output.png:
            return
        t, every = m.t, self.scene.output.png_every
        k = int(np.floor(t / every + 1e-9))
        if t > 0 and k <= int(np.floor(self.last_snapshot_t / every + 1e-9)):
            return
        (out / "snapshots").mkdir(exist_ok=True)
        snapshot_png(out / "snapshots" / f"{self.scene.name}_{k:05d}.png", self.scene, m)
        self.last_snapshot_t = t

    def sample(self) -> None:
        t1 = time.perf_counter()
        m = self.view()

        def check_and_measure():
            self.guard(m, self.scene.kind)  # before anything of this state is written
            return self.sampler(m)

        row = _on_root(self.comm, check_and_measure)
        t2 = time.perf_counter()
        self.log.write(row)
        if self.root:
            if self.csv is not None:
                self.csv.write(row)
            self.write_vtk(m)
            self.write_snapshot(m)
        self.timings["sample"] += t2 - t1
        self.timings["write"] += time.perf_counter() - t2

    def checkpoint(self) -> None:
        if self.out_dir is None:
            return
        t1 = time.perf_counter()
        arrays = self.model.checkpoint_arrays()  # None on ranks other than 0
        self.last_checkpoint_t = self.model.t  # on every rank: the next decision is shared
        if arrays is None:
            return
        arrays.update(
            run_k=np.int64(self.k),
            run_i=np.int64(self.i),
            run_rows=np.int64(len(self.log.rows)),
            sampler=np.asarray(self.sampler.state(), dtype=float),
            scene_name=np.str_(self.scene.name),
            guard=self.guard.state(),
        )
        if self.csv is not None:
            self.csv.sync()  # the rows the checkpoint counts are on disk before it is
        with atomic_path(self.out_dir / CHECKPOINT) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        self.timings["write"] += time.perf_counter() - t1

    def kept_checkpoint_t(self) -> float | None:
        """The time of the checkpoint the run folder holds, None if there is none."""
        if self.out_dir is None or not (self.out_dir / CHECKPOINT).is_file():
            return None
        return float(self.last_checkpoint_t)

    # -------------------------------------------------------------- loop

    def interrupted(self) -> RunInterrupted:
        exc = RunInterrupted(self.out_dir, self.model.t)
        exc.collective = True  # every rank stops at the same step (the stop flag is shared)
        return exc

    def loop(self) -> None:
        model, times = self.model, self.times
        bar = _progress(self.scene.t_end, self.progress, self.scene.name, initial=model.t)
        every_ckpt = self.scene.output.checkpoint_every
        partitioned = getattr(model, "partitioned", False)
        try:
            with _stop_on_signals() as flag:
                while self.k < len(times):
                    t_prev, t_out = times[self.k - 1], times[self.k]
                    n = steps_in(t_out - t_prev, self.scene.dt)
                    h = (t_out - t_prev) / n
                    t1 = time.perf_counter()
                    while self.i < n:
                        try:
                            model.step(h)
                        except SolverError as exc:  # a failed solve (all ranks alike)
                            if not partitioned:  # a NaN or negative value is named first
                                self.guard.fields(model, self.scene.kind)
                            err = exc.at(model.t)
                            err.collective = partitioned
                            raise err from None
                        except (ValueError, FloatingPointError, ZeroDivisionError):
                            if not partitioned:  # the guard is collective when partitioned
                                self.guard(model, self.scene.kind)  # names what broke
                            raise
                        self.i += 1
                        bar.update(h)
                        if partitioned:  # a signal reaches the ranks at different steps
                            flag["stop"] = bool(self.comm.allreduce(int(flag["stop"])))
                        if flag["stop"] and self.i < n:
                            self.timings["step"] += time.perf_counter() - t1
                            self.checkpoint()
                            raise self.interrupted()
                    self.timings["step"] += time.perf_counter() - t1
                    model.t = float(t_out)
                    bar.n = model.t
                    bar.refresh()
                    self.sample()
                    self.k += 1
                    self.i = 0
                    done = self.k == len(times)
                    if partitioned:  # a signal may have come while rank 0 was writing
                        flag["stop"] = bool(self.comm.allreduce(int(flag["stop"])))
                    if (
                        done
                        or flag["stop"]
                        or model.t - self.last_checkpoint_t >= every_ckpt * (1 - 1e-9)
                    ):
                        self.checkpoint()
                    if flag["stop"] and not done:
                        raise self.interrupted()
        finally:
            bar.close()

    def close(self) -> None:
        """Close the CSV writer (idempotent)."""
        if self.csv is not None:
            self.csv.close()

    def finish(self, t_start: float) -> RunResult:
        observables = self.log.arrays()
        scene, model, out_dir = self.scene, self.model, self.out_dir
        if out_dir is not None:
            t1 = time.perf_counter()
            view = self.view()
            if self.root:
                _final_outputs(out_dir, scene, view, observables)
            self.timings["write"] += time.perf_counter() - t1
        wall = time.perf_counter() - t_start
        if out_dir is not None and self.root:
            meta = {
                "scene": scene.name,
                "seed": scene.seed,
                "dt": scene.dt,
                "steps": model.steps,
                "grid_cells": model.grid.n_cells,
                "mpi_ranks": self.comm.size,
                "solver": {
                    "backend": getattr(model, "backend", "fipy"),
                    "linear_solver": _solver_description(model),
                    "tolerance": scene.solver.tolerance,
                    "stats": model.solver_stats(),
                },
                "wall_time_s": wall,
                "timings_s": self.timings,
                "seconds_per_step": self.timings["step"] / max(model.steps, 1),
                "versions": _versions(),
            }
            win = getattr(model, "window", None)
            if win is not None:
                meta["window"] = win.summary()
            atomic_write_text(out_dir / "run.json", json.dumps(meta, indent=2) + "\n")
        return RunResult(scene, observables, model, out_dir, wall, self.timings, self.comm.rank)


def run(
    scene: Scene | str | os.PathLike,
    out: str | os.PathLike | None = None,
    progress: bool | None = None,
    overwrite: bool = False,
) -> RunResult:
    """Run a scene to ``t_end``.

    Parameters
    ----------
    scene : Scene, or path or built-in name
        The scene to run (names and paths are loaded with `load_scene`).
    out : path, optional
        Output folder. ``None``: nothing is written; observables are returned only.
    progress : bool, optional
        Show a progress bar over simulated time; default: only on a terminal.
    overwrite : bool
        Replace a run already in ``out``.

    Returns
    -------
    RunResult

    Raises
    ------
    RunInterrupted
        On SIGINT/SIGTERM, after writing a checkpoint that `resume` continues.
    """
    t_start = time.perf_counter()
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    comm = _communicator(scene)

    def prepare():
        path = prepare_out(out, overwrite)
        atomic_write_text(path / "scene.toml", scene.to_toml())
        return path

    out_dir = _on_root(comm, prepare) if out is not None else None
    r = _Run(scene, out_dir, progress, comm)
    try:
        if out_dir is not None and r.root:
            r.csv = CsvWriter(out_dir / "observables.csv", r.sampler.columns)
        r.open_vtk()
        r.sample()
        r.loop()
    except DivergenceError as exc:
        exc.checkpoint_t = r.kept_checkpoint_t()
        raise
    finally:
        r.close()
    return r.finish(t_start)


def _remove_temporaries(out_dir: Path) -> None:
    """Delete what a killed run left of its atomic writes (`pdebact.writers.atomic_path`:
    ``.NAME.XXXXXXXX.tmp``, never renamed into place) in the folder and its sub-folders."""
    for folder in (out_dir, *(p for p in out_dir.iterdir() if p.is_dir())):
        for tmp in folder.glob(".*.*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()


def _load_checkpoint(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise SceneError(str(path), "no checkpoint: this folder is not a run") from None
    except Exception as exc:  # zipfile/ValueError/OSError: a damaged file
        raise SceneError(str(path), f"the checkpoint is damaged ({type(exc).__name__})") from None


def resume(out: str | os.PathLike, progress: bool | None = None) -> RunResult:
    """Continue a run from the checkpoint in its output folder, bit for bit.

    Parameters
    ----------
    out : path
        A folder written by `run` (it holds ``scene.toml``, ``observables.csv`` and
        ``checkpoint.npz``).
    """
    t_start = time.perf_counter()
    out_dir = Path(out)
    scene_file = out_dir / "scene.toml"
    if not out_dir.is_dir() or not scene_file.is_file():
        raise SceneError(str(out_dir), "is not a run folder (no scene.toml)")
    _remove_temporaries(out_dir)
    arrays = _load_checkpoint(out_dir / CHECKPOINT)
    try:
        name = str(arrays["scene_name"])
        k, i, rows = int(arrays["run_k"]), int(arrays["run_i"]), int(arrays["run_rows"])
    except KeyError as exc:
        raise SceneError(str(out_dir / CHECKPOINT), f"the checkpoint lacks {exc}") from None
    try:
        data = tomllib.loads(scene_file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(str(scene_file), f"is not valid TOML: {exc}") from None
    scene = scene_from_dict(data, name=name)
    r = _Run(scene, out_dir, progress, _communicator(scene))
    try:
        r.model.restore(arrays)
    except (KeyError, ValueError) as exc:
        raise SceneError(str(out_dir / CHECKPOINT), f"does not fit the scene: {exc}") from None
    r.sampler.set_state(arrays["sampler"])
    if "guard" in arrays:  # checkpoints before the guard's state was kept: from here
        r.guard.set_state(arrays["guard"])
    r.k, r.i, r.last_checkpoint_t = k, i, r.model.t
    r.last_snapshot_t = r.model.t
    # keep the observables written up to the checkpoint, drop any later rows
    csv_path = out_dir / "observables.csv"
    try:
        old = read_csv(csv_path)
    except (OSError, ValueError) as exc:
        raise SceneError(str(csv_path), f"cannot be read: {exc}") from None
    if any(len(old.get(c, ())) < rows for c in r.sampler.columns):
        raise SceneError(str(csv_path), "holds fewer rows than the checkpoint recorded")
    for j in range(rows):
        r.log.write({c: old[c][j] for c in r.sampler.columns})
    r.comm.Barrier()  # every rank has read the file before rank 0 rewrites it
    try:
        if r.root:
            lines = csv_path.read_text(encoding="utf-8").splitlines(keepends=True)
            atomic_write_text(csv_path, "".join(lines[: rows + 1]))  # header + the rows kept
            r.csv = CsvWriter(csv_path, r.sampler.columns, append=True)
        r.open_vtk(resume=True)
        r.loop()
    except DivergenceError as exc:
        exc.checkpoint_t = r.kept_checkpoint_t()
        raise
    finally:
        r.close()
    return r.finish(t_start)
