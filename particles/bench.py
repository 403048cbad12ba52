"""Throughput benchmark of the mechanics (cell-steps per second).

``python -m particles.bench [N ...]`` places N cells on a jittered, slightly compressed brick
lattice filling a strip of the periodic box (free space above and below, so the colony can
relax and expand), compiles the kernels on a small colony first, and then reports

* ``relax``: one :func:`~particles.motion.relax` call over a long span stopped after a fixed
  number of steps, and
* ``grow``: repeated :func:`~particles.colony.advance` steps (growth at fixed c, division,
  relaxation) of ``dt`` hours each,

as cell-evaluations/s = cells × force evaluations (all stages of all steps) / wall seconds
(compile time excluded).
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from .colony import advance
from .motion import relax
from .params import CellParams
from .state import Box, CellState

__all__ = ["dense_colony", "bench_relax", "bench_grow", "main"]


def dense_colony(
    n_cells: int,
    params: CellParams | None = None,
    *,
    length: float = 2.0,
    squeeze: float = 0.02,
    fill: float = 0.5,
    seed: int = 0,
) -> tuple[CellState, Box]:
    """A jittered brick lattice of ``n_cells`` horizontal-ish rods.

    Neighbouring rods overlap by about ``squeeze d0`` (the lattice spacing is ``1 - squeeze``
    times the touching spacing); orientations are jittered by ±0.05 rad and positions by
    ±0.02 d0. The lattice fills a horizontal strip of height ``fill Ly`` of a near-square
    periodic box.
    """
    p = CellParams() if params is None else params
    rng = np.random.default_rng(seed)
    d0 = p.d0
    ax = (length + d0) * (1 - squeeze)
    ay = d0 * (1 - squeeze)
    # near-square box: ncol ax ≈ nrow ay / fill
    nrow = max(2, int(round(math.sqrt(n_cells * ax * fill / ay))))
    ncol = max(2, int(math.ceil(n_cells / nrow)))
    Lx = ncol * ax
    Ly = max(nrow * ay / fill, 2 * (p.l_max + d0) + 1)
    k = np.arange(n_cells)
    row, col = k // ncol, k % ncol
    x = (col + 0.5 * (row % 2)) * ax + rng.uniform(-0.02, 0.02, n_cells) * d0
    y = 0.5 * (Ly - nrow * ay) + (row + 0.5) * ay + rng.uniform(-0.02, 0.02, n_cells) * d0
    th = rng.uniform(-0.05, 0.05, n_cells)
    box = Box(Lx, Ly)
    x, y = box.wrap(x, y)
    return CellState.from_arrays(x, y, th, np.full(n_cells, length)), box


def _warmup(params: CellParams) -> None:
    st, box = dense_colony(200, params, seed=1)
    relax(st, params, box, 1.0, max_steps=20)
    advance(st, 10.0, params, box, 1e-3, np.random.default_rng(0), max_steps=20)


def bench_relax(
    n_cells: int,
    n_steps: int = 200,
    params: CellParams | None = None,
    *,
    repeat: int = 3,
    shuffle: bool = False,
    threads: int | None = None,
) -> dict:
    """Time ``n_steps`` mechanics steps of a dense colony, ``repeat`` times.

    With ``shuffle`` the cells are stored in random order (like an old colony whose daughters
    were appended at the end). ``threads`` is passed to :func:`~particles.motion.relax`.
    Returns a dict; ``cell_steps_per_s`` is from the fastest repeat, ``cell_steps_per_s_median``
    from the median.
    """
    p = CellParams() if params is None else params
    _warmup(p)
    st0, box = dense_colony(n_cells, p)
    if shuffle:
        perm = np.random.default_rng(1).permutation(st0.n)
        st0 = CellState.from_arrays(
            st0.x[perm], st0.y[perm], st0.theta[perm], st0.length[perm], ids=st0.id[perm]
        )
    walls = []
    for _ in range(max(1, repeat)):
        st = st0.copy()
        t0 = time.perf_counter()
        st, info = relax(st, p, box, 1e3, max_steps=n_steps, threads=threads)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    return {
        "mode": "relax-shuffled" if shuffle else "relax",
        "threads": threads,
        "cells": st.n,
        "steps": info.n_evals,
        "rebuilds": info.n_rebuilds,
        "wall_s": wall,
        "cell_steps_per_s": st.n * info.n_evals / wall,
        "cell_steps_per_s_median": st.n * info.n_evals / float(np.median(walls)),
        "dt_min_h": info.dt_min,
        "dt_max_h": info.dt_max,
        "max_overlap": info.max_overlap,
    }


def bench_grow(
    n_cells: int,
    n_outer: int = 5,
    dt: float = 2e-3,
    c: float = 10.0,
    params: CellParams | None = None,
    threads: int | None = None,
) -> dict:
    """Time ``n_outer`` growth+division+mechanics steps of ``dt`` hours at nutrient c."""
    p = CellParams() if params is None else params
    _warmup(p)
    st, box = dense_colony(n_cells, p)
    st, _ = relax(st, p, box, 0.01)  # settle the lattice first
    rng = np.random.default_rng(0)
    steps = 0
    cell_steps = 0
    rebuilds = 0
    t0 = time.perf_counter()
    for _ in range(n_outer):
        st, _, info = advance(st, c, p, box, dt, rng, threads=threads)
        steps += info.n_evals
        rebuilds += info.n_rebuilds
        cell_steps += st.n * info.n_evals
    wall = time.perf_counter() - t0
    return {
        "mode": "grow",
        "threads": threads,
        "cells": st.n,
        "steps": steps,
        "rebuilds": rebuilds,
        "wall_s": wall,
        "cell_steps_per_s": cell_steps / wall,
        "sim_time_h": n_outer * dt,
    }


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sizes", nargs="*", type=int, default=[1000, 10000, 30000])
    ap.add_argument("--steps", type=int, default=1000, help="steps of the relax benchmark")
    ap.add_argument("--outer", type=int, default=10, help="outer steps of the grow benchmark")
    ap.add_argument("--repeat", type=int, default=3, help="repeats of the relax benchmark")
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2],
                    help="thread counts (relax's threads), timed in alternation")  # fmt: skip
    args = ap.parse_args(argv)
    import numba

    print(f"numba {numba.__version__}, {numba.get_num_threads()} threads available")
    for n in args.sizes:
        rows = []
        for th in args.threads:
            rows += [
                bench_relax(n, args.steps, repeat=args.repeat, threads=th),
                bench_relax(n, args.steps, repeat=args.repeat, shuffle=True, threads=th),
                bench_grow(n, args.outer, threads=th),
            ]
        base = {r["mode"]: r["cell_steps_per_s"] for r in rows if r["threads"] == args.threads[0]}
        for r in rows:
            med = r.get("cell_steps_per_s_median")
            extra = f" (median {med:.3e})" if med else ""
            ratio = r["cell_steps_per_s"] / base[r["mode"]]
            print(
                f"{r['mode']:14s} threads={r['threads']} N={r['cells']:6d} "
                f"evals={r['steps']:5d} rebuilds={r['rebuilds']:4d} wall={r['wall_s']:.3f}s "
                f"cell-evals/s={r['cell_steps_per_s']:.3e}{extra} x{ratio:.2f}"
            )


if __name__ == "__main__":
    main()
