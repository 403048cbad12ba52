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

``--peer`` adds py-pde (``pip install .[peer]``; its explicit Euler, numba-compiled, on the same
cell-centred 5-point grid with no-flux walls; the evolution rate one fused loop, py-pde's fastest
form here): its error at its stability limit and at half of it on a two-column strip (first
order: the Δt for a target is the smaller of the limit and target/C), its cost per step on the
plate in the same interleaved rounds.

Run: ``python -m validation.time_order [--peer]`` (512², ≈ 2 min of CPU) or
``--nx 64 --ny 256``.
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


def _pdebact_stepper(nx: int, ny: int, dt: float, order: int):
    m = model(nx, ny, dt, order)
    m.step(dt)  # compile and factorise outside the timing

    def advance(k: int) -> None:
        for _ in range(k):
            m.step(dt)

    return advance


def step_costs(steppers: dict, steps: int, rounds: int) -> dict:
    """CPU seconds per step of each stepper (``advance(k)`` takes k steps), least of ``rounds``
    interleaved rounds."""
    best = dict.fromkeys(steppers, math.inf)
    for _ in range(rounds):
        for key, advance in steppers.items():
            t0 = time.process_time()
            advance(steps)
            best[key] = min(best[key], (time.process_time() - t0) / steps)
    return best


# ------------------------------------------------------------------------------------ py-pde


def _pypde():
    try:
        import pde
    except ImportError:
        raise SystemExit("--peer needs py-pde: pip install .[peer]") from None
    return pde


def _fused_nb(pde):
    """NB as a py-pde `PDEBase` whose evolution rate is one fused 5-point no-flux loop."""
    D, DB, g = PAR["D"], PAR["D_B"], PAR["gamma"]

    class FusedNB(pde.PDEBase):
        explicit_time_dependence = False

        def evolution_rate(self, state, t=0):  # py-pde's generic operators (not timed)
            c, rho = state
            bc = {"derivative": 0}
            rate = D * c.laplace(bc) - g * rho * c
            return pde.FieldCollection([rate, DB * rho.laplace(bc) + g * rho * c])

        def make_evolution_rate(self, state, backend):
            nx, ny = state.grid.shape
            dx, dy = state.grid.discretization
            ix2, iy2 = 1.0 / dx**2, 1.0 / dy**2

            def rhs(data, t=0.0):
                out = np.empty_like(data)
                c, r = data[0], data[1]
                for i in range(nx):
                    im = i - 1 if i > 0 else 0
                    ip = i + 1 if i < nx - 1 else nx - 1
                    for j in range(ny):
                        jm = j - 1 if j > 0 else 0
                        jp = j + 1 if j < ny - 1 else ny - 1
                        cc, rr = c[i, j], r[i, j]
                        lc = (c[im, j] + c[ip, j] - 2 * cc) * ix2
                        lc += (c[i, jm] + c[i, jp] - 2 * cc) * iy2
                        lr = (r[im, j] + r[ip, j] - 2 * rr) * ix2
                        lr += (r[i, jm] + r[i, jp] - 2 * rr) * iy2
                        out[0, i, j] = D * lc - g * rr * cc
                        out[1, i, j] = DB * lr + g * rr * cc
                return out

            return rhs

    return FusedNB()


def _pypde_state(pde, nx: int, ny: int):
    """The initial state (c, ρ_B) of the module docstring; py-pde's arrays are (nx, ny)."""
    L = PAR["dx"] * ny
    grid = pde.CartesianGrid([[0, PAR["dx"] * nx], [0, L]], [nx, ny])
    y = grid.cell_coords[..., 1]
    rho = 0.5 * (1.0 - np.tanh(PAR["a"] * (y - 0.3 * L)))
    fields = [pde.ScalarField(grid, PAR["C0"] * (1.0 - rho)), pde.ScalarField(grid, rho)]
    return pde.FieldCollection(fields)


