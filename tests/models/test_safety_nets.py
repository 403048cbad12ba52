"""Every safety net catches the fault it is for, ends the run as documented, and loses nothing.

Faults injected: a linear solver forced to stop early (spectral PCG and FiPy CG), a solve that
claims a tighter tolerance than it met (the mass fix-up's budget), a NaN in a field, drift of the
total mass across a resume, and a SIGKILL between the checkpoint's write and its rename. Each
ends with exit status 3 (or the kill), the last good checkpoint kept, and ``pdebact resume``
(once the fault is gone) gives the same observables as a run that never failed.
"""

from __future__ import annotations

import dataclasses
import math
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import pdebact
from pdebact import cli
from pdebact.errors import DivergenceError, SolverError
from pdebact.models import continuum
from pdebact.solvers.spectral import SpectralEquation
from tests.helpers import assert_raw_conservation, small_scene

ROOT = Path(__file__).resolve().parents[2]

SNB = {
    "nutrient_diffusion": {"D": 0.1},
    "bacteria_diffusion": {"D_B": 5e-4},
    "growth": {"gamma": 1.0},
    "noise": {"mu": 0.05},
}
OUT = {"output.every": 0.25, "output.checkpoint_every": 0.25, "output.png": False}


def _scene(tmp_path: Path, **over) -> Path:
    sc = small_scene(SNB, n=16, t_end=2.0, **{**OUT, **over})
    path = tmp_path / "s.toml"
    path.write_text(sc.to_toml())
    return path


def _reference(tmp_path: Path, scene: Path) -> bytes:
    ref = tmp_path / "ref"
    pdebact.run(pdebact.load_scene(scene), out=ref)
    return (ref / "observables.csv").read_bytes()


def _run_cli(capsys, *args) -> tuple[int, str]:
    code = cli.main([*args, "--no-progress"])
    return code, capsys.readouterr().err


def _fault_after(monkeypatch, t_fault: float, fault) -> None:
    """Call ``fault(model)`` after every step that ends past ``t_fault``."""
    real = continuum.ContinuumModel.step

    def step(self, dt):
        real(self, dt)
        if self.t > t_fault:
            fault(self)

    monkeypatch.setattr(continuum.ContinuumModel, "step", step)


def _poisoned_run(tmp_path: Path, monkeypatch, capsys, scene: Path, t_fault: float):
    """Run ``scene`` from the CLI with one ρ_B cell set to NaN after every step past
    ``t_fault``; returns the exit status, stderr and the run folder."""

    def poison(model):
        model._rb[37] = math.nan

    _fault_after(monkeypatch, t_fault, poison)
    out = tmp_path / "r"
    code, err = _run_cli(capsys, "run", str(scene), "--out", str(out))
    return code, err, out


def _kept_and_resumed(out: Path, ref_csv: bytes, t_kept: float) -> None:
    """The checkpoint is the last good state; resuming (fault gone) loses nothing."""
    with np.load(out / "checkpoint.npz", allow_pickle=False) as ck:
        assert float(ck["t"]) == t_kept
        assert np.isfinite(ck["rho_b"]).all() and np.isfinite(ck["c"]).all()
    pdebact.resume(out)
    assert (out / "observables.csv").read_bytes() == ref_csv


# ------------------------------------------------------------------ a solver stopped early


@pytest.mark.parametrize("backend", ["spectral", "fipy"])
def test_solver_stopped_early_ends_the_run_with_exit_3(tmp_path, monkeypatch, capsys, backend):
    scene = _scene(tmp_path, **{"solver.backend": backend, "solver.method": "cg"})
    ref = _reference(tmp_path, scene)

    def starve(model):  # the nutrient's CG may take one iteration from now on
        eq = model.equations["c"]
        if backend == "spectral":
            eq.max_iterations = 1
        else:
            eq.equation._solver.iterations = 1

    _fault_after(monkeypatch, 1.1, starve)
    out = tmp_path / "r"
    code, err = _run_cli(capsys, "run", str(scene), "--out", str(out))
    assert code == 3
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    msg = lines[0]
    assert msg.startswith("pdebact: diverged: the c solve did not converge")
    assert "residual" in msg and "of the initial after 1 iterations" in msg
    assert "solver.max_iterations" in msg and "at t = 1.1" in msg
    assert msg.endswith("(the last good checkpoint, at t = 1, is kept)")
    monkeypatch.undo()
    _kept_and_resumed(out, ref, 1.0)


