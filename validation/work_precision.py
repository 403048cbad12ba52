r"""What accuracy costs in time (work–precision): NB front, sNB ensemble front, agents' mechanics.

Cost is the CPU time of the process (``time.process_time``) spent in each run, not wall time:
the runs are single-threaded (run with ``NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1``) and the machine
may be shared.

**NB** (mean field): a planar front (D_B = γ = C0 = 1, v* = 2) in a strip, for a grid of
(dx, dt), linear-solver tolerances and both solver layers. The error is that of the measured speed
over [t_end/2, t_end] against (a) the continuum prediction v* less Bramson's lag and (b) the speed
of the discrete scheme (`pdebact.theory.discrete_front_speed`) less the same lag, both limited to
≈ 2e-3 at these times by the slower pre-asymptotic corrections, and (c) a fine reference run
(dx = 1/32, dt = 0.0025) measured over the same window, which isolates the discretisation error.

**sNB** (noisy): the ensemble-mean speed over [30, 60] of a front in a narrow strip with the
paper's D_B = 5e-4, γ = 1, C0 = 1 and the paper's noise strength, against a fine reference
ensemble. Choices, and why:

- *Continuum noise scaling*, σ² = μ²/V_cell (``SNB``). With the paper's lattice scaling
  (σ = μ per cell) the noise per unit length, hence the particle number
  N = √(γC0 D_B)/(σ² dx) (`validation.brunet_derrida`), changes with dx, so refining dx would
  change the model and there is no limit to converge to. With the continuum scaling
  N = √(γC0 D_B) L_x/μ² is fixed. On a strip of width L_x = 0.02 (one of the paper's cells)
  μ = 1e-3 is exactly the paper's lattice noise μ = 0.05 at its dx = 0.02, N = 447; the script
  uses a moderate μ = 1e-3/√10, N = 4470 (ln N = 8.4, a Brunet–Derrida deficit of ≈ 5%): the
  member-to-member spread of the speed is 1.7–3.0% there (median 2.3% over the full run's cases)
  against 2.9% at N = 447 (32 members, dx = 0.005), so the paper's strength would need ≈ 1.6×
  the members for the same SE (a first estimate, 1.45% from 32 members at dx = 0.01, promised
  more). The spread is the front's own diffusion, which falls only like 1/ln³N.
- *A strip refined along y only* (width fixed): the square-root noise in one dimension has a
  continuum limit (Mueller–Mytnik–Quastel), in two it does not, so the dx study is along the
  front's direction of motion.
- *D = D_B* instead of the paper's D = 0.1: then ρ ≡ 1 and u = ρ_B obeys the sFKPP equation
  exactly (the Brunet–Derrida setting). With D = 0.1 the 1-D front is in the nutrient-depletion
  transient (0.4–0.47 v*, accelerating; see front_speed in `validation/README.md`) and the
  spread of the speed was 3–7% instead of ≈ 2% (8 members each, t_end = 100–200, N = 447–4470).
- t_end = 60 (the speed over [30, 60]): per-member cost grows like t_end² (the strip grows with
  the run), the variance of the speed falls like 1/t_end, so shorter runs are cheaper for a given
  standard error; 60 is ≈ 1.6 ln²N, the relaxation time of the cut-off front.

The dx × dt grid runs on one column (``nx = 1``), where the spectral layer solves both equations
directly (tridiagonal), so the tolerance has no effect there. The tolerance and solver-layer sweep
runs on two columns (``nx = 2``, same L_x and noise), where the nutrient solve (variable sink) is
the spectral layer's preconditioned CG, as on a plate, against FiPy. FiPy solves the same discrete
equations: with the same seeds it gives the same trajectories (to ≈ 1e-14 at tolerance 1e-10), so
a few FiPy members, paired with the spectral members of the same seeds, give its cost at the same
error. Error bars are the ensemble standard errors of the case and the reference combined; a level
counts as *resolved* when |error| + 2 SE is below it.

**Agents** (a) two collinear rods relaxing an overlap, against the analytic
h(t) = (h0^{-1/2} + E√d0 t/(ζl))^{-2}, for a range of the mechanics ``tolerance``; (b) a
growing colony (built-in ``agents-line``, 75 cells in 50 × 100 µm, grown to t0 with the default
``tolerance``) stepped on from the same state and seed with ``tolerance`` = 4e-3 … 2.5e-4
against a tight-tolerance reference (costs in force evaluations): the positional difference of
cells matched by id (the runs divide the same cells at the same steps as long as the ids match,
which is checked) after a short horizon.

For each part, the script prints the cheapest setting that reaches 1% and 0.1%.

Run: ``python -m validation.work_precision --quick`` (≈ 70 s of CPU) or ``--full`` (≈ 6 min);
``--snb-orders`` runs only the sNB ensembles at ``solver.time_order`` 1 and 2 (`snb_time_orders`,
192 members per case, ≈ 15 min).
"""

