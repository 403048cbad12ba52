"""``pdebact bench``: what a step costs, per model, grid size and solver layer, on this machine.

For NB, sNB and sNBNL with the paper's parameters (D_B = 5e-4, D = 0.1, γ = 1, μ = 0.05, a
front across a square plate with dx = 0.02, dt = 0.05) at n² cells and each solver layer, it times
a few steps after a warm-up step and reports wall seconds per step (the median of the timed
steps), µs per cell per step, cells·steps per second and the peak memory allocated during the
steps and the build (tracemalloc, so it counts numpy and FiPy arrays, not the interpreter). For
the agents it reports the mechanics throughput of `particles.bench` (cells × sub-steps per
second) at 1 000 / 10 000 / 30 000 cells.

The two solver layers of one model and size (and, with ``--time-orders 1 2``, both
``solver.time_order`` steps of each) are built side by side and timed in alternation, one step
of each in turn (`time_interleaved`), so that a busy machine slows all alike; each row also
gives ``ratio_to_spectral``, the median FiPy step over the median spectral step of the same
time order, and ``ratio_to_order1``, its median step over that of the same layer at
time_order = 1 (NaN where that was not timed). The FiPy
layer is left out at 2048² (its matrices need ≈ 10 GB there). ``python -m pdebact.runs.bench`` runs
a subset (``--sizes 1024 --models sNB sNBNL --backends spectral fipy --steps 5``).
"""

from __future__ import annotations

import csv
import statistics
import time
import tracemalloc
from pathlib import Path

from ..models.builder import build
from ..scene.schema import scene_from_dict

MODELS = {"NB": (False, False), "sNB": (False, True), "sNBNL": (True, True)}


def continuum_scene(model: str, n: int, backend: str, time_order: int = 1):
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
        "solver": {"backend": backend, "time_order": time_order},
    })  # fmt: skip


def time_continuum(model: str, n: int, backend: str, steps: int) -> dict:
    """Build a model, take one warm-up step, then time ``steps`` steps (one backend alone)."""
    return time_interleaved(model, n, (backend,), steps)[0]


def time_interleaved(model: str, n: int, backends, steps: int, orders=(1,)) -> list[dict]:
    """Build one model per backend and time order, take one warm-up step each, then time
    ``steps`` rounds of one step of each in turn; one row per (order, backend), with the
    median step time.

    The peak memory is measured in a second pass per model (build and one step under
    tracemalloc), because tracemalloc slows numpy's allocations and would distort the timing.
    """
    configs = [(order, backend) for order in orders for backend in backends]
    models, warm = [], []
    for order, backend in configs:
        t0 = time.perf_counter()
        m = build(continuum_scene(model, n, backend, order))
        m.step(0.05)
        warm.append(time.perf_counter() - t0)
        models.append(m)
    times: list[list[float]] = [[] for _ in models]
    for _ in range(steps):
        for k, m in enumerate(models):
            t0 = time.perf_counter()
            m.step(0.05)
            times[k].append(time.perf_counter() - t0)
    used = [m.backend for m in models]
    del models, m
    cells = n * n
    rows = []
    for k, (order, backend) in enumerate(configs):
        tracemalloc.start()
        m = build(continuum_scene(model, n, backend, order))
        m.step(0.05)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        del m
        wall = statistics.median(times[k])
        rows.append({
            "model": model, "backend": used[k], "cells": cells, "steps": steps,
            "s_per_step": wall, "us_per_cell_step": 1e6 * wall / cells,
            "cell_steps_per_s": cells / wall, "peak_bytes_per_cell": peak / cells,
            "build_and_first_step_s": warm[k], "time_order": order,
        })  # fmt: skip
    nan = float("nan")
    for r in rows:
        same = {q["backend"]: q["s_per_step"] for q in rows if q["time_order"] == r["time_order"]}
        first = [q["s_per_step"] for q in rows
                 if q["time_order"] == 1 and q["backend"] == r["backend"]]  # fmt: skip
        r["ratio_to_spectral"] = r["s_per_step"] / same["spectral"] if "spectral" in same else nan
        r["ratio_to_order1"] = r["s_per_step"] / first[0] if first else nan
    return rows