def test_a_failure_before_the_first_checkpoint_says_none_is_kept(tmp_path, monkeypatch, capsys):
    scene = _scene(tmp_path, **{"output.checkpoint_every": 1.0})
    code, err, out = _poisoned_run(tmp_path, monkeypatch, capsys, scene, 0.3)
    assert code == 3
    assert err.strip().endswith("(no checkpoint had been written yet)"), err
    assert not (out / "checkpoint.npz").exists()


def test_pcg_limit_is_a_solver_error_not_a_traceback():
    """The spectral PCG at its iteration limit raises `SolverError` (the runner's exit 3), with
    the equation's name and its residual, and reports itself not converged."""
    grid = continuum.fvm.rectangle(1.0, 1.0, 32, 32)
    rho = np.random.default_rng(0).random(grid.n_cells)
    eq = SpectralEquation(grid, 0.1, sink=lambda: 50.0 * rho, max_iterations=2, name="c")
    with pytest.raises(SolverError, match="the c solve did not converge") as info:
        eq.solve(np.ones(grid.n_cells), 0.05)
    rep = info.value.report
    assert not rep.converged and rep.iterations == 2 and rep.residual > eq.tolerance
    assert eq.stats.unconverged == 1 and isinstance(info.value, DivergenceError)


# ------------------------------------------------------------------ the mass fix-up's budget


def _lying_pcg(monkeypatch, loose: float) -> None:
    """The spectral PCG stops at ``loose`` but reports the scene's tolerance."""
    real = SpectralEquation._pcg

    def pcg(self, x, b, diag, cx, cy):
        strict, self.tolerance = self.tolerance, loose
        try:
            out = real(self, x, b, diag, cx, cy)
        finally:
            self.tolerance = strict
        r = self.report
        self.report = dataclasses.replace(r, allowed=r.allowed * strict / loose)
        return out

    monkeypatch.setattr(SpectralEquation, "_pcg", pcg)


def test_loosened_solve_fails_the_conservation_check_and_stops_the_run(monkeypatch):
    sc = small_scene(SNB, n=32, t_end=3.0, dt=0.1, C0=2.0, **{"solver.method": "cg"})
    m = pdebact.build(sc)
    for _ in range(3):  # honest: every raw error within budget
        m.step(0.1)
        assert_raw_conservation(m)
    _lying_pcg(monkeypatch, 1e-3)
    with pytest.raises(SolverError, match="more than its residual allows") as info:
        m.step(0.1)  # the run stops at the first loosened solve
    assert "the c solve left its total off by" in str(info.value)
    assert m.fixup.stats["c"]["max_budget_used"] > 1.0
    with pytest.raises(AssertionError):  # and the conservation check fails on it
        assert_raw_conservation(m)


# ------------------------------------------------------------------ a NaN in a field


def test_nan_in_a_field_ends_the_run_and_nothing_is_lost(tmp_path, monkeypatch, capsys):
    scene = _scene(tmp_path)
    ref = _reference(tmp_path, scene)
    code, err, out = _poisoned_run(tmp_path, monkeypatch, capsys, scene, 1.1)
    assert code == 3
    assert len(err.strip().splitlines()) == 1
    assert "diverged: rho_B is not finite in 1 cells" in err and "t = 1.1" in err
    monkeypatch.undo()
    _kept_and_resumed(out, ref, 1.0)


# ------------------------------------------------------------------ the guard across a resume


