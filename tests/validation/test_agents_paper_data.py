"""The committed tables of the paper-size agent study are what `validation.agents_paper`
computes from the committed members (``validation/data/agents_paper``)."""

import csv
import json
import math
import shutil

import numpy as np
import pytest

from validation import agents_paper
from validation.common import read_table


def _read(name):
    with open(agents_paper.DATA / name) as fh:
        return list(csv.DictReader(fh))


def _close(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-5, abs=1e-12)


def test_committed_table_is_recomputed_from_the_committed_members():
    members = sorted(agents_paper.DATA.glob("C0=*_e*.csv"))
    assert members, "no member data committed"
    fresh = agents_paper.table()
    assert sum(r["n"] for r in fresh) == len(members)
    committed = _read("table.csv")
    assert [(float(r["C0"]), int(r["n"])) for r in committed] == [(r["C0"], r["n"]) for r in fresh]
    for old, new in zip(committed, fresh, strict=True):
        for key in new:
            assert _close(float(old[key]), float(new[key])), (new["C0"], key)


def test_committed_fit_is_recomputed_from_the_committed_members():
    (old,) = _read("fit.csv")
    new = agents_paper.fit(agents_paper.table())
    for key in new:
        assert _close(float(old[key]), float(new[key])), key


def _check_member_json(p):
    C0, e = agents_paper._parse(p.stem), int(p.stem.split("_e")[1])
    seeds = {(c, k): s for c, k, s in agents_paper.members(10)}
    info = json.loads(p.read_text())
    assert info["seed"] == seeds[C0, e], p.name
    assert info["grid_cells"] == round(agents_paper.LX * agents_paper.box_height(C0)), p.name
    assert info["steps"] * info["dt"] == pytest.approx(agents_paper.T_END), p.name


def test_every_member_is_the_paper_set_up_and_ran_to_t_kdiv_9_inside_its_box():
    # a member whose colony reached the periodic seam stops early and is not committed, so every
    # committed member ran to t k_div = 9 and is measured there, never the box
    for p in sorted(agents_paper.DATA.glob("C0=*_e*.json")):
        _check_member_json(p)
    for C0, ms in agents_paper.ensembles().items():
        assert all(o["t"][-1] == pytest.approx(agents_paper.T_END) for o in ms), C0
    for row in agents_paper.table():
        assert row["t_measured"] == pytest.approx(agents_paper.T_END), row["C0"]
        assert row["n"] >= agents_paper.MIN_SEEDS >= 2, row["C0"]


def test_pending_members_are_finished_members_of_a_c0_short_of_seeds():
    pending = sorted(agents_paper.PENDING.glob("C0=*_e*.json"))
    in_tables = set(agents_paper.ensembles())
    counts: dict[float, int] = {}
    for p in pending:
        _check_member_json(p)
        o = read_table(p.with_suffix(".csv"))
        assert o["t"][-1] == pytest.approx(agents_paper.T_END), p.name
        C0 = agents_paper._parse(p.stem)
        assert C0 not in in_tables, p.name
        counts[C0] = counts.get(C0, 0) + 1
    assert all(n < agents_paper.MIN_SEEDS for n in counts.values()), counts


def _colonies(where):
    for p in sorted(where.glob("colony_C0=*_e00.npz")):
        C0 = agents_paper._parse(p.stem)
        yield C0, np.load(p), read_table(where / f"C0={C0:g}_e00.csv")


def test_committed_colonies_are_the_first_seeds_final_cells():
    for C0, z, first in [*_colonies(agents_paper.DATA), *_colonies(agents_paper.PENDING)]:
        assert z["x"].size == int(first["n_cells"][-1])
        assert z["c"].shape == (
            round(agents_paper.box_height(C0)) // agents_paper.NUTRIENT_STRIDE,
            round(agents_paper.LX) // agents_paper.NUTRIENT_STRIDE,
        )
        assert 0.0 <= z["y"].min() and z["y"].max() <= agents_paper.box_height(C0)


def _fake_member(runs, name):
    d = runs / name
    d.mkdir(parents=True)
    (d / "observables.csv").write_text("t,n_cells\n0,1\n90,2\n")
    (d / "run.json").write_text("{}")


def test_collect_holds_a_c0_in_pending_until_it_has_min_seeds(tmp_path):
    runs, data = tmp_path / "runs", tmp_path / "data"
    for name in ("C0=10_e00", "C0=10_e01", "C0=100_e00"):
        _fake_member(runs, name)
    (runs / "C0=100_e01").mkdir()  # unfinished: no run.json
    assert agents_paper.collect(runs, data) == 3
    assert sorted(p.name for p in data.glob("*.json")) == ["C0=10_e00.json", "C0=10_e01.json"]
    assert sorted(p.name for p in (data / "pending").iterdir()) == [
        "C0=100_e00.csv", "C0=100_e00.json"]  # fmt: skip
    assert agents_paper.committed(data) == {"C0=10_e00", "C0=10_e01", "C0=100_e00"}
    # a later session: the first run folder is gone, the second seed finished
    shutil.rmtree(runs / "C0=100_e00")
    shutil.rmtree(runs / "C0=100_e01")
    _fake_member(runs, "C0=100_e01")
    assert agents_paper.collect(runs, data) == 3
    assert not any((data / "pending").iterdir())
    assert {p.stem for p in data.glob("C0=100_e*.csv")} == {"C0=100_e00", "C0=100_e01"}


def test_a_fit_is_rejected_by_its_chi2_only_when_the_law_misses_the_points():
    """Speeds on the law V = α(1 − C*/C0)^{3/4} within their SE give a fit that stands; the
    committed speeds (C0 = 10, 50, 100: a twelve-fold jump the law cannot follow) do not."""
    from validation.agents_cstar import vstar_law

    C0 = np.array([200.0, 250.0, 300.0, 400.0])
    se = np.full(C0.size, 0.05)
    rng = np.random.default_rng(5)
    V = vstar_law(C0, 5.0, 150.0) + rng.normal(0.0, 1.0, C0.size) * se
    rows = [{"C0": c, "speed": v, "speed_se": s} for c, v, s in zip(C0, V, se, strict=True)]
    good = agents_paper.fit(rows)
    assert good["cstar"] == pytest.approx(150.0, rel=0.2) and not agents_paper.fit_rejected(good)
    committed = agents_paper.fit(agents_paper.table())
    if committed["points"] >= 3 and committed["C0_min"] < 200:
        assert agents_paper.fit_rejected(committed)
    assert agents_paper.fit_rejected({**good, "cstar": math.nan})
