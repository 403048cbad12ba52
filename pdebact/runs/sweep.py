"""Sweeps and ensembles: many ordinary runs of one scene, executed through Dask distributed.

A sweep is the product of the values of some scene keys (``vary``) times ``ensemble`` noise
seeds. Every member is an ordinary run folder (``scene.toml``, ``observables.csv``,
``checkpoint.npz``, ``run.json``) under one sweep folder, so ``pdebact resume`` and every tool
that reads a run also read a member. The sweep folder holds::

    OUT/
      sweep.json       base scene (TOML text), vary, ensemble, seeds, status of every member
      members.csv      folder -> point, ensemble index, seed, varied values
      p000_e00/ ...    one run folder per member: point p, ensemble index e
      summary.csv      per point and output time: mean and standard error of each observable
      asymptotic.csv   per point: mean and standard error of the asymptotic speed and final
                       roughness (of the area radius and σ_r for a radial colony)
      sweep.png        the plot of a run's observables.png, mean ± SE against t, one curve
                       per point, with the theory's reference lines

Seeds
-----
Member ``(p, e)`` has the seed ``member_seeds(scene.seed, ensemble)[e]``, an integer drawn from
the ``e``-th child of ``numpy.random.SeedSequence(scene.seed).spawn(...)``; it does not depend
on the worker count, the order in which members run, or the size of the ensemble (growing the
ensemble from 10 to 20 keeps the first 10 members). The seeds are *shared by all parameter
points* (common random numbers): member ``e`` of every point starts its noise from the same
stream. Each point's mean and standard error are unaffected (its members are independent of
each other), but two points are correlated through their shared seeds, which usually makes the
*difference* between points less noisy; compare points member by member (paired) if a test of
a difference needs independent samples. A varied key that changes the grid or the time step
moves the random numbers to other cells and steps, so the correlation is weaker there.

Laptop
------
The default is an embedded `distributed.LocalCluster` (worker processes, one thread each,
nothing to start)::

    pdebact sweep snb-front --vary initial.C0=0.5,1,2 --ensemble 8 --workers 2 --out sw

    >>> import pdebact
    >>> from pdebact.runs.sweep import sweep
    >>> res = sweep(pdebact.load_scene("snb-front"), {"initial.C0": [0.5, 1, 2]},
    ...             ensemble=8, out="sw", workers=2)              # doctest: +SKIP

A Python script that starts the local cluster needs an ``if __name__ == "__main__":`` guard:
the worker processes are started with ``spawn`` and import the main module again.
``workers=0`` (``--workers 0``) runs the members one after the other in this process, without
Dask.

Cluster
-------
The same sweep against a running Dask scheduler::

    dask scheduler                          # prints tcp://HOST:8786
    dask worker tcp://HOST:8786 --nthreads 1 --nworkers 4    # on every machine
    pdebact sweep snb-front --vary initial.C0=0.5,1,2 --ensemble 8 \\
        --scheduler tcp://HOST:8786 --out /shared/sw

or ``--scheduler PATH`` of the file written by ``dask scheduler --scheduler-file PATH``, or,
from Python, any
`distributed.Client` (e.g. of a ``dask_jobqueue.SLURMCluster``) passed as ``client=``. The
workers need pdebact installed and must see the sweep folder at the same absolute path (a
shared file system): they write the member folders themselves; this process writes only
``sweep.json``, ``members.csv`` and the summaries.

Reruns
------
Running the same sweep again into the same folder skips the finished members (those with a
``run.json``), resumes members that hold a checkpoint but no ``run.json`` (a killed worker, an
interrupted sweep) and runs the failed and missing ones again. A folder that holds a different
sweep (other base scene or other ``vary``) is refused.

One domain larger than a machine (MPI) is not a sweep; see ``docs/scale-out.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import itertools
import json
import math
import os
import socket
import sys
import time
import tomllib
import traceback
import uuid
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SceneError
from ..io.writers import atomic_write_text, format_value, progress_bar, read_csv
from ..scene.schema import Scene, load_scene, parse_override, scene_from_dict
from .runner import CHECKPOINT, RunInterrupted, resume, run

__all__ = [
    "Member",
    "SweepResult",
    "add_parser",
    "aggregate",
    "asymptotic_speed",
    "main",
    "member_seeds",
    "parse_vary",
    "plan",
    "run_member",
    "sweep",
]

SWEEP_JSON = "sweep.json"
MEMBERS_CSV = "members.csv"
SUMMARY_CSV = "summary.csv"
ASYMPTOTIC_CSV = "asymptotic.csv"
PLOT_PNG = "sweep.png"
LOCK = ".sweep.lock"
FORMAT = 1  # version of sweep.json

#: environment of embedded worker processes: one thread each (on a 2-core machine, threads
#: beyond the cores slow every worker down)
WORKER_ENV = {
    "OPENBLAS_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "NUMBA_NUM_THREADS": "1",
}


# --------------------------------------------------------------------------- members


@dataclass
class Member:
    """One run of a sweep: parameter point ``point``, ensemble index ``index``.

    Attributes
    ----------
    name : str
        Folder name inside the sweep folder, ``p{point:03d}_e{index:02d}``.
    point, index : int
        Index of the parameter point (in the order of the product of ``vary``) and of the seed.
    seed : int
        The member's ``scene.seed``.
    values : dict
        The varied keys and their values at this point.
    scene : Scene
        The member's validated scene (base scene, varied values, seed).
    path : Path or None
        The member's run folder (absolute), once the sweep folder is known.
    status : str
        ``"finished"``, ``"failed"`` or ``"pending"``.
    error : str or None
        One line, ``"ExceptionType: message"``, for a failed member.
    ran : bool
        Whether this call ran (or resumed) the member; ``False`` for a member skipped because
        it had finished before.
    info : dict
        What the worker reported (wall time, whether it resumed, host, traceback of a failure).
    asymptotic_speed, final_roughness : float
        Filled in by the aggregation for a finished member (``nan`` otherwise).
    """

    name: str
    point: int
    index: int
    seed: int
    values: dict[str, Any]
    scene: Scene
    path: Path | None = None
    status: str = "pending"
    error: str | None = None
    ran: bool = False
    info: dict[str, Any] = field(default_factory=dict)
    asymptotic_speed: float = math.nan
    final_roughness: float = math.nan


@dataclass
class SweepResult:
    """What a sweep returns.

    Attributes
    ----------
    out : Path
        The sweep folder.
    scene : Scene
        The base scene.
    vary : dict of str to list
        The varied keys and their values, in the order of the product.
    ensemble : int
        Members per parameter point.
    seeds : list of int
        The member seed of each ensemble index (shared by all points).
    members : list of Member
        Every member, point-major (``p000_e00, p000_e01, …, p001_e00, …``).
    summary : dict of str to ndarray
        The columns of ``summary.csv``: the varied keys, ``t``, ``n`` and ``<col>_mean``,
        ``<col>_se`` for every observable column.
    asymptotic : dict of str to ndarray
        The columns of ``asymptotic.csv``: the varied keys, ``n``, ``asymptotic_speed_mean``,
        ``asymptotic_speed_se``, ``final_roughness_mean``, ``final_roughness_se``.
    paths : dict of str to Path
        ``sweep_json``, ``members_csv``, ``summary_csv``, ``asymptotic_csv``, ``plot``.
    wall_time : float
        Seconds.
    """

    out: Path
    scene: Scene
    vary: dict[str, list]
    ensemble: int
    seeds: list[int]
    members: list[Member]
    summary: dict[str, np.ndarray]
    asymptotic: dict[str, np.ndarray]
    paths: dict[str, Path]
    wall_time: float = 0.0

    @property
    def finished(self) -> list[Member]:
        """The members that have finished (now or in an earlier call)."""
        return [m for m in self.members if m.status == "finished"]

    @property
    def failed(self) -> list[Member]:
        """The members that failed (in the call that ran them)."""
        return [m for m in self.members if m.status == "failed"]

    @property
    def ok(self) -> bool:
        """Whether every member has finished."""
        return all(m.status == "finished" for m in self.members)


def member_seeds(seed: int, ensemble: int) -> list[int]:
    """The seeds of ensemble members ``0 … ensemble-1`` of a scene whose seed is ``seed``.

    Member ``e`` gets ``int(SeedSequence(seed).spawn(ensemble)[e].generate_state(1, uint32)[0])``;
    a child of `numpy.random.SeedSequence.spawn` depends only on its index, so the seed of
    member ``e`` is the same for every ``ensemble > e``.
    """
    children = np.random.SeedSequence(seed).spawn(ensemble)
    return [int(c.generate_state(1, dtype=np.uint32)[0]) for c in children]


def member_name(point: int, index: int) -> str:
    """Folder name of member ``(point, index)``: ``p000_e00`` (wider from 1000 / 100 on)."""
    return f"p{point:03d}_e{index:02d}"


def _normalise_vary(vary: Mapping[str, Sequence] | None) -> dict[str, list]:
    if vary is None:
        return {}
    if not isinstance(vary, Mapping):
        raise SceneError("vary", "must map dotted scene keys to lists of values")
    out: dict[str, list] = {}
    for key, values in vary.items():
        if not isinstance(key, str) or "." not in key:
            raise SceneError(f"vary {key}", "name a dotted scene key, e.g. initial.C0")
        if key == "scene.seed":
            raise SceneError(
                "vary scene.seed", "the seeds come from the ensemble; use ensemble=N instead"
            )
        if isinstance(values, (str, bytes)) or not isinstance(values, Sequence):
            raise SceneError(f"vary {key}", "needs a list of values, e.g. [1.0, 2.0]")
        values = list(values)
        if not values:
            raise SceneError(f"vary {key}", "needs at least one value")
        seen = [json.dumps(v, sort_keys=True, default=str) for v in values]
        for i, s in enumerate(seen):
            if s in seen[:i]:
                raise SceneError(f"vary {key}", f"lists the value {format_value(values[i])} twice")
        out[key] = values
    return out


def plan(scene: Scene, vary: Mapping[str, Sequence] | None, ensemble: int = 1) -> list[Member]:
    """Every member of a sweep, validated, point-major; nothing runs and nothing is written.

    Parameters
    ----------
    scene : Scene
        The base scene.
    vary : mapping of dotted key to sequence of values
        The parameter points are the product of the value lists, in the mapping's order.
    ensemble : int
        Seeds per point (see `member_seeds`).

    Raises
    ------
    SceneError
        A bad ``vary`` or ``ensemble``, or a member scene that is refused; the key reads
        ``"vary KEY=VALUE"``.
    """
    if isinstance(ensemble, bool) or not isinstance(ensemble, int) or ensemble < 1:
        raise SceneError("ensemble", f"must be a positive integer, got {ensemble!r}")
    vary = _normalise_vary(vary)
    seeds = member_seeds(scene.seed, ensemble)
    keys = list(vary)
    members: list[Member] = []
    for p, combo in enumerate(itertools.product(*(vary[k] for k in keys))):
        values = dict(zip(keys, combo, strict=True))
        try:
            point_scene = scene.replace(**values) if values else scene
        except SceneError as exc:
            raise _vary_error(values, exc) from None
        for e, seed in enumerate(seeds):
            try:
                member_scene = point_scene.replace(**{"scene.seed": seed})
            except SceneError as exc:  # pragma: no cover - a seed from uint32 is always valid
                raise _vary_error(values, exc) from None
            members.append(Member(member_name(p, e), p, e, seed, dict(values), member_scene))
    return members


def _vary_error(values: Mapping[str, Any], exc: SceneError) -> SceneError:
    """``vary initial.C0=-1: must be …`` for one bad value, else the whole point."""
    if exc.key in values:
        return SceneError(f"vary {exc.key}={format_value(values[exc.key])}", exc.reason)
    point = ", ".join(f"{k}={format_value(v)}" for k, v in values.items())
    return SceneError(f"vary {point}", str(exc))


# --------------------------------------------------------------------------- one member


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_member(folder: str, scene_toml: str, name: str = "scene") -> dict[str, Any]:
    """Run one member into ``folder``: what a Dask worker (or the serial path) calls.

    A folder with a checkpoint but no ``run.json`` (an interrupted member) is resumed; if its
    checkpoint cannot be used, or the folder holds no checkpoint, the member runs afresh
    (replacing whatever the folder held). Exceptions are caught and reported, not raised,
    except `RunInterrupted` (SIGINT in the serial path), which stops the sweep.

    Parameters
    ----------
    folder : str
        The member's run folder (absolute on a cluster).
    scene_toml : str
        The member's resolved scene as TOML text.
    name : str
        Scene name recorded in the run.

    Returns
    -------
    dict
        ``status`` (``"finished"`` or ``"failed"``), ``error`` (one line or ``None``),
        ``traceback``, ``resumed``, ``wall_time``, ``steps``, ``host``, ``pid``.
    """
    t0 = time.perf_counter()
    info: dict[str, Any] = {
        "status": "failed",
        "error": None,
        "traceback": None,
        "resumed": False,
        "wall_time": 0.0,
        "steps": None,
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    try:
        path = Path(folder)
        scene = scene_from_dict(tomllib.loads(scene_toml), name=name)
        result = None
        partial = (
            path.is_dir()
            and (path / CHECKPOINT).is_file()
            and (path / "scene.toml").is_file()
            and not (path / "run.json").exists()
        )
        if partial and _same_scene((path / "scene.toml").read_text(encoding="utf-8"), scene):
            try:
                result = resume(path, progress=False)
                info["resumed"] = True
            except SceneError:
                result = None  # a damaged or inconsistent checkpoint: run afresh
        if result is None:
            result = run(scene, out=path, progress=False, overwrite=True)
        info["status"] = "finished"
        info["steps"] = int(getattr(result.model, "steps", 0))
    except RunInterrupted:
        raise
    except Exception as exc:
        info["error"] = _one_line(exc)
        info["traceback"] = traceback.format_exc()
    info["wall_time"] = time.perf_counter() - t0
    return info


# --------------------------------------------------------------------------- bookkeeping


def _same_scene(text: str, scene: Scene) -> bool:
    """Whether TOML text (an earlier call's scene) resolves to ``scene`` with today's defaults."""
    try:
        return scene_from_dict(tomllib.loads(text), check_memory=False).to_toml() == scene.to_toml()
    except (SceneError, tomllib.TOMLDecodeError, TypeError, ValueError):
        return False


def _is_finished(path: Path) -> bool:
    return (path / "run.json").is_file() and (path / "observables.csv").is_file()


def _state(
    scene: Scene, vary: dict, ensemble: int, seeds: list[int], members: list[Member]
) -> dict:
    return {
        "format": FORMAT,
        "scene_name": scene.name,
        "base_scene": scene.to_toml(),
        "vary": vary,
        "ensemble": ensemble,
        "seeds": seeds,
        "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "members": {
            m.name: {
                "point": m.point,
                "e": m.index,
                "seed": m.seed,
                "values": m.values,
                "status": m.status,
                "error": m.error,
                **{
                    k: m.info[k]
                    for k in ("resumed", "wall_time", "host", "traceback")
                    if k in m.info
                },
            }
            for m in members
        },
    }


def _write_state(out: Path, state: dict) -> None:
    atomic_write_text(out / SWEEP_JSON, json.dumps(state, indent=2, default=str) + "\n")


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[Any]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([format_value(v) for v in row])
    atomic_write_text(path, buf.getvalue())


def _write_members_csv(out: Path, vary: dict, members: list[Member]) -> None:
    keys = list(vary)
    rows = [[m.name, m.point, m.index, m.seed, *(m.values[k] for k in keys)] for m in members]
    _write_csv(out / MEMBERS_CSV, ["folder", "point", "e", "seed", *keys], rows)


def _check_folder(out: Path, scene: Scene, vary: dict, members: list[Member]) -> dict:
    """Refuse a sweep folder that holds another sweep, or member folders of other scenes.

    Returns the members recorded by an earlier call (``{}`` for a new sweep).
    """
    old: dict = {}
    if out.exists() and not out.is_dir():
        raise SceneError(str(out), "the sweep path exists and is not a folder")
    state_file = out / SWEEP_JSON
    if state_file.is_file():
        try:
            old = json.loads(state_file.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SceneError(str(state_file), f"cannot be read: {exc}") from None
        if not isinstance(old, dict):
            raise SceneError(str(state_file), "is not a sweep record")
        same_vary = json.loads(json.dumps(vary, default=str)) == old.get("vary")
        base = old.get("base_scene")
        if not same_vary or not isinstance(base, str) or not _same_scene(base, scene):
            raise SceneError(
                str(out),
                "holds a different sweep (other base scene or vary); choose another out folder",
            )
    elif out.is_dir():
        own = {m.name for m in members} | {MEMBERS_CSV, SUMMARY_CSV, ASYMPTOTIC_CSV, PLOT_PNG}
        strangers = [p.name for p in out.iterdir() if p.name not in own and p.name[0] != "."]
        if strangers:
            raise SceneError(
                str(out), f"is not empty and holds no {SWEEP_JSON} (it holds {strangers[0]})"
            )
    for m in members:
        toml_file = out / m.name / "scene.toml"
        if toml_file.is_file() and not _same_scene(toml_file.read_text(encoding="utf-8"), m.scene):
            raise SceneError(
                str(out / m.name), "holds a run of another scene than this sweep's member"
            )
    recorded = old.get("members", {})
    return recorded if isinstance(recorded, dict) else {}


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on the sweep folder (refuse a second sweep running into it)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not on POSIX
        yield
        return
    fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise SceneError(str(out), "another sweep is running into this folder") from None
        yield
    finally:
        os.close(fd)


# --------------------------------------------------------------------------- execution


def _run_serial(todo: list[Member], done: Callable[[Member, dict], None]) -> None:
    for m in todo:
        done(m, run_member(str(m.path), m.scene.to_toml(), m.scene.name))


def _run_dask(client, todo: list[Member], done: Callable[[Member, dict], None]) -> None:
    from distributed import as_completed

    futures = {}
    for m in todo:
        fut = client.submit(
            run_member,
            str(m.path),
            m.scene.to_toml(),
            m.scene.name,
            key=f"pdebact-{m.name}-{uuid.uuid4().hex[:8]}",
            pure=False,
        )
        futures[fut] = m
    try:
        for fut in as_completed(list(futures), loop=client.loop):
            m = futures[fut]
            try:
                info = fut.result()
            except Exception as exc:  # the worker died (KilledWorker), could not import, …
                info = {"status": "failed", "error": _one_line(exc), "traceback": None}
            done(m, info)
    except BaseException:
        with contextlib.suppress(Exception):
            client.cancel(list(futures))
        raise


@contextlib.contextmanager
def _dask_client(client, workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """The client to use: the one given, one connected to ``scheduler``, or a local cluster."""
    if client is not None:
        yield client
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            if Path(scheduler).is_file():
                own = Client(scheduler_file=scheduler, set_as_default=False)
            else:
                own = Client(scheduler, set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SceneError("scheduler", f"cannot connect to {scheduler}: {exc}") from None
        try:
            yield own
        finally:
            own.close()
        return
    with warnings.catch_warnings():
        # the scheduler's HTTP endpoint moves to a free port when 8787 is taken (another
        # sweep running): nothing for the user to act on
        warnings.filterwarnings("ignore", message="Port .* is already in use", category=UserWarning)
        cluster = LocalCluster(
            n_workers=workers or 2,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            env=dict(WORKER_ENV),
        )
    try:
        own = Client(cluster, set_as_default=False)
        try:
            yield own
        finally:
            own.close()
    finally:
        cluster.close()


def sweep(
    scene: Scene | str | os.PathLike,
    vary: Mapping[str, Sequence] | None = None,
    ensemble: int = 1,
    out: str | os.PathLike | None = None,
    client=None,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | None = None,
) -> SweepResult:
    """Run the product of the varied values times ``ensemble`` seeds, and aggregate.

    Parameters
    ----------
    scene : Scene, or path or built-in name
        The base scene.
    vary : mapping of dotted key to sequence of values, optional
        E.g. ``{"initial.C0": [0.5, 1.0], "effects.bacteria_diffusion.D_B": [1e-3, 1e-2]}``;
        the points are the product, in this order. ``None`` or ``{}``: one point (a pure
        ensemble).
    ensemble : int
        Seeds per point; member ``(p, e)`` has seed ``member_seeds(scene.seed, ensemble)[e]``,
        the same at every point (common random numbers, see the module docstring).
    out : path, optional
        The sweep folder; default ``sweeps/NAME``. Running the same sweep into it again skips
        the finished members.
    client : distributed.Client, optional
        Run the members on this client's cluster (it is not closed).
    workers : int, optional
        Size of the embedded `distributed.LocalCluster` (default 2 worker processes, one thread
        each); ``0`` runs the members serially in this process without Dask.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``) or a scheduler file.
    progress : bool, optional
        One progress bar over members; default: only when stderr is a terminal.

    Returns
    -------
    SweepResult

    Raises
    ------
    SceneError
        Refused input, before anything runs or any folder is made: a bad ``vary`` value
        (``"vary initial.C0=-1: …"``), ``ensemble``, ``workers``, a folder holding another
        sweep, or a scheduler that cannot be reached.
    RunInterrupted
        SIGINT during the serial path (the member keeps its checkpoint; run again to go on).
    """
    t_start = time.perf_counter()
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if client is not None and scheduler is not None:
        raise SceneError("scheduler", "give either a client or a scheduler address, not both")
    if workers is not None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
            raise SceneError("workers", f"must be a non-negative integer, got {workers!r}")
        if workers and (client is not None or scheduler is not None):
            raise SceneError("workers", "sets the size of a local cluster; a scheduler has its own")
        if workers == 0 and (client is not None or scheduler is not None):
            raise SceneError("workers", "0 runs serially, without the client or scheduler given")
    vary = _normalise_vary(vary)
    members = plan(scene, vary, ensemble)
    seeds = member_seeds(scene.seed, ensemble)
    out_dir = Path(out if out is not None else Path("sweeps") / scene.name).resolve()
    recorded = _check_folder(out_dir, scene, vary, members)

    for m in members:
        m.path = out_dir / m.name
        if _is_finished(m.path):
            m.status = "finished"
            old = recorded.get(m.name, {})
            m.info = {k: old[k] for k in ("resumed", "wall_time", "host") if k in old}
    todo = [m for m in members if m.status != "finished"]

    with contextlib.ExitStack() as stack:
        # connect (or start the local cluster) before writing anything: an unreachable
        # scheduler is refused like a bad value
        dask_client = None
        if todo and workers != 0:
            dask_client = stack.enter_context(_dask_client(client, workers, scheduler))
        out_dir.mkdir(parents=True, exist_ok=True)
        stack.enter_context(_locked(out_dir))
        _write_members_csv(out_dir, vary, members)
        _write_state(out_dir, _state(scene, vary, ensemble, seeds, members))

        bar = progress_bar(
            len(members), progress, f"sweep {scene.name}", "member", len(members) - len(todo)
        )
        last_write, failures = [time.monotonic()], [0]

        def done(m: Member, info: dict) -> None:
            m.ran = True
            m.info = info
            m.status = info.get("status", "failed")
            m.error = info.get("error")
            if m.status == "failed":
                failures[0] += 1
                bar.set_postfix(failed=failures[0], refresh=False)
            bar.update(1)
            if time.monotonic() - last_write[0] > 1.0:
                _write_state(out_dir, _state(scene, vary, ensemble, seeds, members))
                last_write[0] = time.monotonic()

        try:
            if dask_client is not None:
                _run_dask(dask_client, todo, done)
            else:
                _run_serial(todo, done)
        finally:
            bar.close()
            _write_state(out_dir, _state(scene, vary, ensemble, seeds, members))

        summary, asym, paths = _aggregate(out_dir, scene, vary, members)
    paths = {"sweep_json": out_dir / SWEEP_JSON, "members_csv": out_dir / MEMBERS_CSV, **paths}
    return SweepResult(
        out_dir, scene, vary, ensemble, seeds, members, summary, asym, paths,
        time.perf_counter() - t_start,
    )  # fmt: skip


# --------------------------------------------------------------------------- aggregation


#: the columns ``asymptotic.csv`` is measured from: a planar front's position and roughness, or
#: a radial colony's area radius and boundary roughness (`pdebact.models.radial`)
FRONT_COLUMNS = {
    "planar": ("front_position", "roughness"),
    "radial": ("radius_area", "radial_roughness"),
}


def asymptotic_speed(t: np.ndarray, front: np.ndarray) -> float:
    """Slope of a least-squares line through ``front`` over the second half of the run.

    The samples used are those with ``t >= t[-1] / 2`` (``nan`` with fewer than two).
    """
    t, front = np.asarray(t, dtype=float), np.asarray(front, dtype=float)
    sel = t >= 0.5 * t[-1] - 1e-12 * abs(t[-1])
    if sel.sum() < 2:
        return math.nan
    return float(np.polyfit(t[sel], front[sel], 1)[0])


def _mean_se(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and standard error (ddof = 1) over axis 0; the SE of one sample is ``nan``."""
    n = a.shape[0]
    mean = np.mean(a, axis=0)
    if n < 2:
        return mean, np.full_like(mean, np.nan, dtype=float)
    return mean, np.std(a, axis=0, ddof=1) / np.sqrt(n)