from __future__ import annotations

import math
import os
import time

import numpy as np

import pdebact
from pdebact import theory

from .common import out_dir, parser, strip_scene, write_csv

# ------------------------------------------------------------------------------------------ NB


def nb_cases(quick: bool):
    dxs = (0.5, 0.25, 0.125) if quick else (0.5, 0.35, 0.25, 0.18, 0.125, 0.0625)
    dts = (0.1, 0.05, 0.02) if quick else (0.2, 0.1, 0.05, 0.02, 0.01, 0.005)
    for dx in dxs:
        for dt in dts:
            yield {"dx": dx, "dt": dt, "backend": "spectral", "tolerance": 1e-10}
    for backend, tol in (
        (("fipy", 1e-10), ("fipy", 1e-6))
        if quick
        else (("fipy", 1e-10), ("fipy", 1e-8), ("fipy", 1e-6), ("spectral", 1e-6))
    ):
        yield {"dx": 0.25, "dt": 0.05, "backend": backend, "tolerance": tol}


def _speed(dx, dt, t_end, backend="spectral", tolerance=1e-10):
    sc = strip_scene(1.0, 1.0, dx, dt, t_end, 2.0 * t_end + 30.0, every=0.5)
    sc = sc.replace(**{"solver.backend": backend, "solver.tolerance": tolerance})
    t0 = time.process_time()
    o = pdebact.run(sc).observables
    cpu = time.process_time() - t0
    return theory.fit_speed(o["t"], o["front_position"], t_end / 2, t_end), cpu


def nb_front(quick: bool = True) -> list[dict]:
    t_end = 30.0 if quick else 60.0
    t1 = t_end / 2
    v_ref, _ = _speed(1 / 32, 0.0025, t_end)
    rows = []
    for case in nb_cases(quick):
        v, cpu = _speed(case["dx"], case["dt"], t_end, case["backend"], case["tolerance"])
        v_c = theory.bramson_mean_speed(2.0, 1.0, t1, t_end)
        vd, ld = theory.discrete_front_speed(1.0, 1.0, case["dx"], case["dt"])
        v_d = theory.bramson_mean_speed(vd, ld, t1, t_end)
        rows.append({
            **case, "cpu_s": cpu, "speed": v, "error_vs_continuum": abs(v / v_c - 1),
            "error_vs_discrete": abs(v / v_d - 1), "error_vs_reference": abs(v / v_ref - 1),
        })  # fmt: skip
    return rows


# ----------------------------------------------------------------------------------------- sNB

#: the sNB strip: the paper's D_B, γ, C0 = 1 and noise (continuum scaling, see the docstring)
SNB = {"D_B": 5e-4, "gamma": 1.0, "C0": 1.0, "mu": 1e-3 / math.sqrt(10.0), "Lx": 0.02,
       "b": 0.3, "t_end": 60.0, "Ly": 3.6}  # fmt: skip


def snb_particle_number() -> float:
    """N = √(γC0 D_B) L_x/μ² of the strip (continuum noise scaling)."""
    p = SNB
    return math.sqrt(p["gamma"] * p["C0"] * p["D_B"]) * p["Lx"] / p["mu"] ** 2


def snb_scene(dx, dt, seed, nx=1, backend="spectral", tolerance=1e-10, method="auto",
              time_order=1):  # fmt: skip
    """sNB (D = D_B: sFKPP) in a strip of width SNB['Lx'], ``nx`` columns, dy = dx."""
    p = SNB
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": p["t_end"], "dt": dt, "seed": seed},
        "domain": {"Lx": p["Lx"], "Ly": p["Ly"], "nx": nx, "ny": int(round(p["Ly"] / dx))},
        "initial": {"C0": p["C0"], "a": 20.0, "b": p["b"]},
        "effects": {
            "nutrient_diffusion": {"D": p["D_B"]},
            "bacteria_diffusion": {"D_B": p["D_B"]},
            "growth": {"gamma": p["gamma"]},
            "noise": {"mu": p["mu"], "scaling": "continuum"},
        },
        "output": {"every": 1.0, "png": False},
        "solver": {"backend": backend, "tolerance": tolerance, "method": method,
                   "time_order": time_order},
    })  # fmt: skip