def pypde_euler(nx: int, ny: int, dt: float):
    """(advance(k), state) of py-pde's explicit Euler at dt on nx × ny, compiled."""
    pde = _pypde()
    state = _pypde_state(pde, nx, ny)
    stepper = pde.EulerSolver(_fused_nb(pde), backend="numba").make_stepper(state, dt=dt)
    stepper(state, 0.0, dt)  # numba compiles here
    clock = [dt]

    def advance(k: int) -> None:
        clock[0] = stepper(state, clock[0], clock[0] + k * dt)

    return advance, state


def pypde_limit(ny: int) -> float:
    """py-pde's explicit Euler step a bit below its stability limit 2/λ_max (λ_max: D times the
    largest eigenvalue of the 5-point no-flux Laplacian on the square plate, plus γ·max ρ_B),
    a whole number of steps to t_end."""
    lam = PAR["D"] * 8.0 / PAR["dx"] ** 2 * math.cos(math.pi / (2 * ny)) ** 2 + PAR["gamma"]
    return PAR["t_end"] / math.ceil(PAR["t_end"] / (0.998 * 2.0 / lam))


def dt_for(target: float, dts, errs) -> float | None:
    """The Δt at which the error is ``target``, log–log interpolated (None outside)."""
    pts = sorted(zip(dts, errs, strict=True))
    for (d0, e0), (d1, e1) in zip(pts, pts[1:], strict=False):
        if e0 <= target <= e1:
            s = math.log(e1 / e0) / math.log(d1 / d0)
            return d0 * (target / e0) ** (1.0 / s)
    return None


def run(nx=512, ny=512, steps=8, rounds=5, check_plate=False, peer=False):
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
    steppers = {
        (o, dt): _pdebact_stepper(nx, ny, dt, o)
        for o in DTS
        for dt in (0.05, *[d for d in at[o] if d is not None])
    }
    if peer:
        limit = pypde_limit(ny)
        pp_err = {}
        for dt in (limit, limit / 2):
            advance, state = pypde_euler(2, ny, dt)
            advance(round(PAR["t_end"] / dt) - 1)  # one step was taken when compiling
            pp_err[dt] = float(np.abs(state.data[1] - ref[None, :]).max())
        C = pp_err[limit / 2] / (limit / 2)
        at["py-pde"] = [min(limit, t / C) for t in TARGETS]
        for dt in sorted(set(at["py-pde"])):
            steppers[("py-pde", dt)] = pypde_euler(nx, ny, dt)[0]
        print(f"py-pde Euler: error {pp_err[limit]:.3e} at its limit dt = {limit:.4g}, "
              f"{pp_err[limit / 2]:.3e} at half")  # fmt: skip
    cost = step_costs(steppers, steps, rounds)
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
    if peer:
        print("\nCPU s per unit time at equal error, and py-pde's time over time_order = 2's")
        print("| error | order 1 | order 2 | py-pde Euler | py-pde / order 2 |")
        print("|---|---|---|---|---|")
        for i, target in enumerate(TARGETS):
            per = [cost[(k, at[k][i])] / at[k][i] if at[k][i] else math.nan for k in (1, 2)]
            pp = cost[("py-pde", at["py-pde"][i])] / at["py-pde"][i]
            print(f"| {target:g} | {per[0]:.3f} | {per[1]:.3f} | {pp:.3f} | {pp / per[1]:.2f} |")
    return errs, at, cost


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nx", type=int, default=512)
    p.add_argument("--ny", type=int, default=512)
    p.add_argument("--steps", type=int, default=8, help="steps per timing round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--check-plate", action="store_true", help="plate error at Δt = 0.05 too")
    p.add_argument("--peer", action="store_true", help="py-pde's explicit Euler too")
    a = p.parse_args(argv)
    run(a.nx, a.ny, a.steps, a.rounds, a.check_plate, a.peer)


if __name__ == "__main__":
    main()
