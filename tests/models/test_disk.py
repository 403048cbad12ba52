r"""Continuum models on a round plate (``domain.shape = "disk"``): Gmsh mesh, FiPy solves.

The radial front. With :math:`C_0 = 1` and :math:`D = D_B` the total :math:`\rho_B + c` stays 1,
so :math:`\rho_B` obeys the Fisher–KPP equation and its front is pulled at
:math:`v^* = 2\sqrt{\gamma D_B}`, :math:`\lambda^* = \sqrt{\gamma/D_B}`. A radially symmetric pulled
front in d dimensions lags by :math:`\frac{d+2}{2\lambda^*}\ln t` (Bramson's planar
:math:`\frac{3}{2\lambda^*}\ln t` plus the curvature's :math:`D_B(d-1)/R` with :math:`R \approx
v^*t`, i.e. :math:`\frac{d-1}{2\lambda^*}\ln t`; Ebert & van Saarloos, Physica D 146 (2000)
1), so in 2-D :math:`R(t) = v^* t - \frac{2}{\lambda^*}\ln t + \text{const}` and the mean speed
over :math:`[t_1, t_2]` is :math:`v^* - \frac{2}{\lambda^*}\ln(t_2/t_1)/(t_2 - t_1)`.
``docs/dish.md`` has the derivation.
"""

import math

import numpy as np
import pytest

import pdebact
from pdebact import SceneError, theory
from pdebact.models import radial
from pdebact.models.observables import RaySampler

pytest.importorskip("gmsh")


def disk_scene(radius=2.0, h=0.2, t_end=1.0, dt=0.05, C0=1.0, D=0.05, D_B=0.05, noise=None,
               every=None, **overrides):  # fmt: skip
    effects = {
        "nutrient_diffusion": {"D": D},
        "bacteria_diffusion": {"D_B": D_B},
        "growth": {"gamma": 1.0},
    }
    if noise is not None:
        effects["noise"] = {"mu": noise, "scaling": "continuum"}
    data = {
        "scene": {"kind": "continuum", "t_end": t_end, "dt": dt, "seed": 4},
        "domain": {"shape": "disk", "radius": radius, "cell_size": h},
        "initial": {"C0": C0, "a": 5.0, "r0": 0.25 * radius},
        "effects": effects,
        "output": {"every": every or t_end / 4, "png": False},
    }
    return pdebact.scene_from_dict(data, overrides=overrides or None)


# ------------------------------------------------------------------ scene keys


@pytest.mark.parametrize(
    ("change", "key"),
    [
        ({"domain.Lx": 2.0}, "domain.Lx"),
        ({"domain.window": True}, "domain.window"),
        ({"solver.backend": "spectral"}, "solver.backend"),
        ({"solver.time_order": 2}, "solver.time_order"),
        ({"initial.r0": 5.0}, "initial.r0"),
        ({"initial.b": 1.0}, "initial.b"),
        ({"domain.cell_size": 1.0}, "domain.cell_size"),
        ({"effects.noise.scaling": "lattice"}, "effects.noise.scaling"),
    ],
)
def test_disk_refusals_name_the_key(change, key):
    with pytest.raises(SceneError) as e:
        disk_scene(noise=0.01, **change)
    assert e.value.key == key
    assert "\n" not in str(e.value)


def test_rectangle_keys_are_still_required():
    data = {
        "scene": {"kind": "continuum", "t_end": 1.0},
        "domain": {"Lx": 1.0, "Ly": 1.0, "nx": 4},
        "initial": {"C0": 1.0},
    }
    with pytest.raises(SceneError) as e:
        pdebact.scene_from_dict(data)
    assert e.value.key == "domain.ny"


