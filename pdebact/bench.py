"""``pdebact bench``: what a step costs, per model, grid size and solver layer, on this machine.

For NB, sNB and sNBNL with the paper's parameters (D_B = 5e-4, D = 0.1, γ = 1, μ = 0.05, a
front across a square plate with dx = 0.02, dt = 0.05) at n² cells and each solver layer, it times
a few steps after a warm-up step and reports wall seconds per step, µs per cell per step,
cells·steps per second and the peak memory allocated during the steps and the build (tracemalloc,
so it counts numpy and FiPy arrays, not the interpreter). For the agents it reports the mechanics
throughput of `particles.bench` (cells × sub-steps per second) at 1 000 / 10 000 / 30 000 cells.

The FiPy layer is timed with one step only at 1024² and above (it takes seconds per step) and is
left out at 2048² (its matrices need ≈ 10 GB there). Numbers are from one process on a possibly
busy machine: compare ratios measured in one run.
"""

from __future__ import annotations

import csv
import time
import tracemalloc
from pathlib import Path

from .builder import build
from .scene import scene_from_dict

MODELS = {"NB": (False, False), "sNB": (False, True), "sNBNL": (True, True)}


def continuum_scene(model: str, n: int, backend: str):
    """The benchmark scene: a front across an n × n plate with the paper's parameters."""
    nonlinear, noisy = MODELS[model]
    L = 0.02 * n
    effects = {
        "nutrient_diffusion": {"D": 0.1},
        "bacteria_diffusion": {"D_B": 5e-4, "nonlinear": nonlinear},
        "growth": {"gamma": 1.0},
    }
    if noisy:
        effects["noise"] = {"mu": 0.05}
    return scene_from_dict({
        "scene": {"kind": "continuum", "t_end": 10.0, "dt": 0.05, "seed": 1},
        "domain": {"Lx": L, "Ly": L, "nx": n, "ny": n},
        "initial": {"C0": 1.0, "a": 20.0, "b": 0.3 * L},
        "effects": effects,
        "solver": {"backend": backend},
    })  # fmt: skip


def time_continuum(model: str, n: int, backend: str, steps: int) -> dict:
    """Build a model, take one warm-up step, then time ``steps`` steps.

    The peak memory is measured in a second pass (build and one step under tracemalloc),
    because tracemalloc slows numpy's allocations and would distort the timing.
    """
    t0 = time.perf_counter()
    m = build(continuum_scene(model, n, backend))
    m.step(0.05)
    warm = time.perf_counter() - t0
    t0 = time.perf_counter()
    for _ in range(steps):
        m.step(0.05)
    wall = (time.perf_counter() - t0) / steps
    used = m.backend
    del m
    tracemalloc.start()
    m = build(continuum_scene(model, n, backend))
    m.step(0.05)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    del m
    cells = n * n
    return {
        "model": model, "backend": used, "cells": cells, "steps": steps,
        "s_per_step": wall, "us_per_cell_step": 1e6 * wall / cells,
        "cell_steps_per_s": cells / wall, "peak_bytes_per_cell": peak / cells,
        "build_and_first_step_s": warm,
    }  # fmt: skip


def time_agents(n_cells: int) -> dict:
    from particles.bench import bench_relax

    r = bench_relax(n_cells, n_steps=200, repeat=2)
    return {
        "model": "agents (mechanics)", "backend": "particles", "cells": n_cells,
        "steps": 200, "s_per_step": n_cells / r["cell_steps_per_s"],
        "us_per_cell_step": 1e6 / r["cell_steps_per_s"], "cell_steps_per_s": r["cell_steps_per_s"],
        "peak_bytes_per_cell": float("nan"), "build_and_first_step_s": float("nan"),
    }  # fmt: skip


def bench(quick: bool = False, out: str | Path = "bench.csv", echo=print) -> list[dict]:
    """Run the benchmark table; write it to ``out`` (CSV) and return its rows."""
    sizes = [256, 512] if quick else [256, 512, 1024, 2048]
    rows = []
    for n in sizes:
        for model in MODELS:
            for backend in ("spectral", "fipy"):
                if backend == "fipy" and n >= 2048:
                    continue
                steps = 1 if (backend == "fipy" and n >= 1024) else 3
                row = time_continuum(model, n, backend, steps)
                rows.append(row)
                echo(_fmt(row))
    for n_cells in [1000, 10000] if quick else [1000, 10000, 30000]:
        row = time_agents(n_cells)
        rows.append(row)
        echo(_fmt(row))
    path = Path(out)
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    echo(f"wrote {path}")
    return rows


def _fmt(r: dict) -> str:
    mem = r["peak_bytes_per_cell"]
    mem_s = "" if mem != mem else f"  {mem:7.0f} B/cell"
    return (
        f"{r['model']:<19} {r['backend']:<9} {r['cells']:>9} cells  {r['s_per_step']:9.4f} s/step"
        f"  {r['us_per_cell_step']:8.3f} µs/cell/step  {r['cell_steps_per_s']:10.3g} cell-steps/s"
        + mem_s
    )
