"""The agent-based colony as assembled from scenes: each effect alone, the coupling, the run."""

import math
import signal
import subprocess
import sys

import numpy as np
import pytest

import pdebact
from pdebact.models.agent_observables import bin_front_heights
from tests.helpers import assert_raw_conservation


def agent_scene(
    effects, cells=None, C0=10.0, L=(30.0, 30.0), n=(30, 30), t_end=1.0, dt=0.01, **overrides
):
    initial = {"C0": C0}
    if cells is not None:
        initial.update(inoculum="cells", cells=cells)
    else:
        initial.update(n_cells=20)
    data = {
        "scene": {"kind": "agents", "t_end": t_end, "dt": dt, "seed": 4},
        "domain": {"Lx": L[0], "Ly": L[1], "nx": n[0], "ny": n[1]},
        "initial": initial,
        "effects": effects,
        "output": {"every": t_end / 2, "png": False},
    }
    return pdebact.scene_from_dict(data, overrides=overrides or None)


def test_growth_without_consumption_grows_at_the_given_c():
    C0, phi, l0 = 4.0, 1.5, 1.0
    sc = agent_scene({"growth": {"phi": phi, "k_div": 0.1}}, cells=[[15.0, 15.0, 0.3, l0]], C0=C0)
    m = pdebact.build(sc)
    assert m.nutrient is None
    m.advance(0.5)
    # exact integral of dl/dt = φ (π r0² + 2 r0 l)/Ā f(C0): A grows exponentially
    p = m.params
    rate = phi * 2 * p.r0 / p.area_mean * C0 / (1 + C0)
    a0 = math.pi * p.r0**2 / (2 * p.r0)
    expected = (l0 + a0) * math.exp(rate * 0.5) - a0
    np.testing.assert_allclose(m.cells.length, [expected], rtol=1e-10)
    np.testing.assert_array_equal(m.c, C0)


def test_mechanics_alone_relaxes_an_overlap_and_keeps_cells():
    cells = [[15.0, 15.0, 0.0, 2.0], [15.0, 15.4, 0.0, 2.0]]  # parallel, overlap 0.6 µm
    m = pdebact.build(agent_scene({"mechanics": {}}, cells=cells))
    m.advance(0.5)
    assert m.cells.n == 2
    assert abs(m.cells.y[1] - m.cells.y[0]) > 0.95  # pushed nearly to contact distance d0
    np.testing.assert_allclose(m.cells.length, 2.0)
    np.testing.assert_allclose(m.cells.x, 15.0, atol=1e-9)


def test_no_nutrient_means_no_growth():
    sc = agent_scene(
        {"growth": {}, "consumption": {}, "nutrient_diffusion": {}, "mechanics": {}}, C0=0.0
    )
    m = pdebact.build(sc)
    l0 = m.cells.length.copy()
    m.advance(0.5)
    np.testing.assert_array_equal(m.cells.length, l0)
    assert m.c.sum() == 0.0


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
def test_nutrient_yield_invariant(backend):
    """While no cell waits at l_max, grown area = Y × nutrient consumed, Y = d0 φ/(k_c Ā); the
    raw nutrient solve conserves within its tolerance's budget at every step."""
    rng = np.random.default_rng(0)
    cells = [
        [x, y, t, 1.0]
        for x, y, t in zip(
            rng.uniform(5, 25, 30), rng.uniform(12, 18, 30), rng.uniform(0, np.pi, 30), strict=True
        )
    ]
    effects = {"growth": {}, "consumption": {}, "nutrient_diffusion": {"D": 50.0}}
    sc = agent_scene(effects, cells=cells, C0=2.0, dt=0.005)
    m = pdebact.build(sc.replace(**{"solver.backend": backend}))
    assert m.backend == backend
    total0 = m.c.sum() * m.grid.cell_volume
    l0 = m.cells.length.sum()
    m.advance(1.5, on_step=lambda h: assert_raw_conservation(m))
    stats = m.solver_stats()["c"]
    assert stats["unconverged"] == 0 and stats["fixup"]["fixups"] == m.steps
    assert not m.cells.ready.any() and m.cells.n == 30
    grown = m.params.d0 * (m.cells.length.sum() - l0)
    consumed = total0 - m.c.sum() * m.grid.cell_volume
    assert consumed == pytest.approx(m.consumed, rel=1e-10)  # nutrient lost = uptake, exactly
    Y = m.params.d0 * m.params.phi / (6.0 * m.params.area_mean)
    assert Y == pytest.approx(0.0824, abs=1e-4)
    assert grown / consumed == pytest.approx(Y, rel=0.02)


