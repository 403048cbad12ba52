r"""The agent colonies at the paper's size: Figs. 1–3 (colonies, speed, roughness against C0).

Table I parameters, D = 1 µm²/h, the paper's line inoculum (300 cells on y = L_y/2 across
L_x = 200 µm, 1.5 cells per µm), a 1 µm nutrient grid, a periodic box, run to t k_div = 9
(90 h) with a sample every hour, for C0 = 10, 50, 100, 200, 300, 400 and several seeds.

The box is the paper's 200 × 400 µm where the fronts stay inside it to 90 h (C0 ≤ 50: they move
≤ 0.3 µm/h), and taller where they would reach the periodic seam before (`box_height`: the
medium-size fronts ran 3.0 µm/h at C0 = 100 and ≈ 4.7 µm/h from C0 = 200 on), so that the
observables never measure the box: the model stops a member whose colony reaches the seam, and
the tables count it as missing. The paper's normalisations use its L_y = 400 µm whatever the
box: σ_f/L_y (Fig. 3) and V/(L_y k_div) (Fig. 2), with V = (1/(2 L_x)) dA_C/dt (two fronts) over
the last third of the run (`validation.agents_nutrient.member_measures`).

Measured per C0 (mean ± standard error over the seeds): V and σ_f at t k_div = 9, the slopes of
σ_f(t) over the second and the last quarter of the run (equal for the paper's linear growth at
C0 ≤ 200), the cells and their density
N/A_C; V(t) and σ_f(t) curves; the colony of the first seed at the end (Fig. 1). The fit
V = α (1 − C*/C0)^{3/4} uses only C0 above C* (`validation.agents_cstar.fit_above_threshold`).

Members are ordinary run folders under ``--runs`` (checkpointed: the same command resumes what
was interrupted and skips what is finished). ``--collect`` copies each finished member's
``observables.csv`` and ``run.json`` into ``validation/data/agents_paper/``, and the first
seed's final colony as ``colony_C0=…_e00.npz`` (cell centres, angles and lengths, float32, and
the nutrient on a 2 µm grid, float16) for the figure; the analysis reads only those, so that
``tests/validation/test_agents_paper_data.py`` recomputes the committed tables. A C0 enters the
tables with ``MIN_SEEDS`` finished members (its V needs a standard error); until then its
members wait in ``validation/data/agents_paper/pending/``, which the analysis does not read, and
a member committed there or in the tables is not run again (a later session runs only the
missing seeds).

Run (hours on 2 cores; cheapest first, pass by pass)::

    python -m validation.agents_paper --full --runs runs/agents_paper --workers 2 [--C0 10 50]
    python -m validation.agents_paper --collect --runs runs/agents_paper
    python -m validation.agents_paper --analyse --markdown
"""

from __future__ import annotations

import csv
import math
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from .agents_cstar import fit_above_threshold, vstar_law
from .agents_nutrient import base_scene, member_measures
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

DATA = HERE / "data" / "agents_paper"
#: members of a C0 with fewer than `MIN_SEEDS` finished members (module docstring)
PENDING = DATA / "pending"
FIGURES = HERE / "figures"
LX = 200.0  # the paper's L_x (µm)
LY_PAPER = 400.0  # the paper's L_y, its normalisation of V and σ_f (µm)
T_END = 90.0  # t k_div = 9
SAMPLES = 90
K_DIV = 0.1  # Table I, 1/h
C0S = (10.0, 50.0, 100.0, 200.0, 300.0, 400.0)
SEEDS = 3
#: the finished members a C0 needs to enter the tables (two give a standard error)
MIN_SEEDS = 2
#: the thinning of the nutrient field kept with a committed colony (grid cells per side)
NUTRIENT_STRIDE = 2


def box_height(C0: float) -> float:
    """L_y of a member (µm): the paper's 400 where the fronts run ≤ 0.3 µm/h (C0 ≤ 50); 600 at
    C0 ≤ 100 (medium-size fronts ≤ 3.1 µm/h, ≤ 280 µm in 90 h from the inoculum at L_y/2);
    1000 above (≈ 4.7 µm/h, ≤ 425 µm)."""
    if C0 <= 50.0:
        return LY_PAPER
    return 600.0 if C0 <= 100.0 else 1000.0


