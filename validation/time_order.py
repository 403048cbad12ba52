r"""Work against precision in time: pdebact's two time orders, both solver layers, and py-pde.

The mean-field NB problem of the paper's parameters: D_B = 5e-4, D = 0.1, γ = C0 = 1, a = 20, an
n_x × n_y plate of cell size dx (0.02, or the paper's 0.01) with no-flux walls,
ρ_B(0) = ½[1 − tanh(a(y − b))], b = 0.3 L_y, t = 0 … 5. The error is max |ρ_B − ρ_B^ref| at t = 5
against the time-converged solution of the same discrete equations (time_order = 2 at
Δt = 5/2¹⁴, checked against Δt = 5/2¹³: their difference, ¾ of the coarser one's error, is
printed and kept).

The problem is planar, so every column of the plate equals the one-column strip: the errors are
measured on one column of n_y cells (cheap, and the same numbers as on the plate, checked with
``--check-plate``), the cost per step on the n_x × n_y plate, all steppers stepped in
alternation (``rounds`` rounds; the least CPU time per step of the rounds). For each code and
target error (1e-2 … 1e-5) the Δt that reaches it is interpolated log–log between the measured
steps, and the cost per step is measured at that Δt.

Codes:

- ``spectral-1``, ``spectral-2``: pdebact's spectral layer (the default), ``solver.time_order``
  1 and 2;
- ``fipy-1``, ``fipy-2`` (``--fipy``): pdebact's FiPy layer, which solves the same discrete
  equations (its column error at Δt = 0.05 is measured against the spectral one and kept), so
  its Δt for a target is the spectral one's and only its cost is measured (few rounds: a FiPy
  step of a 512² plate takes seconds);
- ``py-pde`` (``--peer``; ``pip install .[peer]``): py-pde's explicit Euler, numba-compiled, on
  the same cell-centred 5-point grid with no-flux walls, its evolution rate one fused loop
  (py-pde's fastest form here; its RK, implicit and scipy solvers were slower). Its error is
  measured on a two-column strip at its stability limit and at the Δt of each smaller target
  (first order: Δt = target / C with C from half the limit); a target above its error at the
  limit costs the limit's step.

``--out DIR`` writes ``errors.csv`` (code, Δt, error), ``costs.csv`` (code, Δt, CPU s per step)
and ``table.csv`` (per target and code: Δt, CPU s per unit of model time, and its ratio to
``spectral-2``), which `work_table` recomputes from the first two (the committed data under
``validation/data/time_order/``, tested), and ``time_order.png`` (cost against error).

Run: ``python -m validation.time_order --peer --fipy --out validation/data/time_order/dx0.02``
(512², 6–8 min of one core beside one other job; 30 min on a loaded machine) and the same with
``--dx 0.01 --out …/dx0.01``; ``--plot`` redraws the
figure from the committed data.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import numpy as np

import pdebact

from .common import HERE, write_csv

PAR = {"D_B": 5e-4, "D": 0.1, "gamma": 1.0, "C0": 1.0, "a": 20.0, "dx": 0.02, "t_end": 5.0}
#: the measured steps of each order: order 1 down to an error ≈ 2.5e-5 (its 1e-5 would take
#: 2 × 10⁵ steps of the reference column), order 2 below 1e-5
DTS = {1: tuple(0.2 / 2**k for k in range(12)), 2: tuple(0.2 / 2**k for k in range(9))}
TARGETS = (1e-2, 1e-3, 1e-4, 1e-5)
DATA = HERE / "data" / "time_order"
#: the codes in the order of the table and the figure
CODES = ("spectral-1", "spectral-2", "fipy-1", "fipy-2", "py-pde")


def model(nx: int, ny: int, dt: float, order: int, dx: float = PAR["dx"],
          backend: str = "spectral"):  # fmt: skip
    """The NB model of the module docstring on nx × ny cells of size dx."""
    L = dx * ny
    return pdebact.build(pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": PAR["t_end"], "dt": dt, "seed": 1},
        "domain": {"Lx": dx * nx, "Ly": L, "nx": nx, "ny": ny, "boundary": "neumann"},
        "initial": {"C0": PAR["C0"], "a": PAR["a"], "b": 0.3 * L},
        "effects": {"nutrient_diffusion": {"D": PAR["D"]},
                    "bacteria_diffusion": {"D_B": PAR["D_B"]},
                    "growth": {"gamma": PAR["gamma"]}},
        "solver": {"backend": backend, "time_order": order},
        "output": {"png": False, "vtk": False},
    }))  # fmt: skip


def final_rho_b(nx: int, ny: int, dt: float, order: int, dx: float = PAR["dx"],
                backend: str = "spectral") -> np.ndarray:  # fmt: skip
    """ρ_B at t_end as (ny, nx)."""
    m = model(nx, ny, dt, order, dx, backend)
    m.advance(PAR["t_end"], dt)
    return m.rho_b.reshape(ny, nx)


def _pdebact_stepper(nx: int, ny: int, dt: float, order: int, dx: float, backend: str):
    m = model(nx, ny, dt, order, dx, backend)
    m.step(dt)  # compile and factorise outside the timing

    def advance(k: int) -> None:
        for _ in range(k):
            m.step(dt)

    return advance


def step_costs(steppers: dict, steps: dict, rounds: int) -> dict:
    """CPU seconds per step of each stepper (``advance(k)`` takes k steps, ``steps[key]`` of them
    a round), least of ``rounds`` interleaved rounds."""
    best = dict.fromkeys(steppers, math.inf)
    for _ in range(rounds):
        for key, advance in steppers.items():
            t0 = time.process_time()
            advance(steps[key])
            best[key] = min(best[key], (time.process_time() - t0) / steps[key])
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


def _pypde_state(pde, nx: int, ny: int, dx: float):
    """The initial state (c, ρ_B) of the module docstring; py-pde's arrays are (nx, ny)."""
    L = dx * ny
    grid = pde.CartesianGrid([[0, dx * nx], [0, L]], [nx, ny])
    y = grid.cell_coords[..., 1]
    rho = 0.5 * (1.0 - np.tanh(PAR["a"] * (y - 0.3 * L)))
    fields = [pde.ScalarField(grid, PAR["C0"] * (1.0 - rho)), pde.ScalarField(grid, rho)]
    return pde.FieldCollection(fields)