def test_cell_estimate_is_close_to_the_mesh():
    """The memory check's cell count (`continuum_cells`) is within 10 % of Gmsh's mesh."""
    from pdebact.scene.schema import continuum_cells
    from pdebact.solvers import fvm

    g = fvm.disk(2.0, 0.1)
    est = continuum_cells({"shape": "disk", "radius": 2.0, "cell_size": 0.1})
    assert abs(est - g.n_cells) < 0.1 * g.n_cells
    assert abs(g.area - math.pi * 4.0) < 0.01 * math.pi * 4.0  # the inscribed polygon


# ------------------------------------------------------------------ observables, exact cases


def test_ray_sampler_is_exact_for_linear_fields():
    """Linear interpolation over Delaunay triangles of the centroids reproduces a linear field
    exactly inside their hull (round-off)."""
    from pdebact.solvers import fvm

    g = fvm.disk(1.0, 0.1)
    rays = RaySampler(g.x, g.y, 0.8, 16, 0.05)  # inside the hull: r ≤ R − h
    f = 2.0 * g.x - 3.0 * g.y + 1.0
    theta = 2 * np.pi * (np.arange(16) + 0.5) / 16
    r = np.arange(rays.shape[1]) * 0.05
    exact = 2.0 * np.cos(theta)[:, None] * r - 3.0 * np.sin(theta)[:, None] * r + 1.0
    np.testing.assert_allclose(rays(f), exact, atol=1e-12)


