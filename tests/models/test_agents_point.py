r"""A colony from a point (``initial.inoculum = "point"``): where its cells start, the refusal of a
box it could wrap round in, the radial columns, and the rate its number of cells grows at.

The growth rate (docs/guide.md, "The growth rate of a colony from one cell"). A daughter is born
at :math:`l_d = (l_{max} - d_0)/2` (the mother is clamped at :math:`l_{max}` and splits into two
end to end); it grows by
:math:`dl/dt = \phi (A/\bar A) f(c) = 2 r_0 \alpha (l + \pi r_0/2)`, :math:`\alpha = \phi f/\bar A`,
exponentially in :math:`l + \pi r_0/2` (the area), so it reaches :math:`l_{max}` after the
deterministic time :math:`T_g = \ln[(l_{max} + \pi r_0/2)/(l_d + \pi r_0/2)]/(2 r_0 \alpha)`, the
same for every cell (every birth length is :math:`l_d`); it then waits an exponential time of rate
:math:`k_{div}`. Growth reads only the cell's length and the nutrient, and the division draws only
the ready flags: neither depends on neighbours or pressure, so at uniform c the number of cells,
crowded or not, is a Bellman–Harris branching process with generation time density
:math:`g(a) = k e^{-k(a - T_g)}` for :math:`a > T_g`. Its mean obeys the renewal equation
:math:`\bar N(t) = 1 - G(t) + 2\int_0^t g(a) \bar N(t - a) da`, so :math:`\bar N \propto e^{rt}`
with the Euler–Lotka root :math:`1 = 2\int e^{-ra} g(a) da = 2 e^{-r T_g} k/(k + r)`, i.e.
:math:`r = W_0(2kT_g e^{kT_g})/T_g - k`; the other roots have real parts below
:math:`-1.9` /h at Table I, so the initial age (a newborn) is forgotten within hours. Table I
(:math:`d_0 = 1`, :math:`l_{max} = 3` µm, :math:`\phi = 1.5` µm/h, :math:`k_{div} = 0.1` /h,
:math:`f = 1`): :math:`T_g = 1.5208` h, :math:`r = 0.077708` /h (doubling in 8.92 h, between
:math:`\ln 2/(T_g + 1/k) = 0.0602` and :math:`\ln 2/T_g`).

The measurement fits :math:`\ln \bar N(t)`, the log of the ensemble mean, not the mean of
:math:`\ln N`: a colony's :math:`\ln N(t) - rt` tends to :math:`\ln W` from below by
:math:`O(1/N)`, which biases the mean slope of :math:`\ln N` over 20–70 h by −1.9 %
(measured on 20 000 simulated colonies; 4 standard errors of this ensemble), while
:math:`\ln \bar N` follows :math:`rt` up to transients of :math:`e^{-1.9 t}`. The standard error
of the slope is the jackknife's over the colonies (its z-scores have unit spread on 200 simulated
ensembles of 400).
"""

import math

import numpy as np
import pytest

import particles
import pdebact
from pdebact.errors import DivergenceError
from pdebact.models.agent_observables import AGENT_COLUMNS
from pdebact.models.radial import RADIAL_COLUMNS, area_radius
from pdebact.scene.schema import point_colony_reach, seam_margin

TABLE_I = {
    "mechanics": {"E": 3e5, "zeta": 200.0},
    "growth": {"phi": 1.5, "l_max": 3.0, "k_div": 0.1, "kick": 0.1},
    "consumption": {"k_c": 6.0},
    "nutrient_diffusion": {"D": 1.0},
}


def point_scene(effects=None, L=(60.0, 60.0), t_end=10.0, dt=0.01, C0=100.0, **initial):
    """A point-inoculum scene (Table I effects unless given) in an L box with 1 µm grid cells."""
    data = {
        "scene": {"kind": "agents", "t_end": t_end, "dt": dt, "seed": 3},
        "domain": {"Lx": L[0], "Ly": L[1], "nx": int(L[0]), "ny": int(L[1])},
        "initial": {"C0": C0, "inoculum": "point", **initial},
        "effects": TABLE_I if effects is None else effects,
        "output": {"every": t_end / 5, "png": False},
    }
    return pdebact.scene_from_dict(data)


# ------------------------------------------------------------------ the inoculum


def test_one_cell_by_default_a_newborn_at_the_centre():
    sc = point_scene()
    assert (sc.initial.n_cells, sc.initial.spread) == (1, 0.0)
    assert (sc.initial.x0, sc.initial.y0) == (30.0, 30.0)
    m = pdebact.build(sc)
    assert m.cells.n == 1
    assert (m.cells.x[0], m.cells.y[0]) == (30.0, 30.0)
    assert m.cells.length[0] == m.params.l_d  # a newborn
    assert 0.0 <= m.cells.theta[0] < math.pi
    # the resolved scene reads back to itself
    assert pdebact.scene_from_dict(sc.to_dict(), name=sc.name) == sc


