"""`build(scene)`: assemble a model from exactly the effects a scene lists."""

from __future__ import annotations

from typing import Any

from ..parallel.ranks import Ranks
from ..scene.effects import Effect, effects_for
from ..scene.schema import Scene


def make_effects(scene: Scene) -> list[Effect]:
    """One effect object per ``[effects.NAME]`` table of the scene, in registry order."""
    registry = effects_for(scene.kind)
    return [
        cls(**dict(scene.effects[name])) for name, cls in registry.items() if name in scene.effects
    ]


#: the model kinds: scene kind -> (module of this package, its builder function). A new kind is
#: a module here with a builder ``(scene, effects, ranks) -> model`` that provides what the run loop
#: reads (`pdebact.runs.runner`), its scene sections (`pdebact.scene.schema.KINDS`) and its
#: effects (`pdebact.scene.effects`); nothing else changes.
MODEL_KINDS = {
    "continuum": ("continuum", "build_continuum"),
    "agents": ("agents", "build_agents"),
}


def build(scene: Scene, ranks: Ranks | None = None) -> Any:
    """Assemble the model of a validated scene.

    Parameters
    ----------
    scene : Scene
        From `pdebact.load_scene`.
    ranks : pdebact.parallel.ranks.Ranks, optional
        The processes the model runs on (a partitioned model splits its grid over them);
        default: those of the scene's backend (`pdebact.parallel.ranks.ranks_for`).

    Returns
    -------
    pdebact.models.continuum.ContinuumModel or pdebact.models.agents.AgentModel
        For ``kind = "continuum"`` or ``"agents"`` (`MODEL_KINDS`).
    """
    import importlib

    from ..solvers import suite

    effects = make_effects(scene)
    suite.request(scene.solver.backend)  # before FiPy is first imported
    try:
        module, builder = MODEL_KINDS[scene.kind]
    except KeyError:  # pragma: no cover - the scene check knows the same kinds
        raise ValueError(f"no model builder for scene kind {scene.kind!r}") from None
    make = getattr(importlib.import_module(f".{module}", __package__), builder)
    return make(scene, effects, ranks)
