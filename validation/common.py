"""Shared helpers of the validation scripts: planar-front strips, output folders, CSV."""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

import pdebact

HERE = Path(__file__).resolve().parent


def strip_scene(
    D_B: float,
    C0: float,
    dx: float,
    dt: float,
    t_end: float,
    Ly: float,
    nonlinear=False,
    D: float = 0.5,
    gamma: float = 1.0,
    b: float = 5.0,
    every: float = 0.5,
    nx: int = 1,
    mu: float | None = None,
    seed: int = 0,
    Lx: float | None = None,
):
    """A planar front along y in a strip of ``nx`` columns (mean field unless ``mu``)."""
    effects = {
        "nutrient_diffusion": {"D": D},
        "bacteria_diffusion": {"D_B": D_B, "nonlinear": nonlinear},
        "growth": {"gamma": gamma},
    }
    if mu is not None:
        effects["noise"] = {"mu": mu}
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": t_end, "dt": dt, "seed": seed},
        "domain": {"Lx": Lx or nx * dx, "Ly": Ly, "nx": nx, "ny": int(round(Ly / dx))},
        "initial": {"C0": C0, "a": 20.0, "b": b},
        "effects": effects,
        "output": {"every": every, "png": False},
    })  # fmt: skip


PAPER = {"D_B": 5e-4, "D": 0.1, "gamma": 1.0, "mu": 0.05}


def paper_scene(C0: float, nonlinear: bool, L: float, n: int, t_end: float, seed: int):
    """sNB / sNBNL with the paper's parameters on an L × L plate of n² cells, 40 samples."""
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": t_end, "dt": 0.05, "seed": seed},
        "domain": {"Lx": L, "Ly": L, "nx": n, "ny": n},
        "initial": {"C0": C0, "a": 20.0, "b": 0.15 * L},
        "effects": {
            "nutrient_diffusion": {"D": PAPER["D"]},
            "bacteria_diffusion": {"D_B": PAPER["D_B"], "nonlinear": nonlinear},
            "growth": {"gamma": PAPER["gamma"]},
            "noise": {"mu": PAPER["mu"]},
        },
        "output": {"every": t_end / 40, "png": False},
    })  # fmt: skip


def parser(description: str, medium: str | None = None) -> argparse.ArgumentParser:
    """``--quick | --full`` (and ``--medium`` with its help text, where a script has one)."""
    p = argparse.ArgumentParser(description=description)
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="small sizes (CI, a few minutes)")
    if medium:
        size.add_argument("--medium", action="store_true", help=medium)
    size.add_argument("--full", action="store_true", help="sizes near the paper's (hours)")
    p.add_argument("--out", default=None, help="output folder (default validation/results)")
    return p


def agent_size_args(description: str, medium: dict):
    """Arguments of the agent scripts: ``(args, size name)`` with ``--medium`` described."""
    args = parser(
        description,
        medium=f"{medium['Lx']:g} x {medium['Ly']:g} µm box to {medium['t_end']:g} h, "
        f"{medium['seeds']} seeds (an hour or two)",
    ).parse_args()
    return args, "full" if args.full else "medium" if args.medium else "quick"


def out_dir(arg: str | None) -> Path:
    path = Path(arg) if arg else HERE / "results"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_csv(path: Path, rows: Sequence[dict]) -> Path:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return path


#: in a member folder of a long study: why it stopped (the study's tables count it as missing)
FAILED = "failed.txt"


def run_member(out: Path, make_scene: Callable[[], object]) -> tuple[float, str]:
    """Run one member of a long study into ``out``, or go on with it: ``(wall s, status)``.

    A folder with ``run.json`` is finished and skipped; one with `FAILED` failed
    deterministically before (resuming would only repeat it); one with a checkpoint is resumed
    (`pdebact.resume`); otherwise ``make_scene()`` is run. An exception other than an interrupt
    is written to `FAILED` and reported in the status, so that the study goes on.
    """
    t0 = time.perf_counter()
    failed = out / FAILED
    try:
        if (out / "run.json").is_file():
            return 0.0, "done before"
        if failed.is_file():
            return 0.0, f"failed before: {failed.read_text().strip()}"
        if (out / "checkpoint.npz").is_file():
            pdebact.resume(out, progress=False)
            return time.perf_counter() - t0, "resumed"
        pdebact.run(make_scene(), out=out, progress=False, overwrite=True)
        return time.perf_counter() - t0, "ran"
    except pdebact.RunInterrupted as exc:
        return time.perf_counter() - t0, f"interrupted: {exc}"
    except Exception as exc:  # noqa: BLE001 - recorded, the study goes on
        msg = f"{type(exc).__name__}: {exc}"
        out.mkdir(parents=True, exist_ok=True)
        failed.write_text(msg + "\n")
        return time.perf_counter() - t0, f"failed: {msg}"


