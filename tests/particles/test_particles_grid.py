"""Deposit / interpolate on a periodic cell-centred grid: mass, adjointness, reference, wrap."""

import numpy as np
import pytest

from particles import (
    bilinear_weights,
    deposit,
    deposit_reference,
    interpolate,
    interpolate_reference,
)

NX, NY, LX, LY = 17, 11, 34.0, 27.5
DX, DY = LX / NX, LY / NY


def points(rng, n):
    x = rng.uniform(-LX, 2 * LX, n)  # also outside the box: periodic
    y = rng.uniform(-LY, 2 * LY, n)
    x[:10] = [0.0, LX, -1e-13, LX - 1e-13, 0.5 * DX, 1.5 * DX, LX - 0.5 * DX, 0.25 * DX, 3, 7]
    y[:10] = [0.0, LY, 0.5 * DY, LY - 1e-13, 0.5 * DY, 2.5 * DY, 0.1, LY - 0.25 * DY, 4, 9]
    return x, y


def test_exact_mass_and_positive():
    rng = np.random.default_rng(41)
    x, y = points(rng, 5000)
    w = rng.uniform(0.5, 4.0, x.size)
    rho = deposit(x, y, w, NX, NY, LX, LY)
    assert rho.shape == (NX * NY,)
    assert rho.sum() * DX * DY == pytest.approx(w.sum(), rel=1e-13)
    assert np.all(rho >= 0)


def test_adjoint_identity():
    rng = np.random.default_rng(42)
    x, y = points(rng, 3000)
    w = rng.normal(size=x.size)
    f = rng.normal(size=NX * NY)
    lhs = np.dot(w, interpolate(f, x, y, NX, NY, LX, LY))
    rhs = np.dot(f, deposit(x, y, w, NX, NY, LX, LY)) * DX * DY
    scale = np.abs(w).sum() * np.abs(f).max()
    assert abs(lhs - rhs) <= 1e-13 * scale


def test_kernels_match_references():
    rng = np.random.default_rng(43)
    x, y = points(rng, 4000)
    w = rng.uniform(0, 3, x.size)
    np.testing.assert_allclose(
        deposit(x, y, w, NX, NY, LX, LY), deposit_reference(x, y, w, NX, NY, LX, LY), rtol=1e-12
    )
    f = rng.normal(size=NX * NY)
    np.testing.assert_allclose(
        interpolate(f, x, y, NX, NY, LX, LY),
        interpolate_reference(f, x, y, NX, NY, LX, LY),
        rtol=1e-12,
        atol=1e-14,
    )
    # the 2-D (ny, nx) layout is accepted and means the same
    np.testing.assert_array_equal(
        interpolate(f.reshape(NY, NX), x, y, NX, NY, LX, LY), interpolate(f, x, y, NX, NY, LX, LY)
    )
    idx, wts = bilinear_weights(x, y, NX, NY, LX, LY)
    np.testing.assert_allclose(wts.sum(axis=1), 1.0, rtol=1e-14)
    assert np.all(wts >= 0) and idx.min() >= 0 and idx.max() < NX * NY


def test_cell_centre_and_periodic_wrap():
    # a point at the centre of cell (i, j) = (3, 2) lands entirely there
    rho = deposit([3.5 * DX], [2.5 * DY], [2.0], NX, NY, LX, LY)
    assert rho[2 * NX + 3] == pytest.approx(2.0 / (DX * DY))
    assert np.count_nonzero(rho) == 1
    # a point a quarter cell right of x = 0 splits between columns NX-1 and 0 (x-fastest order)
    rho = deposit([0.25 * DX], [2.5 * DY], [1.0], NX, NY, LX, LY).reshape(NY, NX)
    assert rho[2, NX - 1] * DX * DY == pytest.approx(0.25)
    assert rho[2, 0] * DX * DY == pytest.approx(0.75)
    # shifting by whole periods changes nothing
    rng = np.random.default_rng(44)
    x, y = rng.uniform(0, LX, 100), rng.uniform(0, LY, 100)
    a = deposit(x, y, 1.0, NX, NY, LX, LY)
    b = deposit(x + 3 * LX, y - 2 * LY, 1.0, NX, NY, LX, LY)
    np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    f = rng.normal(size=NX * NY)
    np.testing.assert_allclose(
        interpolate(f, x, y, NX, NY, LX, LY),
        interpolate(f, x - LX, y + LY, NX, NY, LX, LY),
        rtol=1e-10,
        atol=1e-12,
    )


def test_interpolation_reproduces_constants_and_linear_fields():
    rng = np.random.default_rng(45)
    x = rng.uniform(0.5 * DX, LX - 0.5 * DX, 500)  # away from the periodic seam
    y = rng.uniform(0.5 * DY, LY - 0.5 * DY, 500)
    assert interpolate(np.full(NX * NY, 3.25), x, y, NX, NY, LX, LY) == pytest.approx(3.25)
    jj, ii = np.mgrid[0:NY, 0:NX]
    f = (2.0 * (ii + 0.5) * DX - 0.5 * (jj + 0.5) * DY).ravel()  # linear in the cell centres
    np.testing.assert_allclose(interpolate(f, x, y, NX, NY, LX, LY), 2.0 * x - 0.5 * y, atol=1e-11)


def test_validation():
    with pytest.raises(ValueError):
        deposit([1.0], [1.0], [1.0], 0, 3, 1.0, 1.0)
    with pytest.raises(ValueError):
        interpolate(np.zeros(5), [1.0], [1.0], 2, 2, 1.0, 1.0)
