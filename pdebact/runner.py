"""The run loop: build the model, step it to each output time, sample, write.

`run` is the Python entry point behind ``pdebact run``. When the output is sampled is set by
`output_times`; what is measured by the sampler (`pdebact.observables`); where it goes by the
writers (`pdebact.writers`, `pdebact.pictures`). Writers never change the state.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .builder import build
from .errors import SceneError
from .observables import ContinuumSampler, bacteria_fraction
from .pictures import save_fraction_png, save_observables_plot
from .scene import Scene, load_scene
from .writers import CsvWriter, MemoryLog, atomic_path, atomic_write_text

RUN_MARKERS = ("scene.toml", "observables.csv")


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
        Seconds spent stepping, sampling and writing.
    """

    scene: Scene
    observables: dict[str, np.ndarray]
    model: Any
    out: Path | None
    wall_time: float
    timings: dict[str, float] = field(default_factory=dict)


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


def _progress(total: float, enabled: bool | None, desc: str):
    from tqdm.auto import tqdm

    disable = (not sys.stderr.isatty()) if enabled is None else (not enabled)
    return tqdm(
        total=total,
        disable=disable,
        desc=desc,
        unit="t",
        bar_format="{desc}: {percentage:3.0f}%|{bar}| t={n:.4g}/{total:.4g} "
        "[{elapsed}<{remaining}]",
    )


def _save_checkpoint(path: Path, model, sampler: ContinuumSampler) -> None:
    rng_state = json.dumps(model.rng.bit_generator.state) if model.rng is not None else ""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                rho_b=model.rho_b,
                c=model.c,
                t=np.float64(model.t),
                steps=np.int64(model.steps),
                rng_state=np.str_(rng_state),
                sampler=np.asarray(sampler.state(), dtype=float),
            )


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
    """
    t_start = time.perf_counter()
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    out_dir = prepare_out(out, overwrite) if out is not None else None
    times = output_times(scene.t_end, scene.output.every)
    timings = {"build": 0.0, "step": 0.0, "sample": 0.0, "write": 0.0}

    if out_dir is not None:
        atomic_write_text(out_dir / "scene.toml", scene.to_toml())
    t0 = time.perf_counter()
    model = build(scene)
    timings["build"] = time.perf_counter() - t0

    sampler = ContinuumSampler()
    log = MemoryLog(sampler.columns)
    writers: list = [log]
    if out_dir is not None:
        writers.append(CsvWriter(out_dir / "observables.csv", sampler.columns))

    def sample() -> None:
        t1 = time.perf_counter()
        row = sampler(model)
        t2 = time.perf_counter()
        for w in writers:
            w.write(row)
        timings["sample"] += t2 - t1
        timings["write"] += time.perf_counter() - t2

    bar = _progress(scene.t_end, progress, scene.name)
    try:
        sample()
        for t_out in times[1:]:
            t1 = time.perf_counter()
            model.advance(t_out, on_step=bar.update)
            timings["step"] += time.perf_counter() - t1
            bar.n = model.t
            bar.refresh()
            sample()
    finally:
        bar.close()
        for w in writers[1:]:
            w.close()

    observables = log.arrays()
    if out_dir is not None:
        t1 = time.perf_counter()
        _save_checkpoint(out_dir / "checkpoint.npz", model, sampler)
        if scene.output.png:
            g = model.grid
            u = bacteria_fraction(model.rho_b, model.c).reshape(g.ny, g.nx)
            save_fraction_png(out_dir / "final.png", u, g.Lx, g.Ly, model.t, title=scene.name)
            save_observables_plot(out_dir / "observables.png", observables, title=scene.name)
        timings["write"] += time.perf_counter() - t1
    wall = time.perf_counter() - t_start
    if out_dir is not None:
        meta = {
            "scene": scene.name,
            "seed": scene.seed,
            "dt": scene.dt,
            "steps": model.steps,
            "cells": model.grid.n_cells,
            "solver": {
                "backend": "fipy",
                "linear_solver": {
                    "lu": "scipy SuperLU (FiPy LinearLUSolver)",
                    "cg": "scipy conjugate gradients (FiPy LinearCGSolver), criterion 'initial'",
                }[model.linear_method],
                "tolerance": scene.solver.tolerance,
                "stats": model.solver_stats(),
            },
            "wall_time_s": wall,
            "timings_s": timings,
            "seconds_per_step": timings["step"] / max(model.steps, 1),
            "versions": _versions(),
        }
        atomic_write_text(out_dir / "run.json", json.dumps(meta, indent=2) + "\n")
    return RunResult(scene, observables, model, out_dir, wall, timings)