def test_line_inoculum_and_same_seed_same_colony():
    effects = {
        "growth": {"k_div": 2.0},
        "mechanics": {},
        "consumption": {},
        "nutrient_diffusion": {},
    }
    a = pdebact.run(agent_scene(effects, t_end=3.0))
    b = pdebact.run(agent_scene(effects, t_end=3.0))
    c = pdebact.run(agent_scene(effects, t_end=3.0, **{"scene.seed": 9}))
    assert a.model.cells.equals(b.model.cells)
    assert not a.model.cells.equals(c.model.cells)
    st = a.model.cells
    assert st.n > 20  # some divided
    assert np.unique(st.id).size == st.n
    assert np.all((st.x >= 0) & (st.x < 30) & (st.y >= 0) & (st.y < 30))
    o = a.observables
    assert o["n_cells"][0] == 20 and np.all(np.diff(o["nutrient_total"]) <= 0)


def test_colony_across_the_periodic_boundary():
    cells = [[29.8, 10.0, 0.0, 2.0], [0.9, 10.0, 0.0, 2.0]]  # overlapping across x = 0
    m = pdebact.build(agent_scene({"mechanics": {}}, cells=cells))
    m.advance(0.3)
    dx = (m.cells.x[1] - m.cells.x[0]) % 30.0
    assert dx > 2.0 + 0.95  # pushed apart through the boundary
    assert m.cells.n == 2


def test_bin_front_heights():
    h = bin_front_heights(np.array([0.5, 0.7, 3.2]), np.array([1.0, 2.0, 5.0]), 4.0, 1.0)
    np.testing.assert_array_equal(np.isnan(h), [False, True, True, False])
    assert h[0] == 2.0 and h[3] == 5.0


@pytest.mark.parametrize(
    "override, key",
    [
        ({"initial.cells": [[40.0, 1.0, 0.0, 1.0]]}, "initial.cells[0]"),
        ({"initial.cells": [[1.0, 1.0, 0.0]]}, "initial.cells[0]"),
        ({"effects.growth.l_max": 0.5}, "effects.growth.l_max"),
        ({"domain.boundary": "neumann"}, "domain.boundary"),
        ({"effects.mechanics.E": -1.0}, "effects.mechanics.E"),
        ({"effects.mechanic": {}}, "effects.mechanic"),
        ({"effects.mechanics.max_move": 0.6}, "effects.mechanics.max_move"),
        ({"effects.mechanics.tolerance": 0.2}, "effects.mechanics.tolerance"),
        ({"effects.mechanics.tolerance": 0.0}, "effects.mechanics.tolerance"),
        ({"effects.mechanics.line_contact": 1.5}, "effects.mechanics.line_contact"),
        ({"effects.mechanics.line_contact": -0.1}, "effects.mechanics.line_contact"),
        # keys of the explicit Euler mechanics with resting cells, which are gone
        ({"effects.mechanics.safety": 1.0}, "effects.mechanics.safety"),
        ({"effects.mechanics.rest_lag": 0.01}, "effects.mechanics.rest_lag"),
    ],
)
def test_agent_refusals(override, key):
    with pytest.raises(pdebact.SceneError) as info:
        agent_scene({"growth": {}, "mechanics": {}}, cells=[[1.0, 1.0, 0.0, 1.0]], **override)
    assert info.value.key == key


def test_builtin_agent_scenes_load():
    for name in ("agents-line", "agents-paper"):
        sc = pdebact.load_scene(name)
        assert sc.kind == "agents"
        assert set(sc.effects) == {"mechanics", "growth", "consumption", "nutrient_diffusion"}
    assert pdebact.load_scene("agents-paper").domain.Lx == 200.0


@pytest.mark.slow
def test_agent_run_writes_outputs_and_resumes_bit_for_bit(tmp_path):
    effects = {
        "growth": {"k_div": 1.0},
        "mechanics": {},
        "consumption": {},
        "nutrient_diffusion": {},
    }
    sc = agent_scene(
        effects,
        t_end=3.0,
        **{"output.every": 0.25, "output.checkpoint_every": 0.25, "output.png": True},
    )
    path = tmp_path / "a.toml"
    path.write_text(sc.to_toml())
    ref = pdebact.run(pdebact.load_scene(path), out=tmp_path / "ref")
    for f in ("observables.csv", "final_cells.csv", "final.png", "observables.png", "run.json"):
        assert (tmp_path / "ref" / f).is_file()
    fc = np.genfromtxt(tmp_path / "ref" / "final_cells.csv", delimiter=",", names=True)
    assert fc.dtype.names == ("x", "y", "theta", "length") and fc.size == ref.model.cells.n

    out = tmp_path / "int"
    proc = subprocess.Popen(
        [sys.executable, "-m", "pdebact", "run", str(path), "--out", str(out), "--no-progress"],
        stderr=subprocess.PIPE,
        text=True,
    )
    import time

    t0 = time.time()
    while time.time() - t0 < 120:
        csv = out / "observables.csv"
        if csv.exists() and len(csv.read_text().splitlines()) >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    pdebact.resume(out)
    assert (out / "observables.csv").read_bytes() == (
        tmp_path / "ref" / "observables.csv"
    ).read_bytes()
    assert (out / "final_cells.csv").read_bytes() == (
        tmp_path / "ref" / "final_cells.csv"
    ).read_bytes()