def member_scene(C0: float, seed: int):
    """The scene of one member (module docstring)."""
    return base_scene(LX, box_height(C0), T_END, C0=C0, samples=SAMPLES, seed=seed)


def members(seeds: int = SEEDS, C0s=C0S) -> list[tuple[float, int, int]]:
    """(C0, ensemble index, seed) of every member, pass by pass (ensemble index), the cheaper
    (smaller C0) first within a pass."""
    from pdebact.runs.sweep import member_seeds

    ss = member_seeds(base_scene(LX, LY_PAPER, T_END).seed, seeds)
    return [(C0, e, ss[e]) for e in range(seeds) for C0 in sorted(C0s)]


def folder(runs: Path, C0: float, e: int) -> Path:
    return runs / f"C0={C0:g}_e{e:02d}"


def _run_member(C0: float, e: int, seed: int, runs: str) -> tuple[str, float, str]:
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    out = folder(Path(runs), C0, e)
    return (str(out), *run_member(out, lambda: member_scene(C0, seed)))


def committed(data: Path = DATA) -> set[str]:
    """Names of the members whose data is committed, in the tables or pending."""
    return committed_members(data, "C0=*_e*")


def run_all(runs: Path, workers: int, seeds: int, C0s=C0S) -> None:
    """Run (or resume) every member not committed yet (`committed`)."""
    runs.mkdir(parents=True, exist_ok=True)
    done = committed()
    todo = [(c, e, seed, str(runs)) for c, e, seed in members(seeds, C0s)
            if folder(runs, c, e).name not in done]  # fmt: skip
    run_members(_run_member, todo, workers, runs)


def _parse(stem: str) -> float:
    return float(stem.split("C0=")[1].split("_e")[0])


def save_colony(member: Path, C0: float, path: Path) -> None:
    """The final colony of a finished member folder, small enough to commit (module docstring)."""
    with open(member / "final_cells.csv") as fh:
        cells = np.array([[float(v) for v in r.values()] for r in csv.DictReader(fh)])
    ck = np.load(member / "checkpoint.npz", allow_pickle=False)
    ny, nx = int(round(box_height(C0))), int(round(LX))
    c = np.asarray(ck["c"]).reshape(ny, nx)[::NUTRIENT_STRIDE, ::NUTRIENT_STRIDE]
    cells = cells.reshape(-1, 4).astype(np.float32)
    np.savez_compressed(path, x=cells[:, 0], y=cells[:, 1], theta=cells[:, 2],
                        length=cells[:, 3], c=c.astype(np.float16))  # fmt: skip


def _member_files(where: Path, name: str) -> list[Path]:
    return [p for p in (where / f"{name}.csv", where / f"{name}.json",
                        where / f"colony_{name}.npz") if p.is_file()]  # fmt: skip


def collect(runs: Path, data: Path = DATA) -> int:
    """Copy each finished member's data into ``data``, and the first seed's colony; then place
    every C0 with fewer than `MIN_SEEDS` members in ``data/pending`` and every other C0 in
    ``data`` (module docstring)."""
    n = collect_members(runs, data, "C0=*_e*")
    for d in sorted(runs.glob("C0=*_e00")):
        if (d / "run.json").is_file() and (d / "final_cells.csv").is_file():
            save_colony(d, _parse(d.name), data / f"colony_{d.name}.npz")
    pending = data / "pending"
    by_c0: dict[float, list[str]] = {}
    for name in committed(data):
        by_c0.setdefault(_parse(name), []).append(name)
    for names in by_c0.values():
        dest = data if len(names) >= MIN_SEEDS else pending
        dest.mkdir(exist_ok=True)
        for name in names:
            for where in (data, pending):
                if where != dest:
                    for p in _member_files(where, name):
                        shutil.move(p, dest / p.name)
    return n


def ensembles(data: Path = DATA) -> dict[float, list[dict[str, np.ndarray]]]:
    """The committed members grouped by C0, in member order."""
    out: dict[float, list[dict[str, np.ndarray]]] = {}
    for p in sorted(data.glob("C0=*_e*.csv")):
        out.setdefault(_parse(p.stem), []).append(read_table(p))
    return dict(sorted(out.items()))


