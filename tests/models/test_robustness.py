"""Hard cases stay stable (invariants asserted), bad input is refused, divergence is caught."""

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pdebact
import pdebact.models.continuum as continuum
from pdebact import theory
from tests.helpers import small_scene
from tests.models.test_agents import agent_scene

PAPER = {
    "nutrient_diffusion": {"D": 0.1},
    "bacteria_diffusion": {"D_B": 5e-4},
    "growth": {"gamma": 1.0},
    "noise": {"mu": 0.05},
}
N, L = 32, 2.0
DX = L / N


def _effects(model, **changes):
    eff = {k: dict(v) for k, v in PAPER.items()}
    if model in ("NB", "NBNL"):
        eff.pop("noise")
    if model in ("NBNL", "sNBNL"):
        eff["bacteria_diffusion"]["nonlinear"] = True
    for key, value in changes.items():
        section, name = key.split(".")
        eff[section][name] = value
    return eff


HARD = {
    # name: (effect changes, scene overrides)
    "dt=20x explicit limit": ({"nutrient_diffusion.D": 1.0}, {"scene.dt": 20 * DX**2 / (4 * 1.0)}),
    "steep a=1/dx": ({}, {"initial.a": 1 / DX}),
    "steep a=10/dx": ({}, {"initial.a": 10 / DX}),
    "C0=100": ({}, {"initial.C0": 100.0, "scene.dt": 0.002}),
    "C0=1e-3": ({}, {"initial.C0": 1e-3}),
    "D_B=1e-7": ({"bacteria_diffusion.D_B": 1e-7}, {}),
    "D=10": ({"nutrient_diffusion.D": 10.0}, {}),
}
NOISY = {"mu=0.5": {"noise.mu": 0.5}, "mu=1e-6": {"noise.mu": 1e-6}}


def _check_invariants(scene, steps=20):
    m = pdebact.build(scene)
    m0 = (m.rho_b + m.c).sum()
    x0 = m.rho_b.sum()
    dt = scene.dt
    for _ in range(steps):
        m.step(dt)
        assert np.isfinite(m.rho_b).all() and np.isfinite(m.c).all()
        assert m.rho_b.min() >= 0.0 and m.c.min() >= 0.0
        assert abs((m.rho_b + m.c).sum() - m0) <= 1e-10 * m0
    return m, x0


@pytest.mark.parametrize("model", ["NB", "sNB", "sNBNL"])
@pytest.mark.parametrize("case", list(HARD) + list(NOISY))
def test_hard_continuum_cases_keep_invariants(model, case):
    if case in NOISY:
        if model == "NB":
            pytest.skip("noise strength does not apply to the mean-field model")
        changes, overrides = NOISY[case], {}
    else:
        changes, overrides = HARD[case]
    overrides = {"scene.dt": 0.05, **overrides}
    sc = small_scene(_effects(model, **changes), n=N, L=L, t_end=1.0, **overrides)
    m, _ = _check_invariants(sc)
    # the colony never outruns the mean-field front: its area per width grows at most at v*
    # (plus the relaxation of the initial profile, a few decay lengths 1/λ*)
    ini, eff = sc.initial, sc.effects
    nl = eff.bacteria_diffusion.nonlinear
    v = theory.pulled_front_speed(1.0, eff.bacteria_diffusion.D_B, ini.C0, nonlinear=nl)
    lam = theory.decay_rate(1.0, eff.bacteria_diffusion.D_B, max(ini.C0, 1e-12), nonlinear=nl)
    rho = m.rho_b + m.c
    u = np.divide(m.rho_b, rho, out=np.zeros_like(rho), where=rho > 0)
    u0 = pdebact.build(sc)
    r0 = u0.rho_b / (u0.rho_b + u0.c)
    advance = (u.sum() - r0.sum()) * DX * DX / L
    t = 20 * sc.dt
    assert advance <= 1.1 * v * t + 4.0 / lam + 2 * DX


@pytest.mark.parametrize("C0", [1.0, 0.0], ids=["c=0 behind the front", "c=0 everywhere"])
def test_degenerate_nonlinear_diffusion(C0):
    sc = small_scene(_effects("sNBNL"), n=N, L=L, t_end=1.0, C0=C0, **{"scene.dt": 0.05})
    m, x0 = _check_invariants(sc)
    if C0 == 0.0:
        # no nutrient: no diffusion, no growth, no noise (u = 1 wherever there are bacteria)
        np.testing.assert_allclose(m.rho_b.sum(), x0, rtol=1e-13)


AGENT_EFFECTS = {"mechanics": {}, "growth": {}, "consumption": {}, "nutrient_diffusion": {}}


def _agent_invariants(model, t_span, steps=10):
    ids0 = set(model.cells.id.tolist())
    total = model.c.sum()
    for _ in range(steps):
        n_before = model.cells.n
        model.advance(model.t + t_span / steps)
        st_ = model.cells
        assert np.isfinite(st_.x).all() and np.isfinite(st_.y).all()
        assert np.unique(st_.id).size == st_.n
        assert st_.n >= n_before  # nothing lost
        assert st_.length.min() >= 0 and st_.length.max() <= model.params.l_max + 1e-12
        assert model.c.sum() <= total * (1 + 1e-12) + 1e-300
        total = model.c.sum()
    return ids0


