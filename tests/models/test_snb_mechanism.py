"""Why the sNB front is slow at the paper's parameters, pinned at small size.

The nutrient diffuses 200 times faster than the bacteria (D = 0.1, D_B = 5e-4): ahead of the front
it is depleted over a layer of length D/v. The mean-field front gets out of that layer only slowly
(a transient of order D/v*²), through its exponentially small leading edge; the demographic noise
cuts that edge off, and the noisy front stays in the depleted layer. So at the paper's parameters
the noise costs far more than the Brunet–Derrida deficit it costs when D = D_B (then ρ is
uniform and u obeys the stochastic FKPP equation).

Both checks run in a co-moving window on the paper's D_B, γ, μ (lattice noise) at dx = 0.02:

- D = D_B: the noisy front's deficit lies in the Brunet–Derrida bracket of its lattice (leading
  form, L = ln N, and the resummed L = ln N + 3 ln ln N), N = √(γC0 D_B)/(σ² dx) = 447;
- D = 0.1: the bound B = v_d (1 − 2 δ_BD), with δ_BD the leading Brunet–Derrida deficit
  (twice what the noise alone costs), is exceeded by the mean-field front late in the run and not
  reached by the noisy one (its ensemble mean plus a Student-t multiple of its standard error).
"""

import math

import numpy as np
import pytest
from scipy import stats

import pdebact
from pdebact import theory
from validation.brunet_derrida import dispersion, predictions

pytestmark = pytest.mark.slow

D_B, MU, DX, C0 = 5e-4, 0.05, 0.02, 1.0


def _scene(D: float, noise: bool, seed: int, nx: int, t_end: float, ahead: float):
    behind = 3 * math.sqrt(D / C0) + 10 / math.sqrt(C0 / D_B)
    Ly = DX * math.ceil((behind + 0.5 + ahead) / DX)
    effects = {
        "nutrient_diffusion": {"D": D},
        "bacteria_diffusion": {"D_B": D_B},
        "growth": {"gamma": 1.0},
    }
    if noise:
        effects["noise"] = {"mu": MU, "generator": "keyed"}
    return pdebact.scene_from_dict({
        "scene": {"kind": "continuum", "t_end": t_end, "dt": 0.1, "seed": seed},
        "domain": {"Lx": nx * DX, "Ly": Ly, "nx": nx, "ny": round(Ly / DX), "window": True,
                   "window_ahead": ahead},
        "initial": {"C0": C0, "a": 20.0, "b": behind + 0.2},
        "effects": effects,
        "output": {"every": t_end / 60, "png": False},
    })  # fmt: skip


def _late_speed(scene) -> float:
    o = pdebact.run(scene).observables
    t, x = o["t"], o["front_position"]
    return theory.fit_speed(t, x, 2 * t[-1] / 3, t[-1])


def _lattice():
    """v_d, the leading BD deficit and the resummed one, for the scheme at dx, dt = 0.1."""
    dt = 0.1
    v_d, lam = theory.discrete_front_speed(1.0, D_B, DX, dt)
    h = 1e-3 * lam
    v2 = sum(
        w * dispersion(lam + s * h, DX, dt, g=1.0, d=D_B) for s, w in ((1, 1), (0, -2), (-1, 1))
    )
    k = lam**2 * v2 / h**2
    N = math.sqrt(C0 * D_B) / (MU**2 * DX)
    return v_d, predictions(N, k)


def test_noise_alone_costs_the_brunet_derrida_deficit():
    v_d, bd = _lattice()
    seeds = 8
    v = np.array([_late_speed(_scene(D_B, True, 20 + s, 1, 300.0, 0.5)) for s in range(seeds)])
    k = stats.t.ppf(0.995, seeds - 1)
    se = v.std(ddof=1) / math.sqrt(seeds)
    deficit = v_d - v.mean()
    assert bd["bd_resummed"] - k * se <= deficit <= bd["bd_deficit"] + k * se


def test_depleted_nutrient_holds_the_noisy_front_back():
    v_d, bd = _lattice()
    bound = v_d - 2 * bd["bd_deficit"]
    ahead = 2 * math.sqrt(0.1 * 300.0)  # the depleted layer's √(D t) at the end, twice
    v_mf = _late_speed(_scene(0.1, False, 0, 4, 300.0, ahead))
    seeds = 4
    v = np.array([_late_speed(_scene(0.1, True, 30 + s, 4, 300.0, ahead)) for s in range(seeds)])
    k = stats.t.ppf(0.995, seeds - 1)
    se = v.std(ddof=1) / math.sqrt(seeds)
    assert v_mf > bound  # the mean-field front gets out of the depleted layer
    assert v.mean() + k * se < bound  # the noisy one does not