def test_outermost_crossing_and_branches():
    u = np.array([[1.0, 0.8, 0.4, 0.0], [1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    r = radial.outermost_crossing(u, 0.5)
    assert r[0] == pytest.approx((1 + 0.3 / 0.4) * 0.5)
    assert r[1] == pytest.approx(1.5) and np.isnan(r[2])
    theta = 2 * np.pi * (np.arange(360) + 0.5) / 360
    for k in (1, 3, 7):
        assert radial.count_branches(10 + 2 * np.cos(k * theta), prominence=1.0) == k
        assert radial.count_branches(10 + 0.4 * np.cos(k * theta), prominence=1.0) == 0


# ------------------------------------------------------------------ conservation, shape


def test_mass_conserved_to_roundoff_mean_field_and_noisy():
    """Σ V(ρ_B + c) over the unstructured mesh is conserved to round-off, with and without the
    continuum noise (volume-weighted restore after every solve)."""
    for noise in (None, 0.01):
        r = pdebact.run(disk_scene(t_end=1.0, noise=noise))
        m = np.asarray(r.observables["mass_total"])
        assert np.max(np.abs(m - m[0])) <= 1e-12 * m[0]
        assert r.observables["radius_area"][-1] > r.observables["radius_area"][0]


@pytest.mark.slow
def test_round_colony_stays_round():
    r"""A mean-field colony from a round inoculum stays round: :math:`\sigma_r` is bounded by the
    boundary's interpolation error, :math:`h^2\max|u''|/(8\min|u'|)` across the front, which for
    a front of decay rate λ* is about :math:`h^2\lambda^*/8` (h the cell size), and no branches."""
    h = 0.1
    r = pdebact.run(disk_scene(radius=3.0, h=h, t_end=4.0))
    lam = math.sqrt(1.0 / 0.05)
    o = r.observables
    assert max(o["radial_roughness"]) <= h**2 * lam / 8
    assert max(o["branches"]) == 0


def lie_reference(L, dr, D, dt, t_end, r0, a, every, radial=True, gamma=1.0, C0=1.0):
    r"""The model's first-order step (`pdebact.models.continuum`, steps 2-3) for a radially
    symmetric colony on annuli of width dr (or, ``radial=False``, a planar front on a line),
    no-flux ends, with D = D_B = ``D``: the nutrient
    :math:`(V/\Delta t + V\gamma\rho_B)c - \Delta(\ldots) = Vc^{old}/\Delta t`, then the bacteria
    with the gain :math:`\gamma\rho_B^{old}c^{new}`, each a tridiagonal solve. Returns the
    sample times and :math:`R_A = \sqrt{\int u\,dA/\pi}` (planar: :math:`\int u\,dx`)."""
    from scipy.linalg import solve_banded

    n = int(round(L / dr))
    edges = np.arange(n + 1) * dr
    rc = 0.5 * (edges[1:] + edges[:-1])
    V = np.pi * np.diff(edges**2) if radial else np.full(n, dr)
    g = D * (2 * np.pi * edges[1:-1] if radial else np.ones(n - 1)) / dr  # face conductances
    rb = 0.5 * (1 - np.tanh(a * (rc - r0)))
    c = C0 * (1 - rb)

    def solve(f, sink):
        ab = np.zeros((3, n))
        ab[1] = V / dt + sink * V
        ab[1, :-1] += g
        ab[1, 1:] += g
        ab[0, 1:] = ab[2, :-1] = -g
        return solve_banded((1, 1), ab, V / dt * f)

    def size(u):
        return math.sqrt(np.dot(V, u) / math.pi) if radial else float(np.dot(V, u))

    ts, sizes = [0.0], [size(rb / (rb + c))]
    every_k = int(round(every / dt))
    for k in range(1, int(round(t_end / dt)) + 1):
        c_new = solve(c, gamma * rb)
        rb = solve(rb + dt * gamma * rb * c_new, 0.0)
        c = c_new
        if k % every_k == 0:
            ts.append(k * dt)
            sizes.append(size(rb / (rb + c)))
    return np.array(ts), np.array(sizes)


def test_radial_front_lags_the_planar_one_by_the_curvature():
    r"""On the 1-D references to t = 200 (λ* dr = 0.09), the radial front falls behind the planar
    one of the same scheme by the curvature's :math:`\int D_B/R\,dt = \frac{1}{2\lambda^*}
    \ln(t + r_0/v^*)` + const (with :math:`R \approx r_0 + v^* t`): the 2-D lag
    :math:`\frac{2}{\lambda^*}\ln t` less Bramson's :math:`\frac{3}{2\lambda^*}\ln t`, whose
    other terms cancel in the difference. The slope fitted over [50, 200] may differ from
    :math:`1/(2\lambda^*)` by the relative size of the terms left out of R in :math:`D_B/R`,
    Bramson's lag :math:`\frac{3}{2\lambda^*}\ln t_1/(v^* t_1)`, and the next order of the
    curvature expansion, :math:`1/(\lambda^* R(t_1))`."""
    D, dt, r0 = 0.05, 0.05, 1.0
    lam, v = math.sqrt(1.0 / D), 2.0 * math.sqrt(D)
    t, Rr = lie_reference(100.0, 0.02, D, dt, 200.0, r0, 5.0, 1.0)
    _, Rp = lie_reference(100.0, 0.02, D, dt, 200.0, r0, 5.0, 1.0, radial=False)
    m = t >= 50.0
    X = np.column_stack([np.log(t[m] + r0 / v), np.ones(m.sum())])
    k = np.linalg.lstsq(X, (Rp - Rr)[m], rcond=None)[0][0]
    t1 = t[m][0]
    tol = 1.5 / lam * math.log(t1) / (v * t1) + 1.0 / (lam * Rr[m][0])
    assert abs(2.0 * lam * k - 1.0) <= tol


@pytest.mark.slow
def test_radial_front_speed_has_the_radial_lag():
    r"""The mean speed of :math:`R_A = \sqrt{A/\pi}` over [8, 12] is the scheme's planar speed
    less the 2-D radial lag :math:`\frac{2}{\lambda}\ln(t_2/t_1)/(t_2 - t_1)`, within the next term
    of the Ebert–van Saarloos expansion (its window average, as in ``test_front_speed.py``) plus the
    speed error of a lattice of the cell size (`theory.discrete_front_speed` at dx = h against
    dx → 0)."""
    h, dt, D_B = 0.1, 0.1, 0.05  # γΔt = 0.1: the scheme's speed (below) knows its step
    r = pdebact.run(
        disk_scene(radius=6.0, h=h, t_end=12.0, dt=dt, every=1.0, **{"initial.r0": 1.0})
    )
    o = r.observables
    t1, t2 = 8.0, 12.0
    V = theory.fit_speed(np.asarray(o["t"]), np.asarray(o["radius_area"]), t1, t2)
    v0, lam = theory.discrete_front_speed(1.0, D_B, 1e-4, dt)
    vh, _ = theory.discrete_front_speed(1.0, D_B, h, dt)
    lag = 2.0 / lam * math.log(t2 / t1) / (t2 - t1)
    evs = 3 * math.sqrt(math.pi) / (2 * lam**2 * math.sqrt(D_B)) * 2 * (t1**-0.5 - t2**-0.5) / (
        t2 - t1
    )  # fmt: skip
    assert abs(V - (v0 - lag)) <= evs + abs(vh - v0)
    # the disk follows the 1-D radial reference of the same step (annuli of h/10): apart from how
    # the initial profile falls on the mesh, by at most a lattice's speed error over the run
    tr, Rr = lie_reference(6.0, 0.01, D_B, dt, 12.0, 1.0, 5.0, 1.0)
    R = np.asarray(o["radius_area"])
    assert np.all(np.abs(R - Rr) <= abs(R[0] - Rr[0]) + abs(vh - v0) * tr)


def test_checkpoint_restore_continues_bit_for_bit():
    """A disk model restored from its checkpoint arrays steps exactly as the original (noise
    generator state included)."""
    scene = disk_scene(noise=0.01)
    a = pdebact.build(scene)
    for _ in range(3):
        a.step(scene.dt)
    saved = a.checkpoint_arrays()
    b = pdebact.build(scene)
    b.restore(saved)
    for _ in range(3):
        a.step(scene.dt)
        b.step(scene.dt)
    np.testing.assert_array_equal(a.rho_b, b.rho_b)
    np.testing.assert_array_equal(a.c, b.c)


def test_vtk_and_picture_of_a_disk_run(tmp_path):
    """``output.vtk`` writes the unstructured mesh (ParaView reads the .vtu triangles); the PNG
    is drawn on the mesh."""
    import meshio

    r = pdebact.run(disk_scene(t_end=0.5, **{"output.vtk": True, "output.png": True}),
                    out=tmp_path / "run")  # fmt: skip
    frames = sorted((tmp_path / "run" / "fields").glob("*.vtu"))
    assert frames
    m = meshio.read(frames[-1])
    assert sum(len(c.data) for c in m.cells) == r.model.grid.n_cells
    assert m.cells[0].type == "triangle"
    np.testing.assert_allclose(m.cell_data["rho_B"][0], r.model.rho_b)
    assert (tmp_path / "run" / "final.png").stat().st_size > 0


def test_open_run_and_render_of_a_disk(tmp_path):
    """A disk run reads back (fields flat in the mesh's order) and renders on its triangles."""
    from pdebact.runs.render import render

    out = tmp_path / "run"
    r = pdebact.run(disk_scene(t_end=0.5, **{"output.vtk": True}), out=out)
    run = pdebact.open_run(out)
    np.testing.assert_allclose(run.frames[-1].fields["rho_B"], r.model.rho_b)
    pngs = render(out, out=tmp_path / "frames")
    assert pngs and all(p.stat().st_size > 0 for p in pngs)


def test_sweep_of_a_disk_measures_the_radial_columns(tmp_path):
    """`pdebact.sweep` over a disk scene: its asymptotic speed is that of ``radius_area``."""
    scene = disk_scene(t_end=1.0, dt=0.1)
    res = pdebact.sweep(scene, vary={"initial.C0": [0.5, 1.0]}, out=tmp_path / "sw",
                        workers=1, progress=False)  # fmt: skip
    assert res.ok
    speeds = [m.asymptotic_speed for m in res.members]
    assert all(np.isfinite(speeds)) and speeds[1] > speeds[0] > 0
