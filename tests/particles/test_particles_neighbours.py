"""Periodic cell list against the brute-force reference, incl. tiny boxes and boundary cells."""

import math

import numpy as np
import pytest

from particles import Box, CellParams, CellState, contact_forces, forces
from particles.geometry import segment_closest_reference
from particles.neighbours import _pairs, bin_counts, brute_force_pairs, cell_list_pairs


def as_set(i, j):
    pairs = list(zip(i.tolist(), j.tolist(), strict=True))
    assert len(pairs) == len(set(pairs)), "a pair is reported twice"
    assert all(a < b for a, b in pairs)
    return set(pairs)


def colony(rng, n, Lx, Ly, boundary=True):
    x = rng.uniform(0, Lx, n)
    y = rng.uniform(0, Ly, n)
    if boundary:
        k = n // 5
        x[:k] = rng.choice([0.0, Lx - 1e-12, Lx / 2, -1e-3, Lx + 0.5, -Lx - 0.3], k)
        y[k : 2 * k] = rng.choice([0.0, Ly - 1e-12, -0.7, Ly + 2.0], k)
    return x, y


CASES = [
    # (Lx, Ly, cutoff, n) -> bins per axis
    (40.0, 30.0, 4.0, 400),  # 10 x 7 bins
    (4.5, 4.5, 4.0, 30),  # 1 x 1 bin (box smaller than 2 cutoff: minimum image still unique)
    (9.0, 9.5, 4.0, 60),  # 2 x 2 bins
    (13.0, 5.0, 4.0, 60),  # 3 x 1 bins
    (8.0, 40.0, 4.0, 200),  # 2 x 10 bins
    (12.0, 12.0, 4.0, 150),  # exactly 3 x 3 bins, each exactly cutoff wide
]


@pytest.mark.parametrize("Lx, Ly, cutoff, n", CASES)
def test_cell_list_equals_brute_force(Lx, Ly, cutoff, n):
    rng = np.random.default_rng(int(Lx * 100 + Ly))
    box = Box(Lx, Ly)
    for _ in range(5):
        x, y = colony(rng, n, Lx, Ly)
        got = as_set(*cell_list_pairs(x, y, box, cutoff))
        ref = as_set(*brute_force_pairs(x, y, box, cutoff))
        assert got == ref
    assert bin_counts(Lx, cutoff) == max(1, math.floor(Lx / cutoff))


def test_empty_and_single():
    box = Box(10, 10)
    for n in (0, 1):
        i, j = cell_list_pairs(np.zeros(n), np.zeros(n), box, 4.0)
        assert i.size == 0 and j.size == 0


def test_dense_cluster_no_cap():
    # 200 cells piled in one bin: all 19900 pairs, no overflow
    rng = np.random.default_rng(5)
    box = Box(50, 50)
    x = 25 + rng.uniform(-0.5, 0.5, 200)
    y = 25 + rng.uniform(-0.5, 0.5, 200)
    i, j = cell_list_pairs(x, y, box, 4.0)
    assert i.size == 200 * 199 // 2
    assert as_set(i, j) == as_set(*brute_force_pairs(x, y, box, 4.0))


def test_more_than_24_contacts_per_cell():
    # one long rod with 40 small discs overlapping it (CellModeller's unchecked max_contacts=24)
    p = CellParams()
    box = Box(30, 30)
    xs = 15 + np.linspace(-1.4, 1.4, 20)
    x = np.concatenate([[15.0], xs, xs])
    y = np.concatenate([[15.0], np.full(20, 15.8), np.full(20, 14.2)])
    th = np.zeros(41)
    ln = np.concatenate([[3.0], np.zeros(40)])
    st = CellState.from_arrays(x, y, th, ln)
    fx, fy, tau = forces(st, p, box)
    i, j = brute_force_pairs(x, y, box, 10.0)
    rx, ry, rt = contact_forces(x, y, th, ln, i, j, box, p.d0, p.E)
    np.testing.assert_allclose(fx, rx, atol=1e-9 * p.E)
    np.testing.assert_allclose(fy, ry, atol=1e-9 * p.E)
    # every disc is pushed away from the rod
    assert np.all(fy[1:21] > 0) and np.all(fy[21:] < 0)


@pytest.mark.parametrize("Lx, Ly", [(30.0, 25.0), (9.0, 9.0)])
def test_verlet_segment_filter_equals_brute_force(Lx, Ly):
    """The mechanics' Verlet list = all pairs with axis distance < d0 + skin."""
    rng = np.random.default_rng(7)
    box = Box(Lx, Ly)
    d0, skin = 1.0, 0.3
    n = int(Lx * Ly / 4)
    x, y = colony(rng, n, Lx, Ly)
    th = rng.uniform(-np.pi, np.pi, n)
    ln = rng.uniform(1.0, 3.0, n)
    cutoff = ln.max() + d0 + skin
    pi = np.empty(4, np.int64)
    pj = np.empty(4, np.int64)
    pi, pj, m = _pairs(x, y, th, ln, n, Lx, Ly, cutoff, d0, skin, True, pi, pj)
    got = as_set(pi[:m], pj[:m])
    i, j = brute_force_pairs(x, y, box, 10 * cutoff)  # all pairs
    r = segment_closest_reference(x[i], y[i], th[i], ln[i], x[j], y[j], th[j], ln[j], Lx, Ly)[4]
    keep = r < d0 + skin
    assert got == as_set(i[keep], j[keep])