def roughening(o: dict[str, np.ndarray]) -> dict[str, float]:
    """How σ_f(t) grows: its least-squares slopes (µm/h) over the second and the last quarter
    of the run (equal for linear growth, the paper's for C0 ≤ 200; the last near 0 where σ_f
    saturates)."""
    t, s = o["t"], o["roughness"]
    T = t[-1]

    def slope(a: float, b: float) -> float:
        k = (t >= a * T - 1e-9) & (t <= b * T + 1e-9)
        return float(np.polyfit(t[k], s[k], 1)[0])

    return {"roughness_slope_q2": slope(0.25, 0.5), "roughness_slope_q4": slope(0.75, 1.0)}


def table(data: Path = DATA) -> list[dict]:
    """One row per C0: the measures at the end (mean ± SE over seeds), how σ_f grows
    (`roughening`), and the paper's normalisations V/(L_y k_div), σ_f/L_y with L_y = 400 µm."""
    rows = []
    for C0, ms in ensembles(data).items():
        Ly = box_height(C0)
        meas = [member_measures(o, LX, Ly) | roughening(o) for o in ms]
        row: dict = {"C0": C0, "Ly": Ly, "n": len(ms)}
        for key in meas[0]:
            row[key], row[key + "_se"] = mean_se([m[key] for m in meas])
        row["speed_over_Ly_kdiv"] = row["speed"] / (LY_PAPER * K_DIV)
        row["roughness_over_Ly"] = row["roughness"] / LY_PAPER
        rows.append(row)
    return rows


def fit(rows: list[dict]) -> dict[str, float]:
    """V = α (1 − C*/C0)^{3/4} fitted to the C0 above C* (`fit_above_threshold`)."""
    return fit_above_threshold([r["C0"] for r in rows], [r["speed"] for r in rows],
                               [r["speed_se"] for r in rows])  # fmt: skip


#: a fit whose χ² (residuals in units of the seeds' standard errors) is this improbable or less
#: is rejected: the law does not describe the points, and its C* and α are not shown
FIT_P_MIN = 1e-3


def fit_rejected(f: dict[str, float]) -> bool:
    """Whether the law is rejected by its own χ²: probability of a χ² at least as large, with
    ``points − 2`` degrees of freedom, below `FIT_P_MIN` (no fit at all counts as rejected)."""
    from scipy.stats import chi2

    if not math.isfinite(f["cstar"]):
        return True
    dof = max(int(f["points"]) - 2, 1)
    return bool(chi2.sf(f["reduced_chi2"] * dof, dof) < FIT_P_MIN)


def curves(data: Path = DATA) -> dict[float, dict[str, np.ndarray]]:
    """Per C0, the ensemble mean and SE of σ_f(t), V(t) = (1/(2 L_x)) dA_C/dt (centred
    differences of the samples) and n_cells(t), on the samples common to every member."""
    out = {}
    for C0, ms in ensembles(data).items():
        n = min(o["t"].size for o in ms)
        t = ms[0]["t"][:n]
        cv: dict[str, np.ndarray] = {"t": t}
        speed = [np.gradient(o["covered_area"][:n], t) / (2.0 * LX) for o in ms]
        for key, arrs in (("roughness", [o["roughness"][:n] for o in ms]), ("speed", speed),
                          ("n_cells", [o["n_cells"][:n] for o in ms])):  # fmt: skip
            a = np.array(arrs)
            cv[key] = a.mean(axis=0)
            cv[key + "_se"] = (a.std(axis=0, ddof=1) / math.sqrt(len(a)) if len(a) > 1
                               else np.full(n, np.nan))  # fmt: skip
        out[C0] = cv
    return out


#: the zoomed panels of the colony figure: this far below and above the upper front (µm)
ZOOM = (40.0, 10.0)