def snb_member(dx, dt, seed, **solver) -> dict:
    """One member: its speed over [t_end/2, t_end], CPU seconds, CG iterations per solve."""
    t_end = SNB["t_end"]
    t0 = time.process_time()
    r = pdebact.run(snb_scene(dx, dt, seed, **solver))
    cpu = time.process_time() - t0
    o, m = r.observables, r.model
    stats = m.solver_stats().get("c", {})
    return {"speed": theory.fit_speed(o["t"], o["front_position"], t_end / 2, t_end), "cpu": cpu,
            "iterations": stats.get("iterations", 0) / max(stats.get("solves", 1), 1),
            "method": m.linear_method, "backend": m.backend}  # fmt: skip


def snb_ensemble(case: dict, seeds) -> tuple[dict, list[dict]]:
    """Mean ± SE of the members' speeds and their mean CPU time, for one setting."""
    members = [snb_member(case["dx"], case["dt"], s, nx=case["nx"], backend=case["backend"],
                          tolerance=case["tolerance"], method=case.get("method", "auto"),
                          time_order=case.get("time_order", 1))
               for s in seeds]  # fmt: skip
    v = np.array([m["speed"] for m in members])
    cpu = np.array([m["cpu"] for m in members])
    n = v.size
    sd = float(v.std(ddof=1)) if n > 1 else float("nan")
    row = {**case, "method": members[0]["method"], "n": n, "speed": float(v.mean()),
           "speed_sd": sd, "speed_se": sd / math.sqrt(n), "cpu_s": float(cpu.mean()),
           "cpu_ensemble_s": float(cpu.sum()),
           "cg_iterations_per_solve": float(np.mean([m["iterations"] for m in members])),
           }  # fmt: skip
    return row, members


def snb_plan(quick: bool) -> dict:
    """Ensemble sizes and settings (see the module docstring)."""
    if quick:
        return {"dxs": (0.04, 0.02, 0.01), "dts": (0.2, 0.1, 0.05), "n": 16,
                "ref": (0.005, 0.025, 32), "tol_at": (0.02, 0.1), "tols": (1e-2, 1e-4, 1e-10),
                "n_tol": 16, "n_fipy": 1}  # fmt: skip
    return {"dxs": (0.04, 0.02, 0.01, 0.005), "dts": (0.2, 0.1, 0.05, 0.025), "n": 48,
            "ref": (0.0025, 0.0125, 96), "tol_at": (0.01, 0.05), "tols": (1e-2, 1e-4, 1e-6, 1e-10),
            "n_tol": 32, "n_fipy": 2}  # fmt: skip


def _mf_speed(dx: float, dt: float) -> float:
    """Mean-field speed of the discrete scheme at (dx, dt) (no noise, no Bramson lag)."""
    p = SNB
    return theory.discrete_front_speed(p["gamma"] * p["C0"], p["D_B"], dx, dt)[0]


def _errors(row: dict, ref: dict, prefix: str = "") -> dict:
    """Relative error of row's mean speed against ref's, with the combined SE."""
    e = row["speed"] / ref["speed"] - 1.0
    se = math.hypot(row["speed_se"], row["speed"] * ref["speed_se"] / ref["speed"]) / ref["speed"]
    return {f"{prefix}error": e, f"{prefix}abs_error": abs(e), f"{prefix}error_se": se,
            f"{prefix}error_upper": abs(e) + 2.0 * se}  # fmt: skip


