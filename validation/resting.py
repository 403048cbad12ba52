r"""What resting cells save: one mechanics call of a saved colony, with and without resting.

``python -m validation.resting RUN_DIR [--rest-speed V ...] [--repeat K]`` reads the checkpoint
of an agent run (``pdebact run ... --out RUN_DIR``), integrates every cell for one coupling step
(which also measures every cell's speed), then times the next call with every cell integrated
against the same call with resting cells (`particles.motion`, "Resting cells") for each rest
speed, alternating the two ``K`` times and taking medians. Each row gives the rest speed, the
two times, the cells that rested and the redos.

The colony of the numbers in ``particles/motion.py`` (C0 = 10, 2874 cells at 300 h):

    pdebact run agents-line --set initial.C0=10 --set domain.Lx=200 --set domain.nx=200 \
        --set domain.Ly=200 --set domain.ny=200 --set initial.n_cells=300 \
        --set scene.t_end=300 --out runs/c10
    NUMBA_NUM_THREADS=1 python -m validation.resting runs/c10
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numpy as np

import particles
from pdebact.builder import build
from pdebact.scene import load_scene

#: rest speeds (µm/h) timed by default
REST_SPEEDS = (3.3e-5, 1e-4, 1e-3)


def measure(run_dir: str | Path, rest_speeds=REST_SPEEDS, repeat: int = 15) -> list[dict]:
    """Time one mechanics call of the saved colony with and without resting cells.

    Returns one row per rest speed (µm/h): ``rest_speed, n_cells, integrated_ms, resting_ms,
    resting, redos``.
    """
    run_dir = Path(run_dir)
    model = build(load_scene(run_dir / "scene.toml", check_memory=False))
    model.restore(dict(np.load(run_dir / "checkpoint.npz")))
    cells, box, dt = model.cells, model.box, model.scene.dt
    rows = []
    for v in rest_speeds:
        params = dataclasses.replace(model.params, rest_speed=float(v))
        rest = particles.RestState.fresh(cells.n, params)
        start, _ = particles.relax(cells.copy(), params, box, dt, rest=rest)  # measures speeds
        full, part = [], []
        for _ in range(repeat):
            t0 = time.perf_counter()
            particles.relax(start.copy(), params, box, dt)
            full.append(time.perf_counter() - t0)
            trial = particles.RestState(rest.budget.copy(), rest.speed.copy())
            t0 = time.perf_counter()
            _, info = particles.relax(start.copy(), params, box, dt, rest=trial)
            part.append(time.perf_counter() - t0)
        rows.append(
            {
                "rest_speed": float(v),
                "n_cells": int(cells.n),
                "integrated_ms": 1e3 * float(np.median(full)),
                "resting_ms": 1e3 * float(np.median(part)),
                "resting": int(info.resting),
                "redos": int(info.redos),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="folder of an agent run with checkpoint.npz and scene.toml")
    p.add_argument("--rest-speed", type=float, nargs="*", default=list(REST_SPEEDS))
    p.add_argument("--repeat", type=int, default=15)
    args = p.parse_args(argv)
    print("rest_speed (µm/h) | all integrated (ms) | resting (ms) | change | resting cells | redos")
    for r in measure(args.run_dir, args.rest_speed, args.repeat):
        change = 100 * (r["resting_ms"] / r["integrated_ms"] - 1)
        print(
            f"{r['rest_speed']:g} | {r['integrated_ms']:.2f} | {r['resting_ms']:.2f} | "
            f"{change:+.0f}% | {r['resting']} of {r['n_cells']} | {r['redos']}"
        )


if __name__ == "__main__":
    main()