def _column(values: list) -> np.ndarray:
    arr = np.asarray(values) if values else np.asarray([], dtype=float)
    if arr.dtype.kind not in "biufU" or arr.ndim != 1:
        arr = np.empty(len(values), dtype=object)
        arr[:] = values
    return arr


def _aggregate(
    out: Path, scene: Scene, vary: dict, members: list[Member]
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, Path]]:
    keys = list(vary)
    by_point: dict[int, list[Member]] = {}
    for m in members:
        by_point.setdefault(m.point, []).append(m)

    obs_cols: list[str] | None = None
    sum_rows: list[list] = []
    point_rows: list[tuple[list, np.ndarray, int, dict]] = []
    asym_rows: list[list] = []
    curves: list[tuple[dict, dict[str, Any], int, Scene]] = []
    for _p, group in sorted(by_point.items()):
        values = group[0].values
        data = []
        for m in group:
            if m.status != "finished":
                continue
            try:
                d = read_csv(m.path / "observables.csv")
            except (OSError, ValueError) as exc:
                raise SceneError(
                    str(m.path / "observables.csv"), f"cannot be read: {exc}"
                ) from None
            front, rough = FRONT_COLUMNS["radial" if "radius_area" in d else "planar"]
            m.asymptotic_speed = asymptotic_speed(d["t"], d[front])
            m.final_roughness = float(d[rough][-1])
            data.append((m, d))
        n = len(data)
        speeds = np.array([m.asymptotic_speed for m, _ in data], dtype=float)
        rough = np.array([m.final_roughness for m, _ in data], dtype=float)
        (sp_m, sp_se), (ro_m, ro_se) = _mean_se(speeds), _mean_se(rough)
        if n == 0:
            sp_m = sp_se = ro_m = ro_se = math.nan
        asym_rows.append([*(values[k] for k in keys), n, sp_m, sp_se, ro_m, ro_se])
        if n == 0:
            continue
        first = data[0][1]
        cols = [c for c in first if c != "t"]
        obs_cols = cols if obs_cols is None else obs_cols + [c for c in cols if c not in obs_cols]
        t = first["t"]
        for m, d in data[1:]:
            if d["t"].shape != t.shape or not np.array_equal(d["t"], t):
                raise SceneError(
                    str(m.path / "observables.csv"),
                    "does not have the output times of the other members of its point",
                )
        stats = {c: _mean_se(np.stack([d[c] for _, d in data])) for c in cols}
        point_rows.append(([*(values[k] for k in keys)], t, n, stats))
        curves.append((values, {"t": t, **stats}, n, group[0].scene))

    # the union of the points' columns (a point without one, e.g. a point of a windowed scene
    # beside one without a window, has NaN there)
    obs_cols = obs_cols or []
    for head, t, n, stats in point_rows:
        nan = np.full(t.shape, math.nan)
        for i, ti in enumerate(t):
            row = [*head, ti, n]
            for c in obs_cols:
                mean, se = stats.get(c, (nan, nan))
                row += [mean[i], se[i]]
            sum_rows.append(row)
    sum_header = [*keys, "t", "n", *itertools.chain.from_iterable(
        (f"{c}_mean", f"{c}_se") for c in obs_cols)]  # fmt: skip
    asym_header = [*keys, "n", "asymptotic_speed_mean", "asymptotic_speed_se",
                   "final_roughness_mean", "final_roughness_se"]  # fmt: skip
    _write_csv(out / SUMMARY_CSV, sum_header, sum_rows)
    _write_csv(out / ASYMPTOTIC_CSV, asym_header, asym_rows)

    def columns(header, rows):
        cols = {}
        for j, h in enumerate(header):
            vals = [r[j] for r in rows]
            cols[h] = _column(vals) if j < len(keys) else np.asarray(vals, dtype=float)
        return cols

    summary = columns(sum_header, sum_rows)
    if "n" in summary:
        summary["n"] = summary["n"].astype(int)
    asym = columns(asym_header, asym_rows)
    asym["n"] = asym["n"].astype(int)
    paths = {"summary_csv": out / SUMMARY_CSV, "asymptotic_csv": out / ASYMPTOTIC_CSV}
    if curves:
        _plot(out / PLOT_PNG, curves, scene.name)
        paths["plot"] = out / PLOT_PNG
    return summary, asym, paths