def test_mechanics_defaults_are_the_particles_defaults():
    """One home for the numbers: the scene schema's mechanics and growth defaults (and d0)
    equal CellParams' (which `particles` keeps for direct use)."""
    import particles
    from pdebact.models.agents import MECHANICS_KEYS
    from pdebact.scene.effects import AgentGrowth, Mechanics
    from pdebact.scene.schema import AGENT_INITIAL

    p = particles.CellParams()
    assert set(MECHANICS_KEYS) == set(Mechanics.params)
    for k in MECHANICS_KEYS:
        assert Mechanics.params[k].default == getattr(p, k), k
    for k in ("phi", "l_max", "k_div", "kick"):
        assert AgentGrowth.params[k].default == getattr(p, k), k
    assert AGENT_INITIAL["d0"].default == p.d0


def starved_strip():
    """A relaxed strip of 200 rods on a poor plate (C0 = 0.5): the interior is soon starved and
    creeps slowly; ten rods are about to be ready to divide. Returns (cells, box sides)."""
    import particles
    from particles.bench import dense_colony

    st, box = dense_colony(200, squeeze=0.03, seed=5, fill=0.5)
    st, _ = particles.relax(st, particles.CellParams(), box, 1.0)
    st.length[::20] = 2.95
    cells = [list(map(float, row)) for row in zip(st.x, st.y, st.theta, st.length, strict=True)]
    return cells, (box.Lx, box.Ly)


STRIP_EFFECTS = {"growth": {"k_div": 1.0}, "mechanics": {}, "consumption": {},
                 "nutrient_diffusion": {}}  # fmt: skip


def strip_model(t_end, **overrides):
    cells, L = starved_strip()
    sc = agent_scene(STRIP_EFFECTS, cells=cells, C0=0.5, L=L, n=(int(L[0]), int(L[1])),
                     t_end=t_end, **overrides)  # fmt: skip
    return pdebact.build(sc)


def test_restart_continues_bit_for_bit_and_old_checkpoints_load():
    """The mechanics' step proposal is part of the checkpoint: a restart continues bit for bit.
    A checkpoint of the explicit-Euler mechanics (resting-cell arrays, no step proposal) loads
    and runs on, and so does one that carries chatter caps (which are not used)."""
    full = strip_model(2.0)
    full.advance(2.0)
    half = strip_model(2.0)
    half.advance(1.0)
    arrays = half.checkpoint_arrays()
    again = strip_model(2.0)
    again.restore(arrays)
    again.advance(2.0)
    assert again.cells.equals(full.cells) and again.mechanics_evals == full.mechanics_evals
    capped = strip_model(2.0)
    capped.restore({**arrays, "mech_chatter": np.full((2, half.cells.n), 1e-3)})
    capped.advance(2.0)
    assert capped.cells.equals(full.cells)
    old = {k: v for k, v in arrays.items() if k not in ("mech_dt", "mech_evals")}
    old.update(rest_budget=np.zeros(half.cells.n), rest_speed=np.zeros(half.cells.n))
    legacy = strip_model(2.0)
    legacy.restore(old)
    legacy.advance(2.0)
    assert legacy.cells.n == full.cells.n and np.array_equal(legacy.cells.id, full.cells.id)
    dx, dy = full.box.min_image(legacy.cells.x - full.cells.x, legacy.cells.y - full.cells.y)
    assert np.hypot(dx, dy).max() < 0.05  # only the first step of the call after restart differs


@pytest.mark.slow
def test_colony_statistics_at_the_default_tolerance_equal_the_tight_ones():
    """Issue #17: an ensemble of small colonies (line inoculum of overlapping rods, fast
    divisions, 2 h) at the default mechanics tolerance and at 1e-5 (the Hertz pair's error is
    then 0.3% against 1.5%): cell numbers, covered area and the rms height of the colony (its
    front) agree within two standard errors of the ensembles (different seeds are independent
    colonies; the same seeds are used at both tolerances)."""

    def stats(tol):
        rows = []
        for seed in range(5):
            sc = agent_scene({"growth": {"k_div": 1.0}, "mechanics": {"tolerance": tol}},
                             t_end=2.0, **{"scene.seed": seed, "initial.n_cells": 30})  # fmt: skip
            m = pdebact.build(sc)
            m.advance(2.0)
            y = m.cells.y
            rows.append((m.cells.n, m.covered_area(), float(np.std(y))))
        return np.array(rows, float)

    default, tight = stats(pdebact.scene.effects.Mechanics.params["tolerance"].default), stats(1e-5)
    assert default[:, 0].min() > 30  # the colonies did grow and divide
    for k in range(3):
        a, b = default[:, k], tight[:, k]
        se = math.sqrt(a.var(ddof=1) / a.size + b.var(ddof=1) / b.size)
        assert abs(a.mean() - b.mean()) <= 2 * se, (k, a, b)
