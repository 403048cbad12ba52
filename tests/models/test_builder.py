"""`build` assembles exactly the effects a scene lists, and nothing else."""

import numpy as np
import pytest

import pdebact
import pdebact.models.continuum as continuum
from pdebact.scene.terms import Consumption, Diffusion, Transfer
from pdebact.solvers.backends import choose_linear_method
from tests.helpers import small_scene

FULL = {
    "nutrient_diffusion": {"D": 0.1},
    "bacteria_diffusion": {"D_B": 5e-4},
    "growth": {"gamma": 1.0},
    "noise": {"mu": 0.05},
}


def _without(*names, **changes):
    eff = {k: dict(v) for k, v in FULL.items() if k not in names}
    for k, v in changes.items():
        eff[k].update(v)
    return eff


def test_full_snb_model_has_every_term():
    m = pdebact.build(small_scene(FULL))
    assert m.spec.terms["c"] == [Diffusion(0.1), Consumption(1.0)]
    assert m.spec.terms["rho_b"] == [Diffusion(5e-4), Transfer("c")]
    assert m.equations["c"].terms == ("diffusion", "sink")
    assert m.equations["rho_b"].terms == ("diffusion", "source")
    assert m.noise_sigma == pytest.approx(0.05) and m.rng is not None


def test_mean_field_scene_builds_no_noise_and_draws_no_random_numbers(monkeypatch):
    m = pdebact.build(small_scene(_without("noise")))
    assert m.spec.noise is None and m.noise_sigma is None and m.rng is None

    def forbidden(*a, **k):
        raise AssertionError("a mean-field model drew random numbers")

    monkeypatch.setattr(continuum, "demographic_step", forbidden)
    monkeypatch.setattr(np.random, "default_rng", forbidden)
    m.step(0.05)


def test_scene_without_nutrient_diffusion_builds_no_diffusion_term_for_c():
    m = pdebact.build(small_scene(_without("nutrient_diffusion")))
    assert not m.spec.has("c", Diffusion)
    assert m.equations["c"].terms == ("sink",)
    # and the pointwise implicit consumption is exact: c_new = c_old / (1 + dt γ ρ_B)
    rho_b, c = m.rho_b, m.c
    m2 = pdebact.build(small_scene(_without("nutrient_diffusion", "noise", "bacteria_diffusion")))
    m2.step(0.05)
    np.testing.assert_allclose(m2.c, c / (1 + 0.05 * rho_b), rtol=1e-14)
    np.testing.assert_allclose(m2.rho_b, rho_b + c - m2.c, rtol=1e-13, atol=1e-15)


def test_nonlinear_diffusion_weights_by_nutrient():
    m = pdebact.build(small_scene(_without(bacteria_diffusion={"nonlinear": True})))
    assert m.spec.terms["rho_b"][0] == Diffusion(5e-4, weight="c")


def test_no_effects_means_nothing_changes():
    m = pdebact.build(small_scene({}))
    assert m.equations == {} and m.rng is None
    before = m.rho_b.copy(), m.c.copy()
    m.advance(1.0)
    np.testing.assert_array_equal(m.rho_b, before[0])
    np.testing.assert_array_equal(m.c, before[1])


@pytest.mark.parametrize("backend", ["fipy", "spectral"])
@pytest.mark.parametrize("boundary", ["neumann", "periodic-x"])
def test_diffusion_only_is_a_pure_heat_equation_step(backend, boundary):
    """One backward-Euler step of D∇²c equals the dense solve, for a field that varies in x and
    y (both halves of the 5-point operator), with no-flux or periodic-x sides."""
    sc = small_scene({"nutrient_diffusion": {"D": 0.3}}, n=6, L=1.2,
                     **{"solver.method": "lu", "solver.backend": backend,
                        "domain.boundary": boundary})  # fmt: skip
    m = pdebact.build(sc)
    assert m.backend == backend
    c0 = 0.5 + np.random.default_rng(3).random(36)  # no symmetry in x or y
    m.set_fields(m.rho_b, c0)
    m.step(0.1)
    n, h = 6, 0.2

    def lap_1d(periodic):
        lap = np.diag(-2.0 * np.ones(n)) + np.diag(np.ones(n - 1), 1) + np.diag(np.ones(n - 1), -1)
        if periodic:
            lap[0, -1] = lap[-1, 0] = 1.0
        else:
            lap[0, 0] = lap[-1, -1] = -1.0  # no flux
        return lap

    lx, ly = lap_1d(boundary == "periodic-x"), lap_1d(False)
    lap = (np.kron(np.eye(n), lx) + np.kron(ly, np.eye(n))) / h**2  # x fastest (FiPy order)
    expected = np.linalg.solve(np.eye(n * n) - 0.1 * 0.3 * lap, c0)
    np.testing.assert_allclose(m.c, expected, rtol=1e-12, atol=1e-14)
    # the x operator matters: without it the answer is far off
    y_only = np.linalg.solve(np.eye(n * n) - 0.1 * 0.3 * np.kron(ly, np.eye(n)) / h**2, c0)
    assert np.abs(m.c - y_only).max() > 1e-2


def test_auto_linear_method():
    assert choose_linear_method("auto", 1e-10, None, 0.05) == "lu"
    assert choose_linear_method("auto", 1e-10, 0.05, 0.05) == "cg"
    assert choose_linear_method("auto", 1e-10, 1e-6, 0.05) == "lu"
    assert choose_linear_method("cg", 1e-10, None, 0.05) == "cg"


def test_a_term_the_model_would_not_build_is_refused():
    """Every term the spec lists is built, or the scene is refused (one line naming effects)."""
    from pdebact.errors import SceneError
    from pdebact.models.continuum import ContinuumModel, check_buildable
    from pdebact.scene.terms import ContinuumSpec

    scene = small_scene({"nutrient_diffusion": {"D": 0.1}})
    good = ContinuumSpec()
    good.add("c", Diffusion(0.1))
    good.add("c", Consumption(1.0))
    good.add("rho_b", Diffusion(1e-3, weight="c"))
    good.add("rho_b", Transfer())
    check_buildable(good)
    cases = {
        "2 Diffusion terms act on c": [("c", Diffusion(0.1)), ("c", Diffusion(0.2))],
        "no Transfer term for c": [("c", Transfer())],
        "no Consumption term for rho_b": [("rho_b", Consumption(1.0))],
        "weighted diffusion of c": [("c", Diffusion(0.1, weight="c"))],
    }
    for message, terms in cases.items():
        spec = ContinuumSpec()
        for name, term in terms:
            spec.add(name, term)
        with pytest.raises(SceneError, match=message):
            ContinuumModel(scene, spec)
