r"""The error constants behind ``scene.dt = "auto"``: how the time-step error of the mean-field
front scales, measured.

In the variables of the front, :math:`\tau = \gamma C_0 t`, :math:`\xi = y\sqrt{\gamma C_0/D_B}`,
:math:`\tilde\rho = \rho/C_0`, the NB equations read
:math:`\partial_\tau\tilde\rho_B = \nabla_\xi^2\tilde\rho_B + \tilde\rho_B\tilde c`,
:math:`\partial_\tau\tilde c = (D/D_B)\nabla_\xi^2\tilde c - \tilde\rho_B\tilde c`: one parameter,
:math:`D/D_B`. So the step error of a scheme of order p should be
:math:`\max|\Delta\rho_B|/C_0 = K_p\,(\gamma C_0\Delta t)^p` with :math:`K_p` a function of
:math:`D/D_B` (and of the grid in front units, :math:`\lambda^*\Delta y`, and the initial
steepness) only. This script measures :math:`K_p` on one column (the planar front: every column
of a plate is this column), for each order, over :math:`D/D_B` ∈ {1, 20, 200} and
:math:`C_0` ∈ {0.25, 1, 4} at the paper's :math:`\gamma = 1`, :math:`D_B = 5\cdot10^{-4}`, with
:math:`\lambda^*\Delta y = 0.45` (the paper's dx = 0.01 at C0 = 1), the initial
:math:`\rho_B = \tfrac12[1 - \tanh(a(y - b))]` with :math:`a/\lambda^* = 0.45` and the error at
:math:`\tau = 5` against the time-converged solution of the same discrete equations
(``time_order = 2`` at :math:`\Delta\tau = 5/2^{13}`, checked against :math:`5/2^{12}`).

What it showed (``validation/data/auto_dt/table.csv``): the first-order step has
:math:`K_1` = 0.23–0.53 over the whole range, nearly independent of C0 and of the grid, largest at
:math:`D = D_B`; the second-order step's error is far smaller but its constant is not universal:
:math:`K_2` ≈ 0.0013 at :math:`D = D_B`, 0.02–0.13 at :math:`D/D_B = 20`, 0.4–3.7 at the paper's
200, growing as C0 falls, and there the fitted order is 1.8. That is not an order reduction
that lasts while the nutrient's D Δt/Δy² ≫ 1: the observed order rises from 1.6 (γC0Δt =
0.1–0.2) through 1.94 (0.0125, D Δt/Δy² = 12) to 2.0 (`order_approach`); the measured steps lie
in the pre-asymptotic range of the error. So the rule takes, per order, the worst-case law over
the measured cases, error ≤ A (γC0Δt)^q (`constants`), and `pdebact.scene.schema.auto_dt` sets
:math:`\gamma C_0\Delta t = (\text{tol}/A)^{1/q}`, tol = ``solver.dt_tolerance`` (relative to
C0). At the paper's parameters it is conservative by a factor 1–2 (order 1) and up to 10
(order 2 at C0 = 4). ``tests/validation/test_auto_dt_data.py`` recomputes the committed table and
the law from the committed data and checks that the scene's constants are these.

Run: ``python -m validation.auto_dt`` (≈ 3 min of one core; writes ``validation/data/auto_dt/``);
``--order-approach`` (≈ 1 min) follows the second order's observed order at D/D_B = 200,
C0 = 0.25 down to D Δt/Δy² < 1 (`order_approach`, ``order_approach.csv``).
"""

from __future__ import annotations

import argparse
import csv
import math
from pathlib import Path

import numpy as np

import pdebact

DATA = Path(__file__).resolve().parent / "data" / "auto_dt"
RATIOS = (1.0, 20.0, 200.0)
C0S = (0.25, 1.0, 4.0)
GAMMA, D_B = 1.0, 5e-4
LAM_DY = 0.45  # λ* Δy: the paper's grid (dx = 0.01) at C0 = 1
TAU = 5.0
#: γC0·Δt of the measured steps, per order (the error's power law holds over these)
STEPS = {1: tuple(0.2 / 2**k for k in range(1, 7)), 2: tuple(0.2 / 2**k for k in range(0, 5))}


