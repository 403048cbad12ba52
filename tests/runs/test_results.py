"""`pdebact.open_run` / `open_sweep` read back runs and sweeps made by the command line, and
what they read is what the run computed (compared with the same scene run in this process)."""

from __future__ import annotations

import numpy as np
import pytest

import pdebact
from pdebact import cli
from pdebact.errors import SceneError
from pdebact.models.observables import bacteria_fraction
from pdebact.runs.runner import output_times

FRONT = [
    "scene.t_end=3", "domain.Ly=4", "domain.ny=40", "output.every=0.5", "output.png=false",
]  # fmt: skip
AGENTS = [
    "scene.t_end=0.5", "output.every=0.25", "domain.Lx=20", "domain.Ly=20", "domain.nx=20",
    "domain.ny=20", "initial.n_cells=8", "output.png=false",
]  # fmt: skip


def _cli(*args: str) -> None:
    assert cli.main([*args]) == 0


def _sets(items):
    return [a for s in items for a in ("--set", s)]


@pytest.fixture(scope="module")
def front_runs(tmp_path_factory):
    """fisher-front, small: one run with a VTK series, one without; and the same scene here."""
    root = tmp_path_factory.mktemp("front")
    _cli("run", "fisher-front", "--out", str(root / "vtk"), "--no-progress",
         *_sets([*FRONT, "output.vtk=true"]))  # fmt: skip
    _cli("run", "fisher-front", "--out", str(root / "plain"), "--no-progress", *_sets(FRONT))
    scene = pdebact.load_scene("fisher-front", FRONT)
    return root, scene, pdebact.run(scene, progress=False)


def test_open_run_reads_scene_observables_and_run_json(front_runs):
    root, scene, result = front_runs
    run = pdebact.open_run(root / "vtk")
    assert run.scene.to_dict() == scene.replace(**{"output.vtk": True}).to_dict()
    assert run.scene.name == "fisher-front" and run.finished
    assert list(run.observables) == list(result.observables)
    for k, v in result.observables.items():  # CSV values are written with repr: exact
        np.testing.assert_array_equal(run.observables[k], v, err_msg=k)
    assert run.info["steps"] == result.model.steps and run.info["scene"] == "fisher-front"
    assert "fisher-front" in repr(run) and run.cells is None


def test_frames_from_the_vtk_series(front_runs):
    root, scene, result = front_runs
    run = pdebact.open_run(root / "vtk")
    assert run.frames.source == "vtk"
    np.testing.assert_allclose(run.frames.times, output_times(scene.t_end, scene.output.every))
    last = run.frames[-1]
    d = scene.domain
    assert last.t == scene.t_end and last.cells is None
    assert set(last.fields) == {"rho_B", "c", "rho", "u"}
    assert all(a.shape == (d.ny, d.nx) for a in last.fields.values())
    m = result.model
    np.testing.assert_array_equal(last.fields["rho_B"].ravel(), m.rho_b)
    np.testing.assert_array_equal(last.fields["c"].ravel(), m.c)
    np.testing.assert_array_equal(last.fields["u"].ravel(), bacteria_fraction(m.rho_b, m.c))
    # an earlier frame: its front position is the observable sampled at that time
    k = 2
    frame = run.frames[k]
    assert frame.t == run.observables["t"][k] == run.frames.at(frame.t + 0.1).t
    xf = frame.fields["u"].sum() * (d.Lx / d.nx) * (d.Ly / d.ny) / d.Lx
    assert xf == pytest.approx(run.observables["front_position"][k], rel=1e-12)
    assert len(run.frames[1:3]) == 2 and len(list(run.frames)) == len(run.frames)
    with pytest.raises(IndexError):
        run.frames[len(run.frames)]


def test_without_vtk_the_last_state_comes_from_the_checkpoint(front_runs):
    root, scene, result = front_runs
    run = pdebact.open_run(root / "plain")
    assert run.frames.source == "checkpoint" and len(run.frames) == 1
    frame = run.frames[-1]
    assert frame.t == scene.t_end
    np.testing.assert_array_equal(frame.fields["rho_B"].ravel(), result.model.rho_b)
    np.testing.assert_array_equal(frame.fields["rho"].ravel(), result.model.rho_b + result.model.c)


