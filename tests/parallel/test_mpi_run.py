"""A continuum run split over MPI ranks (``solver.backend = "petsc"``) and the keyed noise.

Everywhere: the refusals (one line, before any work), ``--solver petsc``, the keyed noise of a
serial run, and the rank bookkeeping of `pdebact.models.continuum.RankBlock` on in-process fake
ranks. Where FiPy's PETSc suite and a matching ``mpiexec`` exist (``PDEBACT_PETSC_PYTHON`` names
a Python that has petsc4py, or this Python has it; `.ci/run` builds one from Debian's
packages): real ``mpiexec -n 1`` and ``-n 2`` runs of ``pdebact run --solver petsc``, against
each other and against a serial FiPy run with the same keyed noise.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import pdebact
from pdebact.errors import SceneError
from pdebact.models.continuum import RankBlock, WholeGrid
from pdebact.parallel import comm as mpi
from tests.helpers import small_scene
from tests.parallel.mpi_prototype import partition
from tests.parallel.test_mpi import bits, run_ranks

ROOT = Path(__file__).resolve().parents[2]
NOISY = {
    "nutrient_diffusion": {"D": 0.1},
    "bacteria_diffusion": {"D_B": 5e-3},
    "growth": {"gamma": 1.0},
    "noise": {"mu": 0.05},
}


def keyed(**kw):
    eff = {**NOISY, "noise": {"mu": 0.05, "generator": "keyed"}}
    return small_scene(eff, n=24, C0=2.0, **kw)


# ----------------------------------------------------------------------------------------------
# refusals and the command line


def test_launched_ranks_reads_the_launchers_environment():
    assert mpi.launched_ranks({}) == 1
    assert mpi.launched_ranks({"OMPI_COMM_WORLD_SIZE": "4"}) == 4
    assert mpi.launched_ranks({"PMI_SIZE": "3"}) == 3
    assert mpi.launched_ranks({"PMI_SIZE": "x"}) == 1
    # ranks on this machine: the launcher's local count, else all of them
    env = {"OMPI_COMM_WORLD_SIZE": "8", "OMPI_COMM_WORLD_LOCAL_SIZE": "4"}
    assert mpi.launched_ranks_here(env) == 4
    assert mpi.launched_ranks_here({"PMI_SIZE": "6", "MPI_LOCALNRANKS": "2"}) == 2
    assert mpi.launched_ranks_here({"PMI_SIZE": "6"}) == 6
    assert mpi.launched_ranks_here({}) == 1


def test_a_rank_of_several_without_petsc_is_refused(tmp_path, monkeypatch, capsys):
    from pdebact.cli import main

    monkeypatch.setenv("PMI_SIZE", "2")
    out = tmp_path / "run"
    assert main(["run", "fisher-front", "--out", str(out), "--no-progress"]) == 2
    assert "solver.backend: this process is one of 2 MPI ranks" in capsys.readouterr().err
    assert not out.exists()
    assert main(["resume", str(out)]) == 2  # not a run: refused as before


def test_petsc_backend_needs_petsc4py_keyed_noise_and_a_continuum_scene(tmp_path):
    with pytest.raises(SceneError, match=r"effects\.noise\.generator: must be \"keyed\""):
        small_scene(NOISY, n=8, **{"solver.backend": "petsc"})
    sc = keyed(**{"solver.backend": "petsc"})  # a valid scene, wherever it is read
    assert sc.solver.backend == "petsc"
    with pytest.raises(SceneError, match=r"solver\.backend: .*agent scenes run in one process"):
        pdebact.load_scene("agents-line", overrides=['solver.backend="petsc"'])
    out = tmp_path / "run"
    if importlib.util.find_spec("petsc4py") is None:  # asked when a run starts, before any file
        cmd = [sys.executable, "-m", "pdebact", "run", "fisher-front", "--solver", "petsc"]
        p = subprocess.run([*cmd, "--out", str(out)], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2
        assert p.stderr.startswith('pdebact: error: solver.backend: "petsc" needs petsc4py')
        assert not out.exists()
    if "fipy" in sys.modules and "petsc" not in str(sys.modules["fipy"].solvers.solver_suite):
        with pytest.raises(SceneError, match=r"imported with its 'scipy' suite in this process"):
            pdebact.run(sc, out=out)  # FiPy's suite cannot change once chosen
        assert not out.exists()


def test_cli_solver_petsc_also_keys_the_noise(tmp_path):
    from pdebact.cli import _scene_for_run

    ns = argparse.Namespace(scene="snb-front", overrides=["scene.t_end=4"], solver="petsc")
    sc = _scene_for_run(ns)
    assert sc.solver.backend == "petsc" and sc.effects.noise.generator == "keyed"
    assert sc.t_end == 4.0
    ns = argparse.Namespace(scene="fisher-front", overrides=[], solver="fipy")
    assert _scene_for_run(ns).solver.backend == "fipy"
    # a scene file that asks for petsc with the sequential noise: --solver petsc keys it
    path = tmp_path / "p.toml"
    text = small_scene(NOISY, n=8).to_toml()
    path.write_text(text.replace('backend = "auto"', 'backend = "petsc"'))
    assert 'backend = "petsc"' in path.read_text()
    ns = argparse.Namespace(scene=str(path), overrides=[], solver="petsc")
    assert _scene_for_run(ns).effects.noise.generator == "keyed"


def test_scene_errors_survive_pickling():
    import pickle

    e = pickle.loads(pickle.dumps(SceneError("domain.nx", "must be positive")))
    assert (e.key, e.reason, str(e)) == (
        "domain.nx",
        "must be positive",
        "domain.nx: must be positive",
    )


# ----------------------------------------------------------------------------------------------
# keyed noise in a serial run


def _steps(model, n, dt=0.05):
    for _ in range(n):
        model.step(dt)
    return model


def test_keyed_noise_same_seed_same_run_and_not_the_sequential_numbers():
    a = _steps(pdebact.build(keyed()), 4)
    b = _steps(pdebact.build(keyed()), 4)
    np.testing.assert_array_equal(bits(a.rho_b), bits(b.rho_b))
    seq = _steps(pdebact.build(small_scene(NOISY, n=24, C0=2.0)), 4)
    assert not np.array_equal(a.rho_b, seq.rho_b)
    other = _steps(pdebact.build(keyed(**{"scene.seed": 6})), 4)
    assert not np.array_equal(a.rho_b, other.rho_b)
    m0 = (seq.rho_b + seq.c).sum()
    assert abs((a.rho_b + a.c).sum() - m0) <= 1e-13 * m0 and a.rho_b.min() >= 0


def test_keyed_noise_spectral_and_fipy_take_the_same_step():
    kw = {"solver.tolerance": 1e-12}
    ref = _steps(pdebact.build(keyed(**kw, **{"solver.backend": "fipy"})), 1)
    fast = _steps(pdebact.build(keyed(**kw, **{"solver.backend": "spectral"})), 1)
    np.testing.assert_allclose(fast.rho_b, ref.rho_b, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(fast.c, ref.c, rtol=1e-9, atol=1e-12)


def test_keyed_noise_checkpoint_restores_bit_for_bit():
    a = _steps(pdebact.build(keyed()), 3)
    arrays = a.checkpoint_arrays()
    assert str(arrays["rng_state"]) == ""  # the key and the step count are the whole state
    b = pdebact.build(keyed())
    b.restore(arrays)
    _steps(a, 2)
    _steps(b, 2)
    np.testing.assert_array_equal(bits(a.rho_b), bits(b.rho_b))
    np.testing.assert_array_equal(bits(a.c), bits(b.c))


# ----------------------------------------------------------------------------------------------
# the rank bookkeeping, on fake ranks


def _slabs(ny, nx, nprocs):
    """FiPy's Grid2D split: owned rows per rank, plus up to two ghost rows on each side."""
    out = []
    for part in partition(ny, nx, nprocs, scheme="fipy"):
        lo, hi = max(part.start - 2, 0), min(part.stop + 2, ny)
        gids = np.arange(lo * nx, hi * nx, dtype=np.int64)
        owned = slice((part.start - lo) * nx, (part.stop - lo) * nx)
        out.append((gids, owned))
    return out


