"""The second-order continuum step (``solver.time_order = 2``): its order, exact results, mass,
positivity, and the refusal of what it cannot do.

The step is a Strang splitting (reaction over dt/2, exact; diffusion over dt by the L-stable
SDIRK2; reaction over dt/2); see `pdebact.models.continuum`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import pdebact
from pdebact.errors import SceneError
from tests.helpers import small_scene, strip_scene

GAMMA_S = 1.0 - 1.0 / math.sqrt(2.0)


def _strip(order: int, dt: float, t_end: float = 1.0, nonlinear: bool = False, **extra):
    """A planar front in a strip of 4 columns (1 for NBNL: the mean-field nonlinear
    diffusion of more columns is solved by FiPy's LU, slow), 100 rows (dx = 0.02)."""
    return strip_scene(
        D_B=5e-2 if nonlinear else 5e-3, D=0.1, dx=0.02, Ly=2.0, b=0.5, nx=1 if nonlinear else 4,
        dt=dt,
        t_end=t_end, nonlinear=nonlinear, every=t_end,
        **{"solver.time_order": order, **extra},
    )  # fmt: skip


def _run(scene) -> np.ndarray:
    m = pdebact.build(scene)
    m.advance(scene.t_end)
    return m.rho_b


@pytest.mark.parametrize("nonlinear", [False, True])
@pytest.mark.parametrize("order", [1, 2])
def test_observed_order(order, nonlinear):
    r"""The ρ_B error against a reference at dt/64 falls by 2^p when dt halves.

    With :math:`e(h) = C h^p (1 + \kappa h + O(h^2))` the observed order of the pair (h, h/2) is
    :math:`p_{obs} = \log_2(e(h)/e(h/2)) = p + \kappa h/(2\ln 2) + O(h^2)`: its deviation from p
    is first order in h, so it halves from the pair (h, h/2) to (h/2, h/4), and the extrapolated
    order :math:`2p_{obs}(h/2) - p_{obs}(h)` is p + O(h²). The reference's own error is taken out
    for p = 1 (measured :math:`|u_h - u_{ref}| = C(h - h_{ref})`, so e(h) is that times
    h/(h − h_ref)); for p = 2 it is (1/16)² of e(h/4) and left in.

    Measured (h = 0.05, 0.025, 0.0125): p = 1: 0.99, 0.99 (NB), 0.98, 0.99 (NBNL), extrapolated
    1.00, 1.00; p = 2: 1.92, 1.96 and 1.94, 1.97, extrapolated 2.00, 2.01. (From h = 0.1 the
    NBNL pair is 2.03, 1.94: two error terms of opposite sign still mix there, so the model of
    e above starts at h = 0.05.) Asserted: the finer pair within 0.15 of p, its deviation
    smaller than the coarser pair's (the O(h) term shrinks) unless both are within 0.05, and the
    extrapolated order within 0.08 of p (what is left is the O(h²) term).
    """
    dts = (0.05, 0.025, 0.0125)
    ref = _run(_strip(order, dts[0] / 64, nonlinear=nonlinear))
    err = []
    for dt in dts:
        err.append(np.abs(_run(_strip(order, dt, nonlinear=nonlinear)) - ref).max())
    if order == 1:  # take the reference's error out: e(h) = C h
        err = [e * (dt / (dt - dts[0] / 64)) for e, dt in zip(err, dts, strict=True)]
    p1, p2 = math.log2(err[0] / err[1]), math.log2(err[1] / err[2])
    assert abs(p2 - order) <= 0.15, (p1, p2)
    assert abs(p2 - order) < abs(p1 - order) or max(abs(p1 - order), abs(p2 - order)) < 0.05
    assert abs(2 * p2 - p1 - order) <= 0.08, (p1, p2)


def test_second_order_is_more_accurate_at_the_default_step():
    """At dt = 0.05 the second-order step's ρ_B error is ≥ 10× below the first-order one's
    (measured 17×): the point of the scheme is its constant, not only its order."""
    ref = _run(_strip(2, 0.05 / 64))
    e1 = np.abs(_run(_strip(1, 0.05)) - ref).max()
    e2 = np.abs(_run(_strip(2, 0.05)) - ref).max()
    assert e2 * 10 < e1


@pytest.mark.parametrize("order", [1, 2])
def test_uniform_reaction_is_exact(order):
    r"""Uniform fields: diffusion does nothing, and ρ_B' = γρ_B c, c' = −γρ_B c is the logistic
    :math:`\rho_B(t) = s\rho_0 e^{\gamma st}/(c_0 + \rho_0 e^{\gamma st})`, s = ρ_0 + c_0.

    Order 2 solves it exactly (its reaction sub-steps are the exact flow; the diffusion solves of
    a uniform field return it to round-off): 1e-13 after 40 steps of a few ε each. Order 1 is
    its own exact recurrence, :math:`c_{n+1} = c_n/(1 + \Delta t\gamma\rho_n)`,
    :math:`\rho_{n+1} = \rho_n + \Delta t\gamma\rho_n c_{n+1}`, and is off the logistic by
    O(dt).
    """
    gamma, dt, n = 1.3, 0.1, 40
    eff = {
        "nutrient_diffusion": {"D": 0.1},
        "bacteria_diffusion": {"D_B": 5e-3},
        "growth": {"gamma": gamma},
    }
    m = pdebact.build(small_scene(eff, n=8, dt=dt, t_end=n * dt, **{"solver.time_order": order}))
    r0, c0 = 0.01, 0.9
    m.set_fields(np.full(64, r0), np.full(64, c0))
    for _ in range(n):
        m.step(dt)
    s, E = r0 + c0, math.exp(gamma * (r0 + c0) * n * dt)
    exact_r = s * r0 * E / (c0 + r0 * E)
    exact_c = s * c0 / (c0 + r0 * E)
    if order == 2:
        np.testing.assert_allclose(m.rho_b, exact_r, rtol=1e-13)
        np.testing.assert_allclose(m.c, exact_c, rtol=1e-13)
    else:
        r, c = r0, c0
        for _ in range(n):
            c = c / (1 + dt * gamma * r)
            r = r + dt * gamma * r * c
        np.testing.assert_allclose(m.rho_b, r, rtol=1e-13)
        np.testing.assert_allclose(m.c, c, rtol=1e-13)
        assert abs(r - exact_r) > 1e-3  # first order: visibly off the logistic at dt = 0.1


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
@pytest.mark.parametrize("order", [1, 2])
def test_cosine_mode_amplification_is_exact(order, backend):
    r"""Pure diffusion (no growth) of a cosine mode of the no-flux grid: it is an eigenvector of
    the 5-point operator with :math:`\lambda = 4\sin^2(\pi m/2n)/h^2`, so after N steps its
    amplitude is exactly :math:`R(z)^N`, :math:`z = -\Delta t D\lambda`, with
    :math:`R(z) = 1/(1 - z)` (backward Euler, order 1), and for order 2
    :math:`R(z) = (1 + (1 - 2\gamma_s)z)/(1 - \gamma_s z)^2` (SDIRK2, the nutrient) and
    :math:`R(z) = (1 + z/2)/(1 - z/2)` (the midpoint rule, the bacteria).

    Both fields, at D dt/h² = 12.5 (c: stiff, R < 0 for SDIRK2, and its second-stage right-hand
    side stays ≥ 0 here, so no MPRK22 fallback) and 0.125 (ρ_B). Tolerance: round-off of N
    direct solves, 1e-12 of the mode's amplitude.
    """
    n, L, dt, N = 16, 1.0, 0.05, 6
    h = L / n
    D, D_B = 12.5 * h**2 / dt, 0.125 * h**2 / dt
    eff = {"nutrient_diffusion": {"D": D}, "bacteria_diffusion": {"D_B": D_B}}
    kw = {"solver.time_order": order, "solver.backend": backend}
    if backend == "fipy":
        kw["solver.method"] = "lu"
    m = pdebact.build(small_scene(eff, n=n, L=L, dt=dt, t_end=N * dt, **kw))
    y = np.repeat(m.grid.y_centres(), n)
    x = np.tile(m.grid.x_centres(), n)
    mode_c = np.cos(3 * np.pi * y / L)  # m = 3 along y
    mode_b = np.cos(2 * np.pi * x / L) * np.cos(np.pi * y / L)  # (2, 1)
    m.set_fields(1.0 + 0.5 * mode_b, 1.0 + 0.5 * mode_c)
    for _ in range(N):
        m.step(dt)

    def R(z, field):
        if order == 1:
            return 1.0 / (1.0 - z)
        if field == "rho_b":
            return (1.0 + 0.5 * z) / (1.0 - 0.5 * z)
        return (1.0 + (1.0 - 2.0 * GAMMA_S) * z) / (1.0 - GAMMA_S * z) ** 2

    def lam(k):
        return 4.0 * math.sin(math.pi * k / (2 * n)) ** 2 / h**2

    g_c = R(-dt * D * lam(3), "c") ** N
    g_b = R(-dt * D_B * (lam(2) + lam(1)), "rho_b") ** N
    if order == 2:
        assert R(-dt * D * lam(3), "c") < 0  # the stiff mode changes sign: not a trivial check
        assert m.positivity_fallbacks == 0
    np.testing.assert_allclose(m.c, 1.0 + 0.5 * g_c * mode_c, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.rho_b, 1.0 + 0.5 * g_b * mode_b, rtol=0, atol=1e-12)


@pytest.mark.parametrize("model", ["NB", "NBNL", "sNB", "sNBNL-C0=16"])
def test_mass_and_positivity_at_the_papers_parameters_and_a_large_step(model):
    """D_B = 5e-4 (D_B c for NBNL), D = 0.1, γ = C0 = 1, a = 20, dx = 0.02, dt = 0.2
    (D dt/dx² = 50): 100 steps from the paper's initial front; and sNBNL at C0 = 16 (D_B C0
    dt/dx² = 4: the bacteria's midpoint step falls back to MPRK22 where it would go negative).
    Σ(ρ_B + c) to round-off (1e-13), both fields ≥ 0, the fix-up within its budget."""
    noise = 0.05 if model.startswith("s") else None
    sc = strip_scene(
        D_B=5e-4, D=0.1, dx=0.02, Ly=4.0, b=0.5, nx=1 if model == "NBNL" else 8, dt=0.2,
        t_end=20.0, every=20.0, C0=16.0 if "16" in model else 1.0,
        nonlinear="NBNL" in model, noise=noise,
        **{"solver.time_order": 2},
    )  # fmt: skip
    m = pdebact.build(sc)
    m0 = (m.rho_b + m.c).sum()
    for _ in range(100):
        m.step(0.2)
        assert m.rho_b.min() >= 0.0 and m.c.min() >= 0.0
    assert abs((m.rho_b + m.c).sum() - m0) <= 1e-13 * m0
    assert m.rho_b.reshape(m.grid.ny, -1)[:, 0].sum() * m.grid.dy > 1.0  # moved on from 0.5
    for name, fix in m.solver_stats().items():
        assert fix["fixup"]["max_budget_used"] <= 1.0, name
    if "16" in model:
        assert m.bacteria_fallbacks > 0


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
def test_bacteria_spike_falls_back_to_mprk22(backend):
    r"""A one-cell spike of ρ_B diffused with D_B dt/h² = 50: the midpoint rule's 2U − f, U the
    backward-Euler solve over dt/2, is strongly negative at the spike, so the bacteria's step is
    MPRK22 (counted), equal to its formulas in dense matrices (as for the nutrient below),
    non-negative and conservative. The first-order step of the same state stays ≥ 0 too."""
    n, dt = 8, 0.05
    h = 1.0 / n
    D_B = 50 * h**2 / dt
    eff = {"nutrient_diffusion": {"D": 0.1}, "bacteria_diffusion": {"D_B": D_B}}
    rb = np.full(n * n, 1e-6)
    rb[n * n // 2 + n // 2] = 1.0
    for order in (1, 2):
        kw = {"solver.time_order": order, "solver.tolerance": 1e-13, "solver.backend": backend}
        if backend == "fipy":
            kw["solver.method"] = "lu"  # spectral: MPRK22's second stage is PCG
        m = pdebact.build(small_scene(eff, n=n, L=1.0, dt=dt, **kw))
        m.set_fields(rb, np.ones(n * n))
        m.step(dt)
        assert m.rho_b.min() > 0.0 and abs(m.rho_b.sum() - rb.sum()) <= 1e-14 * rb.sum()
    assert (m.bacteria_fallbacks, m.positivity_fallbacks) == (1, 0)
    assert m.solver_stats()["rho_b"]["positivity_fallbacks"] == 1
    L = D_B * _laplacian(n, h)
    u = np.linalg.solve(np.eye(n * n) - 0.5 * dt * L, rb)
    assert (2 * u - rb).min() < -0.1  # the midpoint rule itself would have gone negative
    np.testing.assert_allclose(m.rho_b, _mprk22_dense(L, rb, dt), rtol=1e-11, atol=1e-15)


def _mprk22_dense(L: np.ndarray, f: np.ndarray, dt: float) -> np.ndarray:
    """MPRK22 of f' = L f in dense matrices: f1 = (1 − dt L)⁻¹ f, w = 1 + f/f1,
    f_new = w⁻¹ (w⁻¹ − dt/2 L)⁻¹ f."""
    f1 = np.linalg.solve(np.eye(f.size) - dt * L, f)
    w = 1.0 + f / f1
    return np.linalg.solve(np.diag(1.0 / w) - 0.5 * dt * L, f) / w


def test_agent_scenes_refuse_time_order_2():
    with pytest.raises(SceneError) as info:
        pdebact.load_scene("agents-line", overrides={"solver.time_order": 2})
    assert info.value.key == "solver.time_order"


def test_keyed_noise_half_steps_resume_bit_for_bit_and_layers_agree():
    """With noise the order-2 step draws two half steps, keyed by 2 × step and 2 × step + 1: the
    step count is still the whole state (a restored model continues bit for bit), and the FiPy
    layer takes the same step (the noise draws are the same, the solves agree to the
    tolerance)."""
    from tests.parallel.test_mpi_run import keyed

    def steps(m, n):
        for _ in range(n):
            m.step(0.05)
        return m

    kw = {"solver.time_order": 2}
    a = steps(pdebact.build(keyed(**kw)), 3)
    arrays = a.checkpoint_arrays()
    b = pdebact.build(keyed(**kw))
    b.restore(arrays)
    steps(a, 2)
    steps(b, 2)
    assert np.array_equal(a.rho_b, b.rho_b) and np.array_equal(a.c, b.c)
    one = steps(pdebact.build(keyed()), 5)
    assert np.abs(one.rho_b - a.rho_b).max() > 1e-3  # other draws: the half steps are keyed anew
    kw["solver.tolerance"] = 1e-12
    ref = steps(pdebact.build(keyed(**kw, **{"solver.backend": "fipy"})), 1)
    fast = steps(pdebact.build(keyed(**kw, **{"solver.backend": "spectral"})), 1)
    np.testing.assert_allclose(fast.rho_b, ref.rho_b, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.c, ref.c, rtol=1e-9, atol=1e-12)


def test_windowed_run(tmp_path):
    """A windowed sNB run (keyed noise) with time_order = 2 moves its window and passes the
    guard's lab-frame mass check at every output."""
    over = {
        "scene.t_end": 24.0, "scene.dt": 0.1, "scene.seed": 3, "domain.Lx": 0.2,
        "domain.nx": 10, "domain.Ly": 1.6, "domain.ny": 80, "domain.window": True,
        "initial.b": 0.5, "effects.nutrient_diffusion.D": 0.01, "effects.noise.generator": "keyed",
        "output.every": 4.0, "output.png": False, "solver.time_order": 2,
    }  # fmt: skip
    res = pdebact.run(pdebact.load_scene("snb-front", over), out=tmp_path / "w")
    assert res.model.window.offset > 0
    assert res.model.rho_b.min() >= 0 and res.model.c.min() >= 0


def _laplacian(n: int, h: float) -> np.ndarray:
    """The dense 5-point Laplacian of an n × n no-flux grid (FiPy's cell order, x fastest)."""
    one = np.zeros((n, n))
    for i in range(n - 1):
        one[i, i + 1] = one[i + 1, i] = 1.0
    one -= np.diag(one.sum(axis=1))
    eye = np.eye(n)
    return (np.kron(eye, one) + np.kron(one, eye)) / h**2


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
def test_rough_nutrient_falls_back_to_mprk22_which_is_non_negative(backend):
    r"""A nutrient spike on a small background with D dt/h² = 12.5: the second SDIRK2 stage's
    right-hand side (1 + √2)U₁ − √2 f is negative at the spike, so the step takes MPRK22
    (counted), whose result is the dense-matrix evaluation of its formulas to round-off:
    :math:`c^{(1)} = (1 - \Delta t L)^{-1}f`, :math:`w = 1 + f/c^{(1)}`,
    :math:`c^{n+1} = w^{-1}(w^{-1} - \tfrac{\Delta t}2 L)^{-1} f` — non-negative, Σc kept. The
    bacteria (D_B dt/h² = 0.125, the midpoint rule) keep their uniform field."""
    n, dt = 8, 0.05
    h = 1.0 / n
    D = 12.5 * h**2 / dt
    eff = {"nutrient_diffusion": {"D": D}, "bacteria_diffusion": {"D_B": 0.125 * h**2 / dt}}
    kw = {"solver.time_order": 2, "solver.backend": backend, "solver.tolerance": 1e-13}
    if backend == "fipy":
        kw["solver.method"] = "lu"
    m = pdebact.build(small_scene(eff, n=n, L=1.0, dt=dt, **kw))
    rng = np.random.default_rng(4)
    f = 1e-3 * rng.random(n * n)
    f[n * n // 2 + 3] = 1.0
    m.set_fields(np.full(n * n, 0.5), f)
    m.step(dt)
    assert m.positivity_fallbacks == 1
    L = D * _laplacian(n, h)
    np.testing.assert_allclose(m.c, _mprk22_dense(L, f, dt), rtol=1e-11, atol=1e-15)
    assert m.c.min() > 0 and abs(m.c.sum() - f.sum()) <= 1e-14 * f.sum()
    np.testing.assert_allclose(m.rho_b, 0.5, rtol=1e-14)
    # SDIRK2 itself would have gone negative here: the fallback is needed
    u1 = np.linalg.solve(np.eye(n * n) - GAMMA_S * dt * L, f)
    u2 = np.linalg.solve(np.eye(n * n) - GAMMA_S * dt * L, f + (1 + math.sqrt(2)) * (u1 - f))
    assert u2.min() < -1e-3


@pytest.mark.parametrize("nonlinear", [False, True])
def test_merged_reaction_half_steps_equal_the_separate_ones(nonlinear, monkeypatch):
    """Mean field: a step's last reaction half step is taken with the next step's first (one
    exact reaction over dt: the flow is a semigroup) unless the fields are read in between. A
    model read after every step (each read settles the owed half step) and one read only at
    the end agree to round-off; the unread one makes one reaction call per step, plus one."""
    from pdebact.solvers import kernels

    calls = []
    real = kernels.logistic_transfer

    def counted(rb, cc, rate_tau):
        calls.append(rate_tau)
        real(rb, cc, rate_tau)

    sc = _strip(2, 0.05, t_end=1.0, nonlinear=nonlinear)
    read, lazy = pdebact.build(sc), pdebact.build(sc)
    for _ in range(20):
        read.step(0.05)
        read.rho_b  # noqa: B018 - the read settles the owed half step
    monkeypatch.setattr(kernels, "logistic_transfer", counted)
    for _ in range(20):
        lazy.step(0.05)
    assert len(calls) == 20 and calls[0] == pytest.approx(0.025 * sc.effects.growth.gamma)
    assert calls[1] == pytest.approx(0.05 * sc.effects.growth.gamma)
    rb, c = lazy.rho_b, lazy.c  # settles: one more call
    assert len(calls) == 21 and lazy.rho_b.tolist() == rb.tolist()  # a second read is a no-op
    np.testing.assert_allclose(rb, read.rho_b, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(c, read.c, rtol=1e-12, atol=1e-15)
    assert lazy.t == pytest.approx(read.t)


def test_noisy_steps_do_not_defer_the_reaction():
    # the noise half steps sit between the reactions of two steps: nothing may be merged
    sc = small_scene(
        {"nutrient_diffusion": {"D": 0.1}, "bacteria_diffusion": {"D_B": 5e-3},
         "growth": {"gamma": 1.0}, "noise": {"mu": 0.05}},
        n=16, C0=1.0, **{"solver.time_order": 2},
    )  # fmt: skip
    m = pdebact.build(sc)
    m.step(sc.dt)
    assert m._tail == 0.0
