r"""Theory check: Bramson's logarithmic lag of the mean-field front, and the discrete speed.

A pulled front moves as :math:`x(t) = v t - \frac{3}{2\lambda^*}\ln t + c + O(t^{-1/2})`
(Bramson; Ebert & van Saarloos 2000). This script runs NB planar fronts in a strip, subtracts the
speed of the discrete scheme (`pdebact.theory.discrete_front_speed`), and fits
:math:`x - v t = -A\ln t + c` over late windows: expected :math:`A = 3/(2\lambda)` with the
scheme's decay rate λ. The fit drifts with the window because of the slower corrections
(measured at dx = 0.25, t ≤ 100: A = 1.68 on [10, 40], 1.58 on [10, 100], 1.51 on [50, 100],
against 3/(2λ) = 1.58); the script prints the windows so the drift is visible. It also measures
the speed against the semi-discrete dispersion relation as dx shrinks.

Run: ``python -m validation.bramson --quick`` (≈ 1 min) or ``--full``.
"""

from __future__ import annotations

import math

import numpy as np

import pdebact
from pdebact import theory

from .common import out_dir, parser, strip_scene, write_csv


def lag_fit(t: np.ndarray, x: np.ndarray, v: float, t1: float, t2: float) -> tuple[float, float]:
    """Fit x - v t = -A ln t + c on t1 <= t <= t2; return A and its (statistical) standard error."""
    m = (t >= t1) & (t <= t2)
    y = x[m] - v * t[m]
    X = np.column_stack([-np.log(t[m]), np.ones(m.sum())])
    coef, res, *_ = np.linalg.lstsq(X, y, rcond=None)
    dof = max(m.sum() - 2, 1)
    s2 = float(res[0]) / dof if res.size else 0.0
    cov = s2 * np.linalg.inv(X.T @ X)
    return float(coef[0]), float(math.sqrt(max(cov[0, 0], 0.0)))


def run(quick: bool = True, out=None) -> dict:
    out = out_dir(out)
    D_B, C0 = 1.0, 1.0
    t_end = 40.0 if quick else 100.0
    Ly = 110.0 if quick else 250.0
    lam = theory.decay_rate(1.0, D_B, C0)
    rows = []
    for dx, dt in [(0.25, 0.05)] if quick else [(0.25, 0.05), (0.125, 0.0125)]:
        r = pdebact.run(strip_scene(D_B, C0, dx, dt, t_end, Ly, every=0.25))
        o = r.observables
        v_d, lam_d = theory.discrete_front_speed(C0 * 1.0, D_B, dx, dt)
        for t1, t2 in ((t_end / 4, t_end), (t_end / 2, t_end)):
            A, se = lag_fit(o["t"], o["front_position"], v_d, t1, t2)
            rows.append({
                "dx": dx, "dt": dt, "t1": t1, "t2": t2,
                "v_star": theory.pulled_front_speed(1.0, D_B, C0), "v_discrete": v_d,
                "lag_coefficient": A, "lag_se": se,
                "expected_3_over_2lambda": 1.5 / lam_d, "expected_continuum": 1.5 / lam,
            })  # fmt: skip
    # speed against the dispersion relation as dx shrinks (dt small: semi-discrete limit)
    disp = []
    for dx in [0.5, 0.25] if quick else [0.5, 0.35, 0.25, 0.18, 0.125]:
        dt = 0.2 * dx**2
        t2 = 30.0
        r = pdebact.run(strip_scene(D_B, C0, dx, dt, t2, 90.0, every=0.5))
        o = r.observables
        v_meas = theory.fit_speed(o["t"], o["front_position"], t2 / 2, t2)
        v_d, lam_d = theory.discrete_front_speed(C0, D_B, dx, dt)
        v_semi, _ = theory.semidiscrete_front_speed(C0, D_B, dx)
        disp.append({
            "dx": dx, "dt": dt, "v_measured": v_meas,
            "v_predicted": theory.bramson_mean_speed(v_d, lam_d, t2 / 2, t2),
            "v_semidiscrete": v_semi, "v_star": 2.0,
        })  # fmt: skip
    write_csv(out / "bramson_lag.csv", rows)
    write_csv(out / "dispersion_speed.csv", disp)
    _plot(out, rows, disp)
    return {"lag": rows, "dispersion": disp}


def _plot(out, rows, disp) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 4))
    for r in rows:
        a.errorbar(r["dx"], r["lag_coefficient"], yerr=2 * r["lag_se"], fmt="o",
                   label=f"fit on [{r['t1']:g}, {r['t2']:g}], dx = {r['dx']}")  # fmt: skip
        a.plot(r["dx"], r["expected_3_over_2lambda"], "kx")
    a.axhline(1.5, color="k", lw=0.8, label="3/(2λ*)")
    a.set_xlabel("dx")
    a.set_ylabel("coefficient of ln t")
    a.legend()
    dx = [d["dx"] for d in disp]
    b.plot(dx, [d["v_measured"] for d in disp], "o", label="measured (window mean)")
    b.plot(dx, [d["v_predicted"] for d in disp], "k.-", label="discrete theory + Bramson")
    b.plot(dx, [d["v_semidiscrete"] for d in disp], "--", label="semi-discrete v(dx)")
    b.axhline(2.0, color="k", lw=0.8)
    b.set_xlabel("dx")
    b.set_ylabel("front speed")
    b.legend()
    fig.tight_layout()
    fig.savefig(out / "bramson.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    args = parser(__doc__.splitlines()[0]).parse_args()
    result = run(quick=not args.full, out=args.out)
    for r in result["lag"]:
        print(f"dx={r['dx']}, t in [{r['t1']:g}, {r['t2']:g}]: ln-t coefficient "
              f"{r['lag_coefficient']:.3f} ± {r['lag_se']:.3f} "
              f"(expected {r['expected_3_over_2lambda']:.3f}; continuum 1.5)")  # fmt: skip
    for d in result["dispersion"]:
        print(f"dx={d['dx']}: v = {d['v_measured']:.4f}, predicted {d['v_predicted']:.4f}, "
              f"semi-discrete {d['v_semidiscrete']:.4f}")  # fmt: skip