def test_a_damaged_checkpoint_is_one_clear_error(front_runs, tmp_path):
    import shutil

    root, _, _ = front_runs
    copy = shutil.copytree(root / "plain", tmp_path / "run")
    (copy / "checkpoint.npz").write_bytes(b"not a zip file")
    with pytest.raises(SceneError, match="checkpoint is damaged"):
        pdebact.open_run(copy)


def test_open_run_refuses_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(SceneError, match="is not a run folder"):
        pdebact.open_run(tmp_path)
    with pytest.raises(SceneError, match="is not a sweep folder"):
        pdebact.open_sweep(tmp_path)


@pytest.mark.slow
def test_open_run_of_an_agent_run(tmp_path):
    out = tmp_path / "colony"
    _cli("run", "agents-line", "--out", str(out), "--no-progress",
         *_sets([*AGENTS, "output.vtk=true"]))  # fmt: skip
    scene = pdebact.load_scene("agents-line", AGENTS)
    result = pdebact.run(scene, progress=False)
    run = pdebact.open_run(out)
    st = result.model.cells
    for k in ("x", "y", "theta", "length"):
        np.testing.assert_array_equal(run.cells[k], getattr(st, k), err_msg=k)
    np.testing.assert_array_equal(run.observables["n_cells"], result.observables["n_cells"])
    last = run.frames[-1]
    assert last.source == "vtk" and last.t == scene.t_end
    np.testing.assert_array_equal(last.fields["c"].ravel(), result.model.c)
    order = np.argsort(last.cells["id"])
    np.testing.assert_array_equal(last.cells["id"][order], np.sort(st.id))
    by_id = np.argsort(st.id)
    np.testing.assert_allclose(last.cells["length"][order], st.length[by_id], rtol=1e-12)
    np.testing.assert_allclose(last.cells["x"][order], st.x[by_id], rtol=1e-12)
    area = last.fields["cell_area_fraction"]
    assert area.shape == (scene.domain.ny, scene.domain.nx) and area.max() > 0
    assert len(run.frames) == 3 and run.frames[0].cells["x"].size == scene.initial.n_cells


@pytest.fixture(scope="module")
def front_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep") / "c0"
    assert cli.main(["sweep", "fisher-front", "--vary", "initial.C0=0.5,1", "--ensemble", "2",
                     "--workers", "0", "--out", str(out), "--no-progress",
                     *_sets(FRONT)]) == 0  # fmt: skip
    return out


def test_open_sweep_reads_members_summary_and_asymptotic(front_sweep):
    from pdebact.runs.sweep import aggregate, asymptotic_speed

    sw = pdebact.open_sweep(front_sweep)
    assert sw.vary == {"initial.C0": [0.5, 1]} and sw.ensemble == 2
    assert sw.points == [{"initial.C0": 0.5}, {"initial.C0": 1}]
    assert [m["status"] for m in sw.members] == ["finished"] * 4
    again = aggregate(front_sweep)  # the sweep's own reading of the same folder
    assert set(sw.summary) == set(again.summary)
    for k, v in again.summary.items():
        np.testing.assert_array_equal(sw.summary[k], np.asarray(v, dtype=float), err_msg=k)
    for k, v in again.asymptotic.items():
        np.testing.assert_array_equal(sw.asymptotic[k], np.asarray(v, dtype=float), err_msg=k)
    # point 1 (C0 = 1): the summary is the mean of its members' observables
    runs = sw.runs(point=1)
    assert len(runs) == 2 and all(r.scene.initial.C0 == 1 for r in runs)
    ps = sw.point_summary(1)
    mean = np.mean([r.observables["front_position"] for r in runs], axis=0)
    np.testing.assert_allclose(ps["front_position_mean"], mean, rtol=1e-14)
    m = sw.member("p001_e01")
    speed = asymptotic_speed(m.observables["t"], m.observables["front_position"])
    assert sw.asymptotic["asymptotic_speed_mean"][1] == pytest.approx(speed, rel=1e-12)
    assert sw.member(1, 1).path == m.path
    assert sw.point_scene(0).initial.C0 == 0.5
    with pytest.raises(KeyError):
        sw.member(5, 0)
