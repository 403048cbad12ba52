r"""Front speed against C0 for the four continuum models (paper Fig. velocity).

Mean field (NB, NBNL): planar fronts in a strip, measured speed against the pulled-front theory
:math:`v^* = 2\sqrt{\gamma D_B C_0}` (NB) and :math:`2 C_0\sqrt{\gamma D_B}` (NBNL), each less
Bramson's lag over the measuring window. Stochastic (sNB, sNBNL): the paper's parameters
(D_B = 5e-4, D = 0.1, γ = 1, μ = 0.05, lattice noise) on a reduced plate, ensemble mean ± standard
error over seeds; noise slows the front most at small C0, where the number of bacteria in the
leading edge is smallest.

Each stochastic row also has the speed of the mean-field front of the same plate
(``v_mean_field``): on the quick plate (dx = 0.02, λ*dx ≈ 0.3–0.9) the lattice and the
transient slow that front to 0.14–0.7 v*, so the noise is measured against it, not against v*.

Run: ``python -m validation.front_speed --quick`` (≈ 6 min) or ``--full`` (paper-like sizes).
"""

from __future__ import annotations

import numpy as np

import pdebact
from pdebact import theory

from .common import PAPER, out_dir, paper_scene, parser, strip_scene, write_csv


def mean_field(C0s, nonlinear: bool, quick: bool) -> list[dict]:
    """NB or NBNL speeds in a strip at D_B = 1 (resolved: λ*·dx = 0.25)."""
    rows = []
    for C0 in C0s:
        lam = theory.decay_rate(1.0, 1.0, C0, nonlinear=nonlinear)
        v_star = theory.pulled_front_speed(1.0, 1.0, C0, nonlinear=nonlinear)
        dx = 0.25 / lam
        dt = 0.05 / (C0 if not nonlinear else max(C0, 1.0))
        t_end = (20.0 if quick else 60.0) / C0
        Ly = v_star * t_end + 30.0 / lam
        sc = strip_scene(1.0, C0, dx, dt, t_end, Ly, nonlinear=nonlinear, b=5.0 / lam,
                         every=t_end / 80)  # fmt: skip
        o = pdebact.run(sc).observables
        v = theory.fit_speed(o["t"], o["front_position"], t_end / 2, t_end)
        rows.append({
            "model": "NBNL" if nonlinear else "NB", "C0": C0, "speed": v, "speed_se": 0.0, "n": 1,
            "v_star": v_star, "v_bramson": theory.bramson_mean_speed(v_star, lam, t_end / 2, t_end),
            "v_mean_field": v,
        })  # fmt: skip
    return rows


def plate_mean_field_speed(C0: float, nonlinear: bool, L: float, n: int, t_end: float) -> float:
    """The mean-field front of the same plate (noise off): planar, so one column of it (same
    dy, dt, initial condition) is the whole plate's front, solved directly
    (`pdebact.solvers.spectral`)."""
    data = paper_scene(C0, nonlinear, L, n, t_end, seed=0).to_dict()
    del data["effects"]["noise"]
    data["domain"].update(Lx=L / n, nx=1)
    o = pdebact.run(pdebact.scene_from_dict(data)).observables
    return theory.fit_speed(o["t"], o["front_position"], t_end / 2, t_end)


def stochastic(C0s, nonlinear: bool, quick: bool, seeds: int) -> list[dict]:
    """sNB or sNBNL ensemble speeds with the paper's parameters on a reduced plate, and the
    mean-field speed of the same plate (``v_mean_field``)."""
    L, n = (2.0, 100) if quick else (10.0, 500)
    rows = []
    for C0 in C0s:
        v_star = theory.pulled_front_speed(1.0, PAPER["D_B"], C0, nonlinear=nonlinear)
        t_end = min(0.6 * L / v_star, 80.0 if quick else 400.0)
        speeds = []
        for s in range(seeds):
            sc = paper_scene(C0, nonlinear, L, n, t_end, seed=100 + s)
            o = pdebact.run(sc).observables
            speeds.append(theory.fit_speed(o["t"], o["front_position"], t_end / 2, t_end))
        sp = np.array(speeds)
        rows.append({
            "model": "sNBNL" if nonlinear else "sNB", "C0": C0, "speed": float(sp.mean()),
            "speed_se": float(sp.std(ddof=1) / np.sqrt(sp.size)) if sp.size > 1 else float("nan"),
            "n": int(sp.size), "v_star": v_star, "v_bramson": float("nan"),
            "v_mean_field": plate_mean_field_speed(C0, nonlinear, L, n, t_end),
        })  # fmt: skip
    return rows


def run(quick: bool = True, out=None) -> list[dict]:
    out = out_dir(out)
    C0s = [0.5, 1.0, 2.0, 4.0] if quick else [0.25, 0.5, 1.0, 2.0, 4.0, 8.0]
    rows = mean_field(C0s, False, quick) + mean_field(C0s, True, quick)
    seeds = 4 if quick else 8
    rows += stochastic(C0s, False, quick, seeds) + stochastic(C0s, True, quick, seeds)
    write_csv(out / "front_speed.csv", rows)
    _plot(out, rows)
    return rows


def _plot(out, rows) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, (mf, st, label) in zip(axes, (("NB", "sNB", "√C0"), ("NBNL", "sNBNL", "C0")),
                                   strict=True):  # fmt: skip
        for model, marker in ((mf, "o"), (st, "s")):
            rs = [r for r in rows if r["model"] == model]
            c0 = np.array([r["C0"] for r in rs])
            v = np.array([r["speed"] / r["v_star"] for r in rs])
            se = np.array([r["speed_se"] / r["v_star"] for r in rs])
            ax.errorbar(c0, v, yerr=np.nan_to_num(se), fmt=marker, label=f"{model} / v*")
            if model == mf:
                vb = np.array([r["v_bramson"] / r["v_star"] for r in rs])
                ax.plot(c0, vb, "kx", label="v* less Bramson lag (same window)")
        ax.axhline(1.0, color="k", lw=0.8, label=f"mean field, v* ∝ {label}")
        ax.set_xscale("log")
        ax.set_xlabel("C0")
        ax.set_ylabel("V / v*")
        ax.legend()
    fig.tight_layout()
    fig.savefig(out / "front_speed.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    args = parser(__doc__.splitlines()[0]).parse_args()
    for r in run(quick=not args.full, out=args.out):
        print(f"{r['model']:6s} C0={r['C0']:<5g} V={r['speed']:.4g} ± {r['speed_se']:.2g}  "
              f"v*={r['v_star']:.4g}  V/v*={r['speed'] / r['v_star']:.3f}")  # fmt: skip
