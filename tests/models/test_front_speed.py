r"""Mean-field planar fronts move at the pulled-front speed, less Bramson's lag.

NB: :math:`v^* = 2\sqrt{\gamma D_B C_0}`, :math:`\lambda^* = \sqrt{\gamma C_0/D_B}`;
NBNL: :math:`v^* = 2 C_0\sqrt{\gamma D_B}`, :math:`\lambda^* = \sqrt{\gamma/D_B}`.
The mean speed over a window [t1, t2] of a pulled front is
:math:`v^* - \frac{3}{2\lambda^*}\ln(t_2/t_1)/(t_2 - t_1)` up to the next term of the
Ebert–van Saarloos expansion, :math:`\frac{3\sqrt\pi}{2\lambda^{*2}\sqrt{D}}t^{-3/2}`, whose window
average is the tolerance against the speed of the discrete scheme (`theory.discrete_front_speed`).
"""

import math

import numpy as np
import pytest

import pdebact
from pdebact import theory
from tests.helpers import strip_scene

pytestmark = pytest.mark.slow


def _evs_term(lam, d_eff, t1, t2):
    """Window average of the t^{-3/2} term of the pulled-front relaxation (magnitude)."""
    return (
        3
        * math.sqrt(math.pi)
        / (2 * lam**2 * math.sqrt(d_eff))
        * 2
        * (t1**-0.5 - t2**-0.5)
        / (t2 - t1)
    )


def _measure(scene):
    r = pdebact.run(scene)
    o = r.observables
    t2 = scene.t_end
    t1 = t2 / 2
    return theory.fit_speed(o["t"], o["front_position"], t1, t2), t1, t2, r


CASES = {
    # name: (D_B, C0, dx, dt, t_end, Ly); λ*·dx = 0.25 in both
    "NB-C0=1": (1.0, 1.0, 0.25, 0.05, 40.0, 110.0),
    "NB-C0=4": (1.0, 4.0, 0.125, 0.0125, 10.0, 55.0),
}


@pytest.mark.parametrize("name", list(CASES))
def test_nb_front_speed(name):
    D_B, C0, dx, dt, t_end, Ly = CASES[name]
    v, t1, t2, r = _measure(strip_scene(D_B=D_B, C0=C0, dx=dx, dt=dt, t_end=t_end, Ly=Ly))
    assert r.model.linear_method == "lu"
    v_star = theory.pulled_front_speed(1.0, D_B, C0)
    lam = theory.decay_rate(1.0, D_B, C0)
    assert lam * dx <= 0.25
    # the criterion: within 2% of v* once the Bramson lag is accounted for
    assert v == pytest.approx(theory.bramson_mean_speed(v_star, lam, t1, t2), rel=0.02)
    # sharper: the discrete scheme's own speed, to within the next term of the expansion
    v_d, lam_d = theory.discrete_front_speed(C0, D_B, dx, dt)
    assert abs(v - theory.bramson_mean_speed(v_d, lam_d, t1, t2)) <= _evs_term(lam, D_B, t1, t2)
    mt = r.observables["mass_total"]
    assert abs(mt[-1] - mt[0]) <= 1e-12 * mt[0]


def test_nb_speed_converges_as_dx_and_dt_shrink():
    speeds = []
    for k in range(3):
        dx, dt = 0.5 / 2**k, 0.1 / 2**k
        v, *_ = _measure(strip_scene(D_B=1.0, C0=1.0, dx=dx, dt=dt, t_end=40.0, Ly=110.0))
        speeds.append(v)
    d1, d2 = abs(speeds[0] - speeds[1]), abs(speeds[1] - speeds[2])
    # a scheme of order p >= 1 in (dx, dt) ∝ h halves (p = 1) or quarters (p = 2) the change
    assert d1 / d2 >= 1.8
    # and the coarse-to-medium change is the one the discrete dispersion relation predicts
    (va, la), (vb, lb) = (
        theory.discrete_front_speed(1.0, 1.0, 0.5 / 2**k, 0.1 / 2**k) for k in (0, 1)
    )
    predicted = theory.bramson_mean_speed(va, la, 20, 40) - theory.bramson_mean_speed(
        vb, lb, 20, 40
    )
    assert speeds[0] - speeds[1] == pytest.approx(predicted, rel=0.25)