def pypde_euler(nx: int, ny: int, dt: float, dx: float = PAR["dx"]):
    """(advance(k), state) of py-pde's explicit Euler at dt on nx × ny, compiled."""
    pde = _pypde()
    state = _pypde_state(pde, nx, ny, dx)
    stepper = pde.EulerSolver(_fused_nb(pde), backend="numba").make_stepper(state, dt=dt)
    stepper(state, 0.0, dt)  # numba compiles here
    clock = [dt]

    def advance(k: int) -> None:
        clock[0] = stepper(state, clock[0], clock[0] + k * dt)

    return advance, state


def pypde_limit(ny: int, dx: float = PAR["dx"]) -> float:
    """py-pde's explicit Euler step a bit below its stability limit 2/λ_max (λ_max: D times the
    largest eigenvalue of the 5-point no-flux Laplacian on the square plate, plus γ·max ρ_B),
    a whole number of steps to t_end."""
    lam = PAR["D"] * 8.0 / dx**2 * math.cos(math.pi / (2 * ny)) ** 2 + PAR["gamma"]
    return PAR["t_end"] / math.ceil(PAR["t_end"] / (0.998 * 2.0 / lam))


def dt_for(target: float, dts, errs) -> float | None:
    """The Δt at which the error is ``target``, log–log interpolated (None outside)."""
    pts = sorted(zip(dts, errs, strict=True))
    for (d0, e0), (d1, e1) in zip(pts, pts[1:], strict=False):
        if e0 <= target <= e1:
            s = math.log(e1 / e0) / math.log(d1 / d0)
            return d0 * (target / e0) ** (1.0 / s)
    return None


