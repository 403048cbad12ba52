"""Mass is conserved to round-off and densities stay non-negative, with and without noise."""

import numpy as np
import pytest

import pdebact
from tests.helpers import assert_raw_conservation, small_scene

EFFECTS = {
    "nutrient_diffusion": {"D": 0.1},
    "bacteria_diffusion": {"D_B": 5e-4},
    "growth": {"gamma": 1.0},
    "noise": {"mu": 0.05},
}


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
@pytest.mark.parametrize("nonlinear", [False, True], ids=["sNB", "sNBNL"])
@pytest.mark.parametrize("boundary", ["neumann", "periodic-x"])
def test_mass_conserved_and_fields_nonnegative_with_noise(nonlinear, boundary, backend):
    """The total is restored to round-off after every step, and the raw solve (before the
    restore) conserves it within what the solver tolerance allows (`assert_raw_conservation`;
    a loosened solve fails that check, tests/models/test_safety_nets.py)."""
    eff = {k: dict(v) for k, v in EFFECTS.items()}
    eff["bacteria_diffusion"]["nonlinear"] = nonlinear
    # strong noise and a loose CG tolerance: conservation must not depend on either
    eff["noise"]["mu"] = 0.3
    sc = small_scene(
        eff,
        n=32,
        t_end=3.0,
        dt=0.1,
        C0=2.0,
        **{"domain.boundary": boundary, "solver.tolerance": 1e-4, "solver.method": "cg",
           "solver.backend": backend},
    )  # fmt: skip
    m = pdebact.build(sc)
    m0 = (m.rho_b + m.c).sum()
    u0 = m.rho_b.copy()
    for _ in range(30):
        m.step(0.1)
        assert m.rho_b.min() >= 0.0 and m.c.min() >= 0.0
        assert np.isfinite(m.rho_b).all() and np.isfinite(m.c).all()
        assert abs((m.rho_b + m.c).sum() - m0) <= 1e-12 * m0
        assert_raw_conservation(m)
    assert m.fixup.stats["c"]["max_raw_error"] > 0.0  # the raw solve is not exact at 1e-4
    assert not np.allclose(m.rho_b, u0)  # something happened


def test_run_records_conserved_total_mass(tmp_path):
    r = pdebact.run(small_scene(EFFECTS, n=24, t_end=2.0, **{"output.png": False}), out=tmp_path)
    mt = r.observables["mass_total"]
    np.testing.assert_allclose(mt, mt[0], rtol=1e-12)
    assert np.all(np.diff(r.observables["mass_bacteria"]) > 0)
    # run.json reports every solve and what the fix-up after it did
    import json

    stats = json.loads((tmp_path / "run.json").read_text())["solver"]["stats"]
    for name in ("c", "rho_b"):
        st = stats[name]
        assert st["unconverged"] == 0 and st["fixup"]["fixups"] == r.model.steps
        assert 0.0 <= st["fixup"]["max_budget_used"] <= 1.0
        assert st["fixup"]["max_rescale"] < 1e-10


def test_same_seed_same_run_and_other_seed_differs():
    a = pdebact.run(small_scene(EFFECTS, n=16, t_end=1.0))
    b = pdebact.run(small_scene(EFFECTS, n=16, t_end=1.0))
    c = pdebact.run(small_scene(EFFECTS, n=16, t_end=1.0, **{"scene.seed": 6}))
    np.testing.assert_array_equal(a.model.rho_b, b.model.rho_b)
    assert not np.array_equal(a.model.rho_b, c.model.rho_b)