def snb_front(quick: bool = True) -> list[dict]:
    """The sNB part: dx × dt grid (1 column), tolerance and layers (2 columns), reference."""
    plan = snb_plan(quick)
    dx_r, dt_r, n_r = plan["ref"]
    ref, _ = snb_ensemble({"strategy": "reference", "backend": "spectral", "nx": 1,
                           "tolerance": 1e-10, "dx": dx_r, "dt": dt_r},
                          range(5000, 5000 + n_r))  # fmt: skip
    v_star = theory.pulled_front_speed(SNB["gamma"], SNB["D_B"], SNB["C0"])
    mf_ref = _mf_speed(dx_r, dt_r)
    rows = []

    def finish(row: dict, extra: dict | None = None) -> dict:
        row.update(_errors(row, ref))
        mf = _mf_speed(row["dx"], row["dt"])
        row.update({"mf_error_estimate": mf / mf_ref - 1.0, "mf_speed": mf,
                    "speed_over_vstar": row["speed"] / v_star, **(extra or {})})  # fmt: skip
        rows.append(row)
        return row

    seeds = range(1000, 1000 + plan["n"])
    for dx in plan["dxs"]:
        for dt in plan["dts"]:
            case = {"strategy": "spectral, 1 column (direct)", "backend": "spectral", "nx": 1,
                    "tolerance": 1e-10, "dx": dx, "dt": dt}  # fmt: skip
            finish(snb_ensemble(case, seeds)[0])
    dx, dt = plan["tol_at"]
    tseeds = range(2000, 2000 + plan["n_tol"])
    tight = None
    for tol in sorted(plan["tols"]):  # tightest first: the others are compared with it too
        case = {"strategy": "spectral, 2 columns (PCG)", "backend": "spectral", "nx": 2,
                "tolerance": tol, "dx": dx, "dt": dt}  # fmt: skip
        row, members = snb_ensemble(case, tseeds)
        if tight is None:
            tight, tight_members = row, members
        finish(row, _errors(row, tight, "tight_"))
    # FiPy (CG, tolerance 1e-10) on the first seeds of the tight spectral ensemble: paired
    fipy = [snb_member(dx, dt, s, nx=2, backend="fipy", tolerance=min(plan["tols"]))
            for s in tseeds[: plan["n_fipy"]]]  # fmt: skip
    paired = max(
        abs(f["speed"] / m["speed"] - 1) for f, m in zip(fipy, tight_members, strict=False)
    )
    row = {**tight, "strategy": "fipy, 2 columns (CG)", "backend": "fipy",
           "method": fipy[0]["method"], "n": len(fipy),
           "cpu_s": float(np.mean([f["cpu"] for f in fipy])),
           "cpu_ensemble_s": float(np.sum([f["cpu"] for f in fipy])),
           "cg_iterations_per_solve": float(np.mean([f["iterations"] for f in fipy]))}  # fmt: skip
    # same trajectories as the spectral members of the same seeds: the spectral ensemble's
    # speed and error stand for FiPy's (``paired_max_rel_diff`` says how closely they agree)
    finish(row, {**_errors(tight, tight, "tight_"), "paired_max_rel_diff": paired})
    ref_row = {**ref, **_errors(ref, ref)}
    ref_row.update({"mf_error_estimate": 0.0, "mf_speed": mf_ref,
                    "speed_over_vstar": ref["speed"] / v_star})  # fmt: skip
    rows.append(ref_row)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return [{k: r.get(k, float("nan")) for k in keys} for r in rows]


#: the time-order comparison of the sNB ensemble speed: grid, steps, members, the reference
#: step at that grid and the finer grid of the study's reference (`snb_plan`, full)
SNB_ORDERS = {"dx": 0.01, "dts": (0.2, 0.1, 0.05, 0.025), "n": 192, "ref_dt": 0.0125,
              "fine_dx": 0.0025}  # fmt: skip


def snb_time_orders(plan: dict = SNB_ORDERS) -> list[dict]:
    r"""The dt error of the sNB ensemble speed at ``solver.time_order`` 1 and 2 (strip of
    `SNB`, one column): for each Δt an ensemble of ``plan['n']`` members per order at
    ``plan['dx']``; ``error`` against a time_order = 2 ensemble at ``plan['ref_dt']`` on the
    same grid (the dt error alone), ``total_error`` against one at ``plan['ref_dt']`` on the
    grid ``plan['fine_dx']`` (dx and dt errors together, as the study's "1%" settings), each ±
    the combined SE. The references use other seeds. The two orders draw different noise for
    the same seed (order 2 keys its two half steps by 2 × step and 2 × step + 1), so their
    ensembles are independent and compared by their combined SE."""
    n = plan["n"]
    base = {"backend": "spectral", "nx": 1, "tolerance": 1e-10}
    refs = {}
    for name, dx, first in (("orders", plan["dx"], 7000), ("fine", plan["fine_dx"], 9000)):
        case = {"strategy": f"{name} reference", **base, "dx": dx, "dt": plan["ref_dt"],
                "time_order": 2}  # fmt: skip
        refs[name], _ = snb_ensemble(case, range(first, first + n))
    ref, fine = refs["orders"], refs["fine"]
    rows = []
    for dt in plan["dts"]:
        for order in (1, 2):
            case = {"strategy": f"order {order}", **base, "dx": plan["dx"], "dt": dt,
                    "time_order": order}  # fmt: skip
            row, _ = snb_ensemble(case, range(1000, 1000 + n))
            rows.append({**row, **_errors(row, ref), **_errors(row, fine, "total_")})
    rows.append({**ref, **_errors(ref, ref), **_errors(ref, fine, "total_")})
    rows.append({**fine, **_errors(fine, ref), **_errors(fine, fine, "total_")})
    keys = list(dict.fromkeys(k for r in rows for k in r))
    return [{k: r.get(k, float("nan")) for k in keys} for r in rows]


