"""VTK time series (pdebact.io.vtk): round trips through meshio and pyvista, resume, atomicity."""

from __future__ import annotations

import os
import shutil
import warnings
from pathlib import Path

import meshio
import numpy as np
import pytest

os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import pyvista as pv  # noqa: E402

with warnings.catch_warnings():
    warnings.simplefilter("ignore", DeprecationWarning)  # FiPy 4.0.3: "numpy.core is deprecated"
    import fipy
    from fipy.meshes.mesh2D import Mesh2D

from pdebact.io import vtk as pvtk  # noqa: E402
from pdebact.io.vtk import CAP_POINTS, CellSeries, FieldSeries, mesh_geometry, read_pvd  # noqa: E402

FIELDS = ("rho_B", "c", "rho", "u")
TIMES = (0.0, 0.1, 0.1 + 0.2)  # 0.30000000000000004: needs repr precision in the .pvd


# ------------------------------------------------------------------------------------------
# meshes
# ------------------------------------------------------------------------------------------


def grid():
    return fipy.Grid2D(nx=7, ny=5, dx=0.5, dy=0.3)


def periodic():
    return fipy.PeriodicGrid2DLeftRight(nx=7, ny=5, dx=0.5, dy=0.3)


def tri():
    return fipy.Tri2D(nx=3, ny=2, dx=1.0, dy=0.7)


def mixed():
    """Quads then triangles (FiPy mesh concatenation): two cell blocks."""
    return fipy.Grid2D(nx=2, ny=2) + (fipy.Tri2D(nx=2, ny=2) + ((2.0,), (0.0,)))


def polygons():
    """Hand-built Mesh2D whose cells are, in order, a triangle, a quad, a pentagon, a triangle."""
    verts = np.array(
        [(0, 0), (1, 0), (2, 0), (3, 0), (0, 1), (1, 1), (2, 1), (3, 1), (2.5, 1.8)], float
    ).T
    cells = [[0, 1, 4], [1, 2, 6, 5], [2, 3, 7, 8, 6], [1, 5, 4]]
    faces: dict[tuple[int, int], tuple[int, tuple[int, int]]] = {}
    cell_faces = []
    for c in cells:
        ids = []
        for a, b in zip(c, c[1:] + c[:1], strict=True):
            key = (min(a, b), max(a, b))
            if key not in faces:  # oriented as its first cell walks it
                faces[key] = (len(faces), (a, b))
            ids.append(faces[key][0])
        cell_faces.append(ids)
    face_vertices = np.array([v for _, v in faces.values()]).T
    cfa = np.ma.masked_all((max(map(len, cell_faces)), len(cells)), dtype=int)
    for j, ids in enumerate(cell_faces):
        cfa[: len(ids), j] = ids
    return Mesh2D(verts, face_vertices, cfa)


def centres(mesh) -> np.ndarray:
    return np.asarray(mesh.cellCenters, dtype=float).T


def random_fields(n: int, rng) -> dict[str, np.ndarray]:
    return {name: rng.random(n) for name in FIELDS}


# ------------------------------------------------------------------------------------------
# helpers reading files back
# ------------------------------------------------------------------------------------------


def meshio_cells(m: meshio.Mesh) -> list[np.ndarray]:
    """Vertex-id rows of every cell, in file order."""
    return [row for block in m.cells for row in block.data]


def vertex_means(points: np.ndarray, cells: list[np.ndarray]) -> np.ndarray:
    return np.array([points[c, :2].mean(axis=0) for c in cells])


