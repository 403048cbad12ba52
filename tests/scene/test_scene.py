"""Scenes: loading, overrides, the resolved TOML, and every refusal (one line naming the key)."""

import math
import subprocess
import sys

import pytest

import pdebact
from pdebact.scene.schema import (
    DT_ERROR,
    builtin_scenes,
    dumps_toml,
    load_scene,
    parse_override,
    scene_from_dict,
)

BASE = {
    "scene": {"kind": "continuum", "t_end": 10.0, "dt": 0.05, "seed": 1},
    "domain": {"Lx": 1.0, "Ly": 2.0, "nx": 8, "ny": 16},
    "initial": {"C0": 1.0},
    "effects": {
        "nutrient_diffusion": {"D": 0.1},
        "bacteria_diffusion": {"D_B": 5e-4},
        "growth": {"gamma": 1.0},
        "noise": {"mu": 0.05},
    },
}


def test_builtin_scenes_load_and_include_the_documented_ones():
    names = set(builtin_scenes())
    assert {"fisher-front", "snb-front", "snbnl-fingers", "agents-line", "agents-paper"} <= names
    for name in names:
        scene = load_scene(name)
        assert scene.name == name
        assert scene.kind in ("continuum", "agents")


def test_defaults_are_filled_and_scene_is_frozen():
    s = scene_from_dict(BASE)
    assert s.domain.boundary == "neumann"
    assert s.effects.noise.scaling == "lattice"
    assert s.effects.bacteria_diffusion.nonlinear is False
    assert s.output.every == pytest.approx(0.1)
    with pytest.raises(AttributeError):
        s.domain.nx = 3
    with pytest.raises(AttributeError):
        s.t_end = 3.0


def test_resolved_toml_round_trips(tmp_path):
    s = scene_from_dict(BASE, name="x")
    path = tmp_path / "x.toml"
    path.write_text(s.to_toml())
    s2 = load_scene(path)
    assert s2 == s


def test_overrides_from_strings_and_dicts():
    s = scene_from_dict(BASE, overrides=["domain.nx=64", "effects.noise.scaling=continuum"])
    assert s.domain.nx == 64
    assert s.effects.noise.scaling == "continuum"
    s = scene_from_dict(BASE, overrides={"effects.noise": False, "scene.dt": "auto"})
    assert not s.has("noise")
    a, q = DT_ERROR[1]  # the measured error law: γC0·dt = (dt_tolerance / A)^(1/q), γ = C0 = 1
    assert s.dt == pytest.approx((1e-2 / a) ** (1 / q)) and 0.017 < s.dt < 0.019
    assert parse_override("a.b=[1, 2]") == ("a.b", [1, 2])
    assert s.replace(**{"initial.C0": 2.0}).initial.C0 == 2.0


@pytest.mark.parametrize("name", sorted(builtin_scenes()))
def test_every_builtin_scene_can_be_replaced_and_round_trips(name):
    """Unset optional keys (e.g. the agents' ``initial.cells`` of a line inoculum) are left out
    of ``to_dict``, so a resolved scene validates again: sweeps vary agent scenes too."""
    s = load_scene(name)
    assert s.replace(**{"scene.seed": 7}).seed == 7
    assert scene_from_dict(s.to_dict(), name=s.name) == s
    assert None not in [v for sec in s.to_dict().values() for v in sec.values()]


def _refusal(overrides=None, drop=None, data=None):
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in (data or BASE).items()}
    d["effects"] = {k: dict(v) for k, v in d["effects"].items()}
    if drop:
        sec, key = drop
        del d[sec][key]
    with pytest.raises(pdebact.SceneError) as info:
        scene_from_dict(d, overrides=overrides)
    msg = str(info.value)
    assert "\n" not in msg
    return info.value