@pytest.mark.parametrize("nprocs", [1, 2, 3])
def test_rank_blocks_compute_the_whole_grid_step(nprocs):
    ny, nx = 11, 5
    rng = np.random.default_rng(3)
    f0 = rng.normal(1.0, 1.0, ny * nx)  # some negative values to clip
    w0 = rng.random(ny * nx)
    k, wscale, dt = 1.0 + 1e-3, 0.05, 0.05

    whole = WholeGrid()
    f2 = f0.copy()
    want_raw2, want_clip2 = whole.raw_and_clip_sum(f2)  # time_order = 2's restore
    f, gain = f0.copy(), np.zeros_like(f0)
    want_clip = whole.clip_sum(f, w0, wscale)
    want_gain = whole.scale_gain(f, k, w0, wscale, gain, dt)
    want_total = whole.total(f)
    slabs = _slabs(ny, nx, nprocs)

    def fn(comm):
        gids, owned = slabs[comm.rank]
        blk = RankBlock(comm, gids, owned)
        fl, wl, gl = f0[gids].copy(), w0[gids].copy(), np.zeros(gids.size)
        f2l = f0[gids].copy()
        sums2 = blk.raw_and_clip_sum(f2l)
        # one rank's negative entry is seen by all (SDIRK2's fallback decision is collective)
        neg = (blk.any_negative(-1.0 if comm.rank == 0 else 0.0), blk.any_negative(0.0),
               blk.maximum(f0[gids]))  # fmt: skip
        clip = blk.clip_sum(fl, wl, wscale)
        g = blk.scale_gain(fl, k, wl, wscale, gl, dt)
        out = clip, g, blk.total(fl), fl, gl, blk.gather(fl, ny * nx), blk.allgather(gl, ny * nx)
        return (*out, sums2, f2l, neg)

    results = run_ranks(nprocs, fn)
    for rank, (clip, g, total, fl, gl, gathered, allg, sums2, f2l, neg) in enumerate(results):
        gids = slabs[rank][0]
        assert sums2 == pytest.approx((want_raw2, want_clip2), rel=1e-14)
        np.testing.assert_array_equal(bits(f2l), bits(f2[gids]))
        assert neg == (True, False, f0.max())
        # totals: sums over owned cells, in another order (round-off)
        assert clip == pytest.approx(want_clip, rel=1e-14)
        assert g == pytest.approx(want_gain, rel=1e-14)
        assert total == pytest.approx(want_total, rel=1e-14)
        # elementwise results on every local cell, ghosts included: the same numbers
        np.testing.assert_array_equal(bits(fl), bits(f[gids]))
        np.testing.assert_array_equal(bits(gl), bits(gain[gids]))
        np.testing.assert_array_equal(bits(allg), bits(gain))
        if rank == 0:
            np.testing.assert_array_equal(bits(gathered), bits(f))
        else:
            assert gathered is None


