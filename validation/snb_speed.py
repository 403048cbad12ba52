r"""sNB front speed against C0 at the paper's grid, with the two controls that explain it.

Three series at the paper's parameters (D_B = 5e-4, γ = 1, μ = 0.05, lattice noise), on a plate
L_x = 5 wide at the paper's dx = 0.01 (its L = 32, N = 3200 grid spacing), each member in a
co-moving window (`pdebact.window`) so that the front never meets a wall:

- ``snb``: the paper's sNB, D = 0.1;
- ``nb``: the same scheme without noise (mean field), D = 0.1: how fast the front gets out of
  the nutrient it depletes ahead of itself (a transient of order :math:`D/v^{*2}`);
- ``ddb``: sNB with D = D_B, where :math:`\rho` stays uniform and the noise alone slows the front
  (Brunet–Derrida).

Each member runs to :math:`\gamma C_0 t = 300` with :math:`\gamma C_0\,\Delta t = 0.1`; its speed V
is the slope of the lab-frame front position over the last third of the run. The window keeps
:math:`2\min(\sqrt{D t_{end}}, D/(0.4 v^*))` of room ahead of the front for the nutrient's depleted
layer (a noisy front runs at ≈ 0.4 v*, so its layer is longer than the mean field's), and
`rough_room` for the front's own span, deepest fjord to highest tip.

Members are ordinary run folders under ``--runs`` (checkpointed: running the command again
resumes what was interrupted and skips what is finished); the member seeds are those of
``pdebact sweep`` (`pdebact.sweep.member_seeds`). ``--collect`` copies each finished member's
``observables.csv`` into ``validation/data/snb_speed/`` (the committed data), and the analysis
(``table``) reads only those files, so that ``tests/test_snb_speed_data.py`` can recompute the
committed table.

Run (hours on 2 cores; the order is cheapest first)::

    python -m validation.snb_speed --full --runs /work/runs/snb_speed --workers 2
    python -m validation.snb_speed --collect --runs /work/runs/snb_speed
    python -m validation.snb_speed --analyse
"""

from __future__ import annotations

import argparse
import csv
import math
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

from .common import HERE, PAPER

DATA = HERE / "data" / "snb_speed"
FAILED = "failed.txt"  # in a member folder: why it stopped (the table counts it as missing)
FIGURES = HERE / "figures"
DX = 0.01
LX = 5.0
C0S = (16.0, 8.0, 4.0, 2.0, 1.0, 0.5, 0.25)  # cheapest first


def rough_room(C0: float) -> float:
    """Room in the window for the front's span, deepest fjord to highest tip: 2.5 for C0 ≥ 1
    (measured spans: 0.45 at C0 = 16, t = 12.5; 1.2 at C0 = 1, t = 300), growing like the
    front's length scales, 1/√C0, below."""
    return max(2.5, 1.5 / math.sqrt(C0) + 1.0)


#: the series: name -> (noise, nutrient D, C0 values, seeds in pass 1)
SERIES = {
    "snb": (True, PAPER["D"], C0S, 2),
    "nb": (False, PAPER["D"], C0S, 1),
    "ddb": (True, PAPER["D_B"], (4.0, 1.0), 2),
}


def v_star(C0: float) -> float:
    """Mean-field pulled-front speed 2√(γ D_B C0)."""
    from pdebact import theory

    return theory.pulled_front_speed(PAPER["gamma"], PAPER["D_B"], C0)


def member_scene(series: str, C0: float, seed: int, dx: float = DX, Lx: float = LX,
                 span: float = 300.0):  # fmt: skip
    """The scene of one member (see the module docstring)."""
    import pdebact
    from pdebact import theory
    from pdebact.scene import window_defaults

    noise, D, _, _ = SERIES[series]
    gamma, D_B = PAPER["gamma"], PAPER["D_B"]
    t_end = span / (gamma * C0)
    dt = 0.1 / (gamma * C0)
    effects = {
        "nutrient_diffusion": {"D": D},
        "bacteria_diffusion": {"D_B": D_B},
        "growth": {"gamma": gamma},
    }
    if noise:
        effects["noise"] = {"mu": PAPER["mu"], "generator": "keyed"}
    behind, _ = window_defaults(effects, C0)
    lam = theory.decay_rate(gamma, D_B, C0)
    ahead = 20.0 / lam + 2.0 * min(math.sqrt(D * t_end), D / (0.4 * v_star(C0)))
    Ly = dx * math.ceil((behind + rough_room(C0) + ahead) / dx)
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": t_end, "dt": dt, "seed": seed,
                  "description": f"{series} C0={C0:g}"},
        "domain": {"Lx": Lx, "Ly": Ly, "nx": round(Lx / dx), "ny": round(Ly / dx),
                   "window": True, "window_behind": behind, "window_ahead": ahead},
        "initial": {"C0": C0, "a": 20.0, "b": behind + 0.2},
        "effects": effects,
        "output": {"every": t_end / 150, "png": True, "png_every": t_end / 3},
    }, name=f"{series}-C0-{C0:g}")  # fmt: skip