@pytest.mark.parametrize(
    "override, key, words",
    [
        ({"domain.nxx": 3}, "domain.nxx", 'did you mean "nx"'),
        ({"effects.nosie.mu": 1.0}, "effects.nosie", 'did you mean "noise"'),
        ({"output.everyy": 1.0}, "output.everyy", "unknown key"),
        ({"domain.nx": 3.5}, "domain.nx", "integer"),
        ({"domain.nx": -3}, "domain.nx", "positive"),
        ({"domain.Lx": 0}, "domain.Lx", "positive"),
        ({"effects.growth.gamma": -1.0}, "effects.growth.gamma", "positive"),
        ({"effects.noise.mu": math.nan}, "effects.noise.mu", "finite"),
        ({"effects.noise.scaling": "grid"}, "effects.noise.scaling", "one of"),
        (
            {"effects.bacteria_diffusion.nonlinear": 1},
            "effects.bacteria_diffusion.nonlinear",
            "true or false",
        ),
        ({"scene.t_end": 0.0}, "scene.t_end", "positive"),
        ({"scene.kind": "fluid"}, "scene.kind", "one of"),
        ({"scene.dt": "fast"}, "scene.dt", '"auto"'),
        ({"output.every": 20.0}, "output.every", "longer than scene.t_end"),
        ({"effects.growth": False}, "effects.noise", "needs effect 'growth'"),
        ({"initial.b": 5.0}, "initial.b", "inside the domain"),
        ({"domain.nx": 200000, "domain.ny": 200000}, "domain", "GiB"),
        ({"solver.tolerance": 2.0}, "solver.tolerance", "between 0 and 1"),
        ({"solver.time_order": 3}, "solver.time_order", "must be one of 1, 2, got 3"),
        ({"solver.time_order": "2"}, "solver.time_order", "integer"),
        ({"bogus.x": 1}, "bogus", "unknown key"),
    ],
)
def test_refusals_name_the_key(override, key, words):
    err = _refusal(overrides=override)
    assert err.key == key
    assert words in str(err)


def test_missing_required_key_is_named():
    err = _refusal(drop=("domain", "ny"))
    assert err.key == "domain.ny" and "required" in str(err)