def _steps_to_end(dt: float) -> int:
    return round(PAR["t_end"] / dt)


def measure(nx=512, ny=512, dx=PAR["dx"], steps=8, rounds=5, check_plate=False, peer=False,
            fipy=False) -> tuple[list[dict], list[dict], dict]:  # fmt: skip
    """Errors and step costs of every code (module docstring): ``(errors, costs, info)``, rows
    ``{"code", "dt", "error"}`` and ``{"code", "dt", "s_per_step"}``."""
    ref = final_rho_b(1, ny, 5.0 / 2**14, 2, dx)[:, 0]
    check = final_rho_b(1, ny, 5.0 / 2**13, 2, dx)[:, 0]
    info = {"nx": nx, "ny": ny, "dx": dx, "reference_check": float(np.abs(check - ref).max())}
    print(f"reference: |ρ_B(Δt = 5/2^13) − ρ_B(Δt = 5/2^14)| = {info['reference_check']:.2e}")
    errors = [{"code": f"spectral-{o}", "dt": dt,
               "error": float(np.abs(final_rho_b(1, ny, dt, o, dx)[:, 0] - ref).max())}
              for o in DTS for dt in DTS[o]]  # fmt: skip
    if check_plate:
        for o in DTS:
            plate = final_rho_b(nx, ny, 0.05, o, dx)
            col = next(r["error"] for r in errors if r["code"] == f"spectral-{o}"
                       and r["dt"] == 0.05)  # fmt: skip
            print(f"order {o}, Δt = 0.05: plate error {np.abs(plate - ref[:, None]).max():.3e}, "
                  f"column error {col:.3e}")  # fmt: skip
    if fipy:
        for o in DTS:
            spec = final_rho_b(1, ny, 0.05, o, dx)[:, 0]
            fp = final_rho_b(1, ny, 0.05, o, dx, backend="fipy")[:, 0]
            info[f"fipy_{o}_vs_spectral"] = float(np.abs(fp - spec).max())
            print(f"FiPy against spectral, order {o}, Δt = 0.05: max |Δρ_B| = "
                  f"{info[f'fipy_{o}_vs_spectral']:.2e}")  # fmt: skip
            errors += [dict(r, code=f"fipy-{o}") for r in errors if r["code"] == f"spectral-{o}"]
    if peer:
        limit = pypde_limit(ny, dx)
        err_at = {}

        def pp_error(dt: float) -> float:
            advance, state = pypde_euler(2, ny, dt, dx)
            advance(_steps_to_end(dt) - 1)  # one step was taken when compiling
            return float(np.abs(state.data[1] - ref[None, :]).max())

        for dt in (limit, limit / 2):
            err_at[dt] = pp_error(dt)
        C = err_at[limit / 2] / (limit / 2)
        for target in TARGETS:
            if target < err_at[limit]:
                # first order: C Δt is the error to a few per cent; aim 5% below the target
                dt = PAR["t_end"] / math.ceil(PAR["t_end"] * C / (0.95 * target))
                err_at.setdefault(dt, pp_error(dt))
        errors += [{"code": "py-pde", "dt": dt, "error": e} for dt, e in sorted(err_at.items())]
        info["pypde_limit"] = limit
        print(f"py-pde Euler: error {err_at[limit]:.3e} at its limit dt = {limit:.4g}")
    steppers, nsteps = {}, {}
    for code in dict.fromkeys(r["code"] for r in errors):
        rows = [r for r in errors if r["code"] == code]
        dts = {r["dt"] for r in rows if code != "py-pde" and r["dt"] == 0.05}
        for target in TARGETS:
            dt = target_dt(code, target, rows)
            if dt is not None:
                dts.add(dt)
        for dt in sorted(dts):
            if code == "py-pde":
                steppers[(code, dt)] = pypde_euler(nx, ny, dt, dx)[0]
            else:
                layer, order = code.split("-")
                steppers[(code, dt)] = _pdebact_stepper(nx, ny, dt, int(order), dx, layer)
            nsteps[(code, dt)] = 1 if code.startswith("fipy") else steps
    fipy_rounds = 2
    cost = step_costs({k: v for k, v in steppers.items() if not k[0].startswith("fipy")},
                      nsteps, rounds)  # fmt: skip
    if fipy:  # seconds per step: few rounds, interleaved with one spectral-2 stepper
        ref_key = next(k for k in steppers if k[0] == "spectral-2")
        sub = {k: v for k, v in steppers.items() if k[0].startswith("fipy")}
        sub[ref_key] = steppers[ref_key]
        fc = step_costs(sub, nsteps, fipy_rounds)
        cost.update({k: v for k, v in fc.items() if k[0].startswith("fipy")})
        info["spectral_2_cost_in_fipy_rounds"] = fc[ref_key]
    costs = [{"code": c, "dt": dt, "s_per_step": s_} for (c, dt), s_ in cost.items()]
    return errors, costs, info