def members(seeds: int | None = None) -> list[tuple[str, float, int, int]]:
    """(series, C0, ensemble index, seed) of every member, cheapest first within a pass."""
    from pdebact.sweep import member_seeds

    out = []
    for series, (_, _, c0s, n) in SERIES.items():
        n = n if seeds is None else max(n, seeds if series != "nb" else 1)
        ss = member_seeds(1, n)
        out += [(series, C0, e, ss[e]) for e in range(n) for C0 in c0s]
    order = {s: i for i, s in enumerate(SERIES)}
    # pass by pass (ensemble index), cheapest C0 first, the three series of a C0 together
    return sorted(out, key=lambda m: (m[2], -m[1], order[m[0]]))


def folder(runs: Path, series: str, C0: float, e: int) -> Path:
    return runs / f"{series}_C0={C0:g}_e{e:02d}"


def _run_member(args) -> tuple[str, float, str]:
    import os

    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    import pdebact

    series, C0, e, seed, runs = args
    out = folder(Path(runs), series, C0, e)
    t0 = time.perf_counter()
    failed = out / FAILED
    try:
        if (out / "run.json").is_file():
            return str(out), 0.0, "done before"
        if failed.is_file():  # a deterministic failure: resuming would only repeat it
            return str(out), 0.0, f"failed before: {failed.read_text().strip()}"
        if (out / "checkpoint.npz").is_file():
            pdebact.resume(out, progress=False)
            return str(out), time.perf_counter() - t0, "resumed"
        pdebact.run(member_scene(series, C0, seed), out=out, progress=False, overwrite=True)
        return str(out), time.perf_counter() - t0, "ran"
    except pdebact.RunInterrupted as exc:
        return str(out), time.perf_counter() - t0, f"interrupted: {exc}"
    except Exception as exc:  # noqa: BLE001 - recorded, the study goes on
        msg = f"{type(exc).__name__}: {exc}"
        failed.write_text(msg + "\n")
        return str(out), time.perf_counter() - t0, f"failed: {msg}"


def run_all(runs: Path, workers: int, seeds: int | None) -> None:
    runs.mkdir(parents=True, exist_ok=True)
    todo = [(s, c, e, seed, str(runs)) for s, c, e, seed in members(seeds)]
    print(f"{len(todo)} members into {runs}", flush=True)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futs = [pool.submit(_run_member, a) for a in todo]
        for f in as_completed(futs):
            out, wall, status = f.result()
            print(f"{time.strftime('%H:%M:%S')} {Path(out).name}: {status} ({wall:.0f} s)",
                  flush=True)  # fmt: skip


def collect(runs: Path, data: Path = DATA) -> int:
    """Copy each finished member's observables.csv (and run.json) into ``data``."""
    data.mkdir(parents=True, exist_ok=True)
    n = 0
    for d in sorted(runs.glob("*_C0=*_e*")):
        if (d / "run.json").is_file():
            shutil.copyfile(d / "observables.csv", data / f"{d.name}.csv")
            shutil.copyfile(d / "run.json", data / f"{d.name}.json")
            n += 1
    return n


def speed_of(t: np.ndarray, x: np.ndarray, third: int = 3) -> float:
    """Slope of a least-squares line through the ``third``-th third of the samples (3: the
    last third, γC0·t ∈ [200, 300]; 2: the middle one, to show how far V still drifts)."""
    span = t[-1] - t[0]
    k = (t >= t[0] + (third - 1) * span / 3.0 - 1e-12) & (t <= t[0] + third * span / 3.0 + 1e-12)
    return float(np.polyfit(t[k], x[k], 1)[0])


