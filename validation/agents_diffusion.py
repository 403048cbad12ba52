r"""Agent-based colonies against the nutrient diffusivity D at C0 = 100 (paper Fig. 4).

Same set-up as `validation.agents_nutrient` (Table I, line inoculum, periodic box), an ensemble
of seeds per D through `pdebact.sweep`. Measured against time, mean ± standard error: the cell
number density n_c = N/A_C (Fig. 4b), the covered area A_C (Fig. 4c), the total nutrient
(Fig. 4d) and the speed V = (1/(2 L_x)) dA_C/dt (Fig. 4e); the colonies at the end (Fig. 4a).

The paper: with D = 1 only the cells at the frontier grow (a slow colony at nearly constant
speed, that eventually covers a larger area); with D ≥ 50 the nutrient consumed inside the
colony is replenished from around it, cells in the interior keep dividing, the colony fills
densely and the nutrient is depleted rapidly, with a sharp rise of the front speed.

Run: ``python -m validation.agents_diffusion --quick`` (30 × 120 µm box, 30 h, D = 1, 200,
2 seeds), ``--medium`` (40 × 400 µm to 90 h, D = 1, 50, 100, 200, 2 seeds) or ``--full``
(200 × 400 µm, 3 seeds; many hours).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import pdebact

from .agents_nutrient import base_scene, colony_panel
from .common import agent_size_args, out_dir, read_table, write_csv

QUICK = {"Lx": 30.0, "Ly": 120.0, "t_end": 30.0, "D": [1.0, 200.0], "seeds": 2}
#: the paper's L_y and time in a narrower box (the fronts are planar on average)
MEDIUM = {"Lx": 40.0, "Ly": 400.0, "t_end": 90.0, "D": [1.0, 50.0, 100.0, 200.0], "seeds": 2}
FULL = {"Lx": 200.0, "Ly": 400.0, "t_end": 90.0, "D": [1.0, 50.0, 100.0, 200.0], "seeds": 3}
COLUMNS = ("cell_density", "covered_area", "nutrient_total", "speed", "n_cells")


def run(quick: bool = True, out=None, workers: int | None = None, size: str | None = None) -> dict:
    """Run the D ensemble; write ``agents_diffusion.csv`` (curves) and PNGs."""
    size_name = size or ("quick" if quick else "full")
    size = {"quick": QUICK, "medium": MEDIUM, "full": FULL}[size_name]
    out = out_dir(out)
    scene = base_scene(size["Lx"], size["Ly"], size["t_end"], C0=100.0)
    folder = out / f"agents_diffusion_{size_name}"
    res = pdebact.sweep(scene, vary={"effects.nutrient_diffusion.D": size["D"]},
                        ensemble=size["seeds"], out=folder, workers=workers,
                        progress=False)  # fmt: skip
    if not res.ok:
        bad = "; ".join(f"{m.name}: {m.error}" for m in res.failed)
        raise RuntimeError(f"agent members failed: {bad}")
    curves, rows = {}, []
    for p, D in enumerate(size["D"]):
        ms = [m for m in res.members if m.point == p]
        obs = [read_table(m.path / "observables.csv") for m in ms]
        t = obs[0]["t"]
        cv = {"t": t, "first": ms[0].path}
        for k in COLUMNS:
            a = np.array([o[k] for o in obs])
            cv[k] = (a.mean(axis=0), a.std(axis=0, ddof=1) / np.sqrt(len(obs)))
        curves[D] = cv
        for i, ti in enumerate(t):
            row = {"D": D, "t": ti, "n": len(obs)}
            for k in COLUMNS:
                row[k] = float(cv[k][0][i])
                row[k + "_se"] = float(cv[k][1][i])
            rows.append(row)
    write_csv(out / "agents_diffusion.csv", rows)
    _plot(out, curves, size)
    return {"curves": curves, "size": size, "rows": rows}


def _plot(out: Path, curves, size) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    Ds = list(curves)
    fig = plt.figure(figsize=(1.6 * len(Ds) + 8.0, 4.6))
    grid = fig.add_gridspec(2, len(Ds) + 2, width_ratios=[1.0] * len(Ds) + [2.5, 2.5])
    for i, D in enumerate(Ds):
        colony_panel(fig.add_subplot(grid[:, i]), curves[D]["first"], size["Lx"], size["Ly"],
                     f"D = {D:g} µm²/h")  # fmt: skip
    panels = [("cell_density", "n_c (1/µm²)"), ("covered_area", "A_C (µm²)"),
              ("nutrient_total", "total nutrient"), ("speed", "V (µm/h)")]  # fmt: skip
    for j, (key, label) in enumerate(panels):
        ax = fig.add_subplot(grid[j // 2, len(Ds) + j % 2])
        for D in Ds:
            cv = curves[D]
            m, se = cv[key]
            ax.plot(cv["t"] * 0.1, m, label=f"D = {D:g}")
            ax.fill_between(cv["t"] * 0.1, m - se, m + se, alpha=0.25)
        ax.set_xlabel("t k_div", fontsize=8)
        ax.set_ylabel(label, fontsize=8)
        ax.tick_params(labelsize=7)
        if j == 0:
            ax.legend(fontsize=7)
    fig.suptitle(f"C0 = 100: colonies against the nutrient diffusivity (paper Fig. 4), "
                 f"t = {size['t_end']:g} h")  # fmt: skip
    fig.tight_layout()
    fig.savefig(out / "agents_diffusion.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    args, name = agent_size_args(__doc__.splitlines()[0], MEDIUM)
    result = run(out=args.out, size=name)
    for D, cv in result["curves"].items():
        fin = {k: (cv[k][0][-1], cv[k][1][-1]) for k in COLUMNS}
        print(
            f"D={D:<5g} at t = {cv['t'][-1]:g} h: "
            + "  ".join(f"{k}={m:.4g} ± {se:.2g}" for k, (m, se) in fin.items())
        )
