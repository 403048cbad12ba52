"""The agent-model validation scripts at --quick size, with the checks their data support.

The quick colonies are small (30 × 120 µm, 30 h, 2 seeds), so the checks are physical facts that
hold member by member (the yield bound, how far nutrient diffusion reaches) or effects many
standard errors large (speed against C0); the paper's numbers (C* ≈ 192 at t k_div = 9) need
``--medium`` or ``--full``.
"""

import csv

import numpy as np
import pytest

from validation import agents_diffusion, agents_nutrient, comparison
from validation.common import read_table

pytestmark = pytest.mark.slow

Y = 1.5 / (6.0 * (np.pi * 0.25 + 1.5 * 0.5 * 3.0))  # d0 φ / (k_c Ā), Table I


@pytest.fixture(scope="module")
def nutrient(tmp_path_factory):
    out = tmp_path_factory.mktemp("agents_nutrient")
    return out, agents_nutrient.run(quick=True, out=out)


def areas(member):
    with open(member / "final_cells.csv") as fh:
        ln = np.array([float(r["length"]) for r in csv.DictReader(fh)])
    return np.pi * 0.25 + ln  # π r0² + 2 r0 l with d0 = 1


def test_speed_grows_with_nutrient(nutrient):
    out, res = nutrient
    for name in ("agents_nutrient.png", "agents_nutrient_colonies.png", "agents_nutrient.csv"):
        assert (out / name).is_file()
    rows = {r["C0"]: r for r in res["rows"]}
    lo, mid, hi = rows[10.0], rows[100.0], rows[400.0]
    # C0 = 10 starves the front (growth layer ≈ √(2 D C0 / k_c) ≈ 2 µm): many SE slower
    assert mid["speed"] - lo["speed"] > 5 * np.hypot(mid["speed_se"], lo["speed_se"])
    assert hi["speed"] >= mid["speed"] - 3 * np.hypot(hi["speed_se"], mid["speed_se"])
    fit = res["fit"]
    assert 0 < fit["cstar"] < 400 and fit["alpha"] > 0


def test_poor_plate_front_roughens(nutrient):
    """The paper: σ_f grows (linearly) in t for C0 ≤ 200."""
    _, res = nutrient
    lo = {r["C0"]: r for r in res["rows"]}[10.0]
    assert lo["roughness_slope"] > 2 * lo["roughness_slope_se"]


def test_grown_area_is_bounded_by_the_yield(nutrient):
    """Every member: cell area grown ≤ Y × nutrient consumed (equality while no cell waits at
    l_max; waiting cells consume without growing)."""
    out, res = nutrient
    size = res["size"]
    folder = out / "agents_nutrient_quick"
    members = sorted(p for p in folder.iterdir() if p.is_dir())
    assert len(members) == len(size["C0"]) * size["seeds"]
    n0 = int(round(1.5 * size["Lx"]))
    a0 = n0 * (np.pi * 0.25 + 1.0)  # the inoculum: cells of length 1
    for m in members:
        obs = read_table(m / "observables.csv")
        consumed = obs["nutrient_total"][0] - obs["nutrient_total"][-1]
        grown = areas(m).sum() - a0
        assert 0 < grown <= Y * consumed * (1 + 1e-9), m.name


def test_diffusion_spreads_the_nutrient(tmp_path):
    res = agents_diffusion.run(quick=True, out=tmp_path)
    assert (tmp_path / "agents_diffusion.png").is_file()
    size = res["size"]
    spread = {}
    for D in size["D"]:
        ck = np.load(res["curves"][D]["first"] / "checkpoint.npz", allow_pickle=False)
        c = np.asarray(ck["c"])
        spread[D] = c.std() / c.mean()
    # D = 1: the colony sits in a hole of depleted nutrient (diffusion length √(D t) ≈ 5 µm);
    # D = 200: √(D t) ≈ 80 µm, the field is nearly flat over the 120 µm box
    assert spread[200.0] < 0.5 * spread[1.0]


def test_comparison_page_reads_the_tables(nutrient, tmp_path):
    """The comparison of trends, from the agent table above and continuum tables made here at a
    tiny size (the continuum scripts are checked in tests/validation/test_validation_*.py)."""
    out, _ = nutrient
    tables = {"agents": comparison._read(out / "agents_nutrient.csv")}
    tables["speed"] = [
        {"model": "sNB", "C0": c, "speed": 2 * np.sqrt(5e-4 * c) * 0.5, "speed_se": 0.0}
        for c in (0.5, 1.0, 2.0)
    ]
    tables["roughness"] = []
    rows = comparison.trends(tables)
    got = {(r["trend"], r["model"]): r for r in rows}
    # V ∝ √C0 gives local exponents 1/2 exactly
    assert got[("speed exponent d lnV/d lnC0", "sNB")]["measured"] == "0.50; 0.50"
    assert ("roughness at the end vs C0", "agents") in got


