"""The spectral solver layer takes the same step as FiPy, for every model, and conserves mass."""

import numpy as np
import pytest

import pdebact
from pdebact.solvers.backends import choose_backend, choose_solver
from tests.helpers import small_scene

MODELS = {
    "NB": (False, False),
    "NBNL": (True, False),
    "sNB": (False, True),
    "sNBNL": (True, True),
}


def _effects(nonlinear, noisy):
    eff = {
        "nutrient_diffusion": {"D": 0.1},
        "bacteria_diffusion": {"D_B": 5e-3, "nonlinear": nonlinear},
        "growth": {"gamma": 1.0},
    }
    if noisy:
        eff["noise"] = {"mu": 0.05}
    return eff


def bent_fields(model, C0: float) -> tuple[np.ndarray, np.ndarray]:
    """A front bent along x and a nutrient modulated along both axes (periodic in x), so that
    both parts of every operator act: ρ_B = ½[1 − tanh(20 (y − b(x)))], b(x) = b0 + 0.15
    cos(2πx/Lx); c = C0 (1 − ρ_B)(1 + 0.3 sin(2πx/Lx) cos(πy/Ly))."""
    g = model.grid
    x = np.tile(g.x_centres(), g.ny)
    y = np.repeat(g.y_centres(), g.nx)
    b = 0.5 + 0.15 * np.cos(2 * np.pi * x / g.Lx)
    rho_b = 0.5 * (1.0 - np.tanh(20.0 * (y - b)))
    c = C0 * (1.0 - rho_b) * (1.0 + 0.3 * np.sin(2 * np.pi * x / g.Lx) * np.cos(np.pi * y / g.Ly))
    return rho_b, c


@pytest.mark.parametrize("time_order", [1, 2])
@pytest.mark.parametrize("boundary", ["neumann", "periodic-x"])
@pytest.mark.parametrize("name", list(MODELS))
def test_spectral_step_equals_fipy_step(name, boundary, time_order):
    """Both layers, both time orders (``solver.time_order = 2``: the Strang step with SDIRK2
    diffusion, whose stage solves each layer makes with its own equations)."""
    nonlinear, noisy = MODELS[name]
    kw = {"domain.boundary": boundary, "solver.tolerance": 1e-12, "solver.time_order": time_order}
    eff = _effects(nonlinear, noisy)
    ref_kw = {**kw, "solver.backend": "fipy", "solver.method": "lu"}
    ref = pdebact.build(small_scene(eff, n=24, C0=2.0, **ref_kw))
    fast = pdebact.build(small_scene(eff, n=24, C0=2.0, **kw, **{"solver.backend": "spectral"}))
    assert ref.backend == "fipy" and fast.backend == "spectral"
    rho_b, c = bent_fields(ref, 2.0)
    assert np.ptp(rho_b.reshape(24, 24), axis=1).max() > 0.5  # varies along x
    assert np.ptp(c.reshape(24, 24), axis=0).max() > 0.5  # and along y
    for m in (ref, fast):
        m.set_fields(rho_b, c)
    start = rho_b.copy()
    m0 = (fast.rho_b + fast.c).sum()
    # with noise only one step is comparable: after it, differences at the solver tolerance
    # change which cells are exactly 0 or 1, hence which cells draw random numbers
    for _ in range(1 if noisy else 3):
        ref.step(0.05)
        fast.step(0.05)
        # same noise (same stream, same draws); solves agree to the CG tolerance of the change
        np.testing.assert_allclose(fast.c, ref.c, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(fast.rho_b, ref.rho_b, rtol=1e-9, atol=1e-12)
        assert abs((fast.rho_b + fast.c).sum() - m0) <= 1e-13 * m0
        assert fast.rho_b.min() >= 0 and fast.c.min() >= 0
    # the x part of the operator acted: the step changed the bent front's columns differently
    change = (fast.rho_b - start).reshape(24, 24)
    assert np.ptp(change, axis=1).max() > 1e-3


def test_auto_backend_rule():
    assert choose_backend("auto", "cg", nonlinear=True, nx=64) == "spectral"
    assert choose_backend("auto", "lu", nonlinear=False, nx=64) == "spectral"
    assert choose_backend("auto", "lu", nonlinear=True, nx=64) == "fipy"
    assert choose_backend("auto", "lu", nonlinear=True, nx=1) == "spectral"
    assert choose_backend("fipy", "cg", nonlinear=False, nx=8) == "fipy"
    m = pdebact.build(small_scene(_effects(True, False), n=8))
    assert m.backend == "fipy" and m.linear_method == "lu"


def test_run_records_backend(tmp_path):
    import json

    pdebact.run(small_scene(_effects(False, True), n=8, t_end=0.5), out=tmp_path / "r")
    meta = json.loads((tmp_path / "r" / "run.json").read_text())
    assert meta["solver"]["backend"] == "spectral"


def test_one_selection_rule_for_both_models():
    """`choose_solver`: the continuum models' rule (LU for a mean-field pulled front, spectral
    unless that needs FiPy's LU) and the agents' nutrient (no pulled tail: CG, spectral)."""
    kw = {"tolerance": 1e-10, "dt": 0.05, "nx": 64}
    assert choose_solver("auto", "auto", pulled=True, nonlinear=True, **kw) == ("fipy", "lu")
    assert choose_solver("auto", "auto", pulled=True, sigma=0.05, nonlinear=True, **kw) == (
        "spectral", "cg",
    )  # fmt: skip
    assert choose_solver("auto", "auto", pulled=True, **kw) == ("spectral", "lu")
    assert choose_solver("auto", "auto", pulled=False) == ("spectral", "cg")
    assert choose_solver("fipy", "lu", pulled=False) == ("fipy", "lu")
