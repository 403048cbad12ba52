"""Observables on synthetic fields with known answers."""

import numpy as np
import pytest

from pdebact.models.observables import bacteria_fraction, front_heights, front_position, roughness


def test_fraction_is_zero_where_total_is_zero():
    u = bacteria_fraction(np.array([0.0, 1.0, 0.5]), np.array([0.0, 1.0, 0.0]))
    np.testing.assert_array_equal(u, [0.0, 0.5, 1.0])


def test_planar_front_heights_are_exact_between_cell_centres():
    ny, nx, dy = 50, 7, 0.1
    y = (np.arange(ny) + 0.5) * dy
    h0 = 2.337
    # piecewise-linear profile crossing 1/2 at h0: the interpolation is exact for it
    u = np.clip(0.5 - (y - h0) / (4 * dy), 0, 1)[:, None] * np.ones((1, nx))
    h = front_heights(u, y)
    np.testing.assert_allclose(h, h0, atol=1e-12)
    assert roughness(h) < 1e-12


def test_roughness_of_a_known_profile():
    ny, nx, dy = 200, 64, 0.05
    y = (np.arange(ny) + 0.5) * dy
    x = np.arange(nx)
    h_true = 5.0 + 0.4 * np.sin(2 * np.pi * x / nx)
    u = np.clip(0.5 - (y[:, None] - h_true[None, :]) / (2 * dy), 0, 1)
    h = front_heights(u, y)
    np.testing.assert_allclose(h, h_true, atol=1e-12)
    assert roughness(h) == pytest.approx(0.4 / np.sqrt(2), rel=1e-12)


def test_heights_take_the_topmost_crossing_and_edge_cases():
    y = (np.arange(10) + 0.5) * 1.0
    u = np.zeros((10, 3))
    u[:3, 0] = 1.0  # crossing between rows 2 and 3 -> h = 2.5 + 0.5
    u[:2, 1] = 1.0
    u[6, 1] = 1.0  # an island above: topmost crossing is between rows 6 and 7
    u[:, 2] = 1.0  # filled column -> h = Ly
    h = front_heights(u, y)
    np.testing.assert_allclose(h, [3.0, 7.0, 10.0])
    assert front_heights(np.zeros((10, 2)), y).tolist() == [0.0, 0.0]


def test_front_position_is_colony_area_per_width():
    u = np.zeros((20, 4))
    u[:5] = 1.0
    assert front_position(u.ravel(), cell_volume=0.25, Lx=2.0) == pytest.approx(20 * 0.25 / 2.0)
