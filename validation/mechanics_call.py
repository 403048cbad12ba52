r"""One mechanics call of a saved colony: force evaluations, steps and wall time per coupling step.

``python -m validation.mechanics_call RUN_DIR [--tolerance T ...] [--repeat K] [--compare DIR]``
reads the checkpoint of an agent run (``pdebact run ... --out RUN_DIR``), advances it by one
coupling step of growth and division (so that the call starts, as in a run, with the fresh
overlaps of the day's daughters) and times `particles.relax` over one coupling step ``dt``, as the
agent model calls it (no cell capped at the start; ``--carry-chatter`` starts from the caps the
checkpoint carries, if it has them, as versions that carried caps between calls did), for each
tolerance (median of ``K`` repeats, the calls interleaved). With ``--compare DIR``, where
``DIR/particles`` is another version of the package (e.g. an older checkout), that version's
``relax`` with its default parameters is timed in the same loop, interleaved, and the rows give
the ratios. Each row: the tolerance, the force evaluations, the steps (accepted and rejected),
the wall time (ms), and the largest distance (µm) of a cell from the result of the tightest
tolerance.

Checkpoints written before the error-controlled mechanics load too: the scene keys they carry
that no longer exist (``max_move`` values, ``safety``, ``rest_lag``, ``rest_speed``) are dropped.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

import particles
from pdebact.models.builder import build
from pdebact.scene.schema import scene_from_dict

#: tolerances timed by default (fractions of d0 per step); the last is the reference
TOLERANCES = (1e-3, 2.5e-4, 1e-4, 1e-6)

#: mechanics keys of older scenes that the current schema does not have
OBSOLETE = ("max_move", "safety", "rest_lag", "rest_speed")


def load_run(run_dir: str | Path):
    """The model of a saved run at its checkpoint (obsolete mechanics keys dropped)."""
    run_dir = Path(run_dir)
    data = tomllib.loads((run_dir / "scene.toml").read_text())
    mech = data.get("effects", {}).get("mechanics", {})
    for k in OBSOLETE:
        mech.pop(k, None)
    model = build(scene_from_dict(data, name=run_dir.name, check_memory=False))
    model.restore(dict(np.load(run_dir / "checkpoint.npz")))
    return model


def _old_relax(path: str | Path):
    """``relax`` and ``CellParams`` of the package ``particles`` found in ``path`` (imported under
    another name, so that both versions live in one process)."""
    init = Path(path) / "particles" / "__init__.py"
    spec = importlib.util.spec_from_file_location(
        "particles_compare", init, submodule_search_locations=[str(init.parent)]
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules["particles_compare"] = mod
    spec.loader.exec_module(mod)
    return mod


def measure(run_dir, tolerances=TOLERANCES, repeat: int = 5, compare=None,
            carry_chatter: bool = False) -> list[dict]:  # fmt: skip
    """Time one mechanics call of the saved colony per tolerance (and of ``compare``).

    Returns one row per tolerance (and a row ``tolerance = None`` for ``compare``): ``n_cells,
    evals, steps, ms, max_dr`` (max_dr against the last tolerance, µm).
    """
    model = load_run(run_dir)
    dt = model.scene.dt
    particles.grow(model.cells, model.c_at_cells(), model.params, dt)
    ids = model.cells.id.copy()
    cells, _ = particles.divide(model.cells, model.params, model.box, dt, model.rng)
    chatter = None
    if carry_chatter:
        saved = np.load(Path(run_dir) / "checkpoint.npz")
        if "mech_chatter" in saved.files:
            chatter = particles.chatter_after_division(saved["mech_chatter"], ids, cells)
    box = model.box
    runs = [(tol, particles.relax, particles.CellParams(**{
        **{f: getattr(model.params, f) for f in model.params.__dataclass_fields__},
        "tolerance": float(tol)}), box, {"dt0": model._mech_dt or None})
        for tol in tolerances]  # fmt: skip
    if compare is not None:
        old = _old_relax(compare)
        p = model.params
        op = old.CellParams(d0=p.d0, l_max=p.l_max, phi=p.phi, k_div=p.k_div, E=p.E,
                            zeta=p.zeta, kick=p.kick)  # fmt: skip
        runs.append((None, old.relax, op, old.Box(box.Lx, box.Ly), {}))
    for _, fn, p, b, kw in runs:  # compile
        fn(cells.copy() if fn is particles.relax else _as_old(cells, old), p, b, 1e-6, **kw)
    walls = {k: [] for k in range(len(runs))}
    results = {}
    for _ in range(max(1, repeat)):
        for k, (tol, fn, p, b, kw) in enumerate(runs):
            st = cells.copy() if tol is not None else _as_old(cells, old)
            if tol is not None and chatter is not None:
                kw = {**kw, "chatter": chatter.copy()}
            t0 = time.perf_counter()
            st, info = fn(st, p, b, dt, **kw)
            walls[k].append(time.perf_counter() - t0)
            results[k] = (st, info)
    ref = results[len(tolerances) - 1][0]
    rows = []
    for k, (tol, *_rest) in enumerate(runs):
        st, info = results[k]
        dx, dy = box.min_image(st.x - ref.x, st.y - ref.y)
        rows.append({
            "tolerance": tol, "n_cells": int(cells.n),
            "evals": int(getattr(info, "n_evals", info.n_steps)), "steps": int(info.n_steps),
            "ms": 1e3 * float(np.median(walls[k])), "max_dr": float(np.hypot(dx, dy).max()),
        })  # fmt: skip
    return rows


def _as_old(cells, old):
    return old.CellState.from_arrays(cells.x, cells.y, cells.theta, cells.length, ids=cells.id)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="folder of an agent run with checkpoint.npz and scene.toml")
    p.add_argument("--tolerance", type=float, nargs="*", default=list(TOLERANCES))
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--compare", help="folder holding another version of the package particles")
    p.add_argument("--carry-chatter", action="store_true",
                   help="start from the chatter caps the checkpoint carries (if any)")  # fmt: skip
    args = p.parse_args(argv)
    rows = measure(args.run_dir, args.tolerance, args.repeat, args.compare, args.carry_chatter)
    base = rows[-1] if args.compare else None
    print("tolerance | cells | force evaluations | steps | ms | max |dr| vs tightest (µm)"
          + (" | evals, ms vs compared" if base else ""))  # fmt: skip
    for r in rows:
        tol = "compared" if r["tolerance"] is None else f"{r['tolerance']:g}"
        extra = ""
        if base:
            extra = f" | {r['evals'] / base['evals']:.3f}, {r['ms'] / base['ms']:.3f}"
        print(f"{tol} | {r['n_cells']} | {r['evals']} | {r['steps']} | {r['ms']:.1f} | "
              f"{r['max_dr']:.2e}{extra}")  # fmt: skip


if __name__ == "__main__":
    main()
