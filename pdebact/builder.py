"""`build(scene)`: assemble a model from exactly the effects a scene lists."""

from __future__ import annotations

from typing import Any

from .effects import Effect, effects_for
from .scene import Scene


def make_effects(scene: Scene) -> list[Effect]:
    """One effect object per ``[effects.NAME]`` table of the scene, in registry order."""
    registry = effects_for(scene.kind)
    return [
        cls(**dict(scene.effects[name])) for name, cls in registry.items() if name in scene.effects
    ]


def build(scene: Scene) -> Any:
    """Assemble the model of a validated scene.

    Parameters
    ----------
    scene : Scene
        From `pdebact.load_scene`.

    Returns
    -------
    pdebact.continuum.ContinuumModel or pdebact.agents.AgentModel
        For ``kind = "continuum"`` or ``"agents"``.
    """
    effects = make_effects(scene)
    from . import solver_suite

    solver_suite.request(scene.solver.backend)  # before FiPy is first imported
    if scene.kind == "continuum":
        from .continuum import build_continuum

        return build_continuum(scene, effects)
    if scene.kind == "agents":
        from .agents import build_agents

        return build_agents(scene, effects)
    raise ValueError(f"no model builder for scene kind {scene.kind!r}")  # pragma: no cover