def test_guard_reference_survives_a_resume(tmp_path):
    """The mass is compared with the run's first state, not the resumed one: a checkpoint
    whose fields drifted by 1e-8 (relative) is caught after the resume."""
    scene = pdebact.load_scene(_scene(tmp_path, **{"scene.t_end": 1.0}))
    out = tmp_path / "r"
    r = pdebact.run(scene, out=out)
    with np.load(out / "checkpoint.npz", allow_pickle=False) as ck:
        arrays = {k: ck[k] for k in ck.files}
    m0 = r.observables["mass_total"][0] / r.model.grid.cell_volume  # the guard sums cells
    assert float(arrays["guard"]) == pytest.approx(m0, rel=1e-12)
    # continue to t = 2 from a checkpoint whose bacteria are scaled by 1 + 1e-8 (a drift)
    t_end = pdebact.load_scene(_scene(tmp_path, **{"scene.t_end": 2.0}))
    (out / "scene.toml").write_text(t_end.to_toml())
    arrays["rho_b"] = arrays["rho_b"] * (1 + 1e-8)
    with open(out / "checkpoint.npz", "wb") as fh:
        np.savez(fh, **arrays)
    with pytest.raises(DivergenceError, match="total mass changed"):
        pdebact.resume(out)


# ------------------------------------------------------------------ SIGKILL inside the rename

KILLER = """
import os, signal, sys
real = os.replace
seen = []

def replace(src, dst):  # the third checkpoint: killed after it is written, before the rename
    if str(dst).endswith("checkpoint.npz"):
        seen.append(dst)
        if len(seen) == 3:
            os.kill(os.getpid(), signal.SIGKILL)
    return real(src, dst)

os.replace = replace
import pdebact
pdebact.run(pdebact.load_scene(sys.argv[1]), out=sys.argv[2])
"""


@pytest.mark.slow
def test_sigkill_between_checkpoint_write_and_rename(tmp_path):
    scene = _scene(tmp_path)
    ref = _reference(tmp_path, scene)
    out = tmp_path / "r"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(KILLER), str(scene), str(out)],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    temps = [p for p in out.iterdir() if p.name.startswith(".checkpoint.npz.")]
    assert len(temps) == 1  # the new checkpoint, written whole, never renamed
    with np.load(temps[0], allow_pickle=False) as new:
        assert float(new["t"]) == 0.75
    # the checkpoint in place is the previous one, whole; the CSV holds at least its rows
    with np.load(out / "checkpoint.npz", allow_pickle=False) as ck:
        assert float(ck["t"]) == 0.5
        rows = int(ck["run_rows"])
    assert len((out / "observables.csv").read_text().splitlines()) >= rows + 1
    pdebact.resume(out)
    assert (out / "observables.csv").read_bytes() == ref
    assert not [p for p in out.iterdir() if p.name.endswith(".tmp")]  # cleaned on resume


# ------------------------------------------------------------------ durable files


def test_every_file_a_resume_needs_is_fsynced(tmp_path, monkeypatch):
    from pdebact.io import writers

    synced: list[str] = []
    real = os.fsync

    def fsync(fd):
        synced.append(os.readlink(f"/proc/self/fd/{fd}"))
        real(fd)

    monkeypatch.setattr(writers.os, "fsync", fsync)
    scene = pdebact.load_scene(_scene(tmp_path, **{"scene.t_end": 0.5, "output.vtk": True}))
    out = tmp_path / "r"
    pdebact.run(scene, out=out)
    names = {Path(p).name for p in synced}
    for stem in ("scene.toml", "checkpoint.npz", "fields.pvd"):
        assert any(n.startswith(f".{stem}.") for n in names), (stem, names)  # before the rename
    assert "observables.csv" in names  # its rows, before each checkpoint that counts them
    assert str(out.resolve()) in {str(Path(p)) for p in synced}  # the renames themselves


def test_csv_is_closed_when_the_first_sample_fails(tmp_path, monkeypatch):
    from pdebact.io import writers
    from pdebact.runs import runner

    closed = []
    real_close = writers.CsvWriter.close
    monkeypatch.setattr(writers.CsvWriter, "close", lambda self: closed.append(real_close(self)))

    def broken(self, resume=False):
        raise OSError("disk full")

    monkeypatch.setattr(runner._Run, "open_writers", broken)
    with pytest.raises(OSError, match="disk full"):
        pdebact.run(pdebact.load_scene(_scene(tmp_path)), out=tmp_path / "r")
    assert closed
