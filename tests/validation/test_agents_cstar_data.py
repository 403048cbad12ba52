"""The committed tables of the C* study are what `validation.agents_cstar` computes from the
committed members (``validation/data/agents_cstar``)."""

import csv
import math

import pytest

from validation import agents_cstar


def _read(name):
    with open(agents_cstar.DATA / name) as fh:
        return list(csv.DictReader(fh))


def _same(committed, fresh, ids, keys):
    assert [tuple(float(r[k]) for k in ids) for r in committed] == [
        tuple(float(r[k]) for k in ids) for r in fresh
    ]
    for old, new in zip(committed, fresh, strict=True):
        for key in keys:
            a, b = float(old[key]), float(new[key])
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-5), key


def test_committed_table_is_recomputed_from_the_committed_members():
    members = sorted(agents_cstar.DATA.glob("kc*_C0=*_e*.csv"))
    assert members, "no member data committed"
    fresh = agents_cstar.table()
    assert sum(r["n"] for r in fresh) == len(members)
    keys = ("speed", "speed_se", "roughness", "roughness_se", "n_cells", "t_measured")
    _same(_read("table.csv"), fresh, ("k_c", "C0", "n"), keys)


def test_committed_fits_and_partners_are_recomputed_from_the_committed_members():
    rows = agents_cstar.table()
    keys = ("alpha", "alpha_se", "cstar", "cstar_se", "max_residual", "reduced_chi2")
    _same(_read("fits.csv"), agents_cstar.fits(rows), ("k_c", "points"), keys)
    _same(_read("partners.csv"), agents_cstar.partners(rows), ("C0_over_kc",),
          ("V_min", "V_max", "spread"))  # fmt: skip
    _same(_read("collapse.csv"), [agents_cstar.collapse_fit(rows)], ("points", "x_min"),
          ("xstar", "xstar_se", "alpha", "alpha_se", "cstar_at_kc6", "cstar_at_kc24"))  # fmt: skip


def test_every_member_ran_to_t_kdiv_9_and_is_measured_there():
    # a member whose colony reached the periodic seam stops early (the model refuses to go on)
    # and is not committed; none filled its box, so V and σ_f are taken at t k_div = 9
    for row in agents_cstar.table():
        assert row["t_measured"] == pytest.approx(agents_cstar.T_END), (row["k_c"], row["C0"])
    for ms in agents_cstar.ensembles().values():
        assert all(o["t"][-1] == pytest.approx(agents_cstar.T_END) for o in ms)