def target_dt(code: str, target: float, errors: list[dict]) -> float | None:
    """The Δt at which ``code`` reaches ``target`` (from its rows of ``errors``): log–log
    interpolated between its measured steps; for py-pde, its stability limit (its largest
    measured Δt) when that is already more accurate, else the measured Δt chosen for the
    target (the largest whose error is at most the target)."""
    rows = sorted((r["dt"], r["error"]) for r in errors if r["code"] == code)
    if not rows:
        return None
    if code == "py-pde":
        ok = [dt for dt, e in rows if e <= target * (1 + 1e-9)]
        return max(ok) if ok else None
    return dt_for(target, *zip(*rows, strict=True))


def work_table(errors: list[dict], costs: list[dict]) -> list[dict]:
    """Per target and code: the Δt that reaches the target, the CPU seconds per unit of model
    time there (cost per step / Δt), and that over ``spectral-2``'s."""
    per_step = {(r["code"], float(r["dt"])): float(r["s_per_step"]) for r in costs}
    out = []
    codes = [c for c in CODES if any(r["code"] == c for r in errors)]
    for target in TARGETS:
        row_cost = {}
        for code in codes:
            dt = target_dt(code, target, errors)
            if dt is None:
                continue
            key = min((k for k in per_step if k[0] == code), key=lambda k: abs(k[1] - dt))
            if abs(key[1] - dt) > 1e-12 * dt:
                raise ValueError(f"{code}: no cost measured at Δt = {dt:g}")
            row_cost[code] = (dt, per_step[key] / dt)
        base = row_cost.get("spectral-2", (math.nan, math.nan))[1]
        for code, (dt, c) in row_cost.items():
            out.append({"target": target, "code": code, "dt": dt, "s_per_unit_time": c,
                        "over_spectral_2": c / base})  # fmt: skip
    return out


def read_rows(path: Path) -> list[dict]:
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    return [{k: (v if k == "code" else float(v)) for k, v in r.items()} for r in rows]


MARKS = {"spectral-1": ("o-", "C0", "pdebact spectral, order 1"),
         "spectral-2": ("s-", "C1", "pdebact spectral, order 2"),
         "fipy-1": ("o--", "C2", "pdebact FiPy, order 1"),
         "fipy-2": ("s--", "C3", "pdebact FiPy, order 2"),
         "py-pde": ("^-", "C4", "py-pde explicit Euler")}  # fmt: skip


