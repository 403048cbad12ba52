"""The co-moving window (`pdebact.models.window`): bookkeeping, scene refusals, and the same front
as on the whole plate."""

import signal

import numpy as np
import pytest

import pdebact
from pdebact.errors import DivergenceError, SceneError
from pdebact.models.window import Window
from tests.runs.test_checkpoint import _cli, _wait_rows

# a front with a short nutrient layer (D/v* = 0.22, √(D t) = 0.8 at t = 60), so that a window of
# height 3 has room enough ahead and the only difference to the whole plate is the retired rows
BASE = {
    "scene.t_end": 60.0,
    "scene.dt": 0.05,
    "scene.seed": 3,
    "domain.Lx": 0.4,
    "domain.nx": 20,
    "initial.b": 0.7,
    "effects.nutrient_diffusion.D": 0.01,
    "effects.noise.generator": "keyed",
    "output.every": 2.0,
    "output.png": False,
}
D_B, D = 5e-4, 0.01


def _pair(noise: bool):
    extra = {} if noise else {"effects.noise": False}
    extra_base = BASE if noise else {k: v for k, v in BASE.items() if "noise" not in k}
    full = pdebact.load_scene(
        "snb-front", extra_base | extra | {"domain.Ly": 6.0, "domain.ny": 300}
    )
    win = pdebact.load_scene(
        "snb-front",
        extra_base | extra | {"domain.Ly": 3.0, "domain.ny": 150, "domain.window": True},
    )
    return full, win


def test_window_shift_keeps_every_sum_and_the_lab_ids():
    rng = np.random.default_rng(0)
    nx, ny = 7, 12
    w = Window(nx, ny, 0.1, behind=0.2, ahead=0.3, C0=2.0)
    # colonised below row 6, open above; random values so that every sum is non-trivial
    rb = np.where(
        np.repeat(np.arange(ny), nx) < 6, 1.0 + rng.random(nx * ny), 0.01 * rng.random(nx * ny)
    )
    c = np.where(np.repeat(np.arange(ny), nx) < 6, 0.1 * rng.random(nx * ny), 2.0)
    before = rb.sum() + c.sum()
    kept_rb = rb.reshape(ny, nx)[4:].copy()
    k = w.update(rb, c, t=1.0)
    assert k == 6 - w.behind_rows == 4
    assert w.offset == 4 and w.y0 == pytest.approx(0.4)
    np.testing.assert_array_equal(rb.reshape(ny, nx)[: ny - 4], kept_rb)
    np.testing.assert_array_equal(rb.reshape(ny, nx)[ny - 4 :], 0.0)
    np.testing.assert_array_equal(c.reshape(ny, nx)[ny - 4 :], 2.0)
    np.testing.assert_array_equal(w.gids, np.arange(nx * ny) + 4 * nx)
    after = rb.sum() + c.sum() + w.mass_outside()
    assert after == pytest.approx(before, rel=1e-14)
    assert w.update(rb, c, t=1.1) == 0  # nothing moved: no shift
    w2 = Window(nx, ny, 0.1, behind=0.2, ahead=0.3, C0=2.0)
    w2.set_state(w.state())
    assert w2.summary() == w.summary()
    np.testing.assert_array_equal(w2.gids, w.gids)


def test_window_stops_a_front_that_reaches_its_top():
    nx, ny = 4, 10
    w = Window(nx, ny, 0.1, behind=0.2, ahead=0.3, C0=1.0)
    rb = np.zeros(nx * ny)
    c = np.ones(nx * ny)
    rb[: 2 * nx] = 2.0  # colonised rows 0-1: nothing to retire
    rb[8 * nx] = 2.0  # one finger reaching row 8, within 3 rows of the top
    with pytest.raises(DivergenceError, match="within .* of the window's top"):
        w.update(rb, c, t=5.0)
    rb[:] = 2.0
    with pytest.raises(DivergenceError, match="fills the whole window"):
        w.update(rb, c, t=5.0)


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        ({"effects.noise.generator": "sequential"}, "effects.noise.generator"),
        ({"domain.Ly": 0.8, "domain.ny": 40}, "domain.Ly"),
        ({"initial.b": 2.9}, "initial.b"),
        ({"domain.window": False, "domain.window_behind": 1.0}, "domain.window_behind"),
        ({"effects.bacteria_diffusion": False}, "domain.window"),
    ],
)
def test_window_scene_refusals(overrides, key):
    over = BASE | {"domain.Ly": 3.0, "domain.ny": 150, "domain.window": True} | overrides
    with pytest.raises(SceneError) as exc:
        pdebact.load_scene("snb-front", over)
    assert exc.value.key == key
    assert "\n" not in str(exc.value)