# -------------------------------------------------------------------------------------- agents


def agent_pair(quick: bool = True) -> list[dict]:
    import particles

    tols = (1e-3, 3e-4, 1e-4, 3e-5, 1e-5, 3e-6)
    if not quick:
        tols = (3e-3, *tols, 1e-6)
    rows = []
    for m in tols:
        p = particles.CellParams(tolerance=m)
        l, h0, T = 2.0, 0.1, 5e-3
        box = particles.Box(40.0, 40.0)
        st = particles.CellState.from_arrays([10.0, 10.0 + l + p.d0 - h0], [10.0, 10.0],
                                             [0.0, 0.0], [l, l])  # fmt: skip
        particles.relax(st.copy(), p, box, 1e-6)  # compile
        t0 = time.process_time()
        st, info = particles.relax(st, p, box, T)
        cpu = time.process_time() - t0
        h = p.d0 - (st.x[1] - st.x[0] - l)
        exact = (h0**-0.5 + p.E * math.sqrt(p.d0) * T / (p.zeta * l)) ** -2
        rows.append({"tolerance": m, "substeps": info.n_evals, "cpu_s": cpu, "overlap": h,
                     "exact": exact, "error": abs(h / exact - 1),
                     # second order with the error per step controlled: ∝ tolerance^{2/3}
                     "error_estimate": (m / tols[0]) ** (2 / 3)})  # fmt: skip
    return rows


def colony_plan(quick: bool) -> dict:
    """Start times of the two phases (h), horizons (h), ``tolerance`` values and the reference."""
    if quick:
        return {"phases": (("inoculum", 0.0), ("grown", 6.0)),
                "horizons": (0.005, 0.02, 0.1, 0.5),
                "moves": (4e-3, 1e-3, 2.5e-4), "ref": 1e-5}  # fmt: skip
    return {"phases": (("inoculum", 0.0), ("grown", 12.0)),
            "horizons": (0.005, 0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0),
            "moves": (4e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4, 6e-5),
            "ref": 3e-6}  # fmt: skip


def _snapshot(model) -> tuple[np.ndarray, ...]:
    st = model.cells
    o = np.argsort(st.id)
    return st.id[o].copy(), st.x[o].copy(), st.y[o].copy(), st.theta[o].copy()