def _plot(path: Path, curves, title: str) -> None:
    """The plot of ``observables.png`` (`pdebact.io.pictures.observables_figure`) with one curve,
    mean ± SE against t, per point."""
    from ..io.pictures import save_observables_plot

    save_observables_plot(path, [_point_curve(*c) for c in curves], title=title)


def _point_curve(values: Mapping[str, Any], stats: Mapping[str, Any], n: int, scene: Scene):
    """The `pdebact.io.pictures.Curve` of one sweep point: ensemble means with their SE."""
    from ..io.pictures import Curve

    label = ", ".join(f"{k}={format_value(v)}" for k, v in values.items()) or "ensemble"
    cols = [c for c in stats if c != "t"]
    errors = {c: stats[c][1] for c in cols} if n > 1 else None
    return Curve(scene, stats["t"], {c: stats[c][0] for c in cols}, errors, f"{label} (n={n})")


def aggregate(out: str | os.PathLike) -> SweepResult:
    """Read a sweep folder again and rewrite its ``summary.csv``, ``asymptotic.csv`` and plot.

    Members count as finished when their folder holds a ``run.json``; nothing runs.

    Raises
    ------
    SceneError
        The folder holds no readable ``sweep.json``.
    """
    out_dir = Path(out).resolve()
    state_file = out_dir / SWEEP_JSON
    try:
        state = json.loads(state_file.read_text(encoding="utf-8"))
        scene = scene_from_dict(
            tomllib.loads(state["base_scene"]), name=state.get("scene_name", "scene")
        )
        vary, ensemble = state["vary"], int(state["ensemble"])
    except FileNotFoundError:
        raise SceneError(str(out_dir), "is not a sweep folder (no sweep.json)") from None
    except (OSError, ValueError, KeyError, tomllib.TOMLDecodeError) as exc:
        raise SceneError(str(state_file), f"cannot be read: {exc}") from None
    members = plan(scene, vary, ensemble)
    recorded = state.get("members", {})
    for m in members:
        m.path = out_dir / m.name
        if _is_finished(m.path):
            m.status = "finished"
        elif recorded.get(m.name, {}).get("status") == "failed":
            m.status, m.error = "failed", recorded[m.name].get("error")
    summary, asym, paths = _aggregate(out_dir, scene, dict(vary), members)
    paths = {"sweep_json": state_file, "members_csv": out_dir / MEMBERS_CSV, **paths}
    seeds = member_seeds(scene.seed, ensemble)
    return SweepResult(out_dir, scene, dict(vary), ensemble, seeds, members, summary, asym, paths)


