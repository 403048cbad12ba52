"""The C* study's analysis (`validation.agents_cstar`): the threshold fit and the scaling test."""

import math

import numpy as np
import pytest

from validation import agents_cstar


def test_fit_recovers_the_law_and_leaves_out_the_points_below_the_threshold():
    # exact speeds of V = 5 (1 - 150/C0)^(3/4) above C* and a slow creep below it (which the
    # formula calls zero): the fit uses only C0 > C* and returns the law
    C0 = np.array([50.0, 100.0, 200.0, 300.0, 400.0, 600.0])
    V = agents_cstar.vstar_law(C0, 5.0, 150.0)
    V[:2] = [0.05, 0.2]
    se = np.full(C0.size, 0.01)
    f = agents_cstar.fit_above_threshold(C0, V, se)
    assert f["points"] == 4 and f["C0_min"] == 200.0
    assert f["alpha"] == pytest.approx(5.0, rel=1e-6)
    assert f["cstar"] == pytest.approx(150.0, rel=1e-6)
    assert f["max_residual"] < 1e-6


def test_fit_needs_three_points_above_the_threshold():
    f = agents_cstar.fit_above_threshold([100.0, 400.0], [1.0, 4.0], [0.1, 0.1])
    assert f["points"] == 0 and math.isnan(f["cstar"]) and math.isnan(f["reduced_chi2"])


def test_the_split_is_the_one_the_law_fits_best():
    # noisy speeds of the law above C* = 150 and a creep below: the split at 150 wins over
    # the ones that take the creeping colonies in (their χ² is far larger)
    rng = np.random.default_rng(3)
    C0 = np.array([25.0, 50.0, 100.0, 200.0, 250.0, 300.0, 400.0, 600.0])
    se = np.full(C0.size, 0.05)
    V = agents_cstar.vstar_law(C0, 5.0, 150.0) + rng.normal(0.0, 0.05, C0.size)
    V[:3] = [0.02, 0.05, 0.2]
    f = agents_cstar.fit_above_threshold(C0, V, se)
    assert f["C0_min"] == 200.0 and f["points"] == 5
    assert abs(f["cstar"] - 150.0) < 3 * f["cstar_se"]
    assert f["reduced_chi2"] < 5.0


def test_partners_compare_the_speeds_of_equal_C0_over_kc():
    rows = [{"k_c": 6.0, "C0": 25.0, "C0_over_kc": 25 / 6, "speed": 1.0},
            {"k_c": 24.0, "C0": 100.0, "C0_over_kc": 100 / 24, "speed": 1.2},
            {"k_c": 24.0, "C0": 400.0, "C0_over_kc": 400 / 24, "speed": 3.0}]  # fmt: skip
    (p,) = agents_cstar.partners(rows)
    assert p["C0_over_kc"] == pytest.approx(25 / 6)
    assert p["spread"] == pytest.approx(0.2 / 1.1)


def test_members_keep_their_fronts_off_the_seam_and_run_the_partners_first():
    ms = agents_cstar.members()
    rich = set(agents_cstar.RICH)
    first_rich = next(i for i, m in enumerate(ms) if (m[0], m[1]) in rich)
    assert all((m[0], m[1]) in rich for m in ms[first_rich:])
    for k_c, C0, _, seed in ms[:3]:
        s = agents_cstar.member_scene(k_c, C0, seed)
        assert s.seed == seed and s.t_end == agents_cstar.T_END
        assert s.effects  # built from the agents-line scene with the member's k_c and C0
    # the richer plates get the taller box
    assert agents_cstar.box_height(6.0, 100.0) == 600.0
    assert agents_cstar.box_height(6.0, 200.0) == 1000.0


def test_pooled_points_of_equal_C0_are_never_split_and_need_three_distinct_values():
    # the law at x = 10, 20, 40 (twice each, as partners are) and a creep at x = 4: the fit
    # uses the three distinct values above x* = 8; three copies of one x alone are no fit
    x = np.repeat([4.0, 10.0, 20.0, 40.0], 2)
    V = agents_cstar.vstar_law(x, 4.0, 8.0)
    V[:2] = [0.1, 0.11]
    f = agents_cstar.fit_above_threshold(x, V, np.full(x.size, np.nan))
    assert f["points"] == 6 and f["C0_min"] == 10.0
    assert f["cstar"] == pytest.approx(8.0, rel=1e-6)
    assert agents_cstar.fit_above_threshold([16.7] * 3, [3.0, 3.1, 2.9], [0.1] * 3)["points"] == 0


def test_collapse_fit_gives_cstar_in_proportion_to_kc():
    # speeds that depend on C0/k_c only, with x* = C*/k_c = 8 h: C* = 48 at k_c = 6, 192 at 24
    rows = []
    for k_c in (6.0, 24.0):
        for x in (4.0, 12.0, 16.0, 30.0):
            v = 0.1 if x < 8.0 else float(agents_cstar.vstar_law(np.array([x]), 4.5, 8.0)[0])
            rows.append({"k_c": k_c, "C0": x * k_c, "C0_over_kc": x, "speed": v,
                         "speed_se": 0.05})  # fmt: skip
    cf = agents_cstar.collapse_fit(rows)
    assert cf["xstar"] == pytest.approx(8.0, rel=1e-6) and cf["x_min"] == 12.0
    assert cf["cstar_at_kc6"] == pytest.approx(48.0, rel=1e-6)
    assert cf["cstar_at_kc24"] == pytest.approx(192.0, rel=1e-6)
