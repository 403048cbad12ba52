"""Covered-area rasterisation: kernel against the numpy reference, area against the exact one."""

import math

import numpy as np
import pytest

from particles import raster


def test_kernel_equals_reference_on_random_cells_with_wrap():
    rng = np.random.default_rng(3)
    n = 40
    x, y = rng.uniform(0, 20, n), rng.uniform(0, 15, n)
    x[:3] = [0.1, 19.9, 10.0]  # on and near the periodic edges
    y[:3] = [7.0, 14.95, 0.02]
    th, ln = rng.uniform(0, np.pi, n), rng.uniform(0, 3, n)
    a = raster.coverage(x, y, th, ln, 1.0, 20.0, 15.0, 0.25)
    b = raster.coverage_reference(x, y, th, ln, 1.0, 20.0, 15.0, 0.25)
    assert a.shape == (60, 80)
    # a pixel centre exactly on an outline may round either way: allow a handful, no more
    assert np.count_nonzero(a != b) <= 2
    assert a.any()


@pytest.mark.parametrize("h", [0.25, 0.125, 0.0625])
def test_area_of_isolated_capsules_within_the_pixel_band(h):
    rng = np.random.default_rng(1)
    x = np.array([5.0, 15.0, 25.0, 35.0])
    y = np.array([5.0, 6.0, 7.0, 4.5])
    th = rng.uniform(0, np.pi, 4)
    ln = np.array([0.0, 1.0, 2.0, 3.0])
    d0 = 1.0
    exact = np.sum(math.pi * 0.25 + ln * d0)
    perimeter = np.sum(math.pi * d0 + 2 * ln)
    area = raster.covered_area(x + 0.013, y + 0.007, th, ln, d0, 40.0, 12.0, h)
    # every misclassified pixel centre lies within half a pixel diagonal of the outline
    assert abs(area - exact) <= perimeter * h / math.sqrt(2)


def test_union_counts_overlap_once():
    a1 = raster.covered_area([5.0], [5.0], [0.0], [2.0], 1.0, 10.0, 10.0, 0.05)
    a2 = raster.covered_area([5.0, 5.0], [5.0, 5.0], [0.0, 0.0], [2.0, 2.0], 1.0, 10.0, 10.0, 0.05)
    assert a1 == a2
