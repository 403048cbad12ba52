"""The run loop: build the model, step it to each output time, sample, write, checkpoint.

`run` is the Python entry point behind ``pdebact run``, `resume` the one behind
``pdebact resume``. *When* output happens is set by `output_times` (and the checkpoint
interval); *what* is measured by the model's sampler (``model.make_sampler()``); *where* it
goes by the CSV log and a list of writers, each with its trigger (`pdebact.io.writers.Every`): the
model's own (``model.output_writers``: VTK series) and the snapshot pictures. Writers never
change the state of the model. The loop never asks what kind of model it runs: a model provides
``step``, ``output_state``, ``make_sampler``, ``output_writers``, ``write_final``,
``save_picture``, ``checked_fields``/``invariant``/``check_state`` (the guard's), ``backend``,
``solver_description``, ``solver_stats``, ``run_info``, ``checkpoint_arrays``/``restore`` and
``partitioned`` (`docs/architecture.md`).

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
import threading
import time
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DivergenceError, SceneError, SolverError
from ..io.pictures import save_run_plot
from ..io.writers import (
    CsvWriter,
    MemoryLog,
    PictureWriter,
    StateWriter,
    atomic_path,
    atomic_write_text,
    progress_bar,
    read_csv,
)  # fmt: skip
from ..models.builder import build
from ..models.guard import Guard
from ..models.stepping import steps_in
from ..parallel.ranks import Ranks, ranks_for
from ..scene.schema import Scene, load_scene, scene_from_dict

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


def ranks_of(scene: Scene) -> Ranks:
    """The processes of a run of ``scene`` (`pdebact.parallel.ranks.ranks_for`).

    For ``solver.backend = "petsc"`` this also makes sure, before any folder is made, that
    FiPy's PETSc suite can be had (`pdebact.solvers.suite.request`).
    """
    if scene.solver.backend == "petsc":  # continuum scenes only (`pdebact.scene` checks)
        from ..solvers import suite

        suite.request("petsc")
    return ranks_for(scene.solver.backend)


class _Run:
    """The state of one run loop: model, sampler, writers, position in the output plan."""

    def __init__(
        self, scene: Scene, out_dir: Path | None, progress: bool | None, ranks: Ranks | None = None
    ) -> None:
        self.scene = scene
        self.out_dir = out_dir
        self.ranks = ranks if ranks is not None else ranks_of(scene)
        self.root = self.ranks.root
        self.progress = progress if self.root else False
        self.times = output_times(scene.t_end, scene.output.every)
        self.timings = {"build": 0.0, "step": 0.0, "sample": 0.0, "write": 0.0}
        t0 = time.perf_counter()
        self.model = build(scene, self.ranks)
        self.timings["build"] = time.perf_counter() - t0
        self.sampler = self.model.make_sampler()
        self.log = MemoryLog(self.sampler.columns)
        self.csv: CsvWriter | None = None
        self.writers: list[StateWriter] = []  # what rank 0 writes at the output times
        self.guard = Guard()
        self.k = 1  # index of the output time being stepped to
        self.i = 0  # steps done inside the current interval
        self.last_checkpoint_t = 0.0

    # -------------------------------------------------------------- output

    def view(self):
        """What the writers read (``model.output_state()``): the model, or its gathered
        fields on rank 0 and None elsewhere (collective when partitioned)."""
        return self.model.output_state()

    def open_writers(self, resume: bool = False) -> None:
        """The writers of this run, in the order they write at each output time: the model's
        own (VTK series, ``output.vtk``), then the snapshot PNGs (``output.png_every``). On
        resume they continue from the model's time."""
        if self.out_dir is None or not self.root:
            return
        self.writers = list(self.model.output_writers(self.out_dir, resume=resume))
        out = self.scene.output
        if out.png:
            pictures = PictureWriter(self.out_dir, self.scene.name, out.png_every)
            if resume:
                pictures.trigger.seen(self.model.t)
            self.writers.append(pictures)

    def sample(self) -> None:
        t1 = time.perf_counter()
        m = self.view()

        def check_and_measure():
            self.guard(m)  # before anything of this state is written
            return self.sampler(m)

        row = self.ranks.on_root(check_and_measure)
        t2 = time.perf_counter()
        self.log.write(row)
        if self.root:
            if self.csv is not None:
                self.csv.write(row)
            for w in self.writers:
                w.offer(m)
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
        bar = progress_bar(self.scene.t_end, self.progress, self.scene.name, "t", model.t)
        every_ckpt = self.scene.output.checkpoint_every
        partitioned = model.partitioned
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
                                self.guard.fields(model)
                            err = exc.at(model.t)
                            err.collective = partitioned
                            raise err from None
                        except (ValueError, FloatingPointError, ZeroDivisionError):
                            if not partitioned:  # the guard is collective when partitioned
                                self.guard(model)  # names what broke
                            raise
                        self.i += 1
                        bar.update(h)
                        # a signal reaches the ranks at different steps
                        flag["stop"] = self.ranks.agree(flag["stop"])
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
                    # a signal may have come while rank 0 was writing
                    flag["stop"] = self.ranks.agree(flag["stop"])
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

    @contextlib.contextmanager
    def driving(self):
        """Around a run's loop (`run`, `resume`): a divergence says which checkpoint the folder
        keeps (``exc.checkpoint_t``), and the writers are closed however the loop ends."""
        try:
            yield self
        except DivergenceError as exc:
            exc.checkpoint_t = self.kept_checkpoint_t()
            raise
        finally:
            self.close()

    def close(self) -> None:
        """Close the CSV writer and the state writers (idempotent)."""
        if self.csv is not None:
            self.csv.close()
        for w in self.writers:
            w.close()

    def finish(self, t_start: float) -> RunResult:
        observables = self.log.arrays()
        scene, model, out_dir = self.scene, self.model, self.out_dir
        if out_dir is not None:
            t1 = time.perf_counter()
            view = self.view()
            if self.root:
                view.write_final(out_dir)
                if scene.output.png:
                    view.save_picture(out_dir / "final.png", title=scene.name)
                    save_run_plot(out_dir / "observables.png", scene, observables)
            self.timings["write"] += time.perf_counter() - t1
        wall = time.perf_counter() - t_start
        if out_dir is not None and self.root:
            meta = {
                "scene": scene.name,
                "seed": scene.seed,
                "dt": scene.dt,
                "steps": model.steps,
                "grid_cells": model.grid.n_cells,
                "mpi_ranks": self.ranks.size,
                "solver": {
                    "backend": model.backend,
                    "linear_solver": model.solver_description(),
                    "tolerance": scene.solver.tolerance,
                    "stats": model.solver_stats(),
                },
                "wall_time_s": wall,
                "timings_s": self.timings,
                "seconds_per_step": self.timings["step"] / max(model.steps, 1),
                "versions": _versions(),
            }
            meta.update(model.run_info())
            atomic_write_text(out_dir / "run.json", json.dumps(meta, indent=2) + "\n")
        return RunResult(scene, observables, model, out_dir, wall, self.timings, self.ranks.rank)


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
    ranks = ranks_of(scene)

    def prepare():
        path = prepare_out(out, overwrite)
        atomic_write_text(path / "scene.toml", scene.to_toml())
        return path

    out_dir = ranks.on_root(prepare) if out is not None else None
    r = _Run(scene, out_dir, progress, ranks)
    with r.driving():
        if out_dir is not None and r.root:
            r.csv = CsvWriter(out_dir / "observables.csv", r.sampler.columns)
        r.open_writers()
        r.sample()
        r.loop()
    return r.finish(t_start)


def _remove_temporaries(out_dir: Path) -> None:
    """Delete what a killed run left of its atomic writes (`pdebact.io.writers.atomic_path`:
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
    r = _Run(scene, out_dir, progress, ranks_of(scene))
    try:
        r.model.restore(arrays)
    except (KeyError, ValueError) as exc:
        raise SceneError(str(out_dir / CHECKPOINT), f"does not fit the scene: {exc}") from None
    r.sampler.set_state(arrays["sampler"])
    if "guard" in arrays:  # checkpoints before the guard's state was kept: from here
        r.guard.set_state(arrays["guard"])
    r.k, r.i, r.last_checkpoint_t = k, i, r.model.t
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
    r.ranks.barrier()  # every rank has read the file before rank 0 rewrites it
    with r.driving():
        if r.root:
            lines = csv_path.read_text(encoding="utf-8").splitlines(keepends=True)
            atomic_write_text(csv_path, "".join(lines[: rows + 1]))  # header + the rows kept
            r.csv = CsvWriter(csv_path, r.sampler.columns, append=True)
        r.open_writers(resume=True)
        r.loop()
    return r.finish(t_start)