def run_members(job: Callable, todo: Sequence[tuple], workers: int, where: Path) -> None:
    """``job(*args)`` for every ``args`` of ``todo`` on ``workers`` processes (``job`` returns
    ``(folder, wall s, status)``); one line per finished member, in the order they finish."""
    print(f"{len(todo)} members into {where}", flush=True)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(job, *a) for a in todo]
        for f in as_completed(futs):
            out, wall, status = f.result()
            print(f"{time.strftime('%H:%M:%S')} {Path(out).name}: {status} ({wall:.0f} s)",
                  flush=True)  # fmt: skip


def collect_members(runs: Path, data: Path, pattern: str, extra: Sequence[str] = ()) -> int:
    """Copy ``observables.csv`` and ``run.json`` of each finished member folder matching
    ``pattern`` under ``runs`` into ``data`` as ``NAME.csv``, ``NAME.json`` (and each file of
    ``extra``, e.g. ``scene.toml``, as ``NAME`` + its suffix): the committed data that the
    study's analysis reads."""
    data.mkdir(parents=True, exist_ok=True)
    n = 0
    for d in sorted(runs.glob(pattern)):
        if (d / "run.json").is_file():
            for f in ("observables.csv", "run.json", *extra):
                shutil.copyfile(d / f, data / f"{d.name}{Path(f).suffix}")
            n += 1
    return n


def committed_members(data: Path, pattern: str) -> set[str]:
    """Names of the members matching ``pattern`` whose data is committed in ``data`` (or in its
    ``pending`` folder): a study's ``--full`` skips them, since run folders do not outlive a
    machine."""
    return {p.stem for d in (data, data / "pending") for p in d.glob(f"{pattern}.json")}


def standard_error(values) -> float:
    """Standard error of the mean, ``std(ddof=1)/√n``; NaN for fewer than two values.

    Computed on the values scaled by their largest magnitude, so that values far below 1e-154
    (an exhausted nutrient) do not lose their spread to the underflow of the squares."""
    v = np.asarray(values, float)
    if v.size < 2:
        return math.nan
    scale = float(np.max(np.abs(v)))
    if not 0.0 < scale < math.inf:
        return float(v.std(ddof=1) / math.sqrt(v.size))
    return scale * float((v / scale).std(ddof=1) / math.sqrt(v.size))


def mean_se(values) -> tuple[float, float]:
    """Mean and `standard_error` of an ensemble's values."""
    v = np.asarray(values, float)
    return float(v.mean()), standard_error(v)


def plus_minus(value: float, se: float, fmt: str = ".3g", se_fmt: str = ".2g") -> str:
    """``value ± se`` for a README table, or ``value`` alone where the SE is NaN (one member)."""
    v = format(value, fmt)
    return v if math.isnan(se) else f"{v} ± {format(se, se_fmt)}"


def read_table(path: Path) -> dict[str, np.ndarray]:
    """A CSV of numbers as one array per column."""
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def study_parser(description: str, runs: str) -> argparse.ArgumentParser:
    """The arguments every long study shares: ``--full`` (run or resume the members),
    ``--collect``, ``--analyse``, ``--markdown``, ``--runs`` (default ``runs``) and
    ``--workers``."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--full", action="store_true", help="run (or resume) the members")
    p.add_argument("--collect", action="store_true", help="copy finished members' data")
    p.add_argument("--analyse", action="store_true", help="tables and figures from the data")
    p.add_argument("--markdown", action="store_true", help="print the README tables")
    p.add_argument("--runs", type=Path, default=Path(runs), help="member folders")
    p.add_argument("--workers", type=int, default=2)
    return p


def run_study(
    args: argparse.Namespace,
    run: Callable[[], None],
    collect: Callable[[], str],
    analyse: Callable[[], object],
    markdown: Callable[[], str],
) -> None:
    """What the `study_parser` flags ask, in their order: run the members, collect their data
    (``collect()`` returns the line to print), analyse it, print the README tables."""
    if args.full:
        run()
    if args.collect:
        print(collect())
    if args.analyse:
        analyse()
    if args.markdown:
        print(markdown())