def test_bad_files(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[scene\nkind = 1")
    with pytest.raises(pdebact.SceneError, match="not valid TOML"):
        load_scene(bad)
    with pytest.raises(pdebact.SceneError, match="no such file or built-in scene"):
        load_scene(tmp_path / "missing.toml")


def test_toml_writer_handles_types():
    text = dumps_toml(
        {"a": {"x": 1, "y": 2.5, "s": 'q"', "b": True, "l": [[1.0, 2.0]]}, "e": {"g": {}}}
    )
    import tomllib

    assert tomllib.loads(text) == {
        "a": {"x": 1, "y": 2.5, "s": 'q"', "b": True, "l": [[1.0, 2.0]]},
        "e": {"g": {}},
    }


@pytest.mark.parametrize(
    "args, key",
    [
        (["run", "fisher-front", "--set", "domain.nx=0"], "domain.nx"),
        (["run", "fisher-front", "--set", "effects.growth.gama=1"], "effects.growth.gama"),
        (["run", "no-such-scene"], "no-such-scene"),
        (["run", "fisher-front", "--set", "nx"], "nx"),
    ],
)
def test_cli_refusal_exits_2_with_one_line(args, key, tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "pdebact", *args, "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "o").exists()  # refused before any work


# ------------------------------------------------------------------ memory per backend and model

BIG = {"domain.nx": 4096, "domain.ny": 4096}


@pytest.fixture
def eight_gib(monkeypatch):
    """A machine with 8 GiB available."""
    import pdebact.scene.schema as scene_module

    monkeypatch.setattr(scene_module, "_memory_available", lambda: 8 * 2**30)


def test_memory_4096_spectral_accepted_fipy_refused(eight_gib):
    sc = load_scene("snb-front", overrides={**BIG, "solver.backend": "spectral"})
    assert sc.domain.nx == 4096  # accepted: 4096² × 160 B = 2.5 GiB
    load_scene("snb-front", overrides=BIG)  # "auto" runs sNB on the spectral layer too
    with pytest.raises(pdebact.SceneError, match=r"39\.1 GiB with the FiPy solver"):
        load_scene("snb-front", overrides={**BIG, "solver.backend": "fipy"})  # CG: 2500 B
    with pytest.raises(pdebact.SceneError, match=r"62\.5 GiB with the FiPy solver"):
        over = {**BIG, "solver.backend": "fipy", "solver.method": "lu"}  # LU keeps its factors
        load_scene("snb-front", overrides=over)


def test_memory_auto_mean_field_nbnl_is_charged_as_fipy(eight_gib):
    """The one configuration where "auto" picks FiPy (mean-field NBNL, nx > 1) is charged so."""
    nbnl = {**BIG, "effects.noise": False, "effects.bacteria_diffusion.nonlinear": True}
    with pytest.raises(pdebact.SceneError, match="with the FiPy solver"):
        load_scene("snb-front", overrides=nbnl)
    sc = load_scene("snb-front", overrides={**nbnl, "solver.method": "cg"})  # spectral PCG
    assert sc.solver.method == "cg"


@pytest.mark.parametrize("time_order", [1, 2])
@pytest.mark.parametrize("nonlinear", [False, True], ids=["sNB", "sNBNL"])
def test_spectral_bytes_per_cell_cover_what_is_measured(nonlinear, time_order):
    """The charge per cell is at least the traced peak of building and stepping the model (numpy
    arrays are traced by tracemalloc; pocketfft's own buffers are not, so the README's RSS
    measurement is the reference and this checks the charge cannot fall below the arrays)."""
    import gc
    import tracemalloc

    from pdebact.solvers.backends import bytes_per_cell

    n = 256
    over = {"domain.nx": n, "domain.ny": n, "solver.backend": "spectral", "output.png": False}
    over["effects.bacteria_diffusion.nonlinear"] = nonlinear
    over["solver.time_order"] = time_order  # 2: the nutrient by MPRK22 (noise), its PCG arrays
    sc = load_scene("snb-front", overrides=over)
    warm = pdebact.build(sc)
    for _ in range(3):  # compile every kernel these steps use (and fill numba's caches) first
        warm.step(sc.dt)
    del warm
    gc.collect()
    tracemalloc.start()
    try:
        m = pdebact.build(sc)
        for _ in range(3):
            m.step(sc.dt)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    measured = peak / n**2
    charged = bytes_per_cell("spectral", "cg", nonlinear, time_order)
    assert measured <= charged  # measured 147 (sNB), 205 (sNBNL); order 2: 170, 243
    assert charged <= 1.3 * measured  # and not a blanket over-estimate


def test_replace_derives_the_defaults_again():
    """Keys left to their defaults (derived from t_end, or dt = "auto") are derived anew by
    `Scene.replace`; keys the scene gives are kept."""
    base = pdebact.scene_from_dict(
        {
            "scene": {"kind": "continuum", "t_end": 10.0, "dt": "auto"},
            "domain": {"Lx": 1.0, "Ly": 4.0, "nx": 4, "ny": 40},
            "initial": {"C0": 1.0},
            "effects": {"bacteria_diffusion": {"D_B": 1e-3}, "growth": {"gamma": 1.0}},
            "output": {"png_every": 5.0},
        }
    )
    longer = base.replace(**{"scene.t_end": 100.0})
    assert (base.output["every"], longer.output["every"]) == (0.1, 1.0)
    assert (base.output["checkpoint_every"], longer.output["checkpoint_every"]) == (1.0, 10.0)
    assert longer.output["png_every"] == 5.0  # given: kept
    assert longer == pdebact.scene_from_dict(base.to_dict() | {
        "scene": base.to_dict()["scene"] | {"t_end": 100.0, "dt": longer.dt},
        "output": {"png_every": 5.0},
    })  # fmt: skip
    assert longer.replace(**{"scene.t_end": 10.0}) == base