def column(ratio: float, C0: float, dtau: float, order: int, lam_dy: float = LAM_DY) -> np.ndarray:
    """ρ_B/C0 at τ = 5 on one column (see the module docstring)."""
    lam = math.sqrt(GAMMA * C0 / D_B)
    dy = lam_dy / lam
    # the front travels 2·τ in ξ; the nutrient's depleted layer reaches √(D/D_B · τ) ahead of it
    length = (10.0 + 2.0 * TAU + 6.0 * math.sqrt(ratio * TAU) + 10.0) / lam
    ny = int(math.ceil(length / dy))
    t_end = TAU / (GAMMA * C0)
    scene = pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": t_end, "dt": dtau / (GAMMA * C0), "seed": 1},
        "domain": {"Lx": dy, "Ly": ny * dy, "nx": 1, "ny": ny},
        "initial": {"C0": C0, "a": 0.45 * lam, "b": 10.0 / lam},
        "effects": {"nutrient_diffusion": {"D": ratio * D_B},
                    "bacteria_diffusion": {"D_B": D_B},
                    "growth": {"gamma": GAMMA}},
        "solver": {"backend": "spectral", "time_order": order},
        "output": {"png": False, "vtk": False},
    })  # fmt: skip
    m = pdebact.build(scene)
    m.advance(t_end, scene.dt)
    return m.rho_b / C0


#: the coarser grids tried at the paper's D/D_B and C0 = 1 (λ*Δy at dx = 0.02 and 0.04)
COARSE = (0.89, 1.79)


def measure() -> list[dict]:
    """One row per (D/D_B, C0, λ*Δy, order, γC0Δt): the error and K = error/(γC0Δt)^p."""
    cases = [(r, c, LAM_DY) for r in RATIOS for c in C0S] + [(200.0, 1.0, g) for g in COARSE]
    rows = []
    for ratio, C0, lam_dy in cases:
        ref = column(ratio, C0, TAU / 2**13, 2, lam_dy)
        check = float(np.abs(column(ratio, C0, TAU / 2**12, 2, lam_dy) - ref).max())
        for order, steps in STEPS.items():
            for dtau in steps:
                err = float(np.abs(column(ratio, C0, dtau, order, lam_dy) - ref).max())
                rows.append({
                    "D_over_DB": ratio, "C0": C0, "lam_dy": lam_dy, "order": order,
                    "gamma_C0_dt": dtau, "error": err, "K": err / dtau**order,
                    "reference_check": check,
                })  # fmt: skip
            print(f"D/D_B = {ratio:g}, C0 = {C0:g}, λ*Δy = {lam_dy:g}, order {order}: K = "
                  + ", ".join(f"{r['K']:.3g}" for r in rows[-len(steps):]))  # fmt: skip
    return rows


def order_approach(ratio: float = 200.0, C0: float = 0.25, levels: int = 10) -> list[dict]:
    """The second-order step's error at D/D_B = ``ratio`` and ``C0`` (the case of the smallest
    fitted order) for γC0Δt = 0.2/2^k, k < ``levels``, down to where D Δt/Δy² < 1, against a
    reference at Δτ = 5/2^16 (checked against 5/2^15), with the observed order between
    successive steps: is the order below 2 a reduction by the stiff nutrient diffusion that
    lasts while D Δt/Δy² ≫ 1, or a pre-asymptotic range of larger steps?"""
    ref = column(ratio, C0, TAU / 2**16, 2)
    check = float(np.abs(column(ratio, C0, TAU / 2**15, 2) - ref).max())
    dy = LAM_DY / math.sqrt(GAMMA * C0 / D_B)
    rows, prev = [], None
    for k in range(levels):
        dtau = 0.2 / 2**k
        err = float(np.abs(column(ratio, C0, dtau, 2) - ref).max())
        stiff = ratio * D_B * dtau / (GAMMA * C0) / dy**2
        rows.append({"gamma_C0_dt": dtau, "D_dt_over_dy2": stiff, "error": err, "K": err / dtau**2,
                     "observed_order": math.log2(prev / err) if prev else math.nan,
                     "reference_check": check})  # fmt: skip
        prev = err
    return rows


