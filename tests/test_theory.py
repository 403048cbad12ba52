"""The analytic speeds used as references converge to the continuum result."""

import math

import pytest

from pdebact import theory


def test_pulled_front_speeds():
    assert theory.pulled_front_speed(1.0, 5e-4, 4.0) == pytest.approx(2 * math.sqrt(2e-3))
    assert theory.pulled_front_speed(2.0, 0.5, 3.0, nonlinear=True) == pytest.approx(
        2 * 3.0 * math.sqrt(1.0)
    )
    assert theory.decay_rate(1.0, 0.25, 1.0) == pytest.approx(2.0)
    assert theory.decay_rate(1.0, 0.25, 9.0, nonlinear=True) == pytest.approx(2.0)


@pytest.mark.parametrize("dx", [0.4, 0.2, 0.1])
def test_semidiscrete_speed_matches_its_expansion(dx):
    v, lam = theory.semidiscrete_front_speed(1.0, 1.0, dx)
    # v*(1 + (λ* dx)²/24) up to O(dx⁴); the next term of the expansion is ≈ -0.0064 (λ*dx)⁴
    assert v == pytest.approx(2.0 * (1 + dx**2 / 24), rel=0.01 * dx**4)
    assert v < 2.0 * (1 + dx**2 / 24)
    assert lam < 1.0


def test_discrete_speed_converges_to_pulled_speed():
    errs = []
    for k in range(4):
        dx, dt = 0.25 / 2**k, 0.025 / 4**k
        v, _ = theory.discrete_front_speed(1.0, 1.0, dx, dt)
        errs.append(abs(v - 2.0))
    # second order in dx with dt ∝ dx²: each halving divides the error by ~4
    for e1, e2 in zip(errs[:-1], errs[1:], strict=True):
        assert 3.5 < e1 / e2 < 4.5
    # and dt -> 0 at fixed dx recovers the semi-discrete speed
    v_semi, _ = theory.semidiscrete_front_speed(1.0, 1.0, 0.25)
    v_fine, _ = theory.discrete_front_speed(1.0, 1.0, 0.25, 1e-6)
    assert v_fine == pytest.approx(v_semi, rel=1e-5)


def test_bramson_window_average():
    # exact average of v - 3/(2 λ t) over [t1, t2]
    v = theory.bramson_mean_speed(2.0, 1.0, 10.0, 20.0)
    assert v == pytest.approx(2.0 - 1.5 * math.log(2.0) / 10.0)