def test_cells_are_uniform_in_the_disk_about_the_given_centre_across_the_seam():
    """n cells uniform in the disk of radius ``spread`` about (x0, y0), here next to the box's
    corner so that the disk wraps; orientations uniform in [0, π); from the inoculum stream
    (the same seed gives the same cells, another seed other cells)."""
    n, R = 1000, 5.0
    growth = {"growth": TABLE_I["growth"]}
    sc = point_scene(growth, L=(200.0, 200.0), t_end=0.1, n_cells=n, spread=R, x0=1.0, y0=199.0)
    m = pdebact.build(sc)
    assert m.cells.n == n
    assert ((m.cells.x >= 0) & (m.cells.x < 200) & (m.cells.y >= 0) & (m.cells.y < 200)).all()
    dx, dy = m.centred()
    rho2 = (dx**2 + dy**2) / R**2  # uniform in the disk: rho² is uniform on [0, 1]
    assert rho2.max() <= 1.0
    se = math.sqrt(1.0 / 12.0 / n)
    assert abs(rho2.mean() - 0.5) < 4 * se
    assert (dx < 0).any() and (dy > 0).any()  # the disk straddles the corner
    phi = np.arctan2(dy, dx)
    assert abs(np.cos(phi).mean()) < 4 / math.sqrt(2 * n)
    th = m.cells.theta
    assert th.min() >= 0 and th.max() < math.pi and abs(th.mean() / math.pi - 0.5) < 4 * se
    np.testing.assert_array_equal(m.cells.length, m.params.l_d)
    again = pdebact.build(sc)
    np.testing.assert_array_equal(again.cells.x, m.cells.x)
    other = pdebact.build(sc.replace(**{"scene.seed": 4}))
    assert not np.array_equal(other.cells.x, m.cells.x)


def test_more_cells_default_to_a_disk_of_a_cell_length():
    sc = point_scene(n_cells=10)
    assert sc.initial.spread == sc.effects.growth.l_max


# ------------------------------------------------------------------ refusals


@pytest.mark.parametrize(
    ("L", "t_end", "key"),
    [((40.0, 60.0), 100.0, "domain.Lx"), ((60.0, 40.0), 100.0, "domain.Ly")],
)
def test_a_box_the_colony_could_wrap_round_is_refused(L, t_end, key):
    with pytest.raises(pdebact.SceneError) as exc:
        point_scene(L=L, t_end=t_end)
    assert exc.value.key == key
    msg = str(exc.value)
    assert "\n" not in msg and "periodic image" in msg and "scene.t_end" in msg


def test_the_refusal_is_the_documented_bound():
    """The scene is refused exactly when `point_colony_reach` at t_end exceeds half the box
    less the seam margin. Nutrient-rich, the bound's area grows like e^{rt} (r the Euler–Lotka
    rate at f(C0)); on a poor plate it is capped by the box's nutrient."""
    sc = point_scene(L=(200.0, 200.0), t_end=10.0)
    dom, ini, eff = dict(sc.domain), dict(sc.initial), dict(sc.effects)
    params = pdebact.build(sc).params
    reach = point_colony_reach(dom, ini, eff, 60.0)
    r = particles.population_growth_rate(params, 100.0)
    ratio = (point_colony_reach(dom, ini, eff, 80.0) - params.l_max) / (reach - params.l_max)
    assert ratio == pytest.approx(math.exp(r * 20.0 / 2))  # radius ∝ √area
    half = reach + seam_margin(params.l_max, params.d0)
    point_scene(L=(2 * half + 0.01,) * 2, t_end=60.0)  # just fits
    with pytest.raises(pdebact.SceneError, match="^domain.Lx: "):
        point_scene(L=(2 * half - 0.01,) * 2, t_end=60.0)
    # C0 = 8: a 200 µm box cannot feed cells beyond a disk of radius 0.46 Lx, whatever t_end
    point_scene(L=(200.0, 200.0), t_end=1000.0, C0=8.0)
    without = {k: v for k, v in TABLE_I.items() if k != "consumption"}
    with pytest.raises(pdebact.SceneError, match="^domain.Lx: "):
        point_scene(without, L=(200.0, 200.0), t_end=1000.0, C0=8.0)