def plot(folders: list[Path], path: Path) -> None:
    """CPU seconds per unit of model time against the error, one panel per grid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(folders), figsize=(6.2 * len(folders), 4.4), squeeze=False)
    for ax, folder in zip(axes[0], folders, strict=True):
        tab = read_rows(folder / "table.csv")
        for code, (fmt, col, label) in MARKS.items():
            rs = [r for r in tab if r["code"] == code]
            if rs:
                ax.plot([r["target"] for r in rs], [r["s_per_unit_time"] for r in rs], fmt,
                        color=col, label=label, ms=5)  # fmt: skip
        errs, costs = read_rows(folder / "errors.csv"), read_rows(folder / "costs.csv")
        for code in ("spectral-1", "spectral-2"):  # the default step Δt = 0.05
            e = next((r["error"] for r in errs if r["code"] == code and r["dt"] == 0.05), None)
            c = next((r["s_per_step"] for r in costs if r["code"] == code and r["dt"] == 0.05),
                     None)  # fmt: skip
            if e is not None and c is not None:
                ax.plot(e, c / 0.05, "*", color=MARKS[code][1], ms=12)
        ax.set(xscale="log", yscale="log", xlabel="max |Δρ_B| at t = 5",
               ylabel="CPU s per unit of model time", title=folder.name)  # fmt: skip
        ax.invert_xaxis()
        ax.legend(fontsize=8, title="★: Δt = 0.05", title_fontsize=8)
    fig.suptitle("NB front, 512² plate: cost at equal accuracy")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def markdown(folders: list[Path]) -> str:
    """The README's tables from the committed data: per grid and target, each code's CPU
    seconds per unit of model time (and its Δt), and py-pde's over spectral-2's."""
    out = []
    for folder in folders:
        tab = read_rows(folder / "table.csv")
        codes = [c for c in CODES if any(r["code"] == c for r in tab)]
        head = "| error | " + " | ".join(codes) + " | py-pde / spectral-2 |"
        out += [f"{folder.name}:", "", head, "|---" * (len(codes) + 2) + "|"]
        for target in TARGETS:
            by = {r["code"]: r for r in tab if r["target"] == target}
            cells = [f"{by[c]['s_per_unit_time']:.3g} ({by[c]['dt']:.2g})" if c in by else "–"
                     for c in codes]  # fmt: skip
            pp = by.get("py-pde")
            ratio = f"{pp['over_spectral_2']:.1f}×" if pp else "–"
            out.append(f"| {target:g} | " + " | ".join(cells) + f" | {ratio} |")
        out.append("")
    return "\n".join(out)


def report(table: list[dict]) -> None:
    print("| error | code | Δt | CPU s per unit time | × spectral-2 |\n|---|---|---|---|---|")
    for r in table:
        print(f"| {r['target']:g} | {r['code']} | {r['dt']:.3g} | {r['s_per_unit_time']:.3g} | "
              f"{r['over_spectral_2']:.2f} |")  # fmt: skip


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--nx", type=int, default=512)
    p.add_argument("--ny", type=int, default=512)
    p.add_argument("--dx", type=float, default=PAR["dx"])
    p.add_argument("--steps", type=int, default=8, help="steps per timing round")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--check-plate", action="store_true", help="plate error at Δt = 0.05 too")
    p.add_argument("--peer", action="store_true", help="py-pde's explicit Euler too")
    p.add_argument("--fipy", action="store_true", help="the FiPy layer's cost too")
    p.add_argument("--out", type=Path, default=None, help="write the CSVs here")
    p.add_argument("--plot", action="store_true", help="redraw the figure from the data")
    p.add_argument("--markdown", action="store_true", help="print the README tables")
    a = p.parse_args(argv)
    folders = sorted(d for d in DATA.glob("dx*") if (d / "table.csv").is_file())
    if a.plot or a.markdown:
        if a.plot:
            plot(folders, HERE / "figures" / "time_order.png")
        if a.markdown:
            print(markdown(folders))
        return
    errors, costs, info = measure(a.nx, a.ny, a.dx, a.steps, a.rounds, a.check_plate, a.peer,
                                  a.fipy)  # fmt: skip
    table = work_table(errors, costs)
    report(table)
    if a.out:
        a.out.mkdir(parents=True, exist_ok=True)
        write_csv(a.out / "errors.csv", errors)
        write_csv(a.out / "costs.csv", costs)
        write_csv(a.out / "table.csv", table)
        write_csv(a.out / "info.csv", [info])
        folders = sorted(d for d in DATA.glob("dx*") if (d / "table.csv").is_file())
        plot(folders or [a.out], HERE / "figures" / "time_order.png")


if __name__ == "__main__":
    main()
