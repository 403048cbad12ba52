"""VTK time series for ParaView: cell fields on FiPy meshes and rod-shaped cells.

Two kinds of series, each one ParaView Collection file (``.pvd``) plus a folder of frames:

* :class:`FieldSeries` -- cell data on a FiPy mesh, ``DIR/fields.pvd`` +
  ``DIR/fields/fields_00000.vtu``, ... (unstructured grids written with meshio, zlib-compressed
  binary). Cells are stored in FiPy's cell order, so ``cell_data`` arrays taken from FiPy
  ``CellVariable`` values line up without reordering.
* :class:`CellSeries` -- agents (2D spherocylinders), ``DIR/cells.pvd`` +
  ``DIR/cells/cells_00000.vtp`` (VTK PolyData). Each frame holds, in one ``.vtp``:

  - one *vertex* per cell at its centre (points ``0 .. n-1``), and
  - one closed *polyline* per cell, its capsule outline (two semicircles of radius ``d0/2``
    joined by the straight sides, :data:`CAP_POINTS` points per cap).

  Every point -- centre and outline -- carries the point data of its cell (``length``,
  ``theta``, ``orientation`` = (cos θ, sin θ, 0), any extra arrays such as ``growth_rate`` and
  ``id``) plus ``is_centre`` (1 at the centre points, 0 on the outlines). So colouring by
  ``growth_rate`` colours the capsule outlines directly; for glyphs, first *Threshold*
  ``is_centre`` to [1, 1], then *Glyph* with orientation array ``orientation`` and scale
  array ``length``.

Looking at a run in ParaView: *File > Open* ``fields.pvd`` and ``cells.pvd`` (both may be
selected in one dialog), *Apply*; both sources share the animation time (the simulated time
``t``, from the ``timestep`` attributes), so the play button runs cells over the nutrient
field. (Open the ``.pvd``, not a single frame: the times live in the collection.)

Files are written atomically: each frame goes to a temporary file in its own folder and is
renamed into place with :func:`os.replace`, then the ``.pvd`` is rewritten the same way. A run
killed at any moment leaves a ``.pvd`` that references only complete frames.

Periodic FiPy grids are exported with their un-wrapped rectangle geometry (each cell is its own
quad over ``[0, Lx] x [0, Ly]``); agents crossing a periodic boundary are drawn un-wrapped
(the outline sticks out of the box).
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from .writers import Every, StateWriter, atomic_path

__all__ = [
    "CAP_POINTS",
    "CellSeries",
    "capsule_outlines",
    "FieldSeries",
    "mesh_geometry",
    "read_pvd",
    "write_pvd",
]

#: Number of outline points on each semicircular cap of a capsule (end points included).
CAP_POINTS = 16

_NAME_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
_RESERVED_CELL_ARRAYS = ("length", "theta", "orientation", "is_centre")


# --------------------------------------------------------------------------------------------
# mesh geometry
# --------------------------------------------------------------------------------------------


def mesh_geometry(mesh: Any) -> tuple[np.ndarray, list[tuple[str, np.ndarray]]]:
    """Points and meshio-style cell blocks of a 2D FiPy mesh, in FiPy's cell order.

    Parameters
    ----------
    mesh : fipy mesh
        A two-dimensional FiPy mesh (``Grid2D``, ``PeriodicGrid2D*``, ``Tri2D``, ``Gmsh2D``, ...).
        Only its geometry is read: ``vertexCoords``, ``cellCenters``, ``numberOfCells`` and
        ``_orderedCellVertexIDs``.

    Returns
    -------
    points : numpy.ndarray, shape (n_vertices, 3), float64
        Vertex coordinates with ``z = 0``.
    cells : list of (str, numpy.ndarray)
        Blocks ``("triangle", conn)``, ``("quad", conn)`` or ``("polygon", conn)`` (``conn`` of
        shape (n_block_cells, k), int64, counter-clockwise vertices). Concatenated in order, the
        blocks list the cells in FiPy's order, so cell-data arrays in FiPy order line up
        (split them with the block sizes, as :class:`FieldSeries` does). A mesh mixing cell
        shapes gets one block per run of equal-shaped cells.

    Raises
    ------
    ValueError
        If the mesh is not two-dimensional or has a cell with fewer than three vertices.

    Notes
    -----
    Rectangular lattices (uniform or non-uniform ``Grid2D`` and the periodic grids, whose cell
    order is x-fastest) take a fast path that builds the ``(nx + 1) (ny + 1)`` vertex lattice
    and its quads directly, without FiPy's cell-to-vertex table; the path is only taken after
    checking that ``vertexCoords`` is such a lattice and that ``cellCenters`` are its rectangle
    centres in x-fastest order. FiPy's periodic grids keep the full vertex lattice, so they are
    exported un-wrapped: each cell is its own quad over ``[0, Lx] x [0, Ly]``.
    """
    vc = np.asarray(mesh.vertexCoords, dtype=np.float64)
    if vc.ndim != 2 or vc.shape[0] != 2:
        raise ValueError(f"mesh_geometry needs a 2D mesh; vertexCoords has shape {vc.shape}")
    points = np.zeros((vc.shape[1], 3), dtype=np.float64)
    points[:, :2] = vc.T
    n_cells = int(mesh.numberOfCells)
    lattice = _lattice(vc, n_cells)
    if lattice is not None and _lattice_centres_match(lattice, mesh.cellCenters):
        return points, [("quad", _lattice_quads(len(lattice[0]) - 1, len(lattice[1]) - 1))]
    return points, _general_blocks(mesh, points, n_cells)


def _lattice(vc: np.ndarray, n_cells: int) -> tuple[np.ndarray, np.ndarray] | None:
    """x and y lines of an x-fastest rectangular vertex lattice, or None if ``vc`` is not one."""
    x, y = vc
    n_vertices = x.size
    if n_vertices < 4:
        return None
    changes = np.flatnonzero(y != y[0])
    if changes.size == 0:
        return None
    nx1 = int(changes[0])
    if nx1 < 2 or n_vertices % nx1:
        return None
    ny1 = n_vertices // nx1
    if ny1 < 2 or (nx1 - 1) * (ny1 - 1) != n_cells:
        return None
    xg = x.reshape(ny1, nx1)
    yg = y.reshape(ny1, nx1)
    xs, ys = xg[0], yg[:, 0]
    if not (np.all(xg == xs[None, :]) and np.all(yg == ys[:, None])):
        return None
    if not (np.all(np.diff(xs) > 0) and np.all(np.diff(ys) > 0)):
        return None
    return xs, ys


def _lattice_centres_match(lattice: tuple[np.ndarray, np.ndarray], cell_centers: Any) -> bool:
    """Whether FiPy's ``cellCenters`` are the lattice's rectangle centres, in x-fastest order."""
    xs, ys = lattice
    nx, ny = len(xs) - 1, len(ys) - 1
    cc = np.asarray(cell_centers, dtype=np.float64)
    if cc.shape != (2, nx * ny):
        return False
    tol = 1e-9 * max(xs[-1] - xs[0], ys[-1] - ys[0])
    xm = 0.5 * (xs[:-1] + xs[1:])
    ym = 0.5 * (ys[:-1] + ys[1:])
    cx = cc[0].reshape(ny, nx)
    cy = cc[1].reshape(ny, nx)
    return bool(np.all(np.abs(cx - xm[None, :]) <= tol) and np.all(np.abs(cy - ym[:, None]) <= tol))


def _lattice_quads(nx: int, ny: int) -> np.ndarray:
    """Counter-clockwise quads of an x-fastest ``(nx + 1) x (ny + 1)`` vertex lattice."""
    nx1 = nx + 1
    i = np.arange(nx, dtype=np.int64)
    j = np.arange(ny, dtype=np.int64)
    v0 = (j[:, None] * nx1 + i[None, :]).ravel()  # lower-left corner of cell j*nx + i
    return np.stack([v0, v0 + 1, v0 + nx1 + 1, v0 + nx1], axis=1)


def _general_blocks(mesh: Any, points: np.ndarray, n_cells: int) -> list[tuple[str, np.ndarray]]:
    """Cell blocks from FiPy's (private) ordered cell-vertex table."""
    ids = mesh._orderedCellVertexIDs
    mask = np.ma.getmaskarray(ids).T  # (n_cells, max_vertices)
    conn = np.asarray(np.ma.getdata(ids), dtype=np.int64).T
    if conn.shape[0] != n_cells:
        raise ValueError(
            f"_orderedCellVertexIDs describes {conn.shape[0]} cells, the mesh has {n_cells}"
        )
    if mask.any():
        # Move the unmasked vertex ids to the front, keeping their order.
        order = np.argsort(mask, axis=1, kind="stable")
        conn = np.take_along_axis(conn, order, axis=1)
        mask = np.take_along_axis(mask, order, axis=1)
    counts = conn.shape[1] - mask.sum(axis=1)
    if n_cells and counts.min() < 3:
        raise ValueError("mesh_geometry needs 2D cells with at least three vertices")
    blocks: list[tuple[str, np.ndarray]] = []
    starts = np.concatenate([[0], np.flatnonzero(np.diff(counts)) + 1, [n_cells]])
    for a, b in zip(starts[:-1], starts[1:], strict=False):
        if b <= a:
            continue
        k = int(counts[a])
        block = np.ascontiguousarray(conn[a:b, :k])
        _make_counter_clockwise(points, block)
        cell_type = {3: "triangle", 4: "quad"}.get(k, "polygon")
        blocks.append((cell_type, block))
    return blocks