@pytest.mark.parametrize(
    ("initial", "key"),
    [
        ({"x0": 60.0}, "initial.x0"),
        ({"y0": -1.0}, "initial.y0"),
        ({"n_cells": 3, "spread": 27.0}, "initial.spread"),
        ({"cells": [[1.0, 1.0, 0.0, 1.0]]}, "initial.cells"),
    ],
)
def test_inoculum_refusals_name_the_key(initial, key):
    with pytest.raises(pdebact.SceneError) as exc:
        point_scene(t_end=1.0, **initial)
    assert exc.value.key == key and "\n" not in str(exc.value)


def test_a_colony_at_the_seam_stops_the_run():
    """At run time: a cell centre within l_max + d0 of the box edges half a box from the
    inoculum centre (minimum image) is a `DivergenceError` at the next check."""
    m = pdebact.build(point_scene(L=(60.0, 60.0), t_end=1.0, x0=10.0))
    m.check_state()
    seam = seam_margin(m.params.l_max, m.params.d0)
    m.cells.append(np.array([10.0 + 30.0 - seam + 0.1]), np.array([30.0]), 0.0, 1.0, False)
    with pytest.raises(DivergenceError, match="periodic seam, half a box from its centre") as exc:
        m.check_state()
    assert "\n" not in str(exc.value)
    m.cells.x[-1] = 10.0 - (30.0 - seam + 0.1) + 60.0  # the other side, across x = 0
    with pytest.raises(DivergenceError):
        m.check_state()
    m.cells.x[-1] = 10.0 + 30.0 - seam - 0.1
    m.check_state()


# ------------------------------------------------------------------ radial columns


def test_radial_columns_follow_the_agent_columns_and_are_sane():
    sc = point_scene(L=(60.0, 60.0), t_end=12.0, n_cells=4)
    res = pdebact.run(sc)
    obs, m = res.observables, res.model
    assert tuple(obs) == AGENT_COLUMNS + RADIAL_COLUMNS
    t, area, R = obs["t"], obs["covered_area"], obs["radius_area"]
    np.testing.assert_allclose(R, [area_radius(a) for a in area])
    assert math.isnan(obs["radial_speed"][0])
    np.testing.assert_allclose(obs["radial_speed"][1:], np.diff(R) / np.diff(t))
    rb, sig, br = obs["radius_boundary"], obs["radial_roughness"], obs["branches"]
    assert (rb > 0).all() and (sig >= 0).all() and (br >= 0).all() and (br == np.round(br)).all()
    assert obs["n_cells"][-1] > 4 and R[-1] > R[0]
    dx, dy = m.centred()
    reach = np.hypot(dx, dy).max()
    assert rb[-1] <= reach + 1e-12  # the mean over bins of the largest centre distance
    assert reach < R[-1] + 2 * m.params.l_max  # a compact colony: cells within its area radius


def test_the_planar_sampler_keeps_its_columns():
    m = pdebact.build(pdebact.load_scene("agents-line", {"scene.t_end": 2.0}))
    assert m.make_sampler().columns == AGENT_COLUMNS and m.centre is None


def test_the_radial_speed_survives_a_checkpoint():
    """The sampler's state (as the runner stores it: floats) carries both speeds' memory."""
    m = pdebact.build(point_scene(t_end=4.0))
    s = m.make_sampler()
    s(m)
    m.advance(2.0)
    s(m)
    state = np.asarray(s.state(), dtype=float)
    fresh = m.make_sampler()
    fresh.set_state(state)
    m.advance(4.0)
    a, b = s(m), fresh(m)
    assert a.keys() == b.keys()
    for k in a:
        assert a[k] == b[k] or (math.isnan(a[k]) and math.isnan(b[k])), k
    assert math.isfinite(b["radial_speed"]) and math.isfinite(b["speed"])


# ------------------------------------------------------------------ the growth rate


def test_population_growth_rate_solves_euler_lotka():
    p = particles.CellParams()
    T = particles.generation_time(p)
    alpha = 2 * 0.5 * 1.5 / (math.pi / 4 + 1.5 * 0.5 * 3.0)  # 2 r0 φ/Ā, 1/h
    assert T == pytest.approx(math.log((3.0 + math.pi / 4) / (1.0 + math.pi / 4)) / alpha)
    r = particles.population_growth_rate(p)
    assert 2 * math.exp(-r * T) * p.k_div / (p.k_div + r) == pytest.approx(1.0, abs=1e-13)
    assert r == pytest.approx(0.077708, abs=1e-6)
    # the step rule's own equation converges to it as dt -> 0
    assert abs(particles.population_growth_rate(p, dt=1e-3) - r) < 1e-4 * r
    # slower on less nutrient: T_g scales as 1/f(c)
    assert particles.generation_time(p, 1.0) == pytest.approx(2 * T)


