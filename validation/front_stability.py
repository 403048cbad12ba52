r"""Is the mean-field front stable to a transverse wave? (what makes the sNB front rough)

The sNB fronts of `validation.snb_speed` roughen far faster than the paper's
:math:`\sigma_h \sim t^{1/3}` at D = 0.1, and hardly at all with D = D_B. Two explanations:

1. the NB front itself (no noise) is unstable to long transverse waves, as diffusion-limited
   growth is (Mullins–Sekerka): the nutrient's depleted layer, of length D/v ahead of the front,
   feeds a bump more than a trough; the noise only seeds the unstable modes;
2. the mean-field front is stable, and the instability needs the noise's cut-off of the leading
   edge (Kessler & Levine, *Nature* 394, 556 (1998), the mechanism the paper cites for the speed).

This script decides between them. It runs the mean-field NB front at the paper's parameters
(D = 0.1, D_B = 5e-4, γ = 1, C0 = 1, the grid of `validation.snb_speed`) in a co-moving window
on a plate half a wavelength wide (no-flux sides: the mode :math:`\cos(kx)`, k = 2π/λ, fits),
starting from the paper's tanh profile with its position modulated,
:math:`b(x) = b_0 + A_0\cos(kx)`, :math:`A_0 = 0.01\lambda` (:math:`kA_0 = 0.06`, linear), and
records the mode's amplitude :math:`A(t)`, the projection of the front heights h(x)
(`pdebact.models.observables.front_heights`) on :math:`\cos(kx)`. The growth rate ω is the slope of
ln|A| over the second half of the run; a stable pulled front relaxes a long wave like
:math:`e^{-D_B k^2 t}` (its transverse diffusion), an unstable one grows.

Run: ``python -m validation.front_stability --full`` (≈ 10 min of one core; writes the
amplitude series to ``validation/data/front_stability/``, the table and the figure), or
``--analyse`` to redo the table and figure from the committed series
(``tests/validation/test_front_stability_data.py`` recomputes the table).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from .common import HERE, PAPER

DATA = HERE / "data" / "front_stability"
FIGURE = HERE / "figures" / "front_stability.png"
WAVELENGTHS = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
C0 = 1.0
T_END = 200.0
DT = 0.1


def scene(wavelength: float, dx: float = 0.01, t_end: float = T_END):
    """The mean-field NB scene of one wavelength (plate λ/2 wide, co-moving window)."""
    import pdebact
    from pdebact.scene.schema import window_defaults

    effects = {
        "nutrient_diffusion": {"D": PAPER["D"]},
        "bacteria_diffusion": {"D_B": PAPER["D_B"]},
        "growth": {"gamma": PAPER["gamma"]},
    }
    behind, ahead = window_defaults(effects, C0)
    ahead = max(ahead, 2.0 * math.sqrt(PAPER["D"] * t_end))  # the depleted layer while it grows
    Lx = wavelength / 2
    Ly = dx * math.ceil((behind + 1.0 + ahead) / dx)
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": t_end, "dt": DT, "seed": 1,
                  "description": f"NB front, transverse wave λ = {wavelength:g}"},
        "domain": {"Lx": Lx, "Ly": Ly, "nx": max(4, round(Lx / dx)), "ny": round(Ly / dx),
                   "window": True, "window_behind": behind, "window_ahead": ahead},
        "initial": {"C0": C0, "a": 20.0, "b": behind + 0.3},
        "effects": effects,
        "output": {"every": t_end / 100, "png": False},
    }, name=f"front-stability-{wavelength:g}")  # fmt: skip


def amplitude(h: np.ndarray, x: np.ndarray, k: float) -> float:
    """Projection of h − mean(h) on cos(kx) over the cells (the mode's amplitude)."""
    m = np.cos(k * x)
    return float(np.dot(h - h.mean(), m) / np.dot(m, m))


def run_one(wavelength: float, dx: float = 0.01, t_end: float = T_END) -> dict[str, np.ndarray]:
    """Run one wavelength; the mode amplitude and the mean front height at every output time."""
    import pdebact
    from pdebact.models import observables as obs

    sc = scene(wavelength, dx, t_end)
    model = pdebact.build(sc)
    g = model.grid
    x = (np.arange(g.nx) + 0.5) * g.Lx / g.nx
    y = np.repeat(g.y_centres(), g.nx)
    k = 2 * math.pi / wavelength
    b = sc.initial["b"] + 0.01 * wavelength * np.cos(k * np.tile(x, g.ny))
    rho_b = 0.5 * (1.0 - np.tanh(sc.initial["a"] * (y - b)))
    model.set_fields(rho_b, C0 * (1.0 - rho_b))
    ts, amps, means = [], [], []
    for t in np.linspace(0.0, t_end, 101):
        model.advance(float(t))
        u = obs.bacteria_fraction(model.rho_b, model.c).reshape(g.ny, g.nx)
        h = obs.front_heights(u, g.y_centres() + model.window.y0, below=model.window.retired_top)
        ts.append(float(t))
        amps.append(amplitude(h, x, k))
        means.append(float(h.mean()))
    return {"t": np.array(ts), "amplitude": np.array(amps), "mean_height": np.array(means)}


#: amplitudes below this are round-off of front heights of order 1–10 (a decayed mode)
FLOOR = 1e-9


def growth_rate(t: np.ndarray, amp: np.ndarray) -> tuple[float, float]:
    """Slope of ln|A| over the second half of the run (of the part before a decaying mode
    reaches round-off, `FLOOR`), and its standard error."""
    ok = np.abs(amp) > FLOOR
    t_last = t[ok][-1] if ok.all() else t[np.argmin(ok)]  # until it first falls to round-off
    k = ok & (t >= t_last / 2) & (t <= t_last)
    (w, _), cov = np.polyfit(t[k], np.log(np.abs(amp[k])), 1, cov=True)
    return float(w), float(math.sqrt(cov[0, 0]))


def table(data: Path = DATA) -> list[dict]:
    """One row per wavelength: ω with its SE, A(end)/A(0), and the transverse-diffusion rate
    −D_B k² a stable pulled front would relax with."""
    rows = []
    for p in sorted(data.glob("lambda=*.csv"), key=lambda q: float(q.stem.split("=")[1])):
        lam = float(p.stem.split("=")[1])
        with open(p) as fh:
            rs = list(csv.DictReader(fh))
        t = np.array([float(r["t"]) for r in rs])
        a = np.array([float(r["amplitude"]) for r in rs])
        w, se = growth_rate(t, a)
        k = 2 * math.pi / lam
        rows.append({
            "wavelength": lam, "omega": w, "omega_se": se, "ratio_end": float(a[-1] / a[0]),
            "minus_DB_k2": -PAPER["D_B"] * k * k,
        })  # fmt: skip
    return rows


def write(data: Path, wavelength: float, series: dict[str, np.ndarray]) -> None:
    data.mkdir(parents=True, exist_ok=True)
    with open(data / f"lambda={wavelength:g}.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(series))
        for row in zip(*series.values(), strict=True):
            w.writerow([f"{v:.9g}" for v in row])


def plot(data: Path, rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4))
    for p in sorted(data.glob("lambda=*.csv"), key=lambda q: float(q.stem.split("=")[1])):
        with open(p) as fh:
            rs = list(csv.DictReader(fh))
        t = np.array([float(r["t"]) for r in rs])
        amp = np.array([float(r["amplitude"]) for r in rs])
        ok = np.abs(amp) > FLOOR  # a decayed mode is drawn until it reaches round-off
        a.semilogy(t[ok], np.abs(amp[ok] / amp[0]), label=f"λ = {p.stem.split('=')[1]}")
    a.set(xlabel="t", ylabel="|A(t)/A(0)|", title="NB front (no noise), C0 = 1: a transverse wave")
    a.legend(fontsize=8)
    lam = np.array([r["wavelength"] for r in rows])
    b.errorbar(lam, [r["omega"] for r in rows], yerr=[r["omega_se"] for r in rows], fmt="o",
               label="measured ω")  # fmt: skip
    b.plot(lam, [r["minus_DB_k2"] for r in rows], "k--", label=r"$-D_B k^2$")
    b.axhline(0.0, color="0.5", lw=0.8)
    b.set(xscale="log", xlabel="wavelength λ", ylabel="growth rate ω (second half)")
    b.set_xticks(lam, [f"{v:g}" for v in lam], minor=False)
    b.minorticks_off()
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def analyse(data: Path = DATA, figure: Path = FIGURE) -> list[dict]:
    rows = table(data)
    if not rows:
        sys.exit(f"no series in {data}")
    with open(data / "table.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: f"{v:.6g}" for k, v in r.items()})
    plot(data, rows, figure)
    for r in rows:
        print(f"λ = {r['wavelength']:<5g} ω = {r['omega']:+.3e} ± {r['omega_se']:.1e}  "
              f"A(end)/A(0) = {r['ratio_end']:.3f}  "
              f"(−D_B k² = {r['minus_DB_k2']:.2e})")  # fmt: skip
    return rows


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--full", action="store_true", help="run every wavelength (paper grid)")
    p.add_argument("--analyse", action="store_true", help="table and figure from the data")
    a = p.parse_args(argv)
    if a.full:
        for lam in WAVELENGTHS:
            write(DATA, lam, run_one(lam))
            print(f"λ = {lam:g} done", flush=True)
    if a.full or a.analyse:
        analyse()


if __name__ == "__main__":
    main()
