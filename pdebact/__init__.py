"""pdebact: spreading of non-motile bacteria on a hard agar plate.

Continuum nutrient–bacteria models (NB, NBNL, sNB, sNBNL) on FiPy meshes, and an agent-based
model of growing, dividing rod-shaped cells (package ``particles``).

>>> import pdebact
>>> scene = pdebact.load_scene("fisher-front", {"scene.t_end": 1.0})
>>> result = pdebact.run(scene)            # doctest: +SKIP
>>> result.observables["front_position"]   # doctest: +SKIP
"""

from .errors import DivergenceError, SceneError
from .models.builder import build
from .runs.results import RunFolder, SweepFolder, open_run, open_sweep
from .runs.runner import RunInterrupted, RunResult, resume, run
from .runs.sweep import SweepResult, sweep
from .scene import Scene, builtin_scenes, load_scene, scene_from_dict

__version__ = "0.1.0"

__all__ = [
    "DivergenceError",
    "RunInterrupted",
    "RunFolder",
    "RunResult",
    "Scene",
    "SceneError",
    "build",
    "builtin_scenes",
    "load_scene",
    "open_run",
    "open_sweep",
    "resume",
    "run",
    "scene_from_dict",
    "sweep",
    "SweepFolder",
    "SweepResult",
]