def read_member(path: Path) -> dict[str, np.ndarray]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def table(data: Path = DATA) -> list[dict]:
    """One row per (series, C0): mean V, its standard error, V/v*, λ*·dx, member count."""
    groups: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for p in sorted(data.glob("*_C0=*_e*.csv")):
        series, rest = p.stem.split("_C0=")
        C0 = float(rest.split("_e")[0])
        o = read_member(p)
        t, x = o["t"], o["front_position"]
        groups.setdefault((series, C0), []).append((speed_of(t, x), speed_of(t, x, third=2)))
    rows = []
    for (series, C0), vs in sorted(groups.items()):
        v, vm = np.array(vs).T
        se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else math.nan
        vs_ = v_star(C0)
        lam_dx = math.sqrt(PAPER["gamma"] * C0 / PAPER["D_B"]) * DX
        rows.append({
            "series": series, "C0": C0, "n": int(v.size), "V": float(v.mean()), "V_se": se,
            "v_star": vs_, "V_over_vstar": float(v.mean()) / vs_,
            "V_over_vstar_se": se / vs_, "V_mid_over_vstar": float(vm.mean()) / vs_,
            "lambda_dx": lam_dx,
        })  # fmt: skip
    return rows


def write_table(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def plot(rows: list[dict], data: Path, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    marks = {"snb": ("s", "sNB, D = 0.1"), "nb": ("o", "NB (no noise), D = 0.1"),
             "ddb": ("^", "sNB, D = D_B")}  # fmt: skip
    colour = {"snb": "C0", "nb": "C1", "ddb": "C2"}
    for series, (m, label) in marks.items():
        rs = [r for r in rows if r["series"] == series]
        if not rs:
            continue
        c0 = np.array([r["C0"] for r in rs])
        v = np.array([r["V"] for r in rs]) / (2 * math.sqrt(PAPER["D_B"]))
        se = np.nan_to_num(np.array([r["V_se"] for r in rs])) / (2 * math.sqrt(PAPER["D_B"]))
        a.errorbar(c0, v, yerr=se, fmt=m, label=label, capsize=2, color=colour[series])
    c = np.geomspace(0.2, 20, 50)
    a.plot(c, np.sqrt(c), "k-", lw=0.8, label=r"mean field $\sqrt{C_0}$")
    unresolved = 1.0 / (DX**2 / PAPER["D_B"])  # λ*·dx = 1
    a.axvspan(unresolved, 20, color="0.9", label=r"$\lambda^* dx > 1$")
    a.set(xscale="log", yscale="log", xlabel="C0", ylabel=r"$V / 2\sqrt{D_B}$",
          title="front speed (L_x = 5, dx = 0.01)")  # fmt: skip
    a.legend(fontsize=8)
    for p in sorted(data.glob("*_C0=1_e00.csv")):
        o = read_member(p)
        series = p.stem.split("_C0=")[0]
        b.plot(o["t"][1:], o["speed"][1:] / v_star(1.0), label=marks[series][1], lw=0.9,
               color=colour[series])  # fmt: skip
    b.axhline(1.0, color="k", lw=0.8)
    b.set(xlabel="t", ylabel="V(t) / v*", title="C0 = 1, member 0", ylim=(0, 1.2))
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def analyse(data: Path = DATA, figures: Path = FIGURES) -> list[dict]:
    rows = table(data)
    if not rows:
        sys.exit(f"no member data in {data}")
    write_table(rows, data / "table.csv")
    plot(rows, data, figures / "snb_speed.png")
    for r in rows:
        print(f"{r['series']:4s} C0={r['C0']:<5g} n={r['n']} V={r['V']:.4g} ± {r['V_se']:.2g}  "
              f"V/v*={r['V_over_vstar']:.3f} (middle third {r['V_mid_over_vstar']:.3f})  "
              f"λ*dx={r['lambda_dx']:.2f}")  # fmt: skip
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--full", action="store_true", help="run (or resume) every member")
    p.add_argument("--collect", action="store_true", help="copy finished members' data")
    p.add_argument("--analyse", action="store_true", help="table and figure from the data")
    p.add_argument("--runs", type=Path, default=Path("runs/snb_speed"), help="member folders")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seeds", type=int, default=None, help="grow the noisy series to N seeds")
    a = p.parse_args(argv)
    if a.full:
        run_all(a.runs, a.workers, a.seeds)
    if a.collect:
        print(f"collected {collect(a.runs)} members into {DATA}")
    if a.analyse:
        analyse()


if __name__ == "__main__":
    main()