def _colony_phase(phase: str, t0: float, plan: dict) -> list[dict]:
    import particles

    hs = plan["horizons"]
    base = pdebact.load_scene("agents-line", {"scene.t_end": t0 + max(hs), "output.every": max(hs)})
    pre = pdebact.build(base)
    pre.advance(t0)
    state = pre.checkpoint_arrays()
    warm = pdebact.build(base)  # compile the numba kernels outside the timed runs
    warm.restore(state)
    warm.advance(t0 + base.dt)
    runs = {}
    for m in (*plan["moves"], plan["ref"]):
        model = pdebact.build(base.replace(**{"effects.mechanics.tolerance": m}))
        model.restore(state)
        # what sets the mechanics steps, over one coupling step from the start state
        _, info = particles.relax(model.cells.copy(), model.params, model.box, base.dt)
        snaps, cpus, subs = [], [], []
        sub0, c0 = model.mechanics_evals, time.process_time()
        for h in hs:
            model.advance(t0 + h)
            cpus.append(time.process_time() - c0)
            subs.append(model.mechanics_evals - sub0)
            snaps.append(_snapshot(model))
        runs[m] = (snaps, cpus, subs, info.limits)
    ref, cpu_ref, sub_ref, _ = runs[plan["ref"]]
    Lx, Ly = base.domain.Lx, base.domain.Ly
    rows = []
    for m in plan["moves"]:
        snaps, cpus, subs, limits = runs[m]
        n_lim = max(sum(limits), 1)
        for k, h in enumerate(hs):
            (i, x, y, th), (ir, xr, yr, thr) = snaps[k], ref[k]
            match = i.shape == ir.shape and bool((i == ir).all())
            common, a, b = np.intersect1d(i, ir, return_indices=True)
            dx = (x[a] - xr[b] + Lx / 2) % Lx - Lx / 2
            dy = (y[a] - yr[b] + Ly / 2) % Ly - Ly / 2
            dth = (th[a] - thr[b] + np.pi / 2) % np.pi - np.pi / 2
            dr = np.hypot(dx, dy)
            rows.append({
                "phase": phase, "t0": t0, "tolerance": m, "reference": plan["ref"], "horizon": h,
                "n_cells": int(i.size), "n_cells_ref": int(ir.size), "ids_match": match,
                "n_matched": int(common.size), "rms_dr": float(np.sqrt(np.mean(dr**2))),
                "max_dr": float(dr.max()), "rms_dtheta": float(np.sqrt(np.mean(dth**2))),
                "cpu_s": cpus[k], "substeps": subs[k], "cpu_ref_s": cpu_ref[k],
                "substeps_ref": sub_ref[k],
                "frac_step_displacement": limits[1] / n_lim,
                "frac_step_error": limits[2] / n_lim,
            })  # fmt: skip
    return rows


def agent_colony(quick: bool = True) -> list[dict]:
    """A colony stepped from one state with several mechanics ``tolerance``, against a tight one.

    Two phases of built-in ``agents-line``: from the inoculum (randomly oriented, overlapping
    cells pushed apart: fast motion) and from a grown colony (slow growth-driven motion).
    Same seed and start state in every run; cells are matched by id.
    """
    plan = colony_plan(quick)
    return [r for phase, t0 in plan["phases"] for r in _colony_phase(phase, t0, plan)]


# ------------------------------------------------------------------------------------- summary


def cheapest(rows: list[dict], key: str, level: float, cost: str = "cpu_s") -> dict | None:
    ok = [r for r in rows if r[key] <= level]
    return min(ok, key=lambda r: r[cost]) if ok else None


def run(quick: bool = True, out=None) -> dict:
    out = out_dir(out or os.environ.get("PDEBACT_VALIDATION_OUT"))
    timing = {}

    def timed(name, fn):
        t = time.process_time()
        res = fn(quick)
        timing[name] = timing.get(name, 0.0) + time.process_time() - t
        return res

    nb, snb = timed("nb", nb_front), timed("snb", snb_front)
    pair, colony = timed("agents", agent_pair), timed("agents", agent_colony)
    write_csv(out / "work_precision_nb.csv", nb)
    write_csv(out / "work_precision_snb.csv", snb)
    write_csv(out / "work_precision_agents.csv", pair)
    write_csv(out / "work_precision_colony.csv", colony)
    _plot(out, nb, snb, pair, colony)
    return {"nb": nb, "snb": snb, "agents": pair, "colony": colony, "cpu_s": timing}


