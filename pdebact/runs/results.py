"""Reading finished runs and sweeps back from their folders: `open_run`, `open_sweep`.

A run folder (``pdebact run … --out DIR`` or ``pdebact.run(scene, out=DIR)``) is read into a
`RunFolder`; a sweep folder (``pdebact sweep … --out DIR``) into a `SweepFolder`. Nothing is
written and nothing runs; the field frames are read only when asked for.

Observables come as a dict of numpy arrays, one per CSV column, the same type as
`pdebact.RunResult.observables` and `pdebact.SweepResult.summary`, so a run read back and a run
just made are used alike. pandas is not a dependency of pdebact (its scientific code never needs
a table type); ``pandas.DataFrame(run.observables)`` makes one where it helps.

>>> import pdebact
>>> run = pdebact.open_run("runs/quickstart")               # doctest: +SKIP
>>> run.observables["speed"][-1], run.info["wall_time_s"]   # doctest: +SKIP
>>> frame = run.frames[-1]                                  # doctest: +SKIP
>>> frame.t, frame.fields["u"].shape                        # doctest: +SKIP
(40.0, (200, 10))
"""

from __future__ import annotations

import csv
import itertools
import json
import os
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import SceneError
from ..io.writers import read_csv
from ..scene.schema import Scene, scene_from_dict

__all__ = ["Frame", "Frames", "RunFolder", "SweepFolder", "open_run", "open_sweep"]


def read_run_scene(run_dir: str | os.PathLike) -> Scene:
    """The scene of a run folder (its ``scene.toml``), named as the run recorded it.

    Raises
    ------
    SceneError
        The folder holds no readable ``scene.toml``.
    """
    run_dir = Path(run_dir)
    path = run_dir / "scene.toml"
    if not path.is_file():
        raise SceneError(str(run_dir), "is not a run folder (no scene.toml)")
    name = run_dir.name
    meta = run_dir / "run.json"
    if meta.is_file():
        try:
            name = json.loads(meta.read_text(encoding="utf-8")).get("scene", name)
        except ValueError:
            pass
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(str(path), f"is not valid TOML: {exc}") from None
    return scene_from_dict(data, name=name, check_memory=False)