def _colony_panel(ax, path: Path, C0: float, zoom: bool = False, note: str = "") -> None:
    """The first seed's colony over its nutrient: the whole box, or (``zoom``) a band of the
    full width round the mean upper front (`ZOOM`); ``note`` goes into the title."""
    from matplotlib.collections import PolyCollection

    from pdebact.io.pictures import capsule_outlines
    from pdebact.models.agent_observables import bin_front_heights

    z = np.load(path)
    Ly = box_height(C0)
    ax.imshow(z["c"].astype(float), origin="lower", extent=(0, LX, 0, Ly), cmap="Greys_r",
              interpolation="nearest", vmin=0.0, vmax=C0)  # fmt: skip
    if z["x"].size:
        polys = capsule_outlines(*(z[k].astype(float) for k in ("x", "y", "theta", "length")),
                                 1.0)  # fmt: skip
        ax.add_collection(PolyCollection(polys, facecolors="tab:orange", edgecolors="k",
                                         linewidths=0.1))  # fmt: skip
    ax.set_xlim(0, LX)
    if zoom:
        upper = z["y"] > 0.5 * Ly
        h = bin_front_heights(z["x"][upper].astype(float), z["y"][upper].astype(float), LX, 1.0)
        front = float(np.nanmean(h)) if np.isfinite(h).any() else 0.5 * Ly
        ax.set_ylim(front - ZOOM[0], front + ZOOM[1])
        ax.set_title(f"C0 = {C0:g}: upper front", fontsize=9)
    else:
        ax.set_ylim(0, Ly)
        size = "" if Ly == LY_PAPER else f"L_y = {Ly:g}"
        extra = ", ".join(x for x in (size, note) if x)
        ax.set_title(f"C0 = {C0:g}" + (f" ({extra})" if extra else ""), fontsize=9)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def plot(rows: list[dict], data: Path, figures: Path) -> None:
    """``agents_paper_colonies.png`` (Fig. 1) and ``agents_paper.png`` (Figs. 2, 3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    # a picture needs one seed: the pending colonies are shown too, marked
    pending = data / "pending"
    cols = sorted([(p, "") for p in data.glob("colony_C0=*_e00.npz")]
                  + [(p, "1 seed, pending") for p in pending.glob("colony_C0=*_e00.npz")],
                  key=lambda pn: _parse(pn[0].stem))  # fmt: skip
    if cols:
        n = len(cols)
        fig = plt.figure(figsize=(max(2.6 * n, 6.0), 7.4))
        grid = fig.add_gridspec(2, n, height_ratios=[3.0, 1.0])
        for i, (p, note) in enumerate(cols):
            _colony_panel(fig.add_subplot(grid[0, i]), p, _parse(p.stem), note=note)
            _colony_panel(fig.add_subplot(grid[1, i]), p, _parse(p.stem), zoom=True)
        fig.suptitle("t k_div = 9 (paper Fig. 1); grey: nutrient")
        fig.tight_layout()
        fig.savefig(figures / "agents_paper_colonies.png", dpi=150)
        plt.close(fig)

    cv = curves(data)
    fig, ax = plt.subplots(1, 4, figsize=(17, 3.9))
    for C0, c in cv.items():
        tk = c["t"] * K_DIV
        for a, key, norm in ((ax[0], "roughness", LY_PAPER),
                             (ax[2], "speed", LY_PAPER * K_DIV)):  # fmt: skip
            m, se = c[key] / norm, np.nan_to_num(c[key + "_se"]) / norm
            a.plot(tk, m, lw=1.0, label=f"C0 = {C0:g}")
            a.fill_between(tk, m - se, m + se, alpha=0.25)
    for C0, c in curves(pending).items() if pending.is_dir() else ():
        for a, key, norm in ((ax[0], "roughness", LY_PAPER),
                             (ax[2], "speed", LY_PAPER * K_DIV)):  # fmt: skip
            a.plot(c["t"] * K_DIV, c[key] / norm, "--", lw=1.0,
                   label=f"C0 = {C0:g} (1 seed, pending)")  # fmt: skip
    ax[0].set(xlabel="t k_div", ylabel="σ_f / L_y", title="roughness (Fig. 3a)")
    ax[2].set(xlabel="t k_div", ylabel="V / (L_y k_div)", title="speed (Fig. 2a)")
    ax[0].legend(fontsize=7)
    c0 = np.array([r["C0"] for r in rows])
    for a, key, norm, name in ((ax[1], "roughness", LY_PAPER, "σ_f / L_y at t k_div = 9 (Fig. 3b)"),
                               (ax[3], "speed", LY_PAPER * K_DIV,
                                "V / (L_y k_div) at t k_div = 9 (Fig. 2b)")):  # fmt: skip
        m = np.array([r[key] for r in rows]) / norm
        se = np.nan_to_num([r[key + "_se"] for r in rows]) / norm
        a.errorbar(c0, m, yerr=se, fmt="o", capsize=2, label="measured")
        a.set(xlabel="C0", title=name)
    f = fit(rows)
    if not fit_rejected(f):
        cc = np.linspace(f["cstar"] * 1.0001, c0.max(), 200)
        ax[3].plot(cc, vstar_law(cc, f["alpha"], f["cstar"]) / (LY_PAPER * K_DIV), "k-", lw=0.9,
                   label=f"fit above C*: C* = {f['cstar']:.3g} ± {f['cstar_se']:.2g}")  # fmt: skip
    ax[3].axvline(192.0, color="k", ls=":", lw=0.8, label="paper's C* = 192")
    ax[3].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(figures / "agents_paper.png", dpi=110)
    plt.close(fig)


def analyse(data: Path = DATA, figures: Path = FIGURES) -> list[dict]:
    rows = table(data)
    if not rows:
        sys.exit(f"no member data in {data}")
    write_csv(data / "table.csv", rows)
    write_csv(data / "fit.csv", [fit(rows)])
    plot(rows, data, figures)
    for r in rows:
        print(f"C0={r['C0']:<5g} L_y={r['Ly']:g} n={r['n']} V={r['speed']:.3g} ± "
              f"{r['speed_se']:.2g} µm/h  σ_f={r['roughness']:.3g} ± {r['roughness_se']:.2g} µm  "
              f"dσ_f/dt={r['roughness_slope_q2']:.3g} / {r['roughness_slope_q4']:.3g} µm/h  "
              f"N={r['n_cells']:.0f}  "
              f"t={r['t_measured']:g} h")  # fmt: skip
    return rows


def markdown(data: Path = DATA) -> str:
    """The table of ``validation/README.md`` from the committed data."""
    rows = table(data)
    out = ["| C0 | box (µm) | seeds | V (µm/h) | V/(L_y k_div) | σ_f (µm) | σ_f/L_y | "
           "dσ_f/dt, 2nd / 4th quarter (µm/h) | cells at 90 h | N/A_C (1/µm²) |",
           "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for r in rows:
        out.append(
            f"| {r['C0']:g} | {LX:g} × {r['Ly']:g} | {r['n']} | "
            f"{plus_minus(r['speed'], r['speed_se'])} | {r['speed_over_Ly_kdiv']:.3g} | "
            f"{plus_minus(r['roughness'], r['roughness_se'])} | {r['roughness_over_Ly']:.3g} | "
            f"{plus_minus(r['roughness_slope_q2'], r['roughness_slope_q2_se'])} / "
            f"{plus_minus(r['roughness_slope_q4'], r['roughness_slope_q4_se'])} | "
            f"{plus_minus(r['n_cells'], r['n_cells_se'], '.0f', '.0f')} | "
            f"{plus_minus(r['cell_density'], r['cell_density_se'])} |"
        )
    f = fit(rows)
    line = (
        f"C* = {plus_minus(f['cstar'], f['cstar_se'])}, "
        f"α = {plus_minus(f['alpha'], f['alpha_se'])} µm/h from {f['points']} points "
        f"(largest residual {f['max_residual']:.2g} µm/h, reduced χ² {f['reduced_chi2']:.3g})"
    )
    out += ["", f"Fit above C*: {line}." if not fit_rejected(f) else
            f"Fit above C* rejected by its χ² (p < {FIT_P_MIN:g}): {line}."]  # fmt: skip
    return "\n".join(out)


def main(argv=None) -> None:
    p = study_parser(__doc__.splitlines()[0], "runs/agents_paper")
    p.add_argument("--seeds", type=int, default=SEEDS)
    p.add_argument("--C0", type=float, nargs="+", default=list(C0S),
                   help="run only these C0 (two commands may then share --runs)")  # fmt: skip
    a = p.parse_args(argv)
    run_study(
        a,
        lambda: run_all(a.runs, a.workers, a.seeds, a.C0),
        lambda: f"collected {collect(a.runs)} members into {DATA}",
        analyse,
        markdown,
    )


if __name__ == "__main__":
    main()