# ----------------------------------------------------------------------------------------------
# real partitioned runs (FiPy's PETSc suite under mpiexec)


def _petsc_python() -> tuple[str, bool]:
    """(python, required): PDEBACT_PETSC_PYTHON (required to work), or this Python if it has
    petsc4py; otherwise skip."""
    named = os.environ.get("PDEBACT_PETSC_PYTHON")
    if named:
        return named, True
    if importlib.util.find_spec("petsc4py") is not None:
        return sys.executable, False
    pytest.skip("no Python with petsc4py (set PDEBACT_PETSC_PYTHON; see docs/scale-out.md)")


def _petsc_env() -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
        OMPI_MCA_rmaps_base_oversubscribe="1", NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
        PYTHONPATH=str(ROOT), MPLBACKEND="Agg",
    )  # fmt: skip
    env.pop("FIPY_SOLVERS", None)
    env.pop("PMI_SIZE", None)
    debian = "/usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real"
    if "PETSC_DIR" not in env and Path(debian).is_dir():
        env["PETSC_DIR"] = debian  # Debian's petsc4py.pth looks there
    return env


def _launcher(python: str, env, required: bool) -> str:
    """The mpiexec that starts 2 ranks of ``python`` (PDEBACT_PETSC_MPIEXEC, the one next to it,
    Debian's, or PATH's)."""
    tried = [os.environ.get("PDEBACT_PETSC_MPIEXEC"), str(Path(python).parent / "mpiexec"),
             "/usr/bin/mpiexec", shutil.which("mpiexec")]  # fmt: skip
    probe = "from mpi4py import MPI; c = MPI.COMM_WORLD; c.rank or print(c.Get_size())"
    for exe in [t for t in tried if t and Path(t).exists()]:
        p = subprocess.run([exe, "-n", "2", python, "-c", probe], capture_output=True, text=True,
                           timeout=120, env=env)  # fmt: skip
        if p.returncode == 0 and p.stdout.split() == ["2"]:
            return exe
    if required:
        pytest.fail(f"no mpiexec of {tried} starts 2 ranks of {python}")
    pytest.skip(f"no mpiexec starts 2 ranks of {python}")


