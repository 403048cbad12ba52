r"""Agent-based colonies against the initial nutrient C0 (paper Figs. 1–3).

Rod-shaped cells (Table I parameters, D = 1 µm²/h) grow from the paper's line inoculum
(1.5 cells per µm on y = L_y/2) in a periodic box; for each C0 an ensemble of seeds runs through
`pdebact.sweep`. Measured per member, as in the paper:

- the colony at the end (Fig. 1: capsules coloured by growth rate over the nutrient);
- the front roughness σ_f(t) (std of the per-bin front heights, bins of width l_d; Fig. 3a) and
  its value at the end against C0 (Fig. 3b), with the slope of a linear fit of σ_f(t) over the
  second half (the paper: σ_f grows linearly in t for C0 ≤ 200);
- the speed V = (1/(2 L_x)) dA_C/dt (A_C the covered area, two fronts; Fig. 2a), and its value
  at the end, the slope of A_C over the last third of the run, against C0 (Fig. 2b) with the
  fit V = α (1 − C*/C0)^{3/4} of Farrell et al. (the paper: C* ≈ 192 at t k_div = 9).

"The end" is ``t_end``, or the first sample at which the colony covers `FILL_LIMIT` of the box
if that comes earlier: a front that reaches the edge of the box stops, and A_C saturates (in the
40 × 400 µm box a C0 = 200 colony fills it at ≈ 75 h), so later samples would measure the box,
not the front. The CSV gives that time as ``t_measured``.

The paper normalises σ_f and V by L_y = 400 µm (and V by k_div); the CSV has both. Ensembles:
mean ± standard error over seeds.

Run: ``python -m validation.agents_nutrient --quick`` (30 × 120 µm box, 30 h, C0 = 10, 100, 400,
2 seeds; ≈ 1.5 min on 2 cores), ``--medium`` (40 × 400 µm: the paper's L_y and time,
t k_div = 9 = 90 h, C0 = 10 … 400, 2 seeds; an hour or two) or ``--full`` (the paper's
200 × 400 µm box, 3 seeds; many hours).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

import pdebact

from .common import agent_size_args, out_dir, read_table, write_csv

QUICK = {"Lx": 30.0, "Ly": 120.0, "t_end": 30.0, "C0": [10.0, 100.0, 400.0], "seeds": 2}
#: the paper's L_y and time in a narrower box (the fronts are planar on average)
MEDIUM = {
    "Lx": 40.0,
    "Ly": 400.0,
    "t_end": 90.0,
    "C0": [10.0, 50.0, 100.0, 200.0, 300.0, 400.0],
    "seeds": 2,
}
FULL = {"Lx": 200.0, "Ly": 400.0, "t_end": 90.0, "C0": [10.0, 50.0, 100.0, 200.0, 300.0, 400.0],
        "seeds": 3}  # fmt: skip


def base_scene(Lx: float, Ly: float, t_end: float, C0: float = 100.0, D: float = 1.0,
               k_c: float = 6.0, samples: int = 30, seed: int | None = None):  # fmt: skip
    """Table I parameters (``k_c`` the consumption rate, 1/h), the paper's line inoculum, a 1 µm
    nutrient grid, ``samples`` rows of observables, no pictures; ``seed`` the scene seed (default
    the built-in scene's)."""
    extra = {} if seed is None else {"scene.seed": seed}
    return pdebact.load_scene("agents-line", overrides={**extra,
        "domain.Lx": Lx, "domain.Ly": Ly, "domain.nx": int(round(Lx)), "domain.ny": int(round(Ly)),
        "initial.n_cells": int(round(1.5 * Lx)), "initial.C0": C0,
        "effects.nutrient_diffusion.D": D, "effects.consumption.k_c": k_c,
        "scene.t_end": t_end, "output.every": t_end / samples, "output.png": False,
    })  # fmt: skip


def late_slope(t: np.ndarray, y: np.ndarray, frac: float) -> float:
    """Least-squares slope of y(t) over the last ``frac`` of the run."""
    keep = t >= t[-1] * (1.0 - frac)
    return float(np.polyfit(t[keep], y[keep], 1)[0])


#: the fraction of the box covered at which a colony's measurements stop (see the docstring)
FILL_LIMIT = 0.8


def member_measures(o: dict[str, np.ndarray], Lx: float, Ly: float) -> dict[str, float]:
    """Speed, roughness and its growth rate, cells and density of one member, at "the end":
    ``t_end`` or the first sample with ``covered_area >= FILL_LIMIT Lx Ly`` (module docstring)."""
    full = np.flatnonzero(o["covered_area"] >= FILL_LIMIT * Lx * Ly)
    end = int(full[0]) if full.size else o["t"].size - 1
    end = max(end, 2)  # at least three samples for the slopes
    t = o["t"][: end + 1]
    return {
        "t_measured": float(t[-1]),
        "speed": late_slope(t, o["covered_area"][: end + 1], 1 / 3) / (2.0 * Lx),
        "roughness": float(o["roughness"][end]),
        "roughness_slope": late_slope(t, o["roughness"][: end + 1], 1 / 2),
        "n_cells": float(o["n_cells"][end]),
        "cell_density": float(o["cell_density"][end]),
    }


def fit_cstar(C0: np.ndarray, V: np.ndarray, se: np.ndarray) -> dict[str, float]:
    r"""Fit V = α max(0, 1 − C*/C0)^{3/4} (weighted least squares); α, C* and their errors."""
    from scipy.optimize import curve_fit

    def model(c, alpha, cstar):
        return alpha * np.clip(1.0 - cstar / c, 0.0, None) ** 0.75

    sigma = np.where(np.isfinite(se) & (se > 0), se, np.nanmax(se[se > 0], initial=1.0))
    p0 = (float(V.max()) * 1.2, 0.5 * float(C0.min()))
    try:
        popt, pcov = curve_fit(model, C0, V, p0=p0, sigma=sigma, absolute_sigma=True,
                               bounds=([0.0, 0.0], [np.inf, float(C0.max())]))  # fmt: skip
    except (RuntimeError, ValueError):
        return {"alpha": np.nan, "alpha_se": np.nan, "cstar": np.nan, "cstar_se": np.nan}
    err = np.sqrt(np.diag(pcov))
    return {"alpha": popt[0], "alpha_se": err[0], "cstar": popt[1], "cstar_se": err[1]}


def run(quick: bool = True, out=None, workers: int | None = None, size: str | None = None) -> dict:
    """Run the C0 ensemble; write ``agents_nutrient.csv``, ``agents_nutrient_fit.csv``, PNGs."""
    size_name = size or ("quick" if quick else "full")
    size = {"quick": QUICK, "medium": MEDIUM, "full": FULL}[size_name]
    out = out_dir(out)
    scene = base_scene(size["Lx"], size["Ly"], size["t_end"])
    folder = out / f"agents_nutrient_{size_name}"
    res = pdebact.sweep(scene, vary={"initial.C0": size["C0"]}, ensemble=size["seeds"],
                        out=folder, workers=workers, progress=False)  # fmt: skip
    if not res.ok:
        bad = "; ".join(f"{m.name}: {m.error}" for m in res.failed)
        raise RuntimeError(f"agent members failed: {bad}")
    Lx, Ly, k_div = size["Lx"], size["Ly"], 0.1
    rows, curves = [], {}
    for p, C0 in enumerate(size["C0"]):
        ms = [m for m in res.members if m.point == p]
        obs = [read_table(m.path / "observables.csv") for m in ms]
        meas = [member_measures(o, Lx, Ly) for o in obs]
        row = {"C0": C0, "n": len(ms)}
        for k in meas[0]:
            v = np.array([m[k] for m in meas])
            row[k] = float(v.mean())
            row[k + "_se"] = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else np.nan
        row["speed_over_Ly_kdiv"] = row["speed"] / (Ly * k_div)
        row["roughness_over_Ly"] = row["roughness"] / Ly
        rows.append(row)
        curves[C0] = {"t": obs[0]["t"], **{
            k: (np.mean([o[k] for o in obs], axis=0),
                np.std([o[k] for o in obs], axis=0, ddof=1) / np.sqrt(len(obs)))
            for k in ("roughness", "speed", "covered_area", "n_cells")
        }, "first": ms[0].path}  # fmt: skip
    C0s = np.array([r["C0"] for r in rows])
    fit = fit_cstar(C0s, np.array([r["speed"] for r in rows]),
                    np.array([r["speed_se"] for r in rows]))  # fmt: skip
    write_csv(out / "agents_nutrient.csv", rows)
    write_csv(out / "agents_nutrient_fit.csv", [fit])
    _plot(out, rows, curves, fit, size)
    return {"rows": rows, "fit": fit, "curves": curves, "size": size}


def colony_panel(ax, member: Path, scene_Lx: float, scene_Ly: float, title: str) -> None:
    """The final colony of a member folder: capsules over the nutrient (as `pdebact render`)."""
    from matplotlib.collections import PolyCollection

    from pdebact.io.pictures import capsule_outlines

    with open(member / "final_cells.csv") as fh:
        cells = np.array([[float(v) for v in r.values()] for r in csv.DictReader(fh)])
    ck = np.load(member / "checkpoint.npz", allow_pickle=False)
    nx, ny = int(round(scene_Lx)), int(round(scene_Ly))
    c = np.asarray(ck["c"]).reshape(ny, nx)
    ax.imshow(c, origin="lower", extent=(0, scene_Lx, 0, scene_Ly), cmap="Greys_r",
              interpolation="nearest")  # fmt: skip
    if cells.size:
        polys = capsule_outlines(cells[:, 0], cells[:, 1], cells[:, 2], cells[:, 3], 1.0)
        ax.add_collection(PolyCollection(polys, facecolors="tab:orange", edgecolors="k",
                                         linewidths=0.2))  # fmt: skip
    ax.set_title(title, fontsize=9)
    ax.set_xlim(0, scene_Lx)
    ax.set_ylim(0, scene_Ly)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def _plot(out: Path, rows, curves, fit, size) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    C0s = [r["C0"] for r in rows]
    fig, axes = plt.subplots(1, len(C0s), figsize=(2.2 * len(C0s), 4.2))
    for ax, C0 in zip(np.atleast_1d(axes), C0s, strict=True):
        colony_panel(ax, curves[C0]["first"], size["Lx"], size["Ly"],
                     f"C0 = {C0:g}, t = {size['t_end']:g} h")  # fmt: skip
    fig.suptitle("colonies against C0 (paper Fig. 1); grey: nutrient")
    fig.tight_layout()
    fig.savefig(out / "agents_nutrient_colonies.png", dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(1, 4, figsize=(16, 3.8))
    for C0 in C0s:
        cv = curves[C0]
        t = cv["t"] * 0.1
        for a, key in ((ax[0], "roughness"), (ax[2], "speed")):
            m, se = cv[key]
            a.plot(t, m, label=f"C0 = {C0:g}")
            a.fill_between(t, m - se, m + se, alpha=0.25)
    ax[0].set(xlabel="t k_div", ylabel="σ_f (µm)", title="roughness (Fig. 3a)")
    ax[2].set(xlabel="t k_div", ylabel="V (µm/h)", title="speed (Fig. 2a)")
    ax[0].legend(fontsize=8)
    c = np.array(C0s)
    r_m = np.array([r["roughness"] for r in rows])
    r_se = np.nan_to_num([r["roughness_se"] for r in rows])
    ax[1].errorbar(c, r_m, yerr=r_se, fmt="o")
    ax[1].set(xlabel="C0", ylabel="σ_f at the end (µm)", title="roughness vs C0 (Fig. 3b)")
    v_m = np.array([r["speed"] for r in rows])
    v_se = np.nan_to_num([r["speed_se"] for r in rows])
    ax[3].errorbar(c, v_m, yerr=v_se, fmt="o", label="measured")
    if np.isfinite(fit["cstar"]):
        cc = np.linspace(c.min(), c.max(), 200)
        ax[3].plot(
            cc,
            fit["alpha"] * np.clip(1 - fit["cstar"] / cc, 0, None) ** 0.75,
            "k-",
            label=f"α(1 − C*/C0)^¾, C* = {fit['cstar']:.3g} ± {fit['cstar_se']:.2g}",
        )
    ax[3].set(xlabel="C0", ylabel="V at the end (µm/h)", title="speed vs C0 (Fig. 2b)")
    ax[3].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "agents_nutrient.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    args, name = agent_size_args(__doc__.splitlines()[0], MEDIUM)
    result = run(out=args.out, size=name)
    for r in result["rows"]:
        print(f"C0={r['C0']:<5g} V={r['speed']:.3g} ± {r['speed_se']:.2g} µm/h  "
              f"σ_f={r['roughness']:.3g} ± {r['roughness_se']:.2g} µm  "
              f"dσ_f/dt={r['roughness_slope']:.3g} ± {r['roughness_slope_se']:.2g} µm/h  "
              f"N={r['n_cells']:.0f}")  # fmt: skip
    f = result["fit"]
    print(
        f"fit V = α(1 − C*/C0)^(3/4): α = {f['alpha']:.3g} ± {f['alpha_se']:.2g}, "
        f"C* = {f['cstar']:.3g} ± {f['cstar_se']:.2g} (paper: C* ≈ 192)"
    )
