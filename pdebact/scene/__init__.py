"""The scene layer: a frozen, validated description of one run (`schema`), read from TOML.

`params` checks one table of keys, `effects` is the registry of the effects a scene may name
(each contributes its `terms` to a model), `schema` holds the sections, the checks and
`Scene`. Nothing here builds a model or imports FiPy.
"""

from .schema import (
    Scene,
    builtin_scenes,
    dumps_toml,
    load_scene,
    parse_override,
    scene_from_dict,
    seam_margin,
    window_defaults,
    window_sizes,
)

__all__ = [
    "Scene", "builtin_scenes", "dumps_toml", "load_scene", "parse_override", "scene_from_dict",
    "seam_margin", "window_defaults", "window_sizes",
]  # fmt: skip
