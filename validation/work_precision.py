r"""What accuracy costs in time (work–precision), for the NB front and the agents' mechanics.

NB: a planar mean-field front (D_B = γ = C0 = 1, v* = 2) in a strip, for a grid of (dx, dt),
linear-solver tolerances and both solver layers. The error is that of the measured speed over
[t_end/2, t_end] against (a) the continuum prediction v* less Bramson's lag and (b) the speed of the
discrete scheme (`pdebact.theory.discrete_front_speed`) less the same lag, both limited to ≈ 2e-3
at these times by the slower pre-asymptotic corrections, and (c) a fine reference run
(dx = 1/32, dt = 0.0025) measured over the same window, which isolates the discretisation error;
the cost is the wall time of the run. Agents: two collinear rods relaxing an overlap, against the
analytic h(t) = (h0^{-1/2} + E√d0 t/(ζl))^{-2}, for a range of the mechanics step bound
``max_move``.
For each, the script prints the cheapest setting that reaches 1% and 0.1%.

Run: ``python -m validation.work_precision --quick`` (≈ 1 min) or ``--full``.
"""

from __future__ import annotations

import math
import time

import pdebact
from pdebact import theory

from .common import out_dir, parser, strip_scene, write_csv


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
    t0 = time.perf_counter()
    o = pdebact.run(sc).observables
    wall = time.perf_counter() - t0
    return theory.fit_speed(o["t"], o["front_position"], t_end / 2, t_end), wall


def nb_front(quick: bool = True) -> list[dict]:
    t_end = 30.0 if quick else 60.0
    t1 = t_end / 2
    v_ref, _ = _speed(1 / 32, 0.0025, t_end)
    rows = []
    for case in nb_cases(quick):
        v, wall = _speed(case["dx"], case["dt"], t_end, case["backend"], case["tolerance"])
        v_c = theory.bramson_mean_speed(2.0, 1.0, t1, t_end)
        vd, ld = theory.discrete_front_speed(1.0, 1.0, case["dx"], case["dt"])
        v_d = theory.bramson_mean_speed(vd, ld, t1, t_end)
        rows.append({
            **case, "wall_s": wall, "speed": v, "error_vs_continuum": abs(v / v_c - 1),
            "error_vs_discrete": abs(v / v_d - 1), "error_vs_reference": abs(v / v_ref - 1),
        })  # fmt: skip
    return rows


def agent_pair(quick: bool = True) -> list[dict]:
    import particles

    moves = (0.03, 0.01, 0.003, 0.001, 3e-4, 1e-4)
    if not quick:
        moves = (0.1, *moves, 3e-5)
    rows = []
    for m in moves:
        p = particles.CellParams(max_move=m)
        l, h0, T = 2.0, 0.1, 5e-3
        box = particles.Box(40.0, 40.0)
        st = particles.CellState.from_arrays([10.0, 10.0 + l + p.d0 - h0], [10.0, 10.0],
                                             [0.0, 0.0], [l, l])  # fmt: skip
        particles.relax(st.copy(), p, box, 1e-6)  # compile
        t0 = time.perf_counter()
        st, info = particles.relax(st, p, box, T)
        wall = time.perf_counter() - t0
        h = p.d0 - (st.x[1] - st.x[0] - l)
        exact = (h0**-0.5 + p.E * math.sqrt(p.d0) * T / (p.zeta * l)) ** -2
        rows.append({"max_move": m, "substeps": info.n_steps, "wall_s": wall,
                     "overlap": h, "exact": exact, "error": abs(h / exact - 1)})  # fmt: skip
    return rows


def cheapest(rows: list[dict], key: str, level: float) -> dict | None:
    ok = [r for r in rows if r[key] <= level]
    return min(ok, key=lambda r: r["wall_s"]) if ok else None


def run(quick: bool = True, out=None) -> dict:
    out = out_dir(out)
    nb, pair = nb_front(quick), agent_pair(quick)
    write_csv(out / "work_precision_nb.csv", nb)
    write_csv(out / "work_precision_agents.csv", pair)
    _plot(out, nb, pair)
    return {"nb": nb, "agents": pair}


def _plot(out, nb, pair) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(18, 4))
    keys = ("error_vs_continuum", "error_vs_discrete", "error_vs_reference")
    for ax, key in zip(axes[:3], keys, strict=True):
        for backend, marker in (("spectral", "o"), ("fipy", "s")):
            rs = [r for r in nb if r["backend"] == backend]
            ax.loglog([r["wall_s"] for r in rs], [max(r[key], 1e-7) for r in rs], marker,
                      label=backend)  # fmt: skip
        ax.axhline(0.01, color="k", lw=0.6)
        ax.axhline(0.001, color="k", lw=0.6, ls="--")
        ax.set_xlabel("wall time (s)")
        ax.set_ylabel(key.replace("_", " "))
        ax.set_title("NB front speed")
        ax.legend()
    axes[3].loglog([r["wall_s"] for r in pair], [r["error"] for r in pair], "o-")
    for r in pair:
        axes[3].annotate(f"{r['max_move']:g}", (r["wall_s"], r["error"]), fontsize=7)
    axes[3].set_xlabel("wall time (s)")
    axes[3].set_ylabel("relative error of the overlap")
    axes[3].set_title("agents: Hertz pair relaxation, max_move")
    fig.tight_layout()
    fig.savefig(out / "work_precision.png", dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    args = parser(__doc__.splitlines()[0]).parse_args()
    res = run(quick=not args.full, out=args.out)
    for key in ("error_vs_continuum", "error_vs_discrete", "error_vs_reference"):
        for level in (0.01, 0.001):
            r = cheapest(res["nb"], key, level)
            best = "none" if r is None else (
                f"dx={r['dx']} dt={r['dt']} {r['backend']} tol={r['tolerance']:g}: "
                f"{r[key]:.2e} in {r['wall_s']:.2f} s")  # fmt: skip
            print(f"NB {key} <= {level:g}: {best}")
    for level in (0.01, 0.001):
        r = cheapest(res["agents"], "error", level)
        best = "none" if r is None else (
            f"max_move={r['max_move']:g}: {r['error']:.2e}, {r['substeps']} sub-steps, "
            f"{r['wall_s'] * 1e3:.1f} ms")  # fmt: skip
        print(f"agents pair <= {level:g}: {best}")
    print("NB cases: dx, dt, backend, tol, wall s, error vs continuum / discrete / reference")
    for r in res["nb"]:
        keys = ("error_vs_continuum", "error_vs_discrete", "error_vs_reference")
        errs = " ".join(f"{r[k]:.2e}" for k in keys)
        print(f"  {r['dx']:<6} {r['dt']:<5} {r['backend']:<8} {r['tolerance']:<6g} "
              f"{r['wall_s']:7.2f} {errs}")  # fmt: skip
