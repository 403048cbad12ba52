"""CellState buffers, Box helpers and CellParams validation."""

import math

import numpy as np
import pytest

import particles
from particles import Box, CellParams, CellState


def test_from_arrays_views_and_copy():
    st = CellState.from_arrays([1, 2], [3, 4], [0.1, 0.2], [1.0, 2.0])
    assert st.n == 2 and st.capacity >= 16 and st.next_id == 2
    assert st.id.tolist() == [0, 1] and not st.ready.any()
    c = st.copy()
    st.x[0] = 9.0  # views write the state
    assert st._x[0] == 9.0 and c.x[0] == 1.0
    assert not st.equals(c)
    d = st.to_dict()
    assert set(d) == {"x", "y", "theta", "length", "ready", "id", "next_id"}


def test_from_arrays_validation():
    with pytest.raises(ValueError):
        CellState.from_arrays([1, 2], [3], [0, 0], [1, 1])
    with pytest.raises(ValueError):
        CellState.from_arrays([1, 2], [3, 4], [0, 0], [1, 1], ids=[5, 5])
    with pytest.raises(ValueError):
        CellState.from_arrays([1], [3], [0], [-1.0])
    with pytest.raises(ValueError):
        CellState.from_arrays([np.nan], [3], [0], [1.0])
    with pytest.raises(ValueError):
        CellState.from_arrays([1], [3], [0], [1.0], ids=[4], next_id=3)


def test_append_is_amortised_geometric():
    st = CellState()
    reallocs = 0
    buf = st._x
    for k in range(5000):
        st.append(float(k), 0.0, 0.0, 1.0)
        if st._x is not buf:
            reallocs += 1
            buf = st._x
    assert st.n == 5000 and st.next_id == 5000
    assert np.array_equal(st.x, np.arange(5000.0))
    assert np.unique(st.id).size == 5000
    # capacity grows by a factor 1.5: about log(5000/16)/log(1.5) ≈ 14 reallocations
    assert reallocs <= math.ceil(math.log(5000 / 16) / math.log(1.5)) + 1
    ids = st.append([1.0, 2.0], [0.0, 0.0], 0.0, 1.0, True)
    assert ids.tolist() == [5000, 5001] and st.ready[-2:].all()


def test_remove_compacts_in_order():
    st = CellState.from_arrays(np.arange(6.0), np.zeros(6), np.zeros(6), np.ones(6))
    st.remove(np.array([True, False, True, False, False, True]))
    assert st.x.tolist() == [1.0, 3.0, 4.0] and st.id.tolist() == [1, 3, 4]
    st.remove([0])
    assert st.id.tolist() == [3, 4] and st.next_id == 6
    with pytest.raises(ValueError):
        st.remove(np.array([True]))


def test_box_wrap_and_min_image():
    box = Box(10, 5)
    x, y = box.wrap([-0.5, 10.0, 23.0, -1e-17], [5.0, -5.5, 2.0, 0.0])
    assert x.tolist() == pytest.approx([9.5, 0.0, 3.0, 0.0])
    assert np.all((x >= 0) & (x < 10)) and np.all((y >= 0) & (y < 5))
    dx, dy = box.min_image([9.0, -6.0], [3.0, -2.4])
    assert dx.tolist() == pytest.approx([-1.0, 4.0]) and dy.tolist() == pytest.approx([-2.0, -2.4])
    with pytest.raises(ValueError):
        Box(0, 1)
    with pytest.raises(ValueError):
        Box(math.inf, 1)


def test_params_validation_and_derived():
    p = CellParams()
    assert p.l_d == 1.0 and p.r0 == 0.5
    assert p.area_mean == pytest.approx(math.pi / 4 + 2.25)
    assert p.area(3.0) == pytest.approx(math.pi / 4 + 3.0)
    for bad in (
        dict(d0=0),
        dict(l_max=1.0),
        dict(zeta=0),
        dict(E=-1),
        dict(kick=4.0),
        dict(max_move=0),
        dict(max_move=0.6),
        dict(tolerance=0.0),
        dict(tolerance=0.2),
        dict(skin=-0.1),
        dict(phi=math.nan),
    ):
        with pytest.raises(ValueError):
            CellParams(**bad)
    with pytest.raises(TypeError):
        CellParams(d0="1")
    with pytest.raises(AttributeError):
        p.d0 = 2.0  # frozen


def test_package_never_imports_pdebact():
    import subprocess
    import sys

    code = "import sys, particles; assert not any(m.startswith('pdebact') for m in sys.modules)"
    subprocess.run([sys.executable, "-c", code], check=True)
    assert set(particles.__all__) <= set(dir(particles))