def read_cells_frame(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The cells of one frame of ``cells.pvd`` (a ``.vtp`` file of capsule outlines).

    Returns ``x``, ``y`` (centres, µm), ``theta`` (rad), ``length`` (cylinder length, µm) and
    every other per-cell array the frame carries (``growth_rate``, ``id``, ``ready``).
    """
    import pyvista as pv

    poly = pv.read(path)
    if poly.n_points == 0:
        return {k: np.zeros(0) for k in ("x", "y", "theta", "length", "growth_rate")}
    centre = np.asarray(poly.point_data["is_centre"]) == 1
    out = {"x": np.asarray(poly.points[centre, 0]), "y": np.asarray(poly.points[centre, 1])}
    for key in poly.point_data.keys():  # noqa: SIM118 (pyvista's DataSetAttributes)
        if key not in ("is_centre", "orientation"):
            out[key] = np.asarray(poly.point_data[key])[centre]
    return out


# --------------------------------------------------------------------------- runs


@dataclass(frozen=True)
class Frame:
    """The state of a run at one output time.

    Attributes
    ----------
    t : float
        Simulated time.
    fields : dict of str to ndarray
        Cell fields, each of shape ``(ny, nx)`` (row j at height y_j; on a disk flat, in the
        mesh's cell order): continuum ``rho_B``,
        ``c``, ``rho`` = ρ_B + c and ``u`` = ρ_B/ρ; agents ``c`` and, from a VTK frame,
        ``cell_area_fraction``.
    cells : dict of str to ndarray or None
        Agents: ``x``, ``y``, ``theta``, ``length`` per cell (and ``growth_rate``, ``id``,
        ``ready`` where the source holds them); ``None`` for continuum runs.
    source : str
        ``"vtk"`` (the run's VTK series) or ``"checkpoint"`` (its ``checkpoint.npz``).
    """

    t: float
    fields: dict[str, np.ndarray]
    cells: dict[str, np.ndarray] | None
    source: str


class Frames(Sequence):
    """The field frames of a run, read lazily (a frame's files are read when it is indexed).

    With a VTK series (the scene had ``output.vtk = true``) there is one frame per output time;
    without one, a single frame: the last state, from ``checkpoint.npz``.

    Attributes
    ----------
    times : ndarray
        The time of every frame.
    """

    def __init__(self, run: RunFolder) -> None:
        self._run = run
        fields_pvd = run.path / "fields.pvd"
        if fields_pvd.is_file():
            from ..io.vtk import read_pvd

            self._vtk = read_pvd(fields_pvd)
            cells_pvd = run.path / "cells.pvd"
            self._cells = dict(read_pvd(cells_pvd)) if cells_pvd.is_file() else {}
            self.times = np.array([t for t, _ in self._vtk], dtype=float)
        else:
            self._vtk = None
            ck = run.path / "checkpoint.npz"
            self.times = np.zeros(0)
            if ck.is_file():  # only its time now; the fields when the frame is asked for
                try:
                    with np.load(ck, allow_pickle=False) as z:
                        self.times = np.array([float(z["t"])])
                except Exception:  # a damaged file: run.checkpoint() says so in one line
                    self.times = np.array([float(run.checkpoint()["t"])])

    @property
    def source(self) -> str:
        """``"vtk"`` or ``"checkpoint"``."""
        return "vtk" if self._vtk is not None else "checkpoint"

    def __len__(self) -> int:
        return len(self.times)

    def __getitem__(self, index):  # type: ignore[override]
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        n = len(self)
        i = int(index) + (n if int(index) < 0 else 0)
        if not 0 <= i < n:
            raise IndexError(f"frame {index} of a run with {n} frames")
        return self._load_vtk(i) if self._vtk is not None else self._load_checkpoint()

    def __iter__(self) -> Iterator[Frame]:
        return (self[i] for i in range(len(self)))

    def at(self, t: float) -> Frame:
        """The frame whose time is nearest to ``t``."""
        if not len(self):
            raise IndexError("the run has no frames")
        return self[int(np.argmin(np.abs(self.times - t)))]

    def _shape(self) -> tuple[int, ...]:
        """(ny, nx) of a grid; (-1,) on a disk, whose fields stay flat in the mesh's order."""
        d = self._run.scene.domain
        if d.get("shape", "rectangle") == "disk":
            return (-1,)
        return d.ny, d.nx

    def _load_vtk(self, i: int) -> Frame:
        import meshio

        t, path = self._vtk[i]
        data = meshio.read(path).cell_data
        fields = {k: np.asarray(v[0], dtype=float).reshape(self._shape()) for k, v in data.items()}
        cells = None
        if self._run.scene.kind == "agents":
            cells = read_cells_frame(self._cells.get(t, path))
        return Frame(float(t), fields, cells, "vtk")

    def _load_checkpoint(self) -> Frame:
        from ..models.observables import continuum_fields

        arrays = self._run.checkpoint()
        t = float(arrays["t"])
        if self._run.scene.kind == "agents":
            fields = {"c": arrays["c"].reshape(self._shape())}
            cells = {k: arrays[k] for k in ("x", "y", "theta", "length", "id", "ready")}
            return Frame(t, fields, cells, "checkpoint")
        fields = continuum_fields(arrays["rho_b"], arrays["c"])
        fields = {k: v.reshape(self._shape()) for k, v in fields.items()}
        return Frame(t, fields, None, "checkpoint")


class RunFolder:
    """A run read back from its folder (see `open_run`).

    Attributes
    ----------
    path : Path
        The run folder.
    scene : Scene
        The resolved scene the run ran (``scene.toml``).
    observables : dict of str to ndarray
        One float array per column of ``observables.csv`` (``t`` first; the columns are listed
        in the README, "Observables").
    info : dict
        ``run.json``: scene name, seed, dt, steps, solver and its statistics, wall time,
        timings, versions; empty for a run that has not finished.
    finished : bool
        Whether the run reached ``scene.t_end`` (it wrote ``run.json``).
    frames : Frames
        The field frames, read lazily.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.scene = read_run_scene(self.path)
        csv_path = self.path / "observables.csv"
        try:
            self.observables = read_csv(csv_path)
        except (OSError, ValueError) as exc:
            raise SceneError(str(csv_path), f"cannot be read: {exc}") from None
        meta = self.path / "run.json"
        self.info: dict[str, Any] = {}
        if meta.is_file():
            try:
                self.info = json.loads(meta.read_text(encoding="utf-8"))
            except ValueError as exc:
                raise SceneError(str(meta), f"cannot be read: {exc}") from None
        self.finished = bool(self.info)
        self._checkpoint: dict[str, np.ndarray] | None = None
        self.frames = Frames(self)

    def __repr__(self) -> str:
        state = "finished" if self.finished else "not finished"
        return (
            f"RunFolder({str(self.path)!r}: {self.scene.name}, {self.scene.kind}, "
            f"{len(self.observables.get('t', ()))} samples, {len(self.frames)} frames, {state})"
        )

    def checkpoint(self) -> dict[str, np.ndarray]:
        """The arrays of ``checkpoint.npz`` (the last checkpointed state), read once.

        Raises
        ------
        SceneError
            The run has no readable checkpoint.
        """
        if self._checkpoint is None:
            from .runner import CHECKPOINT, _load_checkpoint

            self._checkpoint = _load_checkpoint(self.path / CHECKPOINT)
        return self._checkpoint

    @property
    def cells(self) -> dict[str, np.ndarray] | None:
        """Agents: the final cells, ``x``, ``y``, ``theta``, ``length`` (``final_cells.csv``
        of a finished run, else the checkpoint's, with ``id`` and ``ready``); ``None`` for
        continuum runs."""
        if self.scene.kind != "agents":
            return None
        final = self.path / "final_cells.csv"
        if final.is_file():
            return read_csv(final)
        arrays = self.checkpoint()
        return {k: arrays[k] for k in ("x", "y", "theta", "length", "id", "ready")}

    def figure(self):
        """The picture of ``observables.png`` (with the theory's reference lines), as a
        matplotlib figure (`pdebact.io.pictures.observables_figure`)."""
        from ..io.pictures import Curve, observables_figure

        obs = self.observables
        values = {k: v for k, v in obs.items() if k != "t"}
        return observables_figure([Curve(self.scene, obs["t"], values)], title=self.scene.name)


def open_run(path: str | os.PathLike) -> RunFolder:
    """Read a run folder back: scene, observables, ``run.json``, field frames, final cells.

    Parameters
    ----------
    path : path
        A folder written by ``pdebact run`` / `pdebact.run` (also a sweep member, or a run
        interrupted before its end).

    Returns
    -------
    RunFolder

    Raises
    ------
    SceneError
        The folder is not a run (no ``scene.toml``) or its files cannot be read.

    Examples
    --------
    >>> run = open_run("runs/quickstart")                       # doctest: +SKIP
    >>> run.scene.effects.growth.gamma, run.observables["front_position"][-1]  # doctest: +SKIP
    >>> run.frames.times                                        # doctest: +SKIP
    """
    return RunFolder(path)


# --------------------------------------------------------------------------- sweeps


def _read_table(path: Path, keys: Sequence[str]) -> tuple[dict[str, np.ndarray], list[list[str]]]:
    """A CSV written by the sweep: float columns, except the varied keys (floats where every
    value is a number, else strings). Also returns the raw text of the key columns per row."""
    try:
        with open(path, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise SceneError(str(path), f"cannot be read: {exc}") from None
    if not rows:
        raise SceneError(str(path), "is empty")
    header, body = rows[0], rows[1:]
    cols: dict[str, np.ndarray] = {}
    for j, name in enumerate(header):
        raw = [r[j] for r in body]
        try:
            cols[name] = np.array([float(v) for v in raw], dtype=float)
        except ValueError:
            if name not in keys:
                raise SceneError(str(path), f"column {name} is not numeric") from None
            cols[name] = np.array(raw, dtype=object)
    if "n" in cols:
        cols["n"] = cols["n"].astype(int)
    key_text = [[r[header.index(k)] for k in keys] for r in body]
    return cols, key_text


class SweepFolder:
    """A sweep read back from its folder (see `open_sweep`).

    Attributes
    ----------
    path : Path
        The sweep folder.
    scene : Scene
        The base scene.
    vary : dict of str to list
        The varied keys and their values, in the order of the product.
    ensemble : int
        Members per parameter point.
    seeds : list of int
        The seed of each ensemble index (shared by all points).
    points : list of dict
        The varied values of every parameter point, in order.
    members : list of dict
        Per member: ``name``, ``point``, ``index``, ``seed``, ``values``, ``status``
        (``"finished"``, ``"failed"`` or ``"pending"``), ``error``, ``path``.
    summary : dict of str to ndarray
        ``summary.csv``: the varied keys, ``t``, ``n`` and ``<col>_mean``, ``<col>_se`` per
        observable, one row per point and output time.
    asymptotic : dict of str to ndarray
        ``asymptotic.csv``: the varied keys, ``n``, ``asymptotic_speed_mean``/``_se``,
        ``final_roughness_mean``/``_se``, one row per point.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        from ..io.writers import format_value
        from .sweep import ASYMPTOTIC_CSV, SUMMARY_CSV, SWEEP_JSON, member_name

        self.path = Path(path)
        state_file = self.path / SWEEP_JSON
        try:
            state = json.loads(state_file.read_text(encoding="utf-8"))
            self.scene = scene_from_dict(
                tomllib.loads(state["base_scene"]),
                name=state.get("scene_name", "scene"),
                check_memory=False,
            )
            self.vary: dict[str, list] = dict(state["vary"])
            self.ensemble = int(state["ensemble"])
            self.seeds = [int(s) for s in state["seeds"]]
        except FileNotFoundError:
            raise SceneError(str(self.path), "is not a sweep folder (no sweep.json)") from None
        except (OSError, ValueError, KeyError, TypeError, tomllib.TOMLDecodeError) as exc:
            raise SceneError(str(state_file), f"cannot be read: {exc}") from None
        keys = list(self.vary)
        self.points = [
            dict(zip(keys, combo, strict=True))
            for combo in itertools.product(*(self.vary[k] for k in keys))
        ]
        recorded = state.get("members", {})
        self.members: list[dict[str, Any]] = []
        for p, values in enumerate(self.points):
            for e, seed in enumerate(self.seeds[: self.ensemble]):
                name = member_name(p, e)
                rec = recorded.get(name, {})
                mpath = self.path / name
                status = rec.get("status", "pending")
                if (mpath / "run.json").is_file():
                    status = "finished"
                self.members.append({
                    "name": name, "point": p, "index": e, "seed": seed, "values": values,
                    "status": status, "error": rec.get("error"), "path": mpath,
                })  # fmt: skip
        self._fmt = format_value
        self.summary: dict[str, np.ndarray] = {}
        self._summary_keys: list[list[str]] = []
        if (self.path / SUMMARY_CSV).is_file():
            self.summary, self._summary_keys = _read_table(self.path / SUMMARY_CSV, keys)
        self.asymptotic: dict[str, np.ndarray] = {}
        if (self.path / ASYMPTOTIC_CSV).is_file():
            self.asymptotic, _ = _read_table(self.path / ASYMPTOTIC_CSV, keys)

    def __repr__(self) -> str:
        done = sum(m["status"] == "finished" for m in self.members)
        return (
            f"SweepFolder({str(self.path)!r}: {self.scene.name}, {len(self.points)} points x "
            f"{self.ensemble} seeds, {done}/{len(self.members)} finished)"
        )

    def member(self, name_or_point: str | int, index: int = 0) -> RunFolder:
        """One member as a `RunFolder`: by folder name (``"p001_e03"``) or by point and
        ensemble index."""
        if isinstance(name_or_point, str):
            match = [m for m in self.members if m["name"] == name_or_point]
        else:
            match = [m for m in self.members if m["point"] == name_or_point and m["index"] == index]
        if not match:
            raise KeyError(f"no member {name_or_point!r} (index {index}) in {self.path}")
        return open_run(match[0]["path"])

    def runs(self, point: int | None = None) -> list[RunFolder]:
        """The finished members (of one point, or of all), as `RunFolder`."""
        return [
            open_run(m["path"])
            for m in self.members
            if m["status"] == "finished" and (point is None or m["point"] == point)
        ]

    def point_summary(self, point: int) -> dict[str, np.ndarray]:
        """The rows of ``summary`` of one parameter point: ``t``, ``n``, ``<col>_mean``,
        ``<col>_se`` against t (empty arrays when no member of the point has finished)."""
        want = [self._fmt(self.points[point][k]) for k in self.vary]
        sel = np.array([row == want for row in self._summary_keys], dtype=bool)
        return {k: v[sel] for k, v in self.summary.items() if k not in self.vary}

    def point_scene(self, point: int) -> Scene:
        """The scene of a parameter point (the base scene with the point's values)."""
        return self.scene.replace(**self.points[point])

    def figure(self):
        """The picture of ``sweep.png``: each point's mean ± SE against t with the theory's
        reference lines, as a matplotlib figure (`pdebact.io.pictures.observables_figure`)."""
        from ..io.pictures import observables_figure
        from .sweep import _point_curve

        curves = []
        for p, values in enumerate(self.points):
            s = self.point_summary(p)
            if not s.get("t", np.zeros(0)).size:
                continue
            cols = [k[: -len("_mean")] for k in s if k.endswith("_mean")]
            stats = {"t": s["t"], **{c: (s[f"{c}_mean"], s[f"{c}_se"]) for c in cols}}
            curves.append(_point_curve(values, stats, int(s["n"][0]), self.point_scene(p)))
        if not curves:
            raise ValueError(f"no member of {self.path} has finished")
        return observables_figure(curves, title=self.scene.name)


def open_sweep(path: str | os.PathLike) -> SweepFolder:
    """Read a sweep folder back: base scene, points, members, summary and asymptotic tables.

    Parameters
    ----------
    path : path
        A folder written by ``pdebact sweep`` / `pdebact.sweep`.

    Returns
    -------
    SweepFolder

    Raises
    ------
    SceneError
        The folder holds no readable ``sweep.json``.

    Examples
    --------
    >>> sw = open_sweep("sweeps/c0")                            # doctest: +SKIP
    >>> sw.asymptotic["initial.C0"], sw.asymptotic["asymptotic_speed_mean"]  # doctest: +SKIP
    >>> sw.member(0, 1).observables["roughness"]                # doctest: +SKIP
    """
    return SweepFolder(path)