def test_agents_stiff_cells_piled_in_one_spot_relax():
    rng = np.random.default_rng(2)
    cells = [[15 + 0.01 * a, 15 + 0.01 * b, t, 1.0] for a, b, t in
             zip(rng.normal(size=200), rng.normal(size=200), rng.uniform(0, np.pi, 200),
                 strict=True)]  # fmt: skip
    sc = agent_scene({"mechanics": {"E": 3e7}}, cells=cells, L=(40.0, 40.0), n=(20, 20))
    m = pdebact.build(sc)
    _agent_invariants(m, 0.05, steps=5)
    assert m.cells.n == 200
    spread = np.hypot(m.cells.x - 20, m.cells.y - 20).max()
    assert spread > 3.0  # the pile pushed itself apart
    assert m.max_overlap < 0.5  # overlaps relaxed from ~1 µm


@pytest.mark.parametrize(
    "case, overrides, C0",
    [
        ("a cell on the periodic boundary", {}, 10.0),
        ("D=200", {"effects.nutrient_diffusion.D": 200.0}, 10.0),
        ("C0=0", {}, 0.0),
        ("C0=1e4", {}, 1e4),
    ],
)
def test_agent_hard_cases(case, overrides, C0):
    cells = [[0.0, 10.0, 0.0, 1.5], [29.999999, 12.0, 1.0, 1.0], [15.0, 0.0, 2.0, 1.8],
             [15.0, 15.0, 0.5, 1.2]]  # fmt: skip
    sc = agent_scene(AGENT_EFFECTS, cells=cells, C0=C0, **overrides)
    m = pdebact.build(sc)
    l0 = m.cells.length.copy()
    _agent_invariants(m, 1.0)
    if C0 == 0.0:
        np.testing.assert_array_equal(m.cells.length, l0)  # nothing grows
    else:
        assert m.cells.n > 4 or m.cells.length.sum() > l0.sum()
    assert np.all((m.cells.x >= 0) & (m.cells.x < 30) & (m.cells.y >= 0) & (m.cells.y < 30))


def test_divergence_guard_stops_keeps_last_good_checkpoint(tmp_path, monkeypatch):
    sc = small_scene(PAPER, n=12, t_end=2.0, **{"output.every": 0.25, "output.png": False,
                                                 "output.checkpoint_every": 0.25})  # fmt: skip
    real_step = continuum.ContinuumModel.step

    def bad_step(self, dt):
        real_step(self, dt)
        if self.t > 1.1:
            f = self.rho_b
            f[7] = math.nan
            self.set_fields(f, self.c)

    monkeypatch.setattr(continuum.ContinuumModel, "step", bad_step)
    with pytest.raises(pdebact.DivergenceError) as info:
        pdebact.run(sc, out=tmp_path / "r")
    msg = str(info.value)
    assert (
        "rho_B is not finite in 1 cells" in msg and "t = 1.1" in msg and "smaller scene.dt" in msg
    )
    assert "\n" not in msg
    ck = np.load(tmp_path / "r" / "checkpoint.npz", allow_pickle=False)
    assert float(ck["t"]) == 1.0 and np.isfinite(ck["rho_b"]).all()
    rows = (tmp_path / "r" / "observables.csv").read_text().splitlines()
    assert rows[-1].startswith("1.0,")


# --------------------------------------------------------------------------- bad input

BASE = {
    "scene": {"kind": "continuum", "t_end": 0.2, "dt": 0.05},
    "domain": {"Lx": 1.0, "Ly": 1.0, "nx": 8, "ny": 8},
    "initial": {"C0": 1.0, "b": 0.3},
    "effects": {"growth": {"gamma": 1.0}, "bacteria_diffusion": {"D_B": 1e-3}},
    "output": {"png": False},
}
KEYS = [
    "scene.t_end",
    "scene.dt",
    "scene.seed",
    "scene.kind",
    "domain.nx",
    "domain.Lx",
    "domain.boundary",
    "initial.C0",
    "initial.a",
    "initial.b",
    "effects.growth.gamma",
    "effects.noise.mu",
    "effects.noise.scaling",
    "effects.nutrient_diffusion.D",
    "effects.bogus.x",
    "output.every",
    "solver.tolerance",
    "solver.method",
    "bogus.key",
]
VALUES = st.one_of(
    st.integers(-5, 40),
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from(["auto", "neumann", "periodic-x", "lattice", "continuum", "lu", "x", ""]),
    st.booleans(),
    st.lists(st.integers(0, 3), max_size=2),
)


@settings(
    max_examples=150, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
@given(st.dictionaries(st.sampled_from(KEYS), VALUES, max_size=4))
def test_random_scenes_are_run_or_refused_cleanly(overrides):
    try:
        sc = pdebact.scene_from_dict(BASE, overrides=overrides)
    except pdebact.SceneError as exc:
        assert "\n" not in str(exc) and exc.key
        return
    if sc.domain.nx * sc.domain.ny > 4096 or sc.t_end / sc.dt > 50:
        return
    r = pdebact.run(sc)
    assert np.isfinite(r.observables["mass_total"]).all()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["run", "fisher-front", "--set", "domain.nxx=3"], 'did you mean "nx"'),
        (["run", "fisher-front", "--set", "scene.t_end=-1"], "scene.t_end"),
        (["run", "fisher-front", "--set", "scene.t_end=nan"], "scene.t_end"),
        (["resume", "/nonexistent/run"], "not a run folder"),
        (["render", "/nonexistent/run"], "not a run folder"),
    ],
)
def test_cli_bad_input_one_line_exit_2(args, needle):
    proc = subprocess.run([sys.executable, "-m", "pdebact", *args], capture_output=True,
                          text=True, timeout=60)  # fmt: skip
    assert proc.returncode == 2
    assert needle in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