# --------------------------------------------------------------------------- command line


def _split_values(text: str) -> list[str]:
    """Split ``V1,V2,…`` at the commas outside brackets, braces and quotes."""
    parts, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur))
            cur = []
            continue
        cur.append(ch)
    parts.append("".join(cur))
    return [p.strip() for p in parts]


def parse_vary(items: Sequence[str]) -> dict[str, list]:
    """``["initial.C0=0.5,1,2", …]`` → ``{"initial.C0": [0.5, 1, 2], …}``.

    Each value is read as a TOML value (like ``--set``), else kept as a bare string; commas
    inside ``[…]``, ``{…}`` and quotes do not split.

    Raises
    ------
    SceneError
        An item without ``=``, an empty value, or a key given twice.
    """
    vary: dict[str, list] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or not raw.strip():
            raise SceneError(item, "a --vary must look like KEY=V1,V2,..., e.g. initial.C0=0.5,1")
        if key in vary:
            raise SceneError(f"--vary {key}", "is given twice; list all its values in one --vary")
        values = []
        for piece in _split_values(raw):
            if not piece:
                raise SceneError(f"--vary {key}", f"has an empty value in {raw.strip()!r}")
            values.append(parse_override(f"{key}={piece}")[1])
        vary[key] = values
    return vary


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` command to the subparsers of the ``pdebact`` parser."""
    s = subparsers.add_parser(
        "sweep",
        help="run a scene over a product of parameter values times N seeds (Dask)",
        description="Run the product of the --vary values times --ensemble seeds, each member "
        "an ordinary run folder under --out; write summary.csv, asymptotic.csv and sweep.png. "
        "Running the same sweep again skips finished members.",
    )
    s.add_argument("scene", help="path of a scene file, or the name of a built-in scene")
    s.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="values of a scene key (TOML values, like --set), e.g. --vary initial.C0=0.5,1,2 "
        "(repeatable: the points are the product)",
    )
    s.add_argument("--ensemble", type=int, default=1, metavar="N", help="seeds per point")
    s.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="K",
        help="worker processes of the local Dask cluster (default 2); 0: serial, no Dask",
    )
    s.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="run on a Dask scheduler (tcp://host:8786, or a scheduler file) instead",
    )
    s.add_argument("--out", help="sweep folder (default: sweeps/NAME)")
    s.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of the base scene, e.g. --set domain.nx=64 (repeatable)",
    )
    s.add_argument("--no-progress", action="store_true", help="no progress bar")
    s.add_argument("--debug", action="store_true", help=argparse.SUPPRESS)
    return s


def main(args: argparse.Namespace) -> int:
    """Run ``pdebact sweep``: 0 when every member finished, 1 when some failed, 2 when refused.

    `RunInterrupted` and `KeyboardInterrupt` propagate (the ``pdebact`` entry point maps them to
    exit status 130).
    """
    try:
        scene = load_scene(args.scene, overrides=getattr(args, "overrides", None) or None)
        result = sweep(
            scene,
            parse_vary(args.vary),
            ensemble=args.ensemble,
            out=args.out,
            workers=args.workers,
            scheduler=args.scheduler,
            progress=False if args.no_progress else None,
        )
    except SceneError as exc:
        if getattr(args, "debug", False):
            raise
        print(f"pdebact: error: {exc}", file=sys.stderr)
        return 2
    ran = sum(m.ran for m in result.members)
    print(
        f"sweep {result.scene.name}: {len(result.members)} members, {len(result.finished)} "
        f"finished ({ran} run now, {len(result.members) - ran} skipped), "
        f"{len(result.failed)} failed, {result.wall_time:.1f} s"
    )
    for m in result.failed:
        print(f"pdebact: {m.name} failed: {m.error}", file=sys.stderr)
    print(f"wrote {result.out}/")
    return 0 if result.ok else 1
