"""The observables plot: which panels, which reference lines (from `pdebact.theory`), bands."""

from __future__ import annotations

import math

import numpy as np
import pytest

import pdebact
from pdebact import theory
from pdebact.io.pictures import (
    ROUGHNESS_ROUNDOFF,
    Curve,
    bramson_speed_samples,
    observables_figure,
    theory_speeds,
)


def _curve(scene, t, **values):
    return Curve(scene, np.asarray(t, float), {k: np.asarray(v, float) for k, v in values.items()})


def _lines(ax):
    return {ln.get_label(): ln for ln in ax.get_lines()}


def test_theory_speeds_are_the_pulled_front_speeds():
    sc = pdebact.load_scene("fisher-front")
    th = theory_speeds(sc)
    assert th["v_star"] == pytest.approx(0.2, rel=1e-15)  # 2 sqrt(1 * 0.01 * 1)
    assert th["lambda_star"] == pytest.approx(10.0, rel=1e-15)  # sqrt(1 * 1 / 0.01)
    assert th["mean_field"]
    nl = sc.replace(**{"effects.bacteria_diffusion.nonlinear": True, "initial.C0": 2.0})
    assert theory_speeds(nl)["v_star"] == pytest.approx(2 * 2.0 * math.sqrt(0.01), rel=1e-15)
    assert not theory_speeds(pdebact.load_scene("snb-front", check_memory=False))["mean_field"]
    assert theory_speeds(pdebact.load_scene("agents-line")) == {}


def test_bramson_samples_are_the_interval_means():
    t = np.array([0.0, 1.0, 2.0, 4.0])
    b = bramson_speed_samples(t, 0.2, 10.0)
    assert np.isnan(b[:2]).all()  # no interval before t0; [0, 1] starts at t = 0
    assert b[2] == theory.bramson_mean_speed(0.2, 10.0, 1.0, 2.0)
    assert b[3] == pytest.approx(0.2 - 0.15 * math.log(2.0) / 2.0, rel=1e-14)


def test_mean_field_plot_has_speed_with_v_star_and_bramson_and_no_roundoff_roughness():
    import matplotlib.pyplot as plt

    sc = pdebact.load_scene("fisher-front")
    t = np.linspace(0, 40, 41)
    speed = np.r_[np.nan, np.full(40, 0.19)]
    fig = observables_figure(
        [_curve(sc, t, front_position=1 + 0.19 * t, speed=speed, roughness=np.full(41, 1e-16))]
    )
    axes = fig.get_axes()
    assert [ax.get_ylabel() for ax in axes] == ["front position", "front speed"]
    lines = _lines(axes[1])
    v = next(ln for k, ln in lines.items() if k.startswith("$v^* ="))
    np.testing.assert_allclose(v.get_ydata(), 0.2)
    bramson = next(ln for k, ln in lines.items() if "Bramson" in k)
    np.testing.assert_array_equal(bramson.get_ydata(), bramson_speed_samples(t, 0.2, 10.0))
    assert "round-off" in axes[0].get_title()
    plt.close(fig)
    # above round-off the roughness panel is back; with noise there is no Bramson line
    noisy = pdebact.load_scene("snb-front", check_memory=False)
    rough = np.full(41, 100 * ROUGHNESS_ROUNDOFF * noisy.domain.Ly)
    fig = observables_figure(
        [_curve(noisy, t, front_position=1 + 0.04 * t, speed=speed, roughness=rough)]
    )
    axes = fig.get_axes()
    assert axes[-1].get_ylabel().startswith("roughness")
    assert not any("Bramson" in k for k in _lines(axes[1]))
    assert any(k.startswith("$v^*") for k in _lines(axes[1]))
    plt.close(fig)


def test_agent_plot_is_against_t_kdiv():
    import matplotlib.pyplot as plt

    sc = pdebact.load_scene("agents-line")
    t = np.array([0.0, 10.0, 20.0])
    obs = {"n_cells": [75, 90, 120], "covered_area": [100, 150, 220], "speed": [np.nan, 0.5, 0.6],
           "roughness": [0.5, 0.9, 1.2], "front_position": [50, 55, 61]}  # fmt: skip
    fig = observables_figure([_curve(sc, t, **obs)])
    axes = fig.get_axes()
    assert len(axes) == 4 and "k_{div}" in axes[-1].get_xlabel()
    x = axes[0].get_lines()[0].get_xdata()
    np.testing.assert_allclose(x, t * sc.effects.growth.k_div)
    assert axes[3].get_ylabel().startswith("roughness")
    plt.close(fig)


def test_ensemble_curves_get_bands():
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection

    sc = pdebact.load_scene("snb-front", check_memory=False)
    t = np.linspace(0, 10, 6)
    values = {"front_position": 1 + 0.04 * t, "speed": np.full(6, 0.04), "roughness": 0.01 * t}
    errors = {"front_position": np.full(6, 0.01), "speed": np.full(6, 1e-3), "roughness": t / 1e3}
    c = Curve(sc, t, values, errors, "C0=1 (n=4)")
    fig = observables_figure([c], title="snb")
    for ax in fig.get_axes():
        bands = [p for p in ax.collections if isinstance(p, PolyCollection)]
        assert len(bands) == 1
    assert "mean ± SE" in fig.get_axes()[0].get_title()
    plt.close(fig)