@pytest.fixture(scope="module")
def petsc():
    python, required = _petsc_python()
    env = _petsc_env()
    return python, _launcher(python, env, required), env


SMALL = ["snb-front", "--set", "domain.nx=32", "--set", "domain.ny=40", "--set", "domain.Lx=1.25",
         "--set", "domain.Ly=1.5", "--set", "initial.b=0.4", "--set", "output.every=0.5",
         "--set", "output.vtk=true", "--set", "output.png=false",
         "--set", "output.checkpoint_every=1", "--no-progress"]  # fmt: skip


def _run(petsc, ranks, out, *args):
    python, mpiexec, env = petsc
    cmd = [python, "-m", "pdebact", *args, "--out", str(out)]
    if ranks:
        cmd = [mpiexec, "-n", str(ranks), *cmd]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, cwd=out.parent)
    assert p.returncode == 0, p.stderr[-3000:]
    return p


def _fields(out):
    with np.load(out / "checkpoint.npz") as f:
        return f["rho_b"].copy(), f["c"].copy(), int(f["steps"])


@pytest.mark.slow
def test_partitioned_run_does_not_depend_on_the_ranks(tmp_path, petsc):
    run = ["run", *SMALL, "--set", "scene.t_end=3"]
    p2 = _run(petsc, 2, tmp_path / "p2", *run, "--solver", "petsc")
    assert p2.stdout.count("wrote") == 1  # one summary, from rank 0
    _run(petsc, 1, tmp_path / "p1", *run, "--solver", "petsc")
    serial = ["--set", 'solver.backend="fipy"', "--set", 'effects.noise.generator="keyed"']
    _run(petsc, 0, tmp_path / "s", *run, *serial)
    meta = json.loads((tmp_path / "p2" / "run.json").read_text())
    assert meta["mpi_ranks"] == 2 and meta["solver"]["backend"] == "petsc"
    assert "PETSc" in meta["solver"]["linear_solver"]
    assert json.loads((tmp_path / "s" / "run.json").read_text())["mpi_ranks"] == 1

    # CG to 1e-10 of the initial residual: the runs agree to that, not bit for bit
    rb2, c2, n2 = _fields(tmp_path / "p2")
    for other in ("p1", "s"):
        rb, c, n = _fields(tmp_path / other)
        assert n == n2 == 60
        np.testing.assert_allclose(rb2, rb, rtol=0, atol=1e-8)
        np.testing.assert_allclose(c2, c, rtol=0, atol=1e-8)
    rows = [np.loadtxt(tmp_path / d / "observables.csv", delimiter=",", skiprows=1)
            for d in ("p2", "p1", "s")]  # fmt: skip
    assert rows[0].shape == (7, 6)
    for r in rows[1:]:
        np.testing.assert_allclose(rows[0], r, rtol=1e-7, atol=1e-9)
    assert rows[0][-1, 5] == pytest.approx(rows[0][0, 5], rel=1e-12)  # mass conserved

    # the VTK series of the whole grid, written by rank 0 alone
    import meshio

    last = sorted((tmp_path / "p2" / "fields").glob("*.vtu"))
    assert len(last) == 7
    a = meshio.read(last[-1])
    b = meshio.read(sorted((tmp_path / "s" / "fields").glob("*.vtu"))[-1])
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.cells[0].data, b.cells[0].data)
    np.testing.assert_allclose(a.cell_data["rho_B"][0], rb2, rtol=0, atol=1e-15)


@pytest.mark.slow
def test_partitioned_second_order_noisy_run_equals_the_serial_one(tmp_path, petsc):
    """sNB at solver.time_order = 2 (noise half steps keyed by 2 × step and 2 × step + 1, the
    nutrient by MPRK22) on 2 ranks against the serial FiPy run with the same keyed noise."""
    run = ["run", *SMALL, "--set", "scene.t_end=2", "--set", "solver.time_order=2"]
    _run(petsc, 2, tmp_path / "p2", *run, "--solver", "petsc")
    serial = ["--set", 'solver.backend="fipy"', "--set", 'effects.noise.generator="keyed"']
    _run(petsc, 0, tmp_path / "s", *run, *serial)
    rb2, c2, _ = _fields(tmp_path / "p2")
    rb, c, _ = _fields(tmp_path / "s")
    np.testing.assert_allclose(rb2, rb, rtol=0, atol=1e-8)  # CG to 1e-10, as above
    np.testing.assert_allclose(c2, c, rtol=0, atol=1e-8)
    stats = json.loads((tmp_path / "p2" / "run.json").read_text())["solver"]["stats"]
    assert stats["c"]["positivity_fallbacks"] > 0  # the noisy nutrient took MPRK22