def _plot(out, nb, snb, pair, colony) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(16, 9))
    axes = axes.ravel()
    keys = ("error_vs_continuum", "error_vs_discrete", "error_vs_reference")
    for ax, key in zip(axes[:3], keys, strict=True):
        for backend, marker in (("spectral", "o"), ("fipy", "s")):
            rs = [r for r in nb if r["backend"] == backend]
            ax.loglog([r["cpu_s"] for r in rs], [max(r[key], 1e-7) for r in rs], marker,
                      label=backend)  # fmt: skip
        ax.set_ylabel(key.replace("_", " "))
        ax.set_title("NB front speed")
    ax = axes[3]
    floor = 1e-4
    grid = [r for r in snb if r["strategy"].startswith("spectral, 1")]
    for dt in sorted({r["dt"] for r in grid}):
        rs = sorted((r for r in grid if r["dt"] == dt), key=lambda r: r["cpu_s"])
        ax.errorbar([r["cpu_s"] for r in rs], [max(r["abs_error"], floor) for r in rs],
                    yerr=[r["error_se"] for r in rs], fmt="o-", ms=4, capsize=2,
                    label=f"spectral 1 col, dt={dt:g} (dx ↓ →)")  # fmt: skip
    for strat, fmt in (("spectral, 2 columns (PCG)", "s--"), ("fipy, 2 columns (CG)", "D")):
        rs = sorted((r for r in snb if r["strategy"] == strat), key=lambda r: r["cpu_s"])
        ax.errorbar([r["cpu_s"] for r in rs], [max(r["abs_error"], floor) for r in rs],
                    yerr=[r["error_se"] for r in rs], fmt=fmt, ms=5, capsize=2,
                    label=f"{strat}" + (", tol ↑ ←" if "PCG" in strat else ""))  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylabel("|ensemble-mean speed / reference − 1| (± SE)")
    ax.set_title("sNB ensemble front speed, per-member CPU")
    ax = axes[4]
    ax.loglog([r["substeps"] for r in pair], [r["error"] for r in pair], "o-", label="measured")
    ax.loglog([r["substeps"] for r in pair], [r["error_estimate"] for r in pair], "k:",
              label="∝ tolerance^(2/3)")  # fmt: skip
    for r in pair:
        ax.annotate(f"{r['tolerance']:g}", (r["substeps"], r["error"]), fontsize=7)
    ax.set_ylim(top=1.0)
    ax.set_ylabel("relative error of the overlap")
    ax.set_title("agents: Hertz pair relaxation, tolerance")
    ax = axes[5]
    hs = sorted({r["horizon"] for r in colony})
    for phase, ls in (("inoculum", "-"), ("grown", "--")):
        for h, color in zip((hs[0], hs[len(hs) // 2], hs[-1]), "C0 C1 C2".split(), strict=True):
            rs = sorted((r for r in colony if r["horizon"] == h and r["phase"] == phase),
                        key=lambda r: r["substeps"])  # fmt: skip
            ax.loglog([r["substeps"] for r in rs], [max(r["rms_dr"], 1e-7) for r in rs],
                      "o" + ls, color=color, ms=4, label=f"{phase}, after {h:g} h")  # fmt: skip
            if h == hs[-1]:
                for r in rs:
                    ax.annotate(f"{r['tolerance']:g}", (r["substeps"], r["rms_dr"]), fontsize=7)
    ax.set_ylabel("rms |Δr| of cells matched by id (d0)")
    ax.set_title(f"agents: colony vs tolerance = {colony[0]['reference']:g}")
    for i, ax in enumerate(axes):
        ax.axhline(0.01, color="k", lw=0.6)
        ax.axhline(0.001, color="k", lw=0.6, ls="--")
        ax.set_xlabel("CPU time (s)" if i < 4 else "mechanics sub-steps (CPU: µs to ms)")
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "work_precision.png", dpi=110)
    plt.close(fig)


def _report(res: dict) -> None:
    for key in ("error_vs_continuum", "error_vs_discrete", "error_vs_reference"):
        for level in (0.01, 0.001):
            r = cheapest(res["nb"], key, level)
            best = "none" if r is None else (
                f"dx={r['dx']} dt={r['dt']} {r['backend']} tol={r['tolerance']:g}: "
                f"{r[key]:.2e} in {r['cpu_s']:.2f} s")  # fmt: skip
            print(f"NB {key} <= {level:g}: {best}")
    snb = [r for r in res["snb"] if r["strategy"] != "reference"]
    for level in (0.01, 0.001):
        for key, what in (("abs_error", "point estimate"), ("error_upper", "resolved, |e|+2SE")):
            r = cheapest(snb, key, level)
            best = "none" if r is None else (
                f"{r['strategy']} dx={r['dx']} dt={r['dt']} tol={r['tolerance']:g}: "
                f"{r['error']:+.2e} ± {r['error_se']:.1e}, {r['cpu_s']:.3f} s/member")  # fmt: skip
            print(f"sNB |error| <= {level:g} ({what}): {best}")
    for level in (0.01, 0.001):
        r = cheapest(res["agents"], "error", level)
        best = "none" if r is None else (
            f"tolerance={r['tolerance']:g}: {r['error']:.2e}, {r['substeps']} sub-steps, "
            f"{r['cpu_s'] * 1e3:.1f} ms")  # fmt: skip
        print(f"agents pair <= {level:g}: {best}")
    hs = sorted({r["horizon"] for r in res["colony"]})
    for phase in dict.fromkeys(r["phase"] for r in res["colony"]):
        for h in (hs[0], hs[-1]):
            rs = [r for r in res["colony"] if r["phase"] == phase and r["horizon"] == h]
            for level in (0.01, 0.001):
                r = cheapest(rs, "rms_dr", level, cost="substeps")  # ms of CPU: jitter
                best = "none" if r is None else (
                    f"tolerance={r['tolerance']:g}: {r['rms_dr']:.2e} d0, {r['substeps']} "
                    f"sub-steps, {r['cpu_s']:.3f} s")  # fmt: skip
                print(f"agents colony ({phase}) after {h:g} h, rms |Δr| <= {level:g} d0: {best}")
    print("NB cases: dx, dt, backend, tol, CPU s, error vs continuum / discrete / reference")
    for r in res["nb"]:
        keys = ("error_vs_continuum", "error_vs_discrete", "error_vs_reference")
        errs = " ".join(f"{r[k]:.2e}" for k in keys)
        print(f"  {r['dx']:<6} {r['dt']:<5} {r['backend']:<8} {r['tolerance']:<6g} "
              f"{r['cpu_s']:7.2f} {errs}")  # fmt: skip
    ref = next(r for r in res["snb"] if r["strategy"] == "reference")
    print(f"sNB: N = {snb_particle_number():.0f}; reference dx={ref['dx']} dt={ref['dt']} "
          f"n={ref['n']}: v = {ref['speed']:.5f} ± {ref['speed_se']:.5f} "
          f"({ref['speed_over_vstar']:.4f} v*), member sd {ref['speed_sd'] / ref['speed']:.2%}, "
          f"{ref['cpu_s']:.2f} s per member")  # fmt: skip
    print(
        "sNB cases: strategy, dx, dt, tol, n, CPU s/member, CG it/solve, error ± SE, "
        "mean-field estimate, error vs tightest tol"
    )
    for r in snb:
        tight = "" if math.isnan(r.get("tight_error", math.nan)) else (
            f" tight {r['tight_error']:+.2e} ± {r['tight_error_se']:.1e}")  # fmt: skip
        pair = "" if math.isnan(r.get("paired_max_rel_diff", math.nan)) else (
            f" paired |Δv/v| {r['paired_max_rel_diff']:.1e}")  # fmt: skip
        print(f"  {r['strategy']:<27} {r['dx']:<6} {r['dt']:<6} {r['tolerance']:<6g} {r['n']:>3} "
              f"{r['cpu_s']:7.3f} {r['cg_iterations_per_solve']:5.1f} "
              f"{r['error']:+.2e} ± {r['error_se']:.1e}  mf {r['mf_error_estimate']:+.2e}"
              f"{tight}{pair}")  # fmt: skip
    print(
        "agents colony: phase, tolerance, horizon h, cells, ids match, rms |Δr|, max |Δr|, rms Δθ, "
        "CPU s, sub-steps (reference: CPU s, sub-steps)"
    )
    for r in res["colony"]:
        print(f"  {r['phase']:<8} {r['tolerance']:<7g} {r['horizon']:<5g} {r['n_cells']:>4} "
              f"{r['ids_match']!s:5} "
              f"{r['rms_dr']:.2e} {r['max_dr']:.2e} {r['rms_dtheta']:.2e} {r['cpu_s']:6.3f} "
              f"{r['substeps']:>7} ({r['cpu_ref_s']:.2f}, {r['substeps_ref']}); "
              f"step set by max_move {r['frac_step_displacement']:.2f}, "
              f"error control {r['frac_step_error']:.2f}")  # fmt: skip
    print("CPU s by part: " + ", ".join(f"{k} {v:.1f}" for k, v in res["cpu_s"].items()))


if __name__ == "__main__":
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--snb-orders", action="store_true",
                   help="only the sNB ensemble speed at time_order 1 and 2")  # fmt: skip
    args = p.parse_args()
    if args.snb_orders:
        rows = snb_time_orders()
        write_csv(out_dir(args.out) / "work_precision_snb_orders.csv", rows)
        for r in rows:
            print(f"{r['strategy']:<16} dx={r['dx']:<7g} dt={r['dt']:<7g} v={r['speed']:.5f} "
                  f"± {r['speed_se']:.5f}  dt error {100 * r['error']:+.2f} ± "
                  f"{100 * r['error_se']:.2f}%  total {100 * r['total_error']:+.2f} ± "
                  f"{100 * r['total_error_se']:.2f}%  CPU {r['cpu_s']:.3g} s")  # fmt: skip
    else:
        _report(run(quick=not args.full, out=args.out))
