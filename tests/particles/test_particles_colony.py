"""Growth + division + mechanics together: reproducibility, ids, overlaps, periodic colony."""

import numpy as np

from particles import Box, CellParams, CellState, advance

# faster division than the paper (k_div = 0.1/h) so that a colony forms in a few simulated hours
P = CellParams(k_div=2.0)
DT = 0.05  # h; growth moves each cap by <= φ (A(l_max)/Ā) dt / 2 ≈ 0.047 µm per step


def seed_cells(x0, y0, box):
    # four touching-free cells near (x0, y0), possibly straddling the periodic edges
    x = x0 + np.array([0.0, 4.0, 0.0, 4.0])
    y = y0 + np.array([0.0, 0.0, 2.0, 2.0])
    x, y = box.wrap(x, y)
    return CellState.from_arrays(x, y, [0.0, 0.1, -0.1, 0.05], [1.0, 1.5, 2.0, 2.5])


BOX = Box(40, 40)


def run(seed, n_steps, x0=20.0, y0=20.0, box=BOX):
    rng = np.random.default_rng(seed)
    st = seed_cells(x0, y0, box)
    born = set(st.id.tolist())
    retired = set()
    hmax = 0.0
    hfinal = 0.0
    for _ in range(n_steps):
        n_before, next_before = st.n, st.next_id
        st, mothers, info = advance(st, 10.0, P, box, DT, rng)
        assert st.n == n_before + mothers.size
        assert st.next_id == next_before + 2 * mothers.size
        retired |= set(mothers.tolist())
        born |= set(range(next_before, st.next_id))
        hmax = max(hmax, info.max_overlap)
        hfinal = max(hfinal, info.final_overlap)
    return st, born, retired, hmax, hfinal


def test_same_seed_same_colony_different_seed_different():
    a = run(7, 60)[0]
    b = run(7, 60)[0]
    c = run(8, 60)[0]
    assert a.n > 8
    assert a.equals(b)
    assert not a.equals(c)


def test_growing_colony_is_sane():
    st, born, retired, hmax, hfinal = run(3, 240)
    n = st.n
    assert n > 60
    ids = st.id.tolist()
    assert len(set(ids)) == n  # no duplicated ids
    assert set(ids) == born - retired  # nothing lost, nothing invented
    for k in ("x", "y", "theta", "length"):
        assert np.all(np.isfinite(getattr(st, k)))
    assert np.all((st.length >= P.l_d - 1e-12) & (st.length <= P.l_max))
    assert np.all((st.x >= 0) & (st.x < 40) & (st.y >= 0) & (st.y < 40))
    # overlaps stay small: growth adds <= 0.05 µm per cap per step and division places daughters
    # inside the mother's outline, so overlaps beyond ~0.1 d0 would mean the mechanics fails to
    # keep up; at the end of each step (after relaxation) they are a few percent of d0
    assert hmax < 0.25 * P.d0
    assert hfinal < 0.12 * P.d0


def test_colony_across_the_periodic_corner():
    box = Box(40, 40)
    st, born, retired, hmax, hfinal = run(4, 160, x0=38.5, y0=39.0, box=box)
    assert st.n > 20
    assert set(st.id.tolist()) == born - retired
    assert np.all((st.x >= 0) & (st.x < 40) & (st.y >= 0) & (st.y < 40))
    # the colony really straddles both edges
    assert st.x.min() < 5 and st.x.max() > 35 and st.y.min() < 5 and st.y.max() > 35
    assert hmax < 0.25 * P.d0 and hfinal < 0.12 * P.d0