def test_window_defaults_follow_the_scene():
    """Unset sizes are derived for each scene anew: a sweep over C0 resizes every member's
    window (behind 3 √(D/γC0) + 10/λ*, ahead 20/λ* + 2 D/v*, λ* = √(γC0/D_B), v* = 2√(γD_B C0))."""
    _, win = _pair(noise=True)
    assert win.domain.window_behind is None and "window_behind" not in win.to_toml()
    for C0 in (1.0, 0.25):
        sc = win.replace(**{"initial.C0": C0, "domain.Ly": 6.0, "domain.ny": 300})
        w = pdebact.build(sc).window
        lam, v = np.sqrt(C0 / D_B), 2 * np.sqrt(D_B * C0)
        assert w.behind_rows == np.ceil((3 * np.sqrt(D / C0) + 10 / lam) / w.dy - 1e-9)
        assert w.ahead_rows == np.ceil((20 / lam + 2 * D / v) / w.dy - 1e-9)


def test_a_shift_of_colonised_rows_changes_no_lab_observable():
    """Rows with u = 1 exactly (c = 0) retire without changing front position, roughness or the
    lab-frame mass (less the far-field rows added), to round-off."""
    from pdebact.models.observables import ContinuumSampler

    _, win = _pair(noise=True)
    m = pdebact.build(win)
    nx, ny = win.domain.nx, win.domain.ny
    rng = np.random.default_rng(1)
    j = np.repeat(np.arange(ny), nx)
    rb = np.where(j < 80, 1.0 + rng.random(nx * ny), 0.0)
    front = (j == 80) | (j == 81)
    rb[front] = 0.3 * rng.random(front.sum())
    cc = np.where(j < 80, 0.0, 1.0)
    m.set_fields(rb, cc)
    before = ContinuumSampler(window=True)(m)
    assert m.window.update(m._rb, m._cc, t=0.0) == 80 - m.window.behind_rows
    after = ContinuumSampler(window=True)(m)
    vol = m.grid.cell_volume
    assert after["front_position"] == pytest.approx(before["front_position"], abs=1e-13)
    assert after["roughness"] == pytest.approx(before["roughness"], abs=1e-13)
    assert after["mass_total"] - m.window.added_c * vol == pytest.approx(
        before["mass_total"], rel=1e-14
    )
    assert after["window_y0"] == pytest.approx(m.window.offset * m.window.dy)


def test_a_frozen_fjord_retires_and_keeps_its_depth():
    """An exhausted fjord (ρ_B = c = 0, as sNBNL fingers leave behind) does not pin the window:
    rows up to the lowest active cell retire, the fjord counts as empty in the front position,
    and its column keeps its lab height (the top of its highest colonised cell) in σ_h."""
    from pdebact.models.observables import ContinuumSampler
    from pdebact.models.window import EXHAUSTED

    _, win = _pair(noise=True)
    m = pdebact.build(win)
    nx, ny = win.domain.nx, win.domain.ny
    rng = np.random.default_rng(2)
    j = np.repeat(np.arange(ny), nx)
    col = np.tile(np.arange(nx), ny)
    rb = np.where(j < 80, 1.0 + rng.random(nx * ny), 0.0)
    cc = np.where(j < 80, 0.0, 1.0)
    fjord = (col == 5) & (j >= 40) & (j < 80)
    rb[fjord] = 0.0
    cc[fjord] = np.where(rng.random(fjord.sum()) < 0.5, 0.0, 0.5 * EXHAUSTED)  # exhausted
    m.set_fields(rb, cc)
    before = ContinuumSampler(window=True)(m)
    assert before["roughness"] > 0.05  # the fjord is 40 rows deep
    k = m.window.update(m._rb, m._cc, t=0.0)
    assert k == 80 - m.window.behind_rows  # not pinned at the fjord's bottom (row 40)
    assert m.window.retired_colonised == k * nx - (k - 40)  # the fjord's cells are not
    after = ContinuumSampler(window=True)(m)
    assert after["front_position"] == pytest.approx(before["front_position"], abs=1e-13)
    assert after["roughness"] == pytest.approx(before["roughness"], abs=1e-13)
    # a fjord that still holds nutrient is active: it pins the window as before
    cc[fjord] = 0.01
    m.set_fields(rb, cc)
    w = Window(nx, ny, m.window.dy, m.window.behind_rows * m.window.dy, 0.3, C0=1.0)
    assert w.update(m._rb, m._cc, t=0.0) == 40 - w.behind_rows


