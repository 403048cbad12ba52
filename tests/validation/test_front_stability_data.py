"""The committed front-stability table is what `validation.front_stability` computes from the
committed amplitude series; its measures recover known modes and rates."""

import csv
import math

import numpy as np
import pytest

from validation import front_stability as fs


def test_committed_table_is_recomputed_from_the_committed_series():
    with open(fs.DATA / "table.csv") as fh:
        committed = list(csv.DictReader(fh))
    fresh = fs.table(fs.DATA)
    assert [float(r["wavelength"]) for r in committed] == [r["wavelength"] for r in fresh]
    for old, new in zip(committed, fresh, strict=True):
        for key in ("omega", "omega_se", "ratio_end", "minus_DB_k2"):
            assert float(old[key]) == pytest.approx(new[key], rel=1e-5, abs=1e-12), key


def test_amplitude_and_growth_rate_recover_a_known_mode():
    lam = 2.0
    k = 2 * math.pi / lam
    x = (np.arange(50) + 0.5) * (lam / 2) / 50  # half a wavelength, cell centres
    h = 3.0 + 0.04 * np.cos(k * x) + 0.01 * np.cos(2 * k * x)  # the mode and its harmonic
    assert fs.amplitude(h, x, k) == pytest.approx(0.04, rel=1e-12)
    t = np.linspace(0, 100, 101)
    w, se = fs.growth_rate(t, -0.02 * np.exp(-3e-3 * t))  # the sign of A does not matter
    assert w == pytest.approx(-3e-3, rel=1e-9) and se < 1e-12


def test_growth_rate_stops_where_a_decayed_mode_reaches_round_off():
    t = np.linspace(0, 100, 101)
    amp = 1e-3 * np.exp(-0.5 * t)  # below the floor from t ≈ 28 on
    amp[t > 60] = 0.0
    w, _ = fs.growth_rate(t, amp)
    assert w == pytest.approx(-0.5, rel=1e-9)
