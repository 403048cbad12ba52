"""`pdebact render` draws every frame of a run from its VTK series, headlessly."""

import subprocess
import sys

import matplotlib.pyplot as plt
import pytest

import pdebact
from tests.helpers import small_scene
from tests.models.test_agents import agent_scene


def test_render_continuum_frames_and_gif(tmp_path):
    sc = small_scene({"growth": {"gamma": 1.0}, "bacteria_diffusion": {"D_B": 1e-3}}, n=10,
                     t_end=1.0, **{"output.vtk": True})  # fmt: skip
    r = pdebact.run(sc, out=tmp_path / "c")
    from pdebact.runs.render import render

    files = render(tmp_path / "c", fmt="gif")
    pngs = [f for f in files if f.suffix == ".png"]
    assert len(pngs) == len(r.observables["t"])
    assert files[-1].suffix == ".gif" and files[-1].stat().st_size > 0
    img = plt.imread(pngs[-1])
    assert img.ndim == 3 and img.shape[0] > 100


def test_render_agents_and_refusals(tmp_path):
    sc = agent_scene({"growth": {}, "mechanics": {}}, t_end=0.5, **{"output.vtk": True})
    pdebact.run(sc, out=tmp_path / "a")
    cmd = [sys.executable, "-m", "pdebact", "render", str(tmp_path / "a"), "--every", "2"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert len(list((tmp_path / "a" / "render").glob("frame_*.png"))) == 2  # t = 0, 0.5 of 3

    sc = small_scene({"growth": {"gamma": 1.0}}, n=6, t_end=0.5)
    pdebact.run(sc, out=tmp_path / "novtk")
    with pytest.raises(pdebact.SceneError, match="output.vtk=true"):
        from pdebact.runs.render import render

        render(tmp_path / "novtk")