@pytest.mark.slow
def test_partitioned_resume_continues_bit_for_bit(tmp_path, petsc):
    """A P = 2 run to t = 1.5, extended to 3 by `pdebact resume` on 2 ranks, equals a P = 2 run
    to 3 bit for bit; resumed on 1 rank instead, it agrees to the solver tolerance."""
    args = [*SMALL, "--solver", "petsc"]
    _run(petsc, 2, tmp_path / "full", "run", *args, "--set", "scene.t_end=3")
    python, mpiexec, env = petsc
    for ranks in (2, 1):
        part = tmp_path / f"part{ranks}"
        _run(petsc, 2, part, "run", *args, "--set", "scene.t_end=1.5")
        text = (part / "scene.toml").read_text()
        assert "t_end = 1.5\n" in text
        (part / "scene.toml").write_text(text.replace("t_end = 1.5\n", "t_end = 3.0\n"))
        cmd = [mpiexec, "-n", str(ranks), python, "-m", "pdebact", "resume", str(part)]
        res = subprocess.run([*cmd, "--no-progress"], capture_output=True, text=True,
                             timeout=600, env=env)  # fmt: skip
        assert res.returncode == 0, res.stderr[-3000:]
        full = tmp_path / "full" / "observables.csv"
        if ranks == 2:
            assert (part / "observables.csv").read_bytes() == full.read_bytes()
            for x, y in zip(_fields(part)[:2], _fields(tmp_path / "full")[:2], strict=True):
                np.testing.assert_array_equal(bits(x), bits(y))
        else:
            a = np.loadtxt(part / "observables.csv", delimiter=",", skiprows=1)
            np.testing.assert_allclose(a, np.loadtxt(full, delimiter=",", skiprows=1),
                                       rtol=1e-7, atol=1e-9)  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("order", [1, 2])
def test_partitioned_mean_field_lu_run(tmp_path, petsc, order):
    """NB without noise: PETSc's LU on 2 ranks against SciPy's LU in one process, at both time
    orders (the second order's stages, fall-backs and restores run on the ranks' blocks)."""
    base = ["run", "fisher-front", "--set", "domain.ny=60", "--set", "domain.Ly=3",
            "--set", "scene.t_end=4", "--set", "output.every=1", "--set", "output.png=false",
            "--set", f"solver.time_order={order}", "--no-progress"]  # fmt: skip
    _run(petsc, 2, tmp_path / "p2", *base, "--solver", "petsc")
    _run(petsc, 0, tmp_path / "s", *base, "--solver", "fipy")
    rb2, c2, _ = _fields(tmp_path / "p2")
    rb, c, _ = _fields(tmp_path / "s")
    np.testing.assert_allclose(rb2, rb, rtol=1e-9, atol=1e-13)
    np.testing.assert_allclose(c2, c, rtol=1e-9, atol=1e-13)


@pytest.mark.slow
def test_mpi_check_fipy_petsc_two_ranks_agree(tmp_path, petsc):
    """`python tests/parallel/mpi_prototype.py --fipy`: a FiPy PETSc solve + keyed noise on 2 ranks
    equals 1 rank to the solver tolerance (1e-14)."""
    python, mpiexec, env = petsc
    env = {**env, "FIPY_SOLVERS": "petsc"}
    got = []
    for nprocs in (1, 2):
        out = tmp_path / f"f{nprocs}.npz"
        args = ["--fipy", "--ny", "21", "--nx", "13", "--steps", "4", "--seed", "5"]
        cmd = [
            mpiexec,
            "-n",
            str(nprocs),
            python,
            str(Path(__file__).with_name("mpi_prototype.py")),
            *args,
        ]
        cmd += ["--out", str(out)]
        subprocess.run(cmd, check=True, timeout=300, env=env, cwd=tmp_path)
        with np.load(out) as f:
            assert int(f["nprocs"]) == nprocs
            got.append((f["rho_b"].copy(), f["c"].copy()))
    np.testing.assert_allclose(got[1][0], got[0][0], rtol=0, atol=1e-10)
    np.testing.assert_allclose(got[1][1], got[0][1], rtol=0, atol=1e-10)
