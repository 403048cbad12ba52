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
the ratios. ``--line-contact W ...`` repeats every tolerance with ``CellParams.line_contact = W``
(the line contact of nearly parallel rods; 0 is the closest-point contact), interleaved too.
Each row: the tolerance, the width, the force evaluations, the steps (accepted and rejected),
the wall time (ms), and the largest distance (µm) of a cell from the result of the tightest
tolerance.

``--step-error DT ...`` instead prints what the error control sees: the embedded error estimate
of one RKC2 step of each length DT (h) from the checkpoint's colony, no cell capped (numpy,
:func:`step_error`), per width: its RMS over the cells against ``tolerance d0``, the share of
the sum of squares from the worst 0.1%, 1% and 10% of the cells, and the median cell's error.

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
            carry_chatter: bool = False, line_contacts=None) -> list[dict]:  # fmt: skip
    """Time one mechanics call of the saved colony per tolerance and line-contact width (and of
    ``compare``).

    Returns one row per tolerance and width (and a row ``tolerance = None`` for ``compare``):
    ``line_contact, n_cells, evals, steps, ms, max_dr`` (max_dr against the last tolerance of the
    same width, µm; the compared row against the last row of the first width).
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
    widths = [model.params.line_contact] if line_contacts is None else list(line_contacts)
    runs = [(tol, particles.relax, particles.CellParams(**{
        **{f: getattr(model.params, f) for f in model.params.__dataclass_fields__},
        "tolerance": float(tol), "line_contact": float(w)}), box, {"dt0": model._mech_dt or None})
        for w in widths for tol in tolerances]  # fmt: skip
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
    nt = len(tolerances)
    rows = []
    for k, (tol, _fn, p, *_rest) in enumerate(runs):
        st, info = results[k]
        ref = results[(k // nt) * nt + nt - 1 if tol is not None else nt - 1][0]
        dx, dy = box.min_image(st.x - ref.x, st.y - ref.y)
        rows.append({
            "tolerance": tol, "line_contact": p.line_contact if tol is not None else 0.0,
            "n_cells": int(cells.n),
            "evals": int(getattr(info, "n_evals", info.n_steps)), "steps": int(info.n_steps),
            "ms": 1e3 * float(np.median(walls[k])), "max_dr": float(np.hypot(dx, dy).max()),
        })  # fmt: skip
    return rows


def step_error(run_dir, dts, line_contacts=(0.0,)) -> list[dict]:
    """Embedded error estimate of one uncapped RKC2 step of each length in ``dts`` (h) from the
    colony of a saved run, per line-contact width (numpy, the stages of `particles.motion`).

    Each cell's error is ``|e_r| + (l/2 + r0)|e_θ|`` (µm), as the step control measures it.
    Returns rows ``line_contact, dt, stages, rms, rms_rotation, top_share (0.1%, 1%, 10%),
    median``.
    """
    from particles.forces import contact_forces, contact_stiffness
    from particles.motion import rkc_coefficients, rkc_error_estimate, rkc_stages, velocities
    from particles.neighbours import cell_list_pairs

    model = load_run(run_dir)
    box, p, c = model.box, model.params, model.cells
    x0, y0, th0, ln = c.x.copy(), c.y.copy(), c.theta.copy(), c.length.copy()
    i, j = cell_list_pairs(x0, y0, box, float(ln.max()) + p.d0 + p.skin)
    tip = 0.5 * ln + p.r0
    rows = []
    for w in line_contacts:

        def vel(d, w=w):
            x, y = box.wrap(x0 + d[0], y0 + d[1])
            fx, fy, tau = contact_forces(x, y, th0 + d[2], ln, i, j, box, p.d0, p.E, w)
            return np.stack(velocities(fx, fy, tau, ln, p))

        rho = contact_stiffness(x0, y0, th0, ln, i, j, box, p.d0, p.E, p.zeta, w).max()
        f0 = vel(np.zeros((3, ln.size)))
        for dt in dts:
            s = rkc_stages(dt, rho)
            co = rkc_coefficients(s)
            d2, d1 = np.zeros_like(f0), co[2, 1] * dt * f0
            for k in range(2, s + 1):
                f = vel(d1) - co[3, k] * f0
                d2, d1 = d1, co[0, k] * d1 + co[1, k] * d2 + co[2, k] * dt * f
            e = rkc_error_estimate(dt, f0, vel(d1), d1)
            rot = tip * np.abs(e[2])
            ei = np.hypot(e[0], e[1]) + rot
            sq = np.sort(ei**2)[::-1]
            cum = np.cumsum(sq) / sq.sum()
            n = ei.size
            rows.append({
                "line_contact": float(w), "dt": float(dt), "stages": int(s),
                "rms": float(np.sqrt(sq.mean())), "rms_rotation": float(np.sqrt((rot**2).mean())),
                "top_share": tuple(float(cum[max(0, n * q // 1000 - 1)]) for q in (1, 10, 100)),
                "median": float(np.median(ei)),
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
    p.add_argument("--line-contact", type=float, nargs="*", default=None,
                   help="line-contact widths to time (default: the run's)")  # fmt: skip
    p.add_argument("--step-error", type=float, nargs="*", default=None, metavar="DT",
                   help="the error estimate of one uncapped step of each length (h)")  # fmt: skip
    args = p.parse_args(argv)
    if args.step_error:
        prm = load_run(args.run_dir).params
        print(
            f"line contact | dt (h) | stages | rms error (µm; tolerance d0 = "
            f"{prm.tolerance * prm.d0:g}) | of it by "
            "rotation | share of worst 0.1%, 1%, 10% | median cell"
        )
        for r in step_error(args.run_dir, args.step_error, args.line_contact or (0.0,)):
            top = ", ".join(f"{v:.2f}" for v in r["top_share"])
            print(f"{r['line_contact']:g} | {r['dt']:g} | {r['stages']} | {r['rms']:.2e} | "
                  f"{r['rms_rotation']:.2e} | {top} | {r['median']:.1e}")  # fmt: skip
        return
    rows = measure(args.run_dir, args.tolerance, args.repeat, args.compare, args.carry_chatter,
                   args.line_contact)  # fmt: skip
    base = rows[-1] if args.compare else None
    print("tolerance | line contact | cells | force evaluations | steps | ms | "
          "max |dr| vs tightest (µm)"
          + (" | evals, ms vs compared" if base else ""))  # fmt: skip
    for r in rows:
        tol = "compared" if r["tolerance"] is None else f"{r['tolerance']:g}"
        extra = ""
        if base:
            extra = f" | {r['evals'] / base['evals']:.3f}, {r['ms'] / base['ms']:.3f}"
        print(f"{tol} | {r['line_contact']:g} | {r['n_cells']} | {r['evals']} | {r['steps']} | "
              f"{r['ms']:.1f} | "
              f"{r['max_dr']:.2e}{extra}")  # fmt: skip


if __name__ == "__main__":
    main()