@pytest.mark.parametrize("C0, dt, t_end", [(0.5, 0.05, 80.0), (2.0, 0.025, 20.0)])
def test_nbnl_front_speed_is_linear_in_C0(C0, dt, t_end):
    D_B, dx = 1.0, 0.25
    scene = strip_scene(D_B=D_B, C0=C0, dx=dx, dt=dt, t_end=t_end, Ly=110.0, nonlinear=True)
    v, t1, t2, _ = _measure(scene)
    v_star = theory.pulled_front_speed(1.0, D_B, C0, nonlinear=True)
    lam = theory.decay_rate(1.0, D_B, C0, nonlinear=True)
    assert v_star == pytest.approx(2 * C0)
    assert v == pytest.approx(theory.bramson_mean_speed(v_star, lam, t1, t2), rel=0.03)


def test_mean_field_nbnl_on_a_2d_plate_runs_on_fipy_at_the_pulled_speed():
    """The one configuration where ``solver.backend = "auto"`` picks FiPy (LU): mean-field NBNL
    with nx > 1. A front bent along x (so the x part of the operator works) flattens and moves
    at v* = 2 C0 √(γ D_B) less Bramson's lag, as the strip does."""
    from pdebact.models.observables import bacteria_fraction, front_position

    C0, D_B, dx, dt, t_end, Ly = 2.0, 1.0, 0.25, 0.025, 12.0, 70.0
    scene = strip_scene(D_B=D_B, C0=C0, dx=dx, dt=dt, t_end=t_end, Ly=Ly, nonlinear=True,
                        nx=4, every=0.5)  # fmt: skip
    m = pdebact.build(scene)
    assert m.backend == "fipy" and m.linear_method == "lu"
    g = m.grid
    x = np.tile(g.x_centres(), g.ny)
    y = np.repeat(g.y_centres(), g.nx)
    lam = theory.decay_rate(1.0, D_B, C0, nonlinear=True)
    b = 5.0 + 1.0 * np.cos(2 * np.pi * x / g.Lx)  # a bent front (no-flux walls: any shape)
    rho_b = 0.5 * (1.0 - np.tanh(20.0 * (y - b)))
    m.set_fields(rho_b, C0 * (1.0 - rho_b))

    def heights():
        u = bacteria_fraction(m.rho_b, m.c).reshape(g.ny, g.nx)
        return (u > 0.5).sum(axis=0) * g.dy

    spread0 = np.ptp(heights())
    assert spread0 >= 1.5  # the x part of the operator has work to do
    ts, xs = [0.0], [front_position(bacteria_fraction(m.rho_b, m.c), g.cell_volume, g.Lx)]
    for k in range(1, int(t_end / 0.5) + 1):
        m.advance(k * 0.5)
        ts.append(m.t)
        xs.append(front_position(bacteria_fraction(m.rho_b, m.c), g.cell_volume, g.Lx))
    v = theory.fit_speed(np.array(ts), np.array(xs), t_end / 2, t_end)
    v_star = theory.pulled_front_speed(1.0, D_B, C0, nonlinear=True)
    assert v == pytest.approx(theory.bramson_mean_speed(v_star, lam, t_end / 2, t_end), rel=0.03)
    assert np.ptp(heights()) <= g.dy  # flattened to within one cell
    # and the bent front's late speed is the strip's (spectral, one column) to the window's
    # relaxation term: the same pulled front
    v_strip, *_ = _measure(strip_scene(D_B=D_B, C0=C0, dx=dx, dt=dt, t_end=t_end, Ly=Ly,
                                       nonlinear=True))  # fmt: skip
    assert abs(v - v_strip) <= _evs_term(lam, D_B * C0, t_end / 2, t_end)
