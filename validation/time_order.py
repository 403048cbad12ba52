r"""First against second order in time (``solver.time_order``): error and cost of the NB front.

The mean-field NB problem of the paper's parameters: D_B = 5e-4, D = 0.1, γ = C0 = 1, a = 20,
dx = 0.02, an n_x × n_y plate with no-flux walls, ρ_B(0) = ½[1 − tanh(a(y − b))], b = 0.3 L_y,
t = 0 … 5. The error is max |ρ_B − ρ_B^ref| at t = 5 against the time-converged solution of the
same discrete equations (time_order = 2 at Δt = 5/2¹⁴, checked against Δt = 5/2¹³: their
difference, ¾ of the coarser one's error, is printed).

The problem is planar, so every column of the plate equals the one-column strip: the errors are
measured on one column of n_y cells (cheap, and the same numbers as on the plate, checked with
``--check-plate``), the cost per step on the n_x × n_y plate (the spectral layer; both orders
stepped in alternation, ``rounds`` rounds of ``steps`` steps, the least CPU time per step of the
rounds). For each order and target error (1e-2, 1e-3, 1e-4) the script prints the Δt that
reaches it (log–log interpolation between the measured steps) and the cost per unit time there.

Run: ``python -m validation.time_order`` (512², ≈ 1 min of CPU) or ``--nx 64 --ny 256``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

import pdebact

PAR = {"D_B": 5e-4, "D": 0.1, "gamma": 1.0, "C0": 1.0, "a": 20.0, "dx": 0.02, "t_end": 5.0}
DTS = {1: tuple(0.2 / 2**k for k in range(11)), 2: tuple(0.2 / 2**k for k in range(7))}
TARGETS = (1e-2, 1e-3, 1e-4)


def model(nx: int, ny: int, dt: float, order: int):
    """The NB model of the module docstring on nx × ny cells (spectral layer)."""
    L = PAR["dx"] * ny
    return pdebact.build(pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": PAR["t_end"], "dt": dt, "seed": 1},
        "domain": {"Lx": PAR["dx"] * nx, "Ly": L, "nx": nx, "ny": ny, "boundary": "neumann"},
        "initial": {"C0": PAR["C0"], "a": PAR["a"], "b": 0.3 * L},
        "effects": {"nutrient_diffusion": {"D": PAR["D"]},
                    "bacteria_diffusion": {"D_B": PAR["D_B"]},
                    "growth": {"gamma": PAR["gamma"]}},
        "solver": {"backend": "spectral", "time_order": order},
        "output": {"png": False, "vtk": False},
    }))  # fmt: skip


def final_rho_b(nx: int, ny: int, dt: float, order: int) -> np.ndarray:
    """ρ_B at t_end as (ny, nx)."""
    m = model(nx, ny, dt, order)
    m.advance(PAR["t_end"], dt)
    return m.rho_b.reshape(ny, nx)


def step_costs(nx: int, ny: int, cases, steps: int, rounds: int) -> dict:
    """CPU seconds per step of each (order, dt), least of ``rounds`` interleaved rounds."""
    models = {}
    for order, dt in cases:
        m = model(nx, ny, dt, order)
        m.step(dt)  # compile and factorise outside the timing
        models[(order, dt)] = m
    best = dict.fromkeys(models, math.inf)
    for _ in range(rounds):
        for key, m in models.items():
            t0 = time.process_time()
            for _ in range(steps):
                m.step(key[1])
            best[key] = min(best[key], (time.process_time() - t0) / steps)
    return best


def dt_for(target: float, dts, errs) -> float | None:
    """The Δt at which the error is ``target``, log–log interpolated (None outside)."""
    pts = sorted(zip(dts, errs, strict=True))
    for (d0, e0), (d1, e1) in zip(pts, pts[1:], strict=False):
        if e0 <= target <= e1:
            s = math.log(e1 / e0) / math.log(d1 / d0)
            return d0 * (target / e0) ** (1.0 / s)
    return None


def run(nx: int = 512, ny: int = 512, steps: int = 8, rounds: int = 5, check_plate=False):
    ref = final_rho_b(1, ny, 5.0 / 2**14, 2)[:, 0]
    check = final_rho_b(1, ny, 5.0 / 2**13, 2)[:, 0]
    print(f"reference: |ρ_B(Δt = 5/2^13) − ρ_B(Δt = 5/2^14)| = {np.abs(check - ref).max():.2e}")
    errs = {o: [np.abs(final_rho_b(1, ny, dt, o)[:, 0] - ref).max() for dt in DTS[o]] for o in DTS}
    if check_plate:
        for o in DTS:
            plate = final_rho_b(nx, ny, 0.05, o)
            i = DTS[o].index(0.05)
            print(f"order {o}, Δt = 0.05: plate error {np.abs(plate - ref[:, None]).max():.3e}, "
                  f"column error {errs[o][i]:.3e}")  # fmt: skip
    at = {o: [dt_for(t, DTS[o], errs[o]) for t in TARGETS] for o in DTS}
    cases = [(o, dt) for o in DTS for dt in (0.05, *[d for d in at[o] if d is not None])]
    cost = step_costs(nx, ny, cases, steps, rounds)
    print(f"\nmax |Δρ_B| at t = 5 (one column of {ny} cells)")
    print("| Δt | order 1 | order 2 |\n|---|---|---|")
    for dt in DTS[1]:
        e2 = errs[2][DTS[2].index(dt)] if dt in DTS[2] else None
        print(f"| {dt:g} | {errs[1][DTS[1].index(dt)]:.3e} | {'' if e2 is None else f'{e2:.3e}'} |")
    print(f"\ncost on {nx} × {ny} (CPU ms per step, s per unit time)")
    print("| order | error | Δt | ms/step | s per unit time |\n|---|---|---|---|---|")
    for o in DTS:
        c = cost[(o, 0.05)]
        i = DTS[o].index(0.05)
        print(f"| {o} | {errs[o][i]:.2e} | 0.05 | {1e3 * c:.2f} | {c / 0.05:.3f} |")
        for target, dt in zip(TARGETS, at[o], strict=True):
            if dt is None:
                print(f"| {o} | {target:g} | (outside the measured steps) | | |")
                continue
            c = cost[(o, dt)]
            print(f"| {o} | {target:g} | {dt:.3g} | {1e3 * c:.2f} | {c / dt:.3f} |")
    return errs, at, cost


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nx", type=int, default=512)
    p.add_argument("--ny", type=int, default=512)
    p.add_argument("--steps", type=int, default=8, help="steps per timing round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--check-plate", action="store_true", help="plate error at Δt = 0.05 too")
    a = p.parse_args(argv)
    run(a.nx, a.ny, a.steps, a.rounds, a.check_plate)


if __name__ == "__main__":
    main()