def test_the_count_does_not_depend_on_the_mechanics():
    """Growth and division read only lengths, ready flags and c: with a uniform nutrient (no
    consumption) the same seed gives the same number of cells, step for step, whether the cells
    push each other (a crowded colony) or overlap freely."""
    effects = {"growth": TABLE_I["growth"]}
    counts = []
    for eff in (effects, {**effects, "mechanics": TABLE_I["mechanics"]}):
        m = pdebact.build(point_scene(eff, L=(60.0, 60.0), t_end=35.0, C0=1e6))
        n = []
        for t in np.arange(1.0, 35.01, 1.0):
            m.advance(t)
            n.append(m.cells.n)
        counts.append(n)
    assert counts[0] == counts[1] and counts[0][-1] >= 8


def _colony_counts(side: int, spacing: float, times: np.ndarray, dt: float, C0: float):
    """``side²`` colonies, each from one newborn cell at the centre of its own square of the
    box, grown together (growth only: the count does not depend on mechanics, above); returns
    the number of cells of every colony at ``times``, shape (side², len(times))."""
    g = TABLE_I["growth"]
    L = side * spacing
    centres = (np.arange(side) + 0.5) * spacing
    xc, yc = (a.ravel() for a in np.meshgrid(centres, centres, indexing="ij"))
    theta = np.random.default_rng(5).uniform(0.0, np.pi, xc.size)
    cells = np.column_stack([xc, yc, theta, np.full(xc.size, 0.5 * (g["l_max"] - 1.0))])
    data = {
        "scene": {"kind": "agents", "t_end": float(times[-1]), "dt": dt, "seed": 11},
        "domain": {"Lx": L, "Ly": L, "nx": 8, "ny": 8},
        "initial": {"C0": C0, "inoculum": "cells", "cells": cells.tolist()},
        "effects": {"growth": g},
    }
    m = pdebact.build(pdebact.scene_from_dict(data))
    out = np.empty((xc.size, times.size))
    for j, t in enumerate(times):
        m.advance(float(t))
        ix, iy = (np.floor(a / spacing).astype(np.int64) for a in (m.cells.x, m.cells.y))
        colony = ix * side + iy
        # every cell is still far from its square's edges (a lineage's division offsets walk
        # ≈ 13 µm by 70 h): the assignment is unambiguous
        dist = np.maximum(np.abs(m.cells.x - xc[colony]), np.abs(m.cells.y - yc[colony]))
        assert dist.max() < 0.4 * spacing
        out[:, j] = np.bincount(colony, minlength=xc.size)
    return out, m.params


def _log_mean_slope(N: np.ndarray, t: np.ndarray) -> tuple[float, float]:
    """Least-squares slope of ln(mean N) against t, and its jackknife standard error over the
    rows (colonies)."""
    M = N.shape[0]
    x = t - t.mean()
    sxx = float(x @ x)
    total = N.sum(axis=0)
    slope = float(np.log(total / M) @ x) / sxx
    loo = (total[None, :] - N) / (M - 1)  # the mean without each colony in turn
    s_i = np.log(loo) @ x / sxx
    se = math.sqrt((M - 1) / M * float(((s_i - s_i.mean()) ** 2).sum()))
    return slope, se


def test_a_colony_from_one_cell_grows_at_the_euler_lotka_rate():
    """400 colonies from one newborn cell each, nutrient-rich (C0 = 1e9: f = 1 − 1e-9): the
    slope of ln(mean N) over 20–70 h (after the first divisions, ≈ T_g + 1/k_div = 11.5 h, and
    their transients) is r = W_0(2kT_g e^{kT_g})/T_g − k within 3 jackknife standard errors.
    The step rule's own rate (m whole steps of growth, geometric waits) differs from the
    continuous r by much less than the standard error, so the comparison is with r itself."""
    dt, C0 = 0.01, 1e9
    times = np.arange(20.0, 70.01, 1.0)
    N, params = _colony_counts(20, 50.0, times, dt, C0)
    r = particles.population_growth_rate(params, C0)
    slope, se = _log_mean_slope(N, times)
    assert se < 0.01 * r  # a sharp test: the standard error is below 1 % of r
    assert abs(particles.population_growth_rate(params, C0, dt=dt) - r) < se / 3
    assert abs(slope - r) < 3 * se, f"measured {slope:.5f} ± {se:.5f} /h, predicted {r:.5f} /h"
    # the rate is the cycle's, not a neighbour's: growth alone (no wait) or waiting alone
    assert abs(slope - math.log(2) / particles.generation_time(params, C0)) > 100 * se
    assert abs(slope - math.log(2) * params.k_div) > 10 * se
