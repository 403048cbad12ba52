r"""Analytic results the models are tested and validated against (mean field, planar fronts).

All speeds are for a front invading :math:`c = C_0` along y; the linearisation ahead of the front
is :math:`\partial_t\rho_B = D_{eff}\nabla^2\rho_B + g\rho_B` with :math:`g = \gamma C_0` and
:math:`D_{eff} = D_B` (NB) or :math:`D_B C_0` (NBNL, nonlinear diffusion
:math:`D_B\nabla\cdot(c\nabla\rho_B)`).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import minimize_scalar


def pulled_front_speed(gamma: float, D_B: float, C0: float, nonlinear: bool = False) -> float:
    r"""Marginal-stability speed :math:`v^* = 2\sqrt{g D_{eff}}`.

    NB: :math:`2\sqrt{\gamma D_B C_0}`; NBNL: :math:`2 C_0\sqrt{\gamma D_B}`.
    """
    d_eff = D_B * C0 if nonlinear else D_B
    return 2.0 * math.sqrt(gamma * C0 * d_eff)


def decay_rate(gamma: float, D_B: float, C0: float, nonlinear: bool = False) -> float:
    r"""Leading-edge decay rate :math:`\lambda^* = \sqrt{g/D_{eff}}` (1/length)."""
    d_eff = D_B * C0 if nonlinear else D_B
    return math.sqrt(gamma * C0 / d_eff)


def bramson_mean_speed(v: float, lam: float, t1: float, t2: float) -> float:
    r"""Mean speed over :math:`[t_1, t_2]` of a pulled front.

    :math:`x(t) = v t - \frac{3}{2\lambda}\ln t`.

    Bramson's logarithmic lag, :math:`v(t) \approx v - 3/(2\lambda t)`, averaged over the window.
    """
    return v - 1.5 / lam * math.log(t2 / t1) / (t2 - t1)


def _lattice_rate(lam: float, d_eff: float, dx: float) -> float:
    return 2.0 * d_eff * (math.cosh(lam * dx) - 1.0) / dx**2


def semidiscrete_front_speed(g: float, d_eff: float, dx: float) -> tuple[float, float]:
    r"""Speed and decay rate of the front of the 3-point lattice, exact in time.

    :math:`v = \min_\lambda [2 D (\cosh\lambda\Delta x - 1)/\Delta x^2 + g]/\lambda`
    :math:`\approx v^*(1 + (\lambda^*\Delta x)^2/24)`.
    """
    lam0 = math.sqrt(g / d_eff)
    res = minimize_scalar(
        lambda lam: (_lattice_rate(lam, d_eff, dx) + g) / lam,
        bounds=(1e-3 * lam0, 10 * lam0),
        method="bounded",
        options={"xatol": 1e-12 * lam0},
    )
    return float(res.fun), float(res.x)


def discrete_front_speed(g: float, d_eff: float, dx: float, dt: float) -> tuple[float, float]:
    r"""Speed and decay rate of the front of this package's scheme (`pdebact.models.continuum`), no
    noise.

    Ahead of the front the step is
    :math:`\rho^{n+1}(1 - \Delta t\,D s(\lambda)) = (1 + g\Delta t)\rho^n`
    (backward-Euler lattice diffusion, explicit growth with the implicitly consumed nutrient
    :math:`c^{n+1} \to C_0`), so
    :math:`v = \min_\lambda [\ln(1 + g\Delta t) - \ln(1 - \Delta t\,D s(\lambda))]
    /(\lambda\Delta t)`,
    :math:`s(\lambda) = 2(\cosh\lambda\Delta x - 1)/\Delta x^2`.
    """
    lam0 = math.sqrt(g / d_eff)
    # the modes with dt·D·s(λ) >= 1 do not exist in the scheme
    lam_max = math.acosh(1.0 + dx**2 / (2.0 * dt * d_eff)) / dx

    def speed(lam: float) -> float:
        return (math.log1p(g * dt) - math.log1p(-dt * _lattice_rate(lam, d_eff, dx))) / (lam * dt)

    res = minimize_scalar(
        speed,
        bounds=(1e-3 * lam0, min(10 * lam0, lam_max * (1 - 1e-9))),
        method="bounded",
        options={"xatol": 1e-12 * lam0},
    )
    return float(res.fun), float(res.x)


def fit_speed(t: np.ndarray, x: np.ndarray, t1: float, t2: float) -> float:
    """Mean speed over ``[t1, t2]``: (x(t2) − x(t1))/(t2 − t1), interpolating the samples."""
    x1, x2 = np.interp([t1, t2], t, x)
    return float((x2 - x1) / (t2 - t1))
