r"""What the line contact changes in a colony, and what the mechanics tolerance does.

The line contact (``effects.mechanics.line_contact``, `particles.geometry`) moves the contact of
nearly parallel rods from their closest points to the load centroid of their overlap: the
torque no longer switches, and the mechanics step is several times cheaper (README,
Performance). It is a change of the contact law, so its colonies must be compared with the
closest-point law's, and the comparison must be made against a closest-point colony that is
itself converged in the mechanics tolerance: the closest-point law's errors at its default
tolerance sit in the rotations of the cells on their switches.

Members: the built-in ``agents-paper`` scene (200 × 400 µm, 300 cells on a line, Table I) to
t = 30 h (about 2 600 cells), seeds 11, 12, … (``scene.seed``), in four settings:

- ``closest``: the paper's closest-point contact at the default tolerance 2.5e-4;
- ``line``: ``line_contact = 0.3`` at the default tolerance;
- ``closest_tight``, ``line_tight``: the same at tolerance 5e-5.

Measured per member at 30 h: cells, covered area, front position, front speed, front roughness
σ_f, and the force evaluations and steps of the mechanics over the run (``run.json``); mean ±
standard error over the seeds per setting. ``--collect`` copies each finished member's
``observables.csv``, ``run.json`` and ``scene.toml`` into ``validation/data/line_contact/``; the
analysis reads
only those (``tests/validation/test_line_contact_data.py`` recomputes the table and checks each
member's scene against its setting).

Run (one member is 1–4 min of one core at the default tolerance, ≈ 10 min for
``closest_tight``)::

    python -m validation.line_contact --full --runs runs/line_contact --workers 2
    python -m validation.line_contact --collect --runs runs/line_contact --analyse --markdown
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import pdebact

from .common import (
    HERE,
    collect_members,
    committed_members,
    mean_se,
    plus_minus,
    read_table,
    run_member,
    run_members,
    run_study,
    study_parser,
    write_csv,
)

DATA = HERE / "data" / "line_contact"

#: the mechanics keys of each setting (the rest are the scene's defaults)
SETTINGS = {
    "closest": {},
    "line": {"line_contact": 0.3},
    "closest_tight": {"tolerance": 5e-5},
    "line_tight": {"tolerance": 5e-5, "line_contact": 0.3},
}

#: seeds per setting: the tight settings cost 2–5× more
SEEDS = {"closest": 16, "line": 16, "closest_tight": 4, "line_tight": 4}
FIRST_SEED = 11
T_END = 30.0

#: the observables compared, as named in observables.csv
OBSERVABLES = ("n_cells", "covered_area", "front_position", "speed", "roughness")


def member_scene(setting: str, seed: int):
    """The ``agents-paper`` scene to ``T_END`` with the setting's mechanics and ``seed``."""
    over = {"scene.t_end": T_END, "scene.seed": seed}
    over.update({f"effects.mechanics.{k}": v for k, v in SETTINGS[setting].items()})
    return pdebact.load_scene("agents-paper", overrides=over)


def name(setting: str, seed: int) -> str:
    return f"{setting}_s{seed}"


def _run_member(setting: str, seed: int, runs: str) -> tuple[str, float, str]:
    out = Path(runs) / name(setting, seed)
    wall, status = run_member(out, lambda: member_scene(setting, seed))
    return str(out), wall, status


def run_all(runs: Path, workers: int) -> None:
    done = committed_members(DATA, "*_s*")
    todo = [(st, FIRST_SEED + k, str(runs)) for st in SETTINGS for k in range(SEEDS[st])
            if name(st, FIRST_SEED + k) not in done]  # fmt: skip
    run_members(_run_member, todo, workers, runs)


def collect(runs: Path, data: Path = DATA) -> int:
    """`collect_members` with each member's ``scene.toml`` (as ``NAME.toml``)."""
    return collect_members(runs, data, "*_s*", extra=("scene.toml",))


def member_row(csv_path: Path) -> dict:
    """The last sample of a member's observables and its mechanics work."""
    o = read_table(csv_path)
    run = json.loads(csv_path.with_suffix(".json").read_text())
    mech = run["solver"]["stats"]["mechanics"]
    setting, seed = csv_path.stem.rsplit("_s", 1)
    row = {"setting": setting, "seed": int(seed), "t": float(o["t"][-1])}
    row.update({k: float(o[k][-1]) for k in OBSERVABLES})
    row.update({"evals": int(mech["evals"]), "steps": int(mech["substeps"]),
                "coupling_steps": int(run["steps"])})  # fmt: skip
    return row


def table(data: Path = DATA) -> list[dict]:
    """Mean and standard error per setting of every observable at the end, and the mechanics
    work per coupling step."""
    rows = [member_row(p) for p in sorted(data.glob("*_s*.csv"))]
    out = []
    for st in SETTINGS:
        m = [r for r in rows if r["setting"] == st and r["t"] == T_END]
        if not m:
            continue
        t = {"setting": st, "n": len(m)}
        for k in OBSERVABLES:
            t[k], t[f"{k}_se"] = mean_se([r[k] for r in m])
        t["evals_per_step"] = float(np.mean([r["evals"] / r["coupling_steps"] for r in m]))
        t["steps_per_step"] = float(np.mean([r["steps"] / r["coupling_steps"] for r in m]))
        out.append(t)
    return out


def analyse(data: Path = DATA) -> list[dict]:
    rows = table(data)
    write_csv(data / "table.csv", rows)
    return rows


def markdown(data: Path = DATA) -> str:
    lines = [
        "| setting | seeds | cells | covered area (µm²) | front (µm) | V (µm/h) | σ_f (µm) | "
        "force evaluations (steps) per coupling step |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in table(data):
        cells = [plus_minus(t[k], t[f"{k}_se"], ".4g", ".2g" if t[f"{k}_se"] < 100 else ".0f")
                 for k in OBSERVABLES]  # fmt: skip
        lines.append(f"| {t['setting']} | {t['n']} | " + " | ".join(cells)
                     + f" | {t['evals_per_step']:.1f} ({t['steps_per_step']:.1f}) |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    p = study_parser(__doc__.splitlines()[0], "runs/line_contact")
    args = p.parse_args(argv)
    run_study(
        args,
        lambda: run_all(args.runs, args.workers),
        lambda: f"{collect(args.runs)} members into {DATA}",
        lambda: analyse(),
        lambda: markdown(),
    )


if __name__ == "__main__":
    main(sys.argv[1:])