def _make_counter_clockwise(points: np.ndarray, conn: np.ndarray) -> None:
    """Reverse, in place, the rows of ``conn`` whose polygon has a negative signed area."""
    xy = points[conn, :2]
    nxt = np.roll(xy, -1, axis=1)
    area2 = np.sum(xy[..., 0] * nxt[..., 1] - nxt[..., 0] * xy[..., 1], axis=1)
    flip = area2 < 0
    if flip.any():
        conn[flip] = conn[flip, ::-1]


# --------------------------------------------------------------------------------------------
# .pvd collections and atomic files
# --------------------------------------------------------------------------------------------


def read_pvd(path: str | os.PathLike) -> list[tuple[float, Path]]:
    """Read a ParaView Collection (``.pvd``) file.

    Parameters
    ----------
    path : path-like
        The ``.pvd`` file.

    Returns
    -------
    list of (float, pathlib.Path)
        ``(timestep, file)`` for every ``DataSet`` entry, in file order; relative file names are
        resolved against the folder of the ``.pvd``.

    Raises
    ------
    ValueError
        If the file is not a VTK Collection or an entry lacks ``timestep`` or ``file``.
    """
    path = Path(path)
    root = ET.parse(path).getroot()
    if root.tag != "VTKFile" or root.get("type") != "Collection":
        raise ValueError(f"{path} is not a VTK Collection file")
    frames: list[tuple[float, Path]] = []
    for ds in root.iter("DataSet"):
        t, f = ds.get("timestep"), ds.get("file")
        if t is None or f is None:
            raise ValueError(f"{path}: DataSet entry without timestep or file")
        frames.append((float(t), path.parent / f))
    return frames