def signed_areas(points: np.ndarray, cells: list[np.ndarray]) -> np.ndarray:
    out = []
    for c in cells:
        x, y = points[c, 0], points[c, 1]
        out.append(0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return np.array(out)


def assert_no_temp_files(*folders: Path) -> None:
    for folder in folders:
        leftovers = [p.name for p in folder.iterdir() if p.name.endswith(".tmp")]
        assert not leftovers, leftovers


def check_frame(path: Path, mesh, data: dict[str, np.ndarray]) -> None:
    """Read one .vtu with meshio and pyvista; values and cell order must match FiPy's."""
    m = meshio.read(path)
    cells = meshio_cells(m)
    assert len(cells) == mesh.numberOfCells
    np.testing.assert_allclose(vertex_means(m.points, cells), centres(mesh), rtol=0, atol=1e-12)
    assert np.all(signed_areas(m.points, cells) > 0)
    for name, values in data.items():
        got = np.concatenate(m.cell_data[name])
        assert got.dtype == np.float64
        assert np.array_equal(got, values)

    g = pv.read(path)
    assert g.n_cells == mesh.numberOfCells
    per_cell = np.array([g.get_cell(i).points[:, :2].mean(axis=0) for i in range(g.n_cells)])
    np.testing.assert_allclose(per_cell, centres(mesh), rtol=0, atol=1e-12)
    for name, values in data.items():
        got = np.asarray(g.cell_data[name])
        assert got.dtype == np.float64
        assert np.array_equal(got, values)


# ------------------------------------------------------------------------------------------
# fields
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize("make_mesh", [grid, periodic], ids=["Grid2D", "PeriodicLeftRight"])
def test_field_series_round_trip(tmp_path, make_mesh):
    mesh = make_mesh()
    rng = np.random.default_rng(1)
    series = FieldSeries(tmp_path, mesh)
    written = []
    for t in TIMES:
        data = random_fields(mesh.numberOfCells, rng)
        path = series.write(t, data)
        assert path == tmp_path / "fields" / f"fields_{len(written):05d}.vtu"
        written.append((t, path, data))

    for _, path, data in written:
        check_frame(path, mesh, data)
        g = pv.read(path)
        # pyvista's own cell centres too (quads: parametric centre = vertex mean)
        np.testing.assert_allclose(
            g.cell_centers().points[:, :2], centres(mesh), rtol=0, atol=1e-12
        )

    frames = read_pvd(tmp_path / "fields.pvd")
    assert [t for t, _ in frames] == list(TIMES)
    assert [p.resolve() for _, p in frames] == [p.resolve() for _, p, _ in written]
    assert series.times == list(TIMES)
    text = (tmp_path / "fields.pvd").read_text()
    assert 'file="fields/fields_00000.vtu"' in text  # relative, "/"-separated
    assert 'timestep="0.30000000000000004"' in text

    reader = pv.get_reader(str(tmp_path / "fields.pvd"))
    assert isinstance(reader, pv.PVDReader)
    assert reader.time_values == list(TIMES)
    for t, _, data in written:
        reader.set_active_time_value(t)
        block = reader.read()[0]
        assert np.array_equal(np.asarray(block.cell_data["u"]), data["u"])
    assert_no_temp_files(tmp_path, tmp_path / "fields")


def test_periodic_grid_is_unwrapped():
    mesh = periodic()
    points, cells = mesh_geometry(mesh)
    assert points.shape == (8 * 6, 3) and points.dtype == np.float64
    assert np.all(points[:, 2] == 0)
    assert [kind for kind, _ in cells] == ["quad"]
    (conn,) = (c for _, c in cells)
    np.testing.assert_allclose(points[:, 0].min(), 0.0)
    np.testing.assert_allclose(points[:, 0].max(), 7 * 0.5)
    np.testing.assert_allclose(points[:, 1].max(), 5 * 0.3)
    # every cell is its own dx*dy rectangle (none spans the periodic seam)
    np.testing.assert_allclose(signed_areas(points, list(conn)), 0.5 * 0.3, rtol=1e-12)


@pytest.mark.parametrize(
    "make_mesh",
    [
        grid,
        periodic,
        lambda: fipy.Grid2D(dx=[1.0, 2.0, 0.5], dy=[0.3, 1.0]),
        lambda: fipy.Grid2D(nx=3, ny=2) + ((1.5,), (-2.0,)),
    ],
    ids=["Grid2D", "PeriodicLeftRight", "NonUniformGrid2D", "translated"],
)
def test_lattice_fast_path_matches_fipy_connectivity(make_mesh):
    mesh = make_mesh()
    points, fast = mesh_geometry(mesh)
    general = pvtk._general_blocks(mesh, points, mesh.numberOfCells)
    assert [k for k, _ in fast] == [k for k, _ in general] == ["quad"]
    assert np.array_equal(np.sort(fast[0][1], axis=1), np.sort(general[0][1], axis=1))


@pytest.mark.parametrize(
    "make_mesh, kinds",
    [
        (tri, ["triangle"]),
        (mixed, ["quad", "triangle"]),
        (polygons, ["triangle", "quad", "polygon", "triangle"]),
    ],
    ids=["Tri2D", "quads+triangles", "polygons"],
)
def test_general_meshes_export_in_fipy_order(tmp_path, make_mesh, kinds):
    mesh = make_mesh()
    points, cells = mesh_geometry(mesh)
    assert [k for k, _ in cells] == kinds
    assert sum(len(c) for _, c in cells) == mesh.numberOfCells
    rng = np.random.default_rng(2)
    series = FieldSeries(tmp_path, mesh, name="general")
    data = random_fields(mesh.numberOfCells, rng)
    path = series.write(0.5, data)
    check_frame(path, mesh, data)
    assert read_pvd(tmp_path / "general.pvd") == [(0.5, path)]


@pytest.mark.skipif(shutil.which("gmsh") is None, reason="gmsh is not installed")
def test_gmsh_disk_exports(tmp_path):
    mesh = fipy.Gmsh2D(
        """
        cellSize = 0.2; radius = 1;
        Point(1) = {0, 0, 0, cellSize}; Point(2) = {-radius, 0, 0, cellSize};
        Point(3) = {0, radius, 0, cellSize}; Point(4) = {radius, 0, 0, cellSize};
        Point(5) = {0, -radius, 0, cellSize};
        Circle(6) = {2, 1, 3}; Circle(7) = {3, 1, 4}; Circle(8) = {4, 1, 5};
        Circle(9) = {5, 1, 2}; Line Loop(10) = {6, 7, 8, 9}; Plane Surface(11) = {10};
        """
    )
    data = random_fields(mesh.numberOfCells, np.random.default_rng(3))
    path = FieldSeries(tmp_path, mesh).write(0.0, data)
    check_frame(path, mesh, data)


def test_field_values_keep_dtype_and_shape(tmp_path):
    mesh = grid()
    n = mesh.numberOfCells
    var = fipy.CellVariable(mesh=mesh, value=np.arange(n, dtype=float))
    data = {"var": var, "ids": np.arange(n, dtype=np.int64), "flag": np.arange(n) % 2 == 0}
    data["vec"] = np.random.default_rng(4).random((n, 3))
    g = pv.read(FieldSeries(tmp_path, mesh).write(0.0, data))
    assert np.array_equal(g.cell_data["var"], np.arange(n, dtype=float))
    assert np.array_equal(g.cell_data["ids"], np.arange(n))
    assert np.array_equal(g.cell_data["flag"], (np.arange(n) % 2 == 0).astype(np.uint8))
    assert np.array_equal(g.cell_data["vec"], data["vec"])


def test_field_write_validation(tmp_path):
    mesh = grid()
    series = FieldSeries(tmp_path, mesh)
    with pytest.raises(ValueError, match="shape"):
        series.write(0.0, {"c": np.zeros(mesh.numberOfCells + 1)})
    series.write(1.0, {"c": np.zeros(mesh.numberOfCells)})
    with pytest.raises(ValueError, match="before"):
        series.write(0.5, {"c": np.zeros(mesh.numberOfCells)})
    with pytest.raises(ValueError, match="finite"):
        series.write(float("nan"), {"c": np.zeros(mesh.numberOfCells)})
    with pytest.raises(ValueError, match="name"):
        FieldSeries(tmp_path, mesh, name="../up")
    assert series.times == [1.0]
    assert sorted(p.name for p in (tmp_path / "fields").iterdir()) == ["fields_00000.vtu"]


# ------------------------------------------------------------------------------------------
# cells
# ------------------------------------------------------------------------------------------


def distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    denom = float(ab @ ab)
    s = np.zeros(len(p)) if denom == 0 else np.clip((p - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + s[:, None] * ab), axis=1)


def some_cells():
    x = np.array([1.0, 4.0, -2.5, 0.3])
    y = np.array([2.0, -1.0, 0.5, 7.0])
    theta = np.array([0.0, 0.7, np.pi / 2, -2.9])
    length = np.array([2.0, 3.5, 0.0, 1.25])
    extra = {"growth_rate": np.array([0.1, 0.25, 0.0, 1.5]), "id": np.array([3, 8, 11, 42])}
    return x, y, theta, length, extra


@pytest.mark.parametrize("d0", [1.0, np.array([1.0, 0.8, 1.2, 0.5])], ids=["scalar", "per-cell"])
def test_cell_series_round_trip(tmp_path, d0):
    x, y, theta, length, extra = some_cells()
    n = x.size
    series = CellSeries(tmp_path)
    path = series.write(2.5, x, y, theta, length, d0, point_data=extra)
    assert path == tmp_path / "cells" / "cells_00000.vtp"

    poly = pv.read(path)
    assert isinstance(poly, pv.PolyData)
    m = 2 * CAP_POINTS
    assert poly.n_points == n * (1 + m)
    # centres: n vertex cells on points 0..n-1
    assert np.array_equal(poly.verts, np.column_stack([np.ones(n), np.arange(n)]).ravel())
    assert np.array_equal(poly.points[:n], np.column_stack([x, y, np.zeros(n)]))
    pd = poly.point_data
    assert np.array_equal(pd["length"][:n], length)
    assert np.array_equal(pd["theta"][:n], theta)
    np.testing.assert_allclose(
        pd["orientation"][:n], np.column_stack([np.cos(theta), np.sin(theta), np.zeros(n)])
    )
    assert np.array_equal(pd["growth_rate"][:n], extra["growth_rate"])
    assert np.array_equal(pd["id"][:n], extra["id"])
    assert np.array_equal(pd["is_centre"], (np.arange(poly.n_points) < n).astype(np.uint8))

    # outlines: n closed polylines, every point d0/2 from its cell's axis segment
    lines = poly.lines.reshape(n, m + 2)
    assert np.all(lines[:, 0] == m + 1)
    assert np.array_equal(lines[:, 1], lines[:, -1])  # closed
    d0s = np.broadcast_to(d0, (n,))
    for i in range(n):
        ids = lines[i, 1:-1]
        assert len(set(ids)) == m
        u = np.array([np.cos(theta[i]), np.sin(theta[i])])
        c = np.array([x[i], y[i]])
        a, b = c - 0.5 * length[i] * u, c + 0.5 * length[i] * u
        dist = distance_to_segment(poly.points[ids, :2], a, b)
        np.testing.assert_allclose(dist, 0.5 * d0s[i], rtol=0, atol=1e-9)
        # the outline carries its cell's data, so colouring by growth_rate colours the capsule
        assert np.all(pd["growth_rate"][ids] == extra["growth_rate"][i])
        assert np.all(pd["id"][ids] == extra["id"][i])
        # the outline goes once around the capsule (turning angle 2*pi, counter-clockwise)
        q = poly.points[ids, :2]
        area = 0.5 * np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])
        exact = length[i] * d0s[i] + np.pi * d0s[i] ** 2 / 4
        assert 0.97 * exact < area <= exact

    reader = pv.get_reader(str(tmp_path / "cells.pvd"))
    assert reader.time_values == [2.5]
    assert read_pvd(tmp_path / "cells.pvd") == [(2.5, path)]
    assert_no_temp_files(tmp_path, tmp_path / "cells")


