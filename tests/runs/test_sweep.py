"""Sweeps: Dask equals serial, reruns skip finished members and resume or redo the others,
summaries equal numpy on the member files, refusals come before anything runs.

Tiny 12x12 scenes with noise (about 0.5 s a member); Dask clusters have 2 worker processes with
one thread each and are closed by the tests.
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest

import pdebact
from pdebact.io.writers import read_csv
from pdebact.models.continuum import ContinuumModel
from pdebact.runs.sweep import (
    add_parser,
    aggregate,
    asymptotic_speed,
    main,
    member_seeds,
    parse_vary,
    plan,
    sweep,
)

BASE = {
    "scene": {"kind": "continuum", "t_end": 1.0, "dt": 0.05, "seed": 7},
    "domain": {"Lx": 1.0, "Ly": 1.0, "nx": 12, "ny": 12},
    "initial": {"C0": 1.0, "a": 20.0, "b": 0.3},
    "effects": {
        "nutrient_diffusion": {"D": 0.1},
        "bacteria_diffusion": {"D_B": 5e-3},
        "growth": {"gamma": 1.0},
        "noise": {"mu": 0.05},
    },
    "output": {"every": 0.25, "png": False},
}
VARY = {"initial.C0": [1.0, 2.0]}
NAMES = [f"p{p:03d}_e{e:02d}" for p in range(2) for e in range(3)]
FILES = ("scene.toml", "observables.csv", "checkpoint.npz", "run.json")


def tiny(**overrides) -> pdebact.Scene:
    return pdebact.scene_from_dict(BASE, name="tiny", overrides=overrides or None)


def mtimes(folder: Path) -> dict[str, int]:
    return {f: (folder / f).stat().st_mtime_ns for f in FILES}


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    """The reference: the 2 x 3 sweep run serially in this process (workers=0)."""
    out = tmp_path_factory.mktemp("serial") / "sw"
    return sweep(tiny(), VARY, ensemble=3, out=out, workers=0, progress=False)


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as c:
        yield c


# ------------------------------------------------------------------------------- seeds, refusals


def test_seeds_do_not_depend_on_ensemble_size_order_or_point():
    seeds = member_seeds(7, 3)
    children = np.random.SeedSequence(7).spawn(3)
    assert seeds == [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]
    assert member_seeds(7, 5)[:3] == seeds and len(set(seeds)) == 3
    members = plan(tiny(), VARY, ensemble=3)
    assert [m.name for m in members] == NAMES
    for m in members:  # common random numbers: member e has seeds[e] at every point
        assert m.seed == m.scene.seed == seeds[m.index]
        assert m.scene.initial.C0 == VARY["initial.C0"][m.point]
    reordered = plan(tiny(), {"initial.C0": [2.0, 1.0]}, ensemble=3)
    by_value = {(m.values["initial.C0"], m.index): m.scene.to_toml() for m in members}
    for m in reordered:
        assert m.scene.to_toml() == by_value[(m.values["initial.C0"], m.index)]


@pytest.mark.parametrize(
    ("vary", "ensemble", "key", "start"),
    [
        ({"initial.C0": [1.0, -1.0]}, 2, "vary initial.C0=-1.0", "vary initial.C0=-1.0: "),
        ({"initial.nope": [1.0]}, 2, "vary initial.nope=1.0", "vary initial.nope=1.0: "),
        ({"domain.Ly": [1.0, 0.2]}, 1, "vary domain.Ly=0.2", "vary domain.Ly=0.2: initial.b"),
        ({"scene.seed": [1, 2]}, 2, "vary scene.seed", "vary scene.seed: "),
        ({"initial.C0": []}, 2, "vary initial.C0", "vary initial.C0: "),
        ({"initial.C0": [1.0, 1.0]}, 2, "vary initial.C0", "vary initial.C0: "),
        (VARY, 0, "ensemble", "ensemble: "),
    ],
)
def test_refused_input_is_refused_before_anything_runs(tmp_path, vary, ensemble, key, start):
    out = tmp_path / "sw"
    with pytest.raises(pdebact.SceneError) as info:
        sweep(tiny(), vary, ensemble=ensemble, out=out, workers=0, progress=False)
    assert info.value.key == key
    assert str(info.value).startswith(start) and "\n" not in str(info.value)
    assert not out.exists()


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        ({"workers": -1}, "workers"),
        ({"workers": 2, "scheduler": "tcp://127.0.0.1:9"}, "workers"),
        ({"client": object(), "scheduler": "tcp://127.0.0.1:9"}, "scheduler"),
    ],
)
def test_conflicting_execution_options_are_refused(tmp_path, kw, key):
    with pytest.raises(pdebact.SceneError) as info:
        sweep(tiny(), VARY, ensemble=2, out=tmp_path / "sw", **kw)
    assert info.value.key == key and not (tmp_path / "sw").exists()


def test_unreachable_scheduler_is_refused_before_anything_is_written(tmp_path):
    import dask
    import distributed  # noqa: F401  (its config section must exist before it is overridden)

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        with pytest.raises(pdebact.SceneError, match="cannot connect") as info:
            sweep(tiny(), VARY, ensemble=2, out=tmp_path / "sw", scheduler="tcp://127.0.0.1:9")
    assert info.value.key == "scheduler" and not (tmp_path / "sw").exists()


def test_a_folder_holding_another_sweep_is_refused(serial):
    with pytest.raises(pdebact.SceneError, match="holds a different sweep"):
        sweep(tiny(), {"initial.C0": [1.0, 3.0]}, ensemble=3, out=serial.out, workers=0)


# ------------------------------------------------------------------------------- execution


def test_local_cluster_of_two_workers_equals_serial(serial, tmp_path):
    assert serial.ok and [m.name for m in serial.members] == NAMES
    res = sweep(tiny(), VARY, ensemble=3, out=tmp_path / "sw", workers=2, progress=False)
    assert res.ok and all(m.ran for m in res.members)
    assert all(m.info["pid"] != serial.members[0].info["pid"] for m in res.members)
    for name in NAMES:
        a, b = serial.out / name, res.out / name
        assert (a / "observables.csv").read_bytes() == (b / "observables.csv").read_bytes()
        assert (a / "scene.toml").read_text() == (b / "scene.toml").read_text()
    # a member is an ordinary run of the base scene with the varied value and its seed
    m = serial.members[-1]
    direct = pdebact.run(tiny(**{"initial.C0": 2.0, "scene.seed": serial.seeds[2]}))
    obs = read_csv(m.path / "observables.csv")
    for col, values in direct.observables.items():
        np.testing.assert_array_equal(obs[col], values)
    seeds = {n: tomllib.loads((m.path.parent / n / "scene.toml").read_text()) for n in NAMES}
    assert [seeds[n]["scene"]["seed"] for n in NAMES] == serial.seeds * 2
    state = json.loads((res.out / "sweep.json").read_text())
    assert state["seeds"] == serial.seeds and state["ensemble"] == 3
    assert {v["status"] for v in state["members"].values()} == {"finished"}
    assert tomllib.loads(state["base_scene"]) == tomllib.loads(tiny().to_toml())
    rows = read_rows(res.out / "members.csv")
    assert [(r["folder"], r["seed"], r["initial.C0"]) for r in rows] == [
        (m.name, str(m.seed), repr(m.values["initial.C0"])) for m in serial.members
    ]
    assert (res.out / "sweep.png").stat().st_size > 0


def test_rerun_skips_finished_members_and_redoes_partial_and_missing_ones(
    serial, cluster, tmp_path
):
    from distributed import Client

    out = tmp_path / "sw"
    shutil.copytree(serial.out, out)
    ref = {n: (serial.out / n / "observables.csv").read_bytes() for n in NAMES}
    # p000_e01 killed after its last checkpoint: no run.json, CSV rows lost -> runs afresh
    (out / "p000_e01" / "run.json").unlink()
    csv_file = out / "p000_e01" / "observables.csv"
    csv_file.write_text("".join(csv_file.read_text().splitlines(keepends=True)[:3]))
    # p000_e02 killed while writing run.json: resumed from its final checkpoint
    (out / "p000_e02" / "run.json").unlink()
    # p001_e00 never started
    shutil.rmtree(out / "p001_e00")
    redo = {"p000_e01", "p000_e02", "p001_e00"}
    before = {n: mtimes(out / n) for n in NAMES if n not in redo}

    with Client(cluster, set_as_default=False) as client:
        res = sweep(tiny(), VARY, ensemble=3, out=out, client=client, progress=False)
    assert res.ok
    assert {m.name for m in res.members if m.ran} == redo
    assert {m.name: m.info["resumed"] for m in res.members if m.ran} == {
        "p000_e01": False,
        "p000_e02": True,
        "p001_e00": False,
    }
    for name in NAMES:
        assert (out / name / "observables.csv").read_bytes() == ref[name], name
        if name not in redo:
            assert mtimes(out / name) == before[name], name


def test_member_failing_mid_run_is_recorded_and_resumed_next_time(tmp_path, monkeypatch):
    scene = tiny(**{"output.checkpoint_every": 0.5})
    step = ContinuumModel.step
    armed = {"on": True}

    def crashing_step(self, dt):  # a crash between the checkpoint at t=0.5 and t_end
        if armed["on"] and self.t > 0.8:
            armed["on"] = False
            raise RuntimeError("simulated crash")
        step(self, dt)

    monkeypatch.setattr(ContinuumModel, "step", crashing_step)
    out = tmp_path / "sw"
    res = sweep(scene, VARY, ensemble=2, out=out, workers=0, progress=False)
    assert not res.ok and [m.name for m in res.failed] == ["p000_e00"]
    assert res.failed[0].error == "RuntimeError: simulated crash"
    state = json.loads((out / "sweep.json").read_text())
    assert state["members"]["p000_e00"]["status"] == "failed"
    assert state["members"]["p000_e00"]["error"] == "RuntimeError: simulated crash"
    assert [v["status"] for k, v in sorted(state["members"].items())][1:] == ["finished"] * 3
    crashed = out / "p000_e00"
    assert (crashed / "checkpoint.npz").is_file() and not (crashed / "run.json").exists()
    assert len((crashed / "observables.csv").read_text().splitlines()) == 1 + 4  # t = 0 … 0.75
    assert res.asymptotic["n"].tolist() == [1, 2]  # the summaries use finished members only

    monkeypatch.setattr(ContinuumModel, "step", step)
    others = {m.name: mtimes(m.path) for m in res.members if m.status == "finished"}
    res2 = sweep(scene, VARY, ensemble=2, out=out, workers=0, progress=False)
    assert res2.ok and [m.name for m in res2.members if m.ran] == ["p000_e00"]
    assert res2.members[0].info["resumed"] is True
    assert {n: mtimes(out / n) for n in others} == others
    ref = pdebact.run(res2.members[0].scene, out=tmp_path / "ref")
    assert (crashed / "observables.csv").read_bytes() == (ref.out / "observables.csv").read_bytes()
    assert res2.asymptotic["n"].tolist() == [2, 2]


# ------------------------------------------------------------------------------- aggregation


def test_summary_statistics_match_numpy_on_the_member_files(serial):
    rows = read_rows(serial.out / "summary.csv")
    asym = read_rows(serial.out / "asymptotic.csv")
    assert len(rows) == 2 * 5 and len(asym) == 2
    for p, c0 in enumerate(VARY["initial.C0"]):
        files = [serial.out / f"p{p:03d}_e{e:02d}" / "observables.csv" for e in range(3)]
        data = [np.genfromtxt(f, delimiter=",", names=True) for f in files]
        mine = [r for r in rows if float(r["initial.C0"]) == c0]
        t = data[0]["t"]
        np.testing.assert_array_equal([float(r["t"]) for r in mine], t)
        assert {r["n"] for r in mine} == {"3"}
        for col in data[0].dtype.names[1:]:
            stack = np.stack([d[col] for d in data])
            mean = stack.mean(axis=0)
            se = stack.std(axis=0, ddof=1) / np.sqrt(3)
            got_mean = np.array([float(r[f"{col}_mean"]) for r in mine])
            got_se = np.array([float(r[f"{col}_se"]) for r in mine])
            np.testing.assert_allclose(got_mean, mean, rtol=1e-12, atol=0, equal_nan=True)
            np.testing.assert_allclose(got_se, se, rtol=1e-9, atol=1e-18, equal_nan=True)
            sel = serial.summary["initial.C0"] == c0
            np.testing.assert_array_equal(serial.summary[f"{col}_mean"][sel], got_mean)
        half = t >= 0.5
        speeds = np.array([np.polyfit(t[half], d["front_position"][half], 1)[0] for d in data])
        rough = np.array([d["roughness"][-1] for d in data])
        a = asym[p]
        assert float(a["initial.C0"]) == c0 and a["n"] == "3"
        for name, x in (("asymptotic_speed", speeds), ("final_roughness", rough)):
            np.testing.assert_allclose(float(a[f"{name}_mean"]), x.mean(), rtol=1e-12)
            se = x.std(ddof=1) / np.sqrt(3)
            np.testing.assert_allclose(float(a[f"{name}_se"]), se, rtol=1e-9)
    again = aggregate(serial.out)
    for col, values in serial.summary.items():
        np.testing.assert_array_equal(again.summary[col], values)


def test_asymptotic_speed_is_the_slope_over_the_second_half():
    t = np.linspace(0.0, 4.0, 9)
    front = np.where(t < 2.0, 5.0 * t, 10.0 + 0.5 * (t - 2.0))
    assert asymptotic_speed(t, front) == pytest.approx(0.5, rel=1e-12)
    assert np.isnan(asymptotic_speed(np.array([0.0, 1.0]), np.array([0.0, 1.0])))


# ------------------------------------------------------------------------------- command line


def test_parse_vary_reads_toml_values_and_keeps_brackets_together():
    vary = parse_vary(
        [
            "initial.C0=0.5,1,2",
            'solver.method="lu",cg',
            "effects.noise=false,{mu = 0.1, scaling = 'lattice'}",
            "initial.cells=[[1.0, 2.0, 0.0, 1.0]],[[3.0, 4.0, 0.0, 1.0]]",
        ]
    )
    assert vary == {
        "initial.C0": [0.5, 1, 2],
        "solver.method": ["lu", "cg"],
        "effects.noise": [False, {"mu": 0.1, "scaling": "lattice"}],
        "initial.cells": [[[1.0, 2.0, 0.0, 1.0]], [[3.0, 4.0, 0.0, 1.0]]],
    }
    for bad in (["initial.C0"], ["initial.C0=1,,2"], ["initial.C0="], ["a.b=1", "a.b=2"]):
        with pytest.raises(pdebact.SceneError):
            parse_vary(bad)


def test_cli_against_a_scheduler_address(cluster, tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="pdebact")
    add_parser(parser.add_subparsers(dest="command", required=True))
    scene_file = tmp_path / "tiny.toml"
    scene_file.write_text(tiny().to_toml())
    out = tmp_path / "sw"

    def cli(*extra: str) -> int:
        args = parser.parse_args(
            ["sweep", str(scene_file), "--ensemble", "2", "--out", str(out), "--no-progress"]
            + list(extra)
        )
        assert args.command == "sweep"
        return main(args)

    assert cli("--vary", "initial.C0=1,-1", "--scheduler", cluster.scheduler_address) == 2
    err = capsys.readouterr().err
    assert err.startswith("pdebact: error: vary initial.C0=-1: ") and err.count("\n") == 1
    assert not out.exists()

    out.mkdir()
    (out / "p000_e01").write_text("not a folder")  # this member fails inside its worker
    assert cli("--vary", "initial.C0=1,2", "--scheduler", cluster.scheduler_address) == 1
    cap = capsys.readouterr()
    fails = [ln for ln in cap.err.splitlines() if ln.startswith("pdebact: ")]
    assert fails == [
        f"pdebact: p000_e01 failed: SceneError: {out / 'p000_e01'}: "
        "the output path exists and is not a folder"
    ]
    assert "4 members, 3 finished" in cap.out

    (out / "p000_e01").unlink()
    assert cli("--vary", "initial.C0=1,2", "--scheduler", cluster.scheduler_address) == 0
    cap = capsys.readouterr()
    assert "4 members, 4 finished (1 run now, 3 skipped), 0 failed" in cap.out
    assert [r["initial.C0"] for r in read_rows(out / "asymptotic.csv")] == ["1", "2"]
    # the same members as the Python API run serially
    ref = sweep(tiny(), {"initial.C0": [1, 2]}, ensemble=2, out=tmp_path / "ref", workers=0)
    for m in ref.members:
        assert (out / m.name / "observables.csv").read_bytes() == (
            m.path / "observables.csv"
        ).read_bytes()
