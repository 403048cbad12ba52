"""Checkpoints: interrupted and killed runs resume to the same observables, bit for bit."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pdebact
from pdebact.models.stepping import steps_in
from pdebact.runs.runner import output_times
from tests.helpers import small_scene

EFFECTS = {
    "nutrient_diffusion": {"D": 0.1},
    "bacteria_diffusion": {"D_B": 5e-4},
    "growth": {"gamma": 1.0},
    "noise": {"mu": 0.05},
}


def _scene_file(tmp_path: Path, t_end=12.0, every=0.5, ckpt=1.0) -> Path:
    sc = small_scene(
        EFFECTS,
        n=40,
        t_end=t_end,
        dt=0.05,
        **{"output.every": every, "output.checkpoint_every": ckpt, "output.png": False},
    )
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    return path


def _cli(*args, **kw):
    return subprocess.Popen(
        [sys.executable, "-m", "pdebact", *args, "--no-progress"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **kw,
    )


def _wait_rows(csv: Path, n: int, proc, timeout=120.0):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if csv.exists() and len(csv.read_text().splitlines()) >= n + 1:
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.05)
    raise AssertionError("run did not progress")


def test_output_times_and_step_plan():
    np.testing.assert_allclose(output_times(1.0, 0.3), [0, 0.3, 0.6, 0.9, 1.0])
    np.testing.assert_allclose(output_times(1.0, 0.25), [0, 0.25, 0.5, 0.75, 1.0])
    assert steps_in(1.0, 0.1) == 10 and steps_in(1.0, 0.3) == 4


def test_resume_of_a_finished_run_changes_nothing(tmp_path):
    out = tmp_path / "a"
    pdebact.run(pdebact.load_scene(_scene_file(tmp_path, t_end=2.0)), out=out)
    before = (out / "observables.csv").read_bytes()
    pdebact.resume(out)
    assert (out / "observables.csv").read_bytes() == before


@pytest.mark.slow
def test_sigint_then_resume_equals_uninterrupted_run(tmp_path):
    scene = _scene_file(tmp_path)
    ref = tmp_path / "ref"
    pdebact.run(pdebact.load_scene(scene), out=ref)

    out = tmp_path / "int"
    proc = _cli("run", str(scene), "--out", str(out))
    _wait_rows(out / "observables.csv", 4, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "pdebact resume" in err
    ck = np.load(out / "checkpoint.npz", allow_pickle=False)
    assert float(ck["t"]) < 12.0  # it really stopped early
    rows = len((out / "observables.csv").read_text().splitlines()) - 1
    assert rows < len(output_times(12.0, 0.5))

    res = subprocess.run(
        [sys.executable, "-m", "pdebact", "resume", str(out), "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    assert (out / "observables.csv").read_bytes() == (ref / "observables.csv").read_bytes()
    a = np.load(out / "checkpoint.npz", allow_pickle=False)
    b = np.load(ref / "checkpoint.npz", allow_pickle=False)
    np.testing.assert_array_equal(a["rho_b"], b["rho_b"])


@pytest.mark.slow
def test_sigkill_leaves_a_whole_checkpoint_that_resumes(tmp_path):
    scene = _scene_file(tmp_path, ckpt=0.5)
    ref = tmp_path / "ref"
    pdebact.run(pdebact.load_scene(scene), out=ref)

    out = tmp_path / "kill"
    proc = _cli("run", str(scene), "--out", str(out))
    _wait_rows(out / "observables.csv", 6, proc)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=60)
    # no temporary file is taken for a checkpoint, and the checkpoint reads whole
    assert not [p for p in out.iterdir() if p.name.endswith(".npz") and p.name != "checkpoint.npz"]
    with np.load(out / "checkpoint.npz", allow_pickle=False) as ck:
        assert set(ck.files) >= {"rho_b", "c", "t", "rng_state", "run_rows"}
    pdebact.resume(out)
    assert (out / "observables.csv").read_bytes() == (ref / "observables.csv").read_bytes()


def test_resume_refuses_non_runs_and_damaged_checkpoints(tmp_path):
    with pytest.raises(pdebact.SceneError, match="not a run folder"):
        pdebact.resume(tmp_path)
    out = tmp_path / "a"
    pdebact.run(pdebact.load_scene(_scene_file(tmp_path, t_end=1.0)), out=out)
    (out / "checkpoint.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(pdebact.SceneError, match="damaged"):
        pdebact.resume(out)
    proc = subprocess.run(
        [sys.executable, "-m", "pdebact", "resume", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and "checkpoint.npz" in proc.stderr


def test_output_folder_holding_a_run_is_refused(tmp_path):
    out = tmp_path / "a"
    pdebact.run(pdebact.load_scene(_scene_file(tmp_path, t_end=1.0)), out=out)
    with pytest.raises(pdebact.SceneError, match="already holds a run"):
        pdebact.run(pdebact.load_scene(_scene_file(tmp_path, t_end=1.0)), out=out)
    pdebact.run(pdebact.load_scene(_scene_file(tmp_path, t_end=1.0)), out=out, overwrite=True)