def test_measures_stop_when_the_colony_fills_the_box():
    """A front at speed V in a 40 × 400 box until it reaches the edges (A_C = Lx Ly): the speed
    is measured before the box is full, where the old last-third slope gave less."""
    Lx, Ly, V = 40.0, 400.0, 3.0
    t = np.arange(0.0, 90.01, 1.0)
    area = np.minimum(2 * Lx * (10.0 + V * t), Lx * Ly)
    o = {"t": t, "covered_area": area, "roughness": 1.0 + 0.01 * t,
         "n_cells": 10 * t, "cell_density": np.ones_like(t)}  # fmt: skip
    m = agents_nutrient.member_measures(o, Lx, Ly)
    t_full = (agents_nutrient.FILL_LIMIT * Ly / 2 - 10.0) / V  # A_C reaches FILL_LIMIT Lx Ly
    assert m["t_measured"] == pytest.approx(np.ceil(t_full))
    assert m["speed"] == pytest.approx(V, rel=1e-12)
    assert m["roughness_slope"] == pytest.approx(0.01, rel=1e-9)
    assert m["roughness"] == pytest.approx(1.0 + 0.01 * np.ceil(t_full))
    assert agents_nutrient.late_slope(t, area, 1 / 3) / (2 * Lx) < 0.5 * V  # what it replaces
    unbounded = dict(o, covered_area=2 * Lx * (10.0 + V * t))  # never fills: the whole run
    assert agents_nutrient.member_measures(unbounded, Lx, 1e9)["t_measured"] == 90.0


def test_mechanics_call_timer_reads_a_run(tmp_path, capsys):
    """`validation.mechanics_call` times one mechanics call of a saved colony per tolerance."""
    import pdebact
    from validation import mechanics_call

    sc = pdebact.load_scene(
        "agents-line",
        overrides={"scene.t_end": 1.0, "output.every": 0.5, "output.png": False, "initial.C0": 1.0},
    )
    pdebact.run(sc, out=tmp_path / "run", progress=False)
    rows = mechanics_call.measure(tmp_path / "run", tolerances=(1e-3, 1e-5), repeat=1)
    assert [r["tolerance"] for r in rows] == [1e-3, 1e-5]
    assert rows[0]["evals"] < rows[1]["evals"] and rows[1]["max_dr"] == 0.0
    assert all(r["ms"] > 0 and r["n_cells"] > 0 for r in rows)
    mechanics_call.main([str(tmp_path / "run"), "--tolerance", "1e-3", "--repeat", "1"])
    assert capsys.readouterr().out.splitlines()[-1].startswith("0.001 | 0 | ")
    # each line-contact width against its own tightest tolerance
    rows = mechanics_call.measure(tmp_path / "run", tolerances=(1e-3, 1e-5), repeat=1,
                                  line_contacts=(0.0, 0.3))  # fmt: skip
    assert [(r["line_contact"], r["tolerance"]) for r in rows] == [
        (0.0, 1e-3), (0.0, 1e-5), (0.3, 1e-3), (0.3, 1e-5)]  # fmt: skip
    assert rows[1]["max_dr"] == 0.0 and rows[3]["max_dr"] == 0.0 and rows[2]["max_dr"] > 0
    # the error estimate of one uncapped step falls with the step, by at least its first order
    err = mechanics_call.step_error(tmp_path / "run", (1e-4, 1e-5), (0.0, 0.3))
    assert [(r["line_contact"], r["dt"]) for r in err] == [
        (0.0, 1e-4), (0.0, 1e-5), (0.3, 1e-4), (0.3, 1e-5)]  # fmt: skip
    for a, b in (err[:2], err[2:]):
        assert 0 < b["rms"] <= 0.1 * a["rms"] * (1 + 1e-9)
        assert all(0 < v <= 1 for v in a["top_share"]) and a["rms_rotation"] <= a["rms"]
    mechanics_call.main([str(tmp_path / "run"), "--step-error", "1e-4", "--line-contact", "0.3"])
    assert capsys.readouterr().out.splitlines()[-1].startswith("0.3 | 0.0001 | ")
