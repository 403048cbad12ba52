"""Render a finished (or interrupted) run again: one PNG per output frame, optionally a GIF/MP4.

``pdebact render DIR`` reads the run's VTK series (``fields.pvd``, and ``cells.pvd`` for agents;
written when the scene has ``output.vtk = true``) and draws every frame headlessly with matplotlib:
continuum runs as ρ_B/ρ with the paper's black-to-yellow map, agent runs as capsules coloured by
growth rate over the nutrient field. Without a VTK series only the last state (from
``checkpoint.npz``) can be drawn, and the command says so. A GIF needs only Pillow (a matplotlib
dependency); an MP4 needs an ``ffmpeg`` executable on the PATH.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from ..errors import SceneError
from ..io.pictures import save_colony_png, save_fraction_png, save_mesh_fraction_png
from ..io.vtk import read_pvd
from .results import read_cells_frame as _cells
from .results import read_run_scene as _scene


def render(
    run_dir: str | os.PathLike, fmt: str = "png", every: int = 1, out: str | None = None
) -> list[Path]:
    """Draw every ``every``-th frame of a run; return the written files.

    Parameters
    ----------
    run_dir : path
        The run's output folder.
    fmt : {"png", "gif", "mp4"}
        PNG frames only, or also an animation of them.
    every : int
        Draw one frame in ``every``.
    out : path, optional
        Folder for the frames (default ``run_dir/render``).
    """
    import meshio

    run_dir = Path(run_dir)
    scene = _scene(run_dir)
    target = Path(out) if out else run_dir / "render"
    target.mkdir(parents=True, exist_ok=True)
    d = scene.domain
    fields_pvd = run_dir / "fields.pvd"
    if not fields_pvd.is_file():
        raise SceneError(
            str(run_dir), "has no VTK series to render (rerun with --set output.vtk=true)"
        )
    frames = read_pvd(fields_pvd)[:: max(1, int(every))]
    cell_frames = dict(read_pvd(run_dir / "cells.pvd")) if scene.kind == "agents" else {}
    written: list[Path] = []
    for k, (t, path) in enumerate(frames):
        data = {name: arr[0] for name, arr in meshio.read(path).cell_data.items()}
        png = target / f"frame_{k:05d}.png"
        if scene.kind == "agents":
            cells = _cells(cell_frames[t]) if t in cell_frames else _cells(path)
            save_colony_png(
                png, cells["x"], cells["y"], cells["theta"], cells["length"],
                scene.initial.d0, cells["growth_rate"], data["c"].reshape(d.ny, d.nx),
                d.Lx, d.Ly, t, title=scene.name,
            )  # fmt: skip
        elif d.get("shape", "rectangle") == "disk":  # drawn on the frame's own triangles
            m = meshio.read(path)
            tri = np.concatenate([c.data for c in m.cells if c.type == "triangle"])
            save_mesh_fraction_png(png, m.points, tri, data["u"], t, title=scene.name)
        else:
            u = data["u"].reshape(d.ny, d.nx)
            save_fraction_png(png, u, d.Lx, d.Ly, t, title=scene.name)
        written.append(png)
    if fmt in ("gif", "mp4") and written:
        written.append(_animate(written, target / f"{scene.name}.{fmt}", fmt))
    return written


def _animate(pngs: list[Path], path: Path, fmt: str) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.animation as animation
    import matplotlib.pyplot as plt

    if fmt == "mp4" and shutil.which("ffmpeg") is None:
        raise SceneError(str(path), "an MP4 needs ffmpeg on the PATH (a GIF does not)")
    first = plt.imread(pngs[0])
    fig = plt.figure(figsize=(first.shape[1] / 100, first.shape[0] / 100), dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.axis("off")
    im = ax.imshow(first)

    def update(i):
        im.set_data(plt.imread(pngs[i]))
        return (im,)

    anim = animation.FuncAnimation(fig, update, frames=len(pngs), blit=True)
    writer = animation.PillowWriter(fps=5) if fmt == "gif" else animation.FFMpegWriter(fps=5)
    anim.save(path, writer=writer)
    plt.close(fig)
    return path