def time_agents(n_cells: int) -> dict:
    from particles.bench import bench_relax

    r = bench_relax(n_cells, n_steps=200, repeat=2)
    return {
        "model": "agents (mechanics)", "backend": "particles", "cells": n_cells,
        "steps": 200, "s_per_step": n_cells / r["cell_steps_per_s"],
        "us_per_cell_step": 1e6 / r["cell_steps_per_s"], "cell_steps_per_s": r["cell_steps_per_s"],
        "peak_bytes_per_cell": float("nan"), "build_and_first_step_s": float("nan"),
        "time_order": 0, "ratio_to_spectral": float("nan"), "ratio_to_order1": float("nan"),
    }  # fmt: skip


def bench(
    quick: bool = False,
    out: str | Path = "bench.csv",
    echo=print,
    *,
    sizes=None,
    models=None,
    backends=("spectral", "fipy"),
    steps: int | None = None,
    agents: bool = True,
    orders=(1,),
) -> list[dict]:
    """Run the benchmark table; write it to ``out`` (CSV) and return its rows.

    ``sizes``, ``models``, ``backends`` select a subset (default: all; ``quick``: 256² and 512²
    only). ``steps``: timed steps per backend (default 5, 3 at 1024² and above). ``orders``:
    the ``solver.time_order`` values to time, side by side.
    """
    if sizes is None:
        sizes = [256, 512] if quick else [256, 512, 1024, 2048]
    models = list(MODELS) if models is None else list(models)
    rows = []
    for n in sizes:
        for model in models:
            these = [b for b in backends if not (b == "fipy" and n >= 2048)]
            if not these:
                continue
            k = steps if steps is not None else (3 if n >= 1024 else 5)
            for row in time_interleaved(model, n, these, k, orders):
                rows.append(row)
                echo(_fmt(row))
    if agents:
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
    ratio = r.get("ratio_to_spectral", float("nan"))
    ratio_s = "" if ratio != ratio or r["backend"] == "spectral" else f"  {ratio:6.1f}× spectral"
    r1 = r.get("ratio_to_order1", float("nan"))
    if r1 == r1 and r.get("time_order") != 1:
        ratio_s += f"  {r1:5.2f}× order 1"
    name = r["model"] + (f" order {r['time_order']}" if r.get("time_order") else "")
    return (
        f"{name:<19} {r['backend']:<9} {r['cells']:>9} cells  {r['s_per_step']:9.4f} s/step"
        f"  {r['us_per_cell_step']:8.3f} µs/cell/step  {r['cell_steps_per_s']:10.3g} cell-steps/s"
        + mem_s
        + ratio_s
    )


def add_arguments(p) -> None:
    """The bench options, shared by ``pdebact bench`` and ``python -m pdebact.runs.bench``."""
    p.add_argument("--quick", action="store_true", help="256² and 512² only, 1k and 10k cells")
    p.add_argument("--sizes", type=int, nargs="+", help="grid sizes n (n² cells)")
    p.add_argument("--models", nargs="+", choices=list(MODELS), help="continuum models to time")
    p.add_argument(
        "--backends", nargs="+", choices=["spectral", "fipy"], default=None,
        help="solver layers to time (default both)",
    )  # fmt: skip
    p.add_argument("--steps", type=int, help="timed steps per backend")
    p.add_argument("--time-orders", type=int, nargs="+", choices=[1, 2], default=[1],
                   help="solver.time_order values to time side by side (default 1)")  # fmt: skip
    p.add_argument("--no-agents", action="store_true", help="leave out the agents' mechanics")
    p.add_argument("--out", default="bench.csv", help="CSV file for the table")


def run_from_args(a) -> list[dict]:
    """Run :func:`bench` with the options of :func:`add_arguments`."""
    return bench(
        quick=a.quick, out=a.out, sizes=a.sizes, models=a.models,
        backends=tuple(a.backends or ("spectral", "fipy")), steps=a.steps,
        agents=not a.no_agents, orders=tuple(a.time_orders),
    )  # fmt: skip


def main(argv=None) -> int:
    """``python -m pdebact.runs.bench [--sizes N ...] [--models M ...] [--backends B ...]``."""
    import argparse

    p = argparse.ArgumentParser(
        prog="python -m pdebact.runs.bench", description=__doc__.split("\n")[0]
    )
    add_arguments(p)
    run_from_args(p.parse_args(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