def write_pvd(path: str | os.PathLike, frames: Iterable[tuple[float, str | os.PathLike]]) -> None:
    """Write a ParaView Collection (``.pvd``) file atomically.

    Parameters
    ----------
    path : path-like
        The ``.pvd`` file to (re)write.
    frames : iterable of (float, path-like)
        ``(time, file)`` pairs; ``file`` is an ordinary path (absolute, or relative to the
        current directory), such as :func:`read_pvd` returns. Files are stored relative to the
        ``.pvd``'s folder (with ``/`` separators); times with ``repr`` precision, so
        :func:`read_pvd` returns them exactly.
    """
    path = Path(path)
    base = path.parent
    lines = [
        '<?xml version="1.0"?>',
        '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
        "  <Collection>",
    ]
    for t, f in frames:
        rel = Path(os.path.relpath(f, base))
        lines.append(
            f'    <DataSet timestep={quoteattr(repr(float(t)))} group="" part="0" '
            f"file={quoteattr(rel.as_posix())}/>"
        )
    lines += ["  </Collection>", "</VTKFile>", ""]
    data = "\n".join(lines).encode("utf-8")

    def _write(tmp: Path) -> None:
        with open(tmp, "wb") as fh:
            fh.write(data)

    _atomic(path, _write)


def _atomic(path: Path, write: Any) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then make it ``path`` durably
    (`pdebact.io.writers.atomic_path`: fsync, rename, fsync of the folder)."""
    with atomic_path(path) as tmp:
        write(tmp)


def _as_time(t: float) -> float:
    t = float(t)
    if not np.isfinite(t):
        raise ValueError(f"time must be finite, got {t!r}")
    return t


class _Series:
    """Shared bookkeeping: frame list, ``.pvd`` rewriting, resume and pruning."""

    _ext = ""

    def _setup(self, out_dir: str | os.PathLike, name: str) -> None:
        if not isinstance(name, str) or not _NAME_RE.match(name):
            raise ValueError(f"series name must be a plain file name, got {name!r}")
        self.out_dir = Path(out_dir).absolute()
        self.name = name
        self.pvd_path = self.out_dir / f"{name}.pvd"
        self.frame_dir = self.out_dir / name
        self.frame_dir.mkdir(parents=True, exist_ok=True)
        self._frames: list[tuple[float, Path]] = []

    @property
    def frames(self) -> list[tuple[float, Path]]:
        """``(time, file)`` of every frame of the series so far, in order."""
        return list(self._frames)

    @property
    def times(self) -> list[float]:
        """The times of the frames so far."""
        return [t for t, _ in self._frames]

    def _frame_path(self, index: int) -> Path:
        return self.frame_dir / f"{self.name}_{index:05d}.{self._ext}"

    def _reset(self, frames: list[tuple[float, Path]]) -> None:
        """Make ``frames`` the series: rewrite the ``.pvd``, then delete unreferenced frames.

        The order (``.pvd`` first) means the collection never references a deleted file.
        """
        self._frames = list(frames)
        write_pvd(self.pvd_path, self._frames)
        keep = {p.resolve() for _, p in self._frames}
        frame_re = re.compile(rf"^{re.escape(self.name)}_\d+\.{self._ext}$")
        tmp_re = re.compile(rf"^\.{re.escape(self.name)}_\d+\.{self._ext}\..*\.tmp$")
        for p in self.frame_dir.iterdir():
            if (frame_re.match(p.name) and p.resolve() not in keep) or tmp_re.match(p.name):
                p.unlink()
        pvd_tmp_re = re.compile(rf"^\.{re.escape(self.name)}\.pvd\..*\.tmp$")
        for p in self.out_dir.iterdir():
            if pvd_tmp_re.match(p.name):
                p.unlink()

    def _resume_frames(self, t_max: float | None) -> list[tuple[float, Path]]:
        if not self.pvd_path.exists():
            return []
        frames = read_pvd(self.pvd_path)
        if t_max is not None:
            t_max = float(t_max)
            frames = [(t, p) for t, p in frames if t <= t_max]
        return frames

    def _add_frame(self, t: float, write: Any) -> Path:
        """Write the next frame with ``write(tmp_path)`` and append it to the ``.pvd``."""
        t = _as_time(t)
        if self._frames and t < self._frames[-1][0]:
            raise ValueError(f"time {t!r} is before the last frame's time {self._frames[-1][0]!r}")
        path = self._frame_path(len(self._frames))
        _atomic(path, write)
        self._frames.append((t, path))
        write_pvd(self.pvd_path, self._frames)
        return path


# --------------------------------------------------------------------------------------------
# fields on FiPy meshes
# --------------------------------------------------------------------------------------------


class FieldSeries(_Series):
    """A VTK time series of cell fields: ``DIR/NAME.pvd`` + ``DIR/NAME/NAME_00000.vtu``, ...

    Parameters
    ----------
    out_dir : path-like
        Output folder (created if missing).
    mesh : fipy mesh
        The 2D FiPy mesh the fields live on; its geometry is read once (:func:`mesh_geometry`).
    name : str, optional
        Series name: the ``.pvd`` file stem and the frame folder. Default ``"fields"``.

    Notes
    -----
    Starting a series (the constructor) writes an empty ``NAME.pvd`` and deletes earlier frames
    ``NAME/NAME_*.vtu`` left in the folder by another run; use :meth:`resume` to continue one.
    Frames are numbered by position: frame ``k`` is ``NAME/NAME_{k:05d}.vtu``.
    """

    _ext = "vtu"

    def __init__(self, out_dir: str | os.PathLike, mesh: Any, name: str = "fields") -> None:
        self._setup(out_dir, name)
        self._set_mesh(mesh)
        self._reset([])

    def _set_mesh(self, mesh: Any) -> None:
        self.points, self.cells = mesh_geometry(mesh)
        sizes = [len(conn) for _, conn in self.cells]
        self.n_cells = int(sum(sizes))
        self._splits = np.cumsum(sizes)[:-1]

    @classmethod
    def resume(
        cls,
        out_dir: str | os.PathLike,
        mesh: Any,
        name: str = "fields",
        t_max: float | None = None,
    ) -> FieldSeries:
        """Reopen an existing series so that further :meth:`write` calls append to it.

        Parameters
        ----------
        out_dir, mesh, name
            As for the constructor.
        t_max : float, optional
            Frames with ``t > t_max`` (written after the checkpoint being resumed) are dropped
            from the ``.pvd`` and their files deleted. ``None`` keeps every frame.

        Returns
        -------
        FieldSeries
            The series, positioned after its last kept frame. A missing ``.pvd`` gives an empty
            series.
        """
        self = cls.__new__(cls)
        self._setup(out_dir, name)
        self._set_mesh(mesh)
        self._reset(self._resume_frames(t_max))
        return self

    def write(self, t: float, cell_data: Mapping[str, Any], y0: float = 0.0) -> Path:
        """Write one frame and add it to the ``.pvd`` collection.

        Parameters
        ----------
        t : float
            Simulated time of the frame (not before the previous frame's time).
        cell_data : mapping of str to array_like
            Cell arrays in FiPy's cell order, shape ``(n_cells,)`` or ``(n_cells, k)`` (FiPy
            ``CellVariable`` objects work too). Values are stored with their dtype (``bool``
            as ``uint8``), so float64 round-trips exactly.
        y0 : float
            Shift of the mesh along y in this frame (a co-moving window's lab position).

        Returns
        -------
        pathlib.Path
            The ``.vtu`` file written.

        Raises
        ------
        ValueError
            If an array does not have one value (row) per cell, or ``t`` goes back in time.
        """
        import meshio

        blocks: dict[str, list[np.ndarray]] = {}
        for key, value in cell_data.items():
            arr = np.asarray(value)
            if arr.dtype == np.bool_:
                arr = arr.astype(np.uint8)
            if arr.ndim not in (1, 2) or arr.shape[0] != self.n_cells:
                raise ValueError(
                    f"cell_data[{key!r}] has shape {arr.shape}; expected ({self.n_cells},) "
                    f"or ({self.n_cells}, k)"
                )
            blocks[str(key)] = np.split(np.ascontiguousarray(arr), self._splits)
        t_f = _as_time(t)
        points = self.points
        if y0:
            points = points.copy()
            points[:, 1] += y0
        out = meshio.Mesh(
            points,
            self.cells,
            cell_data=blocks,
        )

        def _write(tmp: Path) -> None:
            meshio.write(tmp, out, file_format="vtu", binary=True, compression="zlib")

        return self._add_frame(t_f, _write)


# --------------------------------------------------------------------------------------------
# rod-shaped cells
# --------------------------------------------------------------------------------------------


def capsule_outlines(
    x: np.ndarray,
    y: np.ndarray,
    theta: np.ndarray,
    length: np.ndarray,
    d0: np.ndarray,
    cap_points: int = CAP_POINTS,
) -> np.ndarray:
    """Outline points of capsules, shape ``(n, 2 * cap_points, 2)``.

    Cell ``i`` has its axis segment from ``c - (l/2) u`` to ``c + (l/2) u`` (``u`` = (cos θ,
    sin θ)) and radius ``d0/2``. The points run counter-clockwise: the cap at ``+u`` from angle
    ``θ - π/2`` to ``θ + π/2``, then the cap at ``-u`` from ``θ + π/2`` to ``θ + 3π/2``; joining
    consecutive points (and the last to the first) gives the straight sides.
    """
    ux, uy = np.cos(theta), np.sin(theta)
    half = 0.5 * length
    r = 0.5 * d0
    s = np.linspace(0.0, np.pi, cap_points)  # (m,)
    phi_a = theta[:, None] - 0.5 * np.pi + s[None, :]
    phi_b = phi_a + np.pi
    out = np.empty((x.size, 2 * cap_points, 2), dtype=np.float64)
    out[:, :cap_points, 0] = (x + half * ux)[:, None] + r[:, None] * np.cos(phi_a)
    out[:, :cap_points, 1] = (y + half * uy)[:, None] + r[:, None] * np.sin(phi_a)
    out[:, cap_points:, 0] = (x - half * ux)[:, None] + r[:, None] * np.cos(phi_b)
    out[:, cap_points:, 1] = (y - half * uy)[:, None] + r[:, None] * np.sin(phi_b)
    return out


class CellSeries(_Series):
    """VTK PolyData series of rod-shaped cells: ``DIR/NAME.pvd`` + ``DIR/NAME/NAME_00000.vtp``.

    Each frame is one ``.vtp`` with ``n`` vertex cells (the cell centres, points ``0 .. n-1``)
    followed by ``n`` closed polylines (the capsule outlines, ``2 * CAP_POINTS + 1`` ids each,
    first id repeated at the end). All points carry their cell's point data: ``length``,
    ``theta``, ``orientation`` (cos θ, sin θ, 0), the extra arrays given to :meth:`write`, and
    ``is_centre`` (uint8, 1 for the centre points). In ParaView: colour by ``growth_rate`` to see
    the capsules; *Threshold* ``is_centre`` = 1, then *Glyph* (orientation ``orientation``,
    scale ``length``) for a glyph view.

    Parameters
    ----------
    out_dir : path-like
        Output folder (created if missing).
    name : str, optional
        Series name, default ``"cells"``.

    Notes
    -----
    As for :class:`FieldSeries`, the constructor starts a new series (empty ``.pvd``, earlier
    ``NAME/NAME_*.vtp`` deleted); :meth:`resume` continues one.
    """

    _ext = "vtp"

    def __init__(self, out_dir: str | os.PathLike, name: str = "cells") -> None:
        self._setup(out_dir, name)
        self._reset([])

    @classmethod
    def resume(
        cls,
        out_dir: str | os.PathLike,
        name: str = "cells",
        t_max: float | None = None,
    ) -> CellSeries:
        """Reopen an existing series so that further :meth:`write` calls append to it.

        Parameters
        ----------
        out_dir, name
            As for the constructor.
        t_max : float, optional
            Frames with ``t > t_max`` are dropped (and their files deleted); ``None`` keeps all.

        Returns
        -------
        CellSeries
        """
        self = cls.__new__(cls)
        self._setup(out_dir, name)
        self._reset(self._resume_frames(t_max))
        return self

    def write(
        self,
        t: float,
        x: Any,
        y: Any,
        theta: Any,
        length: Any,
        d0: float | Any,
        point_data: Mapping[str, Any] | None = None,
    ) -> Path:
        """Write one frame of cells and add it to the ``.pvd`` collection.

        Parameters
        ----------
        t : float
            Simulated time (not before the previous frame's time).
        x, y : array_like, shape (n,)
            Cell centres.
        theta : array_like, shape (n,)
            Orientations (rad).
        length : array_like, shape (n,)
            Cylinder lengths (the axis segment; the whole rod is ``length + d0`` long), >= 0.
        d0 : float or array_like, shape (n,)
            Cell diameter(s).
        point_data : mapping of str to array_like, optional
            Extra per-cell arrays, shape ``(n,)`` or ``(n, k)``, e.g. ``growth_rate`` and ``id``.
            Names ``length``, ``theta``, ``orientation`` and ``is_centre`` are reserved.

        Returns
        -------
        pathlib.Path
            The ``.vtp`` file written.

        Raises
        ------
        ValueError
            On mismatched shapes, negative lengths, reserved names or ``t`` going back in time.
        """
        from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
        from vtkmodules.vtkCommonCore import vtkPoints
        from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
        from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

        x = np.asarray(x, dtype=np.float64).ravel()
        n = x.size
        y, theta, length = (np.asarray(a, dtype=np.float64).ravel() for a in (y, theta, length))
        if not (y.size == theta.size == length.size == n):
            raise ValueError("x, y, theta and length must have the same length")
        d0 = np.broadcast_to(np.asarray(d0, dtype=np.float64), (n,))
        if np.any(length < 0) or np.any(d0 <= 0):
            raise ValueError("cell lengths must be >= 0 and diameters > 0")
        extra: dict[str, np.ndarray] = {}
        for key, value in (point_data or {}).items():
            if key in _RESERVED_CELL_ARRAYS:
                raise ValueError(f"point_data name {key!r} is reserved")
            arr = np.asarray(value)
            if arr.dtype == np.bool_:
                arr = arr.astype(np.uint8)
            if arr.ndim not in (1, 2) or arr.shape[0] != n:
                raise ValueError(f"point_data[{key!r}] has shape {arr.shape}; expected ({n}, ...)")
            extra[str(key)] = arr
        t_f = _as_time(t)

        m = 2 * CAP_POINTS
        outline = capsule_outlines(x, y, theta, length, d0)
        points = np.zeros((n * (1 + m), 3), dtype=np.float64)
        points[:n, 0], points[:n, 1] = x, y
        points[n:, :2] = outline.reshape(-1, 2)
        ids = n + np.arange(n * m, dtype=np.int64).reshape(n, m)
        poly = vtkPolyData()
        vtk_points = vtkPoints()
        vtk_points.SetData(numpy_to_vtk(points, deep=True))
        poly.SetPoints(vtk_points)

        def _cell_array(offsets: np.ndarray, connectivity: np.ndarray) -> Any:
            cells = vtkCellArray()
            cells.SetData(
                numpy_to_vtkIdTypeArray(offsets.astype(np.int64), deep=True),
                numpy_to_vtkIdTypeArray(connectivity.astype(np.int64), deep=True),
            )
            return cells

        # n vertex cells (the centres), then n closed polylines of m + 1 ids (the outlines).
        poly.SetVerts(_cell_array(np.arange(n + 1), np.arange(n)))
        poly.SetLines(
            _cell_array((m + 1) * np.arange(n + 1), np.column_stack([ids, ids[:, :1]]).ravel())
        )

        owner = np.concatenate([np.arange(n), np.repeat(np.arange(n), m)])
        orientation = np.column_stack([np.cos(theta), np.sin(theta), np.zeros(n)])
        per_cell = {"length": length, "theta": theta, "orientation": orientation, **extra}
        arrays = {key: arr[owner] for key, arr in per_cell.items()}
        arrays["is_centre"] = (np.arange(owner.size) < n).astype(np.uint8)
        for key, full in arrays.items():
            vtk_arr = numpy_to_vtk(np.ascontiguousarray(full), deep=True)
            vtk_arr.SetName(key)
            poly.GetPointData().AddArray(vtk_arr)

        def _write(tmp: Path) -> None:
            writer = vtkXMLPolyDataWriter()
            writer.SetFileName(str(tmp))
            writer.SetInputData(poly)
            writer.SetDataModeToBinary()
            writer.SetCompressorTypeToZLib()
            if writer.Write() != 1:
                raise OSError(f"VTK could not write {tmp}")

        return self._add_frame(t_f, _write)


class FieldWriter(StateWriter):
    """Drives a `FieldSeries` from the run loop: one frame of ``view.vtk_fields()`` at every
    output time, in lab-frame heights (``view.frame_y0``)."""

    def __init__(self, series: FieldSeries) -> None:
        self.series = series
        self.trigger = Every(0.0)

    def _write(self, view) -> None:
        self.series.write(view.t, view.vtk_fields(), y0=view.frame_y0)