def test_window_state_of_an_older_checkpoint_is_read():
    """A checkpoint written before ``retired_colonised``/``retired_top`` were kept (only
    colonised rows retired) restores both from the offset."""
    w = Window(4, 30, 0.1, behind=0.2, ahead=0.3, C0=1.0)
    old = np.array([6, 2, 24.0, 30.0, 0.1, 24.0, 0.05, 0.2, 0.1])  # the nine older values
    w.set_state(old)
    assert w.offset == 6 and w.retired_colonised == 24
    np.testing.assert_allclose(w.retired_top, 0.6)
    w2 = Window(4, 30, 0.1, behind=0.2, ahead=0.3, C0=1.0)
    w2.set_state(w.state())
    assert w2.summary() == w.summary()
    np.testing.assert_array_equal(w2.retired_top, w.retired_top)
    with pytest.raises(ValueError, match="window state"):
        w2.set_state(np.zeros(5))


def test_window_top_margin_is_exact():
    nx, ny = 3, 20
    w = Window(nx, ny, 0.1, behind=0.2, ahead=0.5, C0=1.0)  # 5 rows ahead
    rb, c = np.zeros(nx * ny), np.ones(nx * ny)
    rb[: 2 * nx] = 2.0
    rb[(ny - w.ahead_rows - 1) * nx] = 2.0  # a colonised cell just below the margin: fine
    assert w.update(rb.copy(), c.copy(), t=0.0) == 0
    rb[(ny - w.ahead_rows) * nx] = 2.0  # one row higher: inside the margin
    with pytest.raises(DivergenceError):
        w.update(rb, c, t=0.0)


def test_window_is_refused_with_the_partitioned_backend():
    over = BASE | {"domain.Ly": 3.0, "domain.ny": 150, "domain.window": True}
    with pytest.raises(SceneError) as exc:
        pdebact.load_scene("snb-front", over | {"solver.backend": "petsc"})
    assert exc.value.key == "domain.window"


@pytest.mark.slow
@pytest.mark.parametrize("noise", [False, True], ids=["NB", "sNB"])
def test_windowed_run_follows_the_whole_plate(noise):
    """Same front position and roughness as on a plate twice as tall, mass exact.

    The tolerance is `Window.front_error_bound`: what the retired rows could still convert and
    what could cross the window's bottom edge. The keyed noise gives both runs the same draws in
    the same lab cells; a difference enters only through the retired rows.
    """
    full, win = _pair(noise)
    rf = pdebact.run(full)
    of = rf.observables
    rw = pdebact.run(win)
    ow = rw.observables
    w = rw.model.window
    assert w.offset > 50  # the window did move: the front ran past the plate's half height
    assert w.y0 + win.domain.Ly < full.domain.Ly  # and stayed inside the tall plate
    bound = w.front_error_bound(win.t_end, D_B, D, rw.model.grid.cell_volume, win.domain.Lx)
    assert 0 < bound < 0.2
    np.testing.assert_allclose(ow["front_position"], of["front_position"], rtol=0, atol=bound)
    np.testing.assert_allclose(ow["roughness"], of["roughness"], rtol=0, atol=bound)
    if not noise:
        assert np.all(ow["roughness"] < 1e-12)
        # the no-flux bottom edge disturbs the fields by at most what a retired cell held, and
        # the disturbance decays into the window like the nutrient behind the front, over
        # ℓ_c = √(D/γC0): above the kept rows the fields match the plate's to that
        nx, ny = win.domain.nx, win.domain.ny
        ell_c = np.sqrt(D / 1.0)
        tol = w.max_retired_c * np.exp(-w.behind_rows * w.dy / ell_c)
        for name in ("rho_b", "c"):
            fw = getattr(rw.model, name).reshape(ny, nx)[w.behind_rows :]
            ff = getattr(rf.model, name).reshape(-1, nx)[w.offset + w.behind_rows : w.offset + ny]
            assert np.abs(fw - ff).max() < tol, name
    # lab-frame mass: the initial window plus the far-field rows added ahead, to round-off
    vol = rw.model.grid.cell_volume
    expected = ow["mass_total"][0] + w.added_c * vol
    assert ow["mass_total"][-1] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_allclose(ow["window_y0"][-1], w.y0)


@pytest.mark.slow
def test_windowed_run_resumes_bit_for_bit(tmp_path):
    _, win = _pair(noise=True)
    win = win.replace(**{"output.checkpoint_every": 4.0, "scene.t_end": 40.0})
    scene = tmp_path / "w.toml"
    scene.write_text(win.to_toml())
    a, b = tmp_path / "a", tmp_path / "b"
    assert _cli("run", str(scene), "--out", str(a)).wait() == 0
    proc = _cli("run", str(scene), "--out", str(b))
    _wait_rows(b / "observables.csv", 11, proc)
    proc.send_signal(signal.SIGINT)
    assert proc.wait() == 130
    assert _cli("resume", str(b)).wait() == 0
    assert (a / "observables.csv").read_bytes() == (b / "observables.csv").read_bytes()