def constants(rows: list[dict]) -> dict[int, tuple[float, float]]:
    """The rule's error law per order, ``(A, q)`` with error ≤ A (γC0Δt)^q over every measured
    case: q the least fitted order (rounded down to 0.05), A the largest error/(γC0Δt)^q
    (rounded up to two significant digits). Worst case, so the rule holds where it was measured."""
    fits = table(rows)
    out = {}
    for o in STEPS:
        q = math.floor(20.0 * min(r["fitted_order"] for r in fits if r["order"] == o)) / 20.0
        a = max(r["error"] / r["gamma_C0_dt"] ** q for r in rows if r["order"] == o)
        digits = 1 - math.floor(math.log10(a))
        out[o] = (math.ceil(a * 10**digits) / 10**digits, q)
    return out


def table(rows: list[dict]) -> list[dict]:
    """Per (D/D_B, C0, order): the least and largest K over the steps, and the power p fitted to
    the error over the steps (log-log least squares)."""
    out = []
    keys = sorted({(r["D_over_DB"], r["C0"], r["lam_dy"], r["order"]) for r in rows})
    for ratio, C0, lam_dy, order in keys:
        rs = [
            r for r in rows
            if (r["D_over_DB"], r["C0"], r["lam_dy"], r["order"]) == (ratio, C0, lam_dy, order)
        ]  # fmt: skip
        x = np.log([r["gamma_C0_dt"] for r in rs])
        y = np.log([r["error"] for r in rs])
        p = float(np.polyfit(x, y, 1)[0])
        ks = [r["K"] for r in rs]
        out.append({"D_over_DB": ratio, "C0": C0, "lam_dy": lam_dy, "order": order,
                    "K_min": min(ks), "K_max": max(ks), "fitted_order": p})  # fmt: skip
    return out


def read_rows(path: Path = DATA / "errors.csv") -> list[dict]:
    with open(path, newline="", encoding="utf-8") as fh:
        return [
            {k: (int(v) if k == "order" else float(v)) for k, v in r.items()}
            for r in csv.DictReader(fh)
        ]


def _write(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--analyse", action="store_true", help="only the table, from the data")
    p.add_argument("--order-approach", action="store_true", help="only `order_approach`")
    args = p.parse_args(argv)
    if args.order_approach:
        rows = order_approach()
        _write(DATA / "order_approach.csv", rows)
        for r in rows:
            print(f"γC0Δt = {r['gamma_C0_dt']:.3g}  DΔt/Δy² = {r['D_dt_over_dy2']:.3g}  "
                  f"error {r['error']:.3e}  K = {r['K']:.3g}  "
                  f"order {r['observed_order']:.2f}")  # fmt: skip
        return
    rows = read_rows() if args.analyse else measure()
    if not args.analyse:
        _write(DATA / "errors.csv", rows)
    tab = table(rows)
    _write(DATA / "table.csv", tab)
    print("| D/D_B | C0 | λ*Δy | order | K min | K max | fitted order |")
    print("|---|---|---|---|---|---|---|")
    for r in tab:
        print(f"| {r['D_over_DB']:g} | {r['C0']:g} | {r['lam_dy']:g} | {r['order']} | "
              f"{r['K_min']:.3g} | {r['K_max']:.3g} | {r['fitted_order']:.2f} |")  # fmt: skip
    print("the rule's error law, error ≤ A (γC0Δt)^q, (A, q) per order:", constants(rows))


if __name__ == "__main__":
    main()