def test_cell_series_empty_frame_and_validation(tmp_path):
    series = CellSeries(tmp_path)
    path = series.write(0.0, [], [], [], [], 1.0, point_data={"growth_rate": []})
    poly = pv.read(path)
    assert poly.n_points == 0 and poly.n_cells == 0
    x, y, theta, length, extra = some_cells()
    with pytest.raises(ValueError, match="reserved"):
        series.write(1.0, x, y, theta, length, 1.0, point_data={"theta": theta})
    with pytest.raises(ValueError, match="shape"):
        series.write(1.0, x, y, theta, length, 1.0, point_data={"id": [1, 2]})
    with pytest.raises(ValueError, match="length"):
        series.write(1.0, x, y[:2], theta, length, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        series.write(1.0, x, y, theta, -length, 1.0)
    assert series.times == [0.0]


# ------------------------------------------------------------------------------------------
# resume, restart, atomicity
# ------------------------------------------------------------------------------------------


def test_field_series_resume_drops_later_frames(tmp_path):
    mesh = grid()
    n = mesh.numberOfCells
    series = FieldSeries(tmp_path, mesh)
    for k, t in enumerate([0.0, 1.0, 2.0]):
        series.write(t, {"c": np.full(n, float(k))})

    resumed = FieldSeries.resume(tmp_path, mesh, t_max=1.5)
    assert resumed.times == [0.0, 1.0]
    assert read_pvd(tmp_path / "fields.pvd") == resumed.frames  # the .pvd is consistent at once
    assert sorted(p.name for p in (tmp_path / "fields").iterdir()) == [
        "fields_00000.vtu",
        "fields_00001.vtu",
    ]
    new = np.full(n, 7.0)
    path = resumed.write(1.75, {"c": new})

    frames = read_pvd(tmp_path / "fields.pvd")
    assert [t for t, _ in frames] == [0.0, 1.0, 1.75]
    assert frames[-1][1] == path
    on_disk = sorted((tmp_path / "fields").iterdir())
    assert [p.resolve() for p in on_disk] == [p.resolve() for _, p in frames]
    assert np.array_equal(pv.read(path).cell_data["c"], new)  # not the stale t = 2 frame
    assert np.array_equal(pv.read(frames[1][1]).cell_data["c"], np.full(n, 1.0))
    assert pv.get_reader(str(tmp_path / "fields.pvd")).time_values == [0.0, 1.0, 1.75]

    # t_max=None keeps everything and appends
    again = FieldSeries.resume(tmp_path, mesh)
    assert again.times == [0.0, 1.0, 1.75]
    again.write(3.0, {"c": new})
    assert [t for t, _ in read_pvd(tmp_path / "fields.pvd")] == [0.0, 1.0, 1.75, 3.0]
    # resuming where nothing was written starts an empty series
    assert FieldSeries.resume(tmp_path / "elsewhere", mesh).times == []
    assert_no_temp_files(tmp_path, tmp_path / "fields")


def test_cell_series_resume_drops_later_frames(tmp_path):
    x, y, theta, length, extra = some_cells()
    series = CellSeries(tmp_path)
    for t in [0.0, 1.0, 2.0]:
        series.write(t, x + t, y, theta, length, 1.0, point_data=extra)
    resumed = CellSeries.resume(tmp_path, t_max=1.5)
    path = resumed.write(1.75, x - 10.0, y, theta, length, 1.0, point_data=extra)
    frames = read_pvd(tmp_path / "cells.pvd")
    assert [t for t, _ in frames] == [0.0, 1.0, 1.75]
    assert sorted(p.name for p in (tmp_path / "cells").iterdir()) == [
        f"cells_{k:05d}.vtp" for k in range(3)
    ]
    assert np.array_equal(pv.read(path).points[: x.size, 0], x - 10.0)
    assert pv.get_reader(str(tmp_path / "cells.pvd")).time_values == [0.0, 1.0, 1.75]


def test_new_series_replaces_an_old_one(tmp_path):
    mesh = grid()
    n = mesh.numberOfCells
    old = FieldSeries(tmp_path, mesh)
    for t in TIMES:
        old.write(t, {"c": np.zeros(n)})
    fresh = FieldSeries(tmp_path, mesh)
    assert read_pvd(tmp_path / "fields.pvd") == []
    assert list((tmp_path / "fields").iterdir()) == []
    fresh.write(5.0, {"c": np.ones(n)})
    assert [t for t, _ in read_pvd(tmp_path / "fields.pvd")] == [5.0]


def test_failed_write_leaves_previous_state(tmp_path, monkeypatch):
    mesh = grid()
    n = mesh.numberOfCells
    series = FieldSeries(tmp_path, mesh)
    first = series.write(0.0, {"c": np.zeros(n)})
    before = (tmp_path / "fields.pvd").read_bytes()

    def broken_write(filename, *args, **kwargs):
        Path(filename).write_bytes(b"<VTKFile truncated")
        raise OSError("disk full")

    monkeypatch.setattr(meshio, "write", broken_write)
    with pytest.raises(OSError, match="disk full"):
        series.write(1.0, {"c": np.ones(n)})
    monkeypatch.undo()

    assert (tmp_path / "fields.pvd").read_bytes() == before
    assert sorted((tmp_path / "fields").iterdir()) == [first]
    assert_no_temp_files(tmp_path, tmp_path / "fields")
    assert series.times == [0.0]
    series.write(1.0, {"c": np.ones(n)})
    assert [t for t, _ in read_pvd(tmp_path / "fields.pvd")] == [0.0, 1.0]


def test_pvd_times_round_trip_exactly(tmp_path):
    times = [0.0, 1 / 3, 1e-300, 12345.678901234567, 2.0**60 + 0.5]
    files = [tmp_path / "sub" / f"f_{k}.vtu" for k in range(len(times))]
    pvtk.write_pvd(tmp_path / "x.pvd", zip(times, files, strict=True))
    assert read_pvd(tmp_path / "x.pvd") == list(zip(times, files, strict=True))
    assert 'file="sub/f_0.vtu"' in (tmp_path / "x.pvd").read_text()
    assert_no_temp_files(tmp_path)


def test_runs_write_vtk_series_that_match_the_observables(tmp_path):
    """A continuum and an agent run with output.vtk = true: .pvd times are the output times."""
    import pdebact
    from tests.helpers import small_scene
    from tests.models.test_agents import agent_scene

    sc = small_scene(
        {"nutrient_diffusion": {"D": 0.1}, "growth": {"gamma": 1.0}},
        n=8,
        t_end=1.0,
        **{"output.vtk": True},
    )
    r = pdebact.run(sc, out=tmp_path / "c")
    frames = read_pvd(tmp_path / "c" / "fields.pvd")
    np.testing.assert_array_equal([t for t, _ in frames], r.observables["t"])
    last = meshio.read(frames[-1][1])
    np.testing.assert_array_equal(last.cell_data["rho_B"][0], r.model.rho_b)

    sc = agent_scene({"growth": {}, "mechanics": {}}, t_end=0.5, **{"output.vtk": True})
    r = pdebact.run(sc, out=tmp_path / "a")
    cells = read_pvd(tmp_path / "a" / "cells.pvd")
    assert [t for t, _ in cells] == list(r.observables["t"])
    poly = pv.read(cells[-1][1])
    centres = poly.point_data["is_centre"] == 1
    np.testing.assert_allclose(poly.points[centres, 0], r.model.cells.x)
    np.testing.assert_allclose(poly.point_data["length"][centres], r.model.cells.length)
