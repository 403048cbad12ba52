r"""Front roughness against time (paper Fig. stats): growth exponents of sNB and sNBNL fronts.

sNB: the paper finds :math:`\sigma_h(t) \sim t^{1/3}` (KPZ growth exponent β = 1/3) and a collapse
of :math:`\sigma_h C_0^{1/3}`; sNBNL: :math:`\sigma_h \sim t` (β = 1) at small C0 and saturation at
large C0. This script runs an ensemble per C0 with the paper's parameters (D_B = 5e-4, D = 0.1,
γ = 1, μ = 0.05, lattice noise) on a reduced plate, fits β to log σ_h against log t for each
member over the late half of the run, and reports the ensemble mean ± standard error of β.

Run: ``python -m validation.roughness --quick`` (≈ 2 min) or ``--full``.
"""

from __future__ import annotations

import numpy as np

import pdebact

from .common import out_dir, paper_scene, parser, write_csv


def member(C0: float, nonlinear: bool, L: float, n: int, t_end: float, seed: int):
    return pdebact.run(paper_scene(C0, nonlinear, L, n, t_end, seed)).observables


def growth_exponent(t: np.ndarray, sigma: np.ndarray, t1: float) -> float:
    """Least-squares slope of log σ_h against log t over t >= t1 (σ_h > 0)."""
    m = (t >= t1) & (sigma > 0)
    return float(np.polyfit(np.log(t[m]), np.log(sigma[m]), 1)[0])


def run(quick: bool = True, out=None) -> list[dict]:
    out = out_dir(out)
    L, n, t_end, seeds = (2.0, 100, 60.0, 3) if quick else (10.0, 500, 400.0, 8)
    rows, curves = [], {}
    for model, nonlinear, C0s in (("sNB", False, (0.5, 1.0, 2.0)),
                                  ("sNBNL", True, (0.5, 1.0, 4.0))):  # fmt: skip
        for C0 in C0s:
            betas, sig = [], []
            for s in range(seeds):
                o = member(C0, nonlinear, L, n, t_end, seed=1000 + s)
                betas.append(growth_exponent(o["t"], o["roughness"], t_end / 2))
                sig.append(o["roughness"])
            b = np.array(betas)
            curves[(model, C0)] = (o["t"], np.mean(sig, axis=0), np.std(sig, axis=0, ddof=1))
            rows.append({
                "model": model, "C0": C0, "n": b.size, "beta_mean": float(b.mean()),
                "beta_se": float(b.std(ddof=1) / np.sqrt(b.size)),
                "final_roughness": float(np.mean([x[-1] for x in sig])),
                "expected_beta": 1 / 3 if model == "sNB" else float("nan"),
            })  # fmt: skip
    write_csv(out / "roughness.csv", rows)
    _plot(out, curves)
    return rows


def _plot(out, curves) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for (model, C0), (t, m, s) in curves.items():
        ax = axes[0] if model == "sNB" else axes[2]
        ax.fill_between(t[1:], (m - s)[1:], (m + s)[1:], alpha=0.2)
        ax.loglog(t[1:], m[1:], label=f"{model}, C0 = {C0:g}")
        if model == "sNB":
            axes[1].loglog(t[1:] ** (1 / 3), (m * C0 ** (1 / 3))[1:], label=f"C0 = {C0:g}")
    t = next(iter(curves.values()))[0][1:]
    axes[0].loglog(t, 0.01 * (t / t[-1]) ** (1 / 3) * 3, "k--", label="∝ t^{1/3}")
    axes[2].loglog(t, 0.05 * t / t[-1], "k--", label="∝ t")
    axes[0].set_title("sNB: σ_h(t)")
    axes[1].set_title("sNB: σ_h C0^{1/3} against t^{1/3}")
    axes[2].set_title("sNBNL: σ_h(t)")
    for ax in axes:
        ax.set_xlabel("t" if ax is not axes[1] else "t^{1/3}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "roughness.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    args = parser(__doc__.splitlines()[0]).parse_args()
    for r in run(quick=not args.full, out=args.out):
        print(f"{r['model']:6s} C0={r['C0']:<4g} beta = {r['beta_mean']:.3f} ± {r['beta_se']:.3f} "
              f"(n={r['n']}), final sigma_h = {r['final_roughness']:.4g}")  # fmt: skip
