"""Scenes: one TOML file that says which physical effects exist and with which parameters.

`load_scene` reads a file or a built-in scene, applies ``--set KEY=VALUE`` overrides, validates
everything and returns a frozen `Scene`. Every refusal is a `SceneError` whose message is one line
naming the dotted key, raised before any field is allocated.

Sections: ``[scene]`` (kind, t_end, dt, seed), ``[domain]``, ``[initial]``, ``[effects.NAME]`` (one
table per effect, see `pdebact.scene.effects`), ``[output]`` and ``[solver]``.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..errors import SceneError
from . import effects as _effects
from .params import Param, check_table, unknown_key

# --------------------------------------------------------------------------- schemas

SCENE_SCHEMA = {
    "kind": Param("str", doc='"continuum" or "agents"'),
    "t_end": Param("float", bound="positive", doc="simulated time to reach"),
    "dt": Param("float|auto", default="auto", bound="positive", doc='time step, or "auto"'),
    "seed": Param("int", default=0, bound="nonnegative", doc="seed of every random stream"),
    "description": Param("str", default="", doc="free text"),
}

OUTPUT_SCHEMA = {
    "every": Param(
        "float", default=None, bound="positive", doc="sampling interval (default t_end/100)"
    ),
    "checkpoint_every": Param(
        "float", default=None, bound="positive", doc="checkpoint interval (default t_end/10)"
    ),
    "png": Param("bool", default=True, doc="write PNG pictures and plots"),
    "png_every": Param(
        "float", default=None, bound="positive", doc="PNG snapshot interval (default t_end/10)"
    ),
    "vtk": Param("bool", default=False, doc="write a VTK time series for ParaView"),
}

SOLVER_SCHEMA = {
    "backend": Param(
        "str",
        default="auto",
        choices=("auto", "fipy", "spectral", "petsc"),
        doc="solver layer; petsc: FiPy's PETSc suite, one grid over MPI ranks",
    ),
    "method": Param(
        "str", default="auto", choices=("auto", "lu", "cg"), doc="linear solver (see the docs)"
    ),
    "tolerance": Param(
        "float", default=1e-10, bound="fraction", doc="CG: residual / initial residual"
    ),
    "max_iterations": Param("int", default=5000, bound="positive", doc="iterations per solve"),
    "time_order": Param(
        "int",
        default=1,
        choices=(1, 2),
        doc="continuum step: 1 (Lie splitting, ≥ 0 for any dt) or 2 (Strang, second order)",
    ),
    "dt_tolerance": Param(
        "float",
        default=1e-2,
        bound="fraction",
        doc='scene.dt = "auto" (continuum): the error of ρ_B it allows, relative to C0',
    ),
}

CONTINUUM_DOMAIN = {
    "shape": Param(
        "str",
        default="rectangle",
        choices=("rectangle", "disk"),
        doc='"rectangle" (a grid of nx × ny cells) or "disk" (a round plate meshed by Gmsh)',
    ),  # fmt: skip
    "Lx": Param("float", default=None, bound="positive", doc="rectangle: width, length units"),
    "Ly": Param("float", default=None, bound="positive", doc="rectangle: height, length units"),
    "nx": Param("int", default=None, bound="positive", doc="rectangle: cells along x"),
    "ny": Param("int", default=None, bound="positive", doc="rectangle: cells along y"),
    "radius": Param("float", default=None, bound="positive", doc="disk: radius, length units"),
    "cell_size": Param(
        "float", default=None, bound="positive", doc="disk: target edge of the triangles"
    ),
    "boundary": Param(
        "str", default="neumann", choices=("neumann", "periodic-x"), doc="boundaries"
    ),
    "window": Param(
        "bool", default=False, doc="co-moving window: the grid follows the front along y"
    ),
    "window_behind": Param(
        "float",
        default=None,
        bound="positive",
        doc="window: colonised height kept below the front (default 3 √(D/γC0) + 10/λ*)",
    ),
    "window_ahead": Param(
        "float",
        default=None,
        bound="positive",
        doc="window: least room above the front's highest point (default 20/λ* + 2 D/v*)",
    ),
}

CONTINUUM_INITIAL = {
    "C0": Param("float", bound="nonnegative", doc="initial nutrient ahead of the colony"),
    "a": Param(
        "float", default=20.0, bound="positive", doc="steepness of the tanh front, 1/length"
    ),
    "b": Param("float", default=1.0, doc="rectangle: initial front position y"),
    "r0": Param(
        "float",
        default=None,
        bound="positive",
        doc="disk: radius of the initial colony at the centre (default radius/10)",
    ),  # fmt: skip
}

#: the domain keys of each continuum shape (the others are refused)
SHAPE_KEYS = {
    "rectangle": ("Lx", "Ly", "nx", "ny"),
    "disk": ("radius", "cell_size"),
}

AGENT_DOMAIN = {
    "Lx": Param("float", bound="positive", doc="box width, µm"),
    "Ly": Param("float", bound="positive", doc="box height, µm"),
    "nx": Param("int", bound="positive", doc="nutrient grid cells along x"),
    "ny": Param("int", bound="positive", doc="nutrient grid cells along y"),
    "boundary": Param("str", default="periodic", choices=("periodic",), doc="agents: periodic"),
    "fill": Param(
        "bool",
        default=False,
        doc="line: let the colony fill the periodic box (its fronts meet at the seam y = 0 = Ly; "
        "the front columns are NaN from then on); false: stop the run there",
    ),
}

AGENT_INITIAL = {
    "C0": Param("float", bound="nonnegative", doc="initial nutrient (half-saturation units)"),
    "inoculum": Param(
        "str",
        default="line",
        choices=("line", "cells", "point"),
        doc='"line" (cells on a line), "cells" (given one by one), "point" (from a point)',
    ),
    "n_cells": Param(
        "int",
        default=None,
        bound="positive",
        doc="line: number of cells (default 300); point: number of cells (default 1)",
    ),
    "x0": Param("float", default=None, doc="point: x of the inoculum centre, µm (default Lx/2)"),
    "y0": Param(
        "float",
        default=None,
        doc="line: height of the line; point: y of the inoculum centre; µm (default Ly/2)",
    ),
    "spread": Param(
        "float",
        default=None,
        bound="nonnegative",
        doc="point: radius of the disk the cells are placed in uniformly, µm (default 0 for one "
        "cell, at the centre; l_max for more)",
    ),
    "strip": Param(
        "float", default=None, bound="positive", doc="line: strip height (default l_max)"
    ),
    "length": Param("float", default=None, bound="positive", doc="initial cylinder length, µm"),
    "d0": Param("float", default=1.0, bound="positive", doc="cell diameter, µm"),
    "cells": Param("cells", default=None, doc="cells: list of [x, y, theta, l] rows"),
}


@dataclass(frozen=True)
class KindSpec:
    """The sections that differ between kinds of scene."""

    domain: Mapping[str, Param]
    initial: Mapping[str, Param]


KINDS: dict[str, KindSpec] = {
    "continuum": KindSpec(CONTINUUM_DOMAIN, CONTINUUM_INITIAL),
    "agents": KindSpec(AGENT_DOMAIN, AGENT_INITIAL),
}

TOP_LEVEL = ("scene", "domain", "initial", "effects", "output", "solver")


# --------------------------------------------------------------------------- frozen containers


class Section(Mapping):
    """A read-only table of a scene; keys are also attributes (``scene.domain.nx``)."""

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, Any]) -> None:
        object.__setattr__(self, "_data", {k: _freeze(v) for k, v in data.items()})

    def __getitem__(self, key: str) -> Any:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __getattr__(self, key: str) -> Any:
        try:
            return self._data[key]
        except KeyError:
            raise AttributeError(key) from None

    def __setattr__(self, key: str, value: Any) -> None:
        raise AttributeError("scene sections are read-only; use Scene.replace or --set")

    def __repr__(self) -> str:
        return f"Section({self._data!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self.items()) == dict(other.items())

    __hash__ = None  # type: ignore[assignment]


def _freeze(v: Any) -> Any:
    if isinstance(v, Mapping):
        return Section(v)
    if isinstance(v, list):
        return tuple(_freeze(x) for x in v)
    return v


def _thaw(v: Any) -> Any:
    if isinstance(v, Mapping):  # unset optional keys (None) are left out, as in scene.toml
        return {k: _thaw(x) for k, x in v.items() if x is not None}
    if isinstance(v, tuple):
        return [_thaw(x) for x in v]
    return v


@dataclass(frozen=True)
class Scene:
    """A validated, immutable scene.

    Attributes
    ----------
    name : str
        Built-in name or file stem.
    kind : str
        ``"continuum"`` or ``"agents"``.
    t_end : float
        Simulated time to reach.
    dt : float
        Time step (``"auto"`` resolved to a number).
    seed : int
        Root of every random stream (`numpy.random.SeedSequence`).
    domain, initial, output, solver : Section
        The validated tables, defaults filled in.
    effects : Section
        One `Section` of parameters per enabled effect, by effect name.
    given : Section or None
        The tables as given (after overrides, before defaults were filled in): what `replace`
        starts from, so that a default derived from another key (``output.every`` from
        ``t_end``, ``dt = "auto"``) is derived again. Not part of equality.
    """

    name: str
    kind: str
    t_end: float
    dt: float
    seed: int
    description: str
    domain: Section
    initial: Section
    effects: Section
    output: Section
    solver: Section
    given: Section | None = field(default=None, compare=False, repr=False)

    def to_dict(self) -> dict[str, Any]:
        """The resolved scene as plain nested dicts (what ``scene.toml`` holds)."""
        head = {"kind": self.kind, "t_end": self.t_end, "dt": self.dt, "seed": self.seed}
        if self.description:
            head["description"] = self.description
        return {
            "scene": head,
            "domain": _thaw(self.domain),
            "initial": _thaw(self.initial),
            "effects": _thaw(self.effects),
            "output": _thaw(self.output),
            "solver": _thaw(self.solver),
        }

    def to_toml(self) -> str:
        """The resolved scene as TOML text; loading it gives an equal scene."""
        return dumps_toml(self.to_dict())

    def replace(self, **overrides: Any) -> Scene:
        """A new scene with dotted-key overrides applied to the tables as given, validated
        again: defaults derived from other keys (``output.every``, ``output.checkpoint_every``,
        ``output.png_every`` from ``t_end``; ``dt = "auto"``) are derived anew."""
        base = self.given if self.given is not None else self.to_dict()
        return scene_from_dict(base, name=self.name, overrides=overrides)

    def has(self, effect: str) -> bool:
        """Whether the scene enables an effect."""
        return effect in self.effects

    def rng_streams(self, n: int) -> list:
        """``n`` independent `SeedSequence` children of the scene seed, in a fixed order."""
        import numpy as np

        return np.random.SeedSequence(self.seed).spawn(n)


# --------------------------------------------------------------------------- loading


def builtin_scenes() -> dict[str, Path]:
    """Names and paths of the scenes shipped with the package."""
    root = resources.files("pdebact") / "scenes"
    return {
        Path(p.name).stem: Path(str(p))
        for p in sorted(root.iterdir(), key=lambda q: q.name)
        if p.name.endswith(".toml")
    }


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``KEY=VALUE``; VALUE is read as a TOML value, or else kept as a bare string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError(text, "an override must look like KEY=VALUE, e.g. domain.nx=64")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    return key, value


def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    for key, value in overrides.items():
        parts = key.split(".")
        if parts[0] not in TOP_LEVEL:
            raise unknown_key("", parts[0], list(TOP_LEVEL))
        if len(parts) < 2:
            raise SceneError(key, "name a key inside the table, e.g. domain.nx=64")
        node = data
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise SceneError(".".join(parts[: i + 1]), "is a value, not a table")
            node = child
        if parts[0] == "effects" and len(parts) == 2 and value is False:
            node.pop(parts[1], None)  # --set effects.noise=false removes an effect
        else:
            node[parts[-1]] = value


def _memory_available() -> int:
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - exotic platforms
        return 1 << 62


#: the measured worst-case step error of the mean-field front per ``solver.time_order``:
#: max|Δρ_B|/C0 ≤ A (γC0Δt)^q, as (A, q), over D/D_B = 1 … 200, C0 = 0.25 … 4 and grids of
#: λ*Δy = 0.45 … 1.8 (``python -m validation.auto_dt``; `tests/validation/test_auto_dt_data.py`
#: holds these equal to what its committed data give)
DT_ERROR = {1: (0.45, 0.95), 2: (1.9, 1.8)}


def auto_dt(
    kind: str,
    effects: Mapping[str, Mapping[str, Any]],
    initial: Mapping,
    every: float,
    tolerance: float = 1e-2,
    order: int = 1,
) -> float:
    r"""The time step chosen for ``dt = "auto"``.

    Continuum, with growth: the implicit diffusion is stable for any step, so dt is set by
    accuracy. The step error of the mean-field front was measured (`DT_ERROR`):
    :math:`\max|\Delta\rho_B|/C_0 \le A\,(\gamma C_0\Delta t)^q`, so
    :math:`\gamma C_0\Delta t = (\text{tol}/A)^{1/q}` keeps it within ``tolerance``
    (``solver.dt_tolerance``): at the default 1e-2, :math:`\gamma C_0\Delta t` = 0.018 for
    ``time_order = 1`` and 0.054 for 2. With noise the rule bounds the deterministic part (the
    noise's own splitting error is measured in the validation, README "Status"). Without growth,
    the output interval. Never longer than the output interval. Agents: 0.01 h, the coupling
    step of growth, division and nutrient (the mechanics sub-steps adapt inside it).
    """
    if kind == "agents":
        return float(min(every, 0.01))
    dt = every
    if "growth" in effects:
        rate = effects["growth"]["gamma"] * max(initial.get("C0", 1.0), 1e-12)
        a, q = DT_ERROR[order]
        dt = min(dt, (tolerance / a) ** (1.0 / q) / rate)
    return float(dt)


def scene_from_dict(
    data: Mapping[str, Any],
    name: str = "scene",
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
    check_memory: bool = True,
) -> Scene:
    """Validate a scene given as nested dicts (as `tomllib` returns them).

    Parameters
    ----------
    data : mapping
        The scene tables.
    name : str
        Name recorded in the scene.
    overrides : mapping of dotted keys to values, or iterable of ``"KEY=VALUE"`` strings
        Applied before validation.
    check_memory : bool
        Refuse a grid whose estimated memory exceeds what this machine has available.

    Raises
    ------
    SceneError
        One line naming the key and what is wrong.
    """
    raw = _thaw(data)
    if not isinstance(raw, dict):
        raise SceneError("scene", "a scene must be a table of tables")
    if overrides:
        if not isinstance(overrides, Mapping):
            overrides = dict(parse_override(s) for s in overrides)
        _apply_overrides(raw, overrides)
    given = _freeze(raw)
    for key in raw:
        if key not in TOP_LEVEL:
            raise unknown_key("", key, list(TOP_LEVEL))
    head = check_table("scene", raw.get("scene", {}), SCENE_SCHEMA)
    kind = head["kind"]
    if kind not in KINDS:
        known = ", ".join(f'"{k}"' for k in KINDS)
        raise SceneError("scene.kind", f"must be one of {known}, got {kind!r}")
    spec = KINDS[kind]
    domain = check_table("domain", raw.get("domain", {}), spec.domain)
    initial = check_table("initial", raw.get("initial", {}), spec.initial)
    solver = check_table("solver", raw.get("solver", {}), SOLVER_SCHEMA)
    output = check_table("output", raw.get("output", {}), OUTPUT_SCHEMA)

    registry = _effects.effects_for(kind)
    table = raw.get("effects", {})
    if not isinstance(table, Mapping):
        raise SceneError("effects", "must hold one table per effect, e.g. [effects.growth]")
    effects: dict[str, dict[str, Any]] = {}
    for ename, params in table.items():
        if ename not in registry:
            raise unknown_key("effects", ename, registry)
        effects[ename] = check_table(f"effects.{ename}", params, registry[ename].params)
    for ename in effects:
        for need in registry[ename].requires:
            if need not in effects:
                raise SceneError(
                    f"effects.{ename}", f"needs effect '{need}', which the scene does not have"
                )

    t_end = head["t_end"]
    if output["every"] is None:
        output["every"] = t_end / 100.0
    if output["every"] > t_end:
        raise SceneError(
            "output.every", f"is longer than scene.t_end ({output['every']} > {t_end})"
        )
    if output["checkpoint_every"] is None:
        output["checkpoint_every"] = t_end / 10.0
    if output["png_every"] is None:
        output["png_every"] = t_end / 10.0
    dt = head["dt"]
    if dt == "auto":
        dt = auto_dt(
            kind, effects, initial, output["every"], solver["dt_tolerance"], solver["time_order"]
        )
    elif dt > t_end:
        raise SceneError("scene.dt", f"is longer than scene.t_end ({dt} > {t_end})")

    if kind == "continuum":
        _check_shape(domain, initial, solver, effects, raw.get("initial", {}))
        _check_continuum(domain, initial, check_memory, solver, effects, float(dt))
    else:
        if solver["backend"] == "petsc":
            raise SceneError(
                "solver.backend",
                '"petsc" splits continuum scenes over MPI ranks; agent scenes run in one process',
            )
        if solver["time_order"] != 1:
            raise SceneError("solver.time_order", "applies to continuum scenes only (keep 1)")
        _check_agents(domain, initial, effects, float(dt), raw.get("initial", {}), float(t_end))

    return Scene(
        name=name,
        kind=kind,
        t_end=float(t_end),
        dt=float(dt),
        seed=head["seed"],
        description=head["description"],
        domain=Section(domain),
        initial=Section(initial),
        effects=Section(effects),
        output=Section(output),
        solver=Section(solver),
        given=given,
    )


def continuum_solver(
    domain: Mapping, solver: Mapping, effects: Mapping, dt: float
) -> tuple[str, str, bool]:
    """The backend and linear method a continuum scene will run with (``"auto"`` resolved as
    the model does, `pdebact.solvers.backends`), and whether its bacteria diffusion is nonlinear."""
    from ..solvers.backends import choose_solver

    nonlinear = bool(effects.get("bacteria_diffusion", {}).get("nonlinear", False))
    disk = domain.get("shape", "rectangle") == "disk"
    sigma = None
    if "noise" in effects and solver["method"] == "auto":
        from ..noise.stream import noise_sigma

        noise = effects["noise"]
        # a disk's triangles: the smallest cells have the largest sigma (about the mean area)
        cell = (domain["Lx"] / domain["nx"]) * (domain["Ly"] / domain["ny"]) if not disk else (
            0.25 * math.sqrt(3.0) * domain["cell_size"] ** 2
        )  # fmt: skip
        sigma = noise_sigma(noise["mu"], noise.get("scaling", "lattice"), cell)
    backend, method = choose_solver(
        "fipy" if disk and solver["backend"] == "auto" else solver["backend"], solver["method"],
        pulled=True, tolerance=solver["tolerance"], sigma=sigma, dt=dt, nonlinear=nonlinear,
        nx=domain["nx"] if not disk else 2,
    )  # fmt: skip
    return backend, method, nonlinear


def continuum_cells(domain: Mapping) -> int:
    """Number of cells of a continuum domain. A disk's is estimated before it is meshed
    (`pdebact.solvers.fvm.disk`): πR² over the area √3 h²/4 of an equilateral triangle of side
    h (measured: 2–8 % fewer than Gmsh makes for R/h = 10 … 100)."""
    if domain.get("shape", "rectangle") == "disk":
        r, h = domain["radius"], domain["cell_size"]
        return int(math.pi * r**2 / (0.25 * math.sqrt(3.0) * h**2)) + 1
    return domain["nx"] * domain["ny"]


def memory_needed(domain: Mapping, solver: Mapping, effects: Mapping, dt: float) -> int:
    """Bytes a continuum scene needs on one process: cells × the measured bytes per cell of its
    backend, linear method and model (`pdebact.solvers.backends.bytes_per_cell`)."""
    from ..solvers.backends import bytes_per_cell

    per_cell = bytes_per_cell(
        *continuum_solver(domain, solver, effects, dt), time_order=solver.get("time_order", 1)
    )
    return continuum_cells(domain) * per_cell


_BACKEND_NAMES = {"spectral": "the spectral solver", "fipy": "the FiPy solver", "petsc": "FiPy"}


def _check_shape(
    domain: dict, initial: dict, solver: dict, effects: dict, given_initial: Mapping
) -> None:
    """The keys of the domain's shape are given and the others are not; what a disk allows."""
    shape = domain["shape"]
    for other, keys in SHAPE_KEYS.items():
        for key in keys:
            if other == shape and domain[key] is None:
                raise SceneError(f"domain.{key}", f"is required with domain.shape = {shape!r}")
            if other != shape and domain[key] is not None:
                raise SceneError(f"domain.{key}", f"applies to domain.shape = {other!r} only")
    if shape == "rectangle":
        if initial["r0"] is not None:
            raise SceneError("initial.r0", 'applies to domain.shape = "disk" only (use initial.b)')
        return
    if "b" in given_initial:
        raise SceneError("initial.b", "applies to rectangles; a disk's colony has initial.r0")
    initial["b"] = None  # not a disk's key: left out of the resolved scene
    R, h = domain["radius"], domain["cell_size"]
    if h > 0.25 * R:
        raise SceneError("domain.cell_size", f"must be at most radius/4 = {0.25 * R:g}")
    if initial["r0"] is None:
        initial["r0"] = 0.1 * R
    if not initial["r0"] < R:
        raise SceneError("initial.r0", f"must be less than domain.radius = {R:g}")
    if domain["boundary"] != "neumann":
        raise SceneError("domain.boundary", 'a disk has a no-flux rim: keep "neumann"')
    if domain["window"]:
        raise SceneError("domain.window", "follows a planar front: not available on a disk")
    if solver["backend"] not in ("auto", "fipy"):
        raise SceneError(
            "solver.backend", 'a disk is an unstructured mesh: FiPy solves it ("auto" or "fipy")'
        )
    if solver["time_order"] != 1:
        raise SceneError("solver.time_order", "a disk runs the first-order step (keep 1)")
    noise = effects.get("noise")
    if noise is not None and noise.get("scaling", "lattice") != "continuum":
        raise SceneError(
            "effects.noise.scaling",
            'must be "continuum" on a disk (one noise per lattice site has no meaning on '
            "triangles of unequal areas; σ = μ/√V per cell)",
        )


def _check_continuum(
    domain: dict, initial: dict, check_memory: bool, solver: dict, effects: dict, dt: float
) -> None:
    if domain["shape"] == "disk":
        _check_memory(domain, check_memory, solver, effects, dt, 1.0)
        return
    if domain["boundary"] == "periodic-x" and domain["nx"] < 3:
        raise SceneError("domain.nx", "a periodic-x grid needs at least 3 cells across")
    if not 0.0 <= initial["b"] <= domain["Ly"]:
        raise SceneError("initial.b", f"must lie inside the domain, 0 <= b <= Ly = {domain['Ly']}")
    if domain["window"]:
        _check_window(domain, initial, solver, effects)
    else:
        for key in ("window_behind", "window_ahead"):
            if domain[key] is not None:
                raise SceneError(f"domain.{key}", "is given but domain.window is false")
    share = 1.0  # the part of the grid whose FiPy objects live on this machine
    if solver["backend"] == "petsc":
        _check_petsc(effects)
        from ..parallel.comm import launched_ranks, launched_ranks_here

        share = launched_ranks_here() / launched_ranks()
    _check_memory(domain, check_memory, solver, effects, dt, share)


def _check_memory(
    domain: dict, check_memory: bool, solver: dict, effects: dict, dt: float, share: float
) -> None:
    """Refuse a continuum grid that needs more memory than is available (``share``: the part of
    the grid on this machine)."""
    if not check_memory:
        return
    need = memory_needed(domain, solver, effects, dt) * share
    have = _memory_available()
    if need > have:
        here = " on this machine (its share of the MPI ranks)" if share < 1 else ""
        with_ = _BACKEND_NAMES[continuum_solver(domain, solver, effects, dt)[0]]
        what = (
            f"a {domain['nx']}x{domain['ny']} grid" if domain["shape"] == "rectangle"
            else f"a disk of about {continuum_cells(domain)} cells"
        )  # fmt: skip
        raise SceneError(
            "domain",
            f"{what} needs about {need / 2**30:.1f} GiB{here} with {with_}, but "
            f"{have / 2**30:.1f} GiB is available",
        )


def window_defaults(effects: Mapping, C0: float) -> tuple[float, float]:
    r"""Default ``(window_behind, window_ahead)`` of a co-moving window (`pdebact.models.window`).

    Behind a front of speed v the nutrient left over decays over
    :math:`2D/(\sqrt{v^2 + 4D\gamma C_0} - v)` (the colonised density is about :math:`C_0`),
    which is :math:`\approx \ell_c = \sqrt{D/(\gamma C_0)}` for :math:`D \gg D_B` and
    :math:`\approx 2.4\,\ell_c` at :math:`D = D_B`; the bacteria fraction reaches 1 within a
    few :math:`1/\lambda^*`. Keep :math:`3\ell_c + 10/\lambda^*`: for :math:`D \gg D_B` the
    nutrient of a retired cell is then :math:`\approx e^{-3} C_0`, and the 10/λ* term gives at
    least five decay lengths when D is comparable to :math:`D_B` or smaller. A retired cell
    counts as colonised; it converts what it holds within a time :math:`\sim 1/(\gamma C_0)`.
    Ahead, the leading edge :math:`\rho_B \propto e^{-\lambda^* z}` is kept over
    :math:`20/\lambda^*`, and the nutrient's depleted layer, of length :math:`D/v` for a front
    of speed v (or :math:`\sqrt{Dt}` while it grows), over :math:`2D/v^*`. Rows enter at
    :math:`C_0` at the front's speed, which is the inflow condition :math:`D c' = v(C_0 - c)`
    that the layer's steady exponential profile obeys; but while the layer grows, a window top
    nearer than about :math:`2\min(D/v, \sqrt{Dt})` depletes the nutrient ahead and slows the
    front. A front slower than :math:`v^*` (noise) has a longer layer: give ``window_ahead``.
    """
    from ..theory import decay_rate, pulled_front_speed

    gamma = effects["growth"]["gamma"]
    bd = effects.get("bacteria_diffusion")
    D_B = bd["D_B"] if bd else 0.0
    nonlinear = bool(bd and bd.get("nonlinear", False))
    if not (D_B > 0 and C0 > 0):
        return math.inf, math.inf  # no pulled front to follow
    lam = decay_rate(gamma, D_B, C0, nonlinear)
    nd = effects.get("nutrient_diffusion")
    ell_c = math.sqrt(nd["D"] / (gamma * C0)) if nd else 0.0
    layer = 2.0 * nd["D"] / pulled_front_speed(gamma, D_B, C0, nonlinear) if nd else 0.0
    return 3.0 * ell_c + 10.0 / lam, 20.0 / lam + layer


def _check_window(domain: dict, initial: dict, solver: dict, effects: dict) -> None:
    """Fill in and check the co-moving window's keys (`pdebact.models.window`)."""
    if "growth" not in effects:
        raise SceneError("domain.window", "needs effect 'growth' (a front to follow)")
    if solver["backend"] == "petsc":
        raise SceneError("domain.window", 'is not available with solver.backend = "petsc"')
    _require_keyed_noise(
        effects,
        "with domain.window (draws keyed by the lab-frame cell, so the window does not change "
        "the noise)",
    )
    behind, ahead = window_sizes(domain, effects, initial["C0"])
    if not math.isfinite(behind) or not math.isfinite(ahead):
        raise SceneError(
            "domain.window", "needs effect 'bacteria_diffusion' and C0 > 0 (a front to follow)"
        )
    dy = domain["Ly"] / domain["ny"]
    if behind + ahead + 2 * dy >= domain["Ly"]:
        raise SceneError(
            "domain.Ly",
            f"a window must be taller than window_behind + window_ahead "
            f"({behind:.4g} + {ahead:.4g}) and two rows",
        )
    if domain["Ly"] - initial["b"] < ahead + dy:
        raise SceneError(
            "initial.b",
            f"the initial front lies within window_ahead = {ahead:.4g} of the window's top",
        )


def window_sizes(domain: Mapping, effects: Mapping, C0: float) -> tuple[float, float]:
    """``(window_behind, window_ahead)`` of a scene: the keys where given, else
    `window_defaults` (computed anew for every scene, so that a sweep over C0 or a rate resizes
    the window of each member)."""
    behind, ahead = window_defaults(effects, C0)
    if domain["window_behind"] is not None:
        behind = domain["window_behind"]
    if domain["window_ahead"] is not None:
        ahead = domain["window_ahead"]
    return behind, ahead


def _check_petsc(effects: dict) -> None:
    """What ``solver.backend = "petsc"`` needs of the scene: noise keyed by cell id (whether
    petsc4py is there is asked when a run starts, `pdebact.solvers.suite.request`)."""
    _require_keyed_noise(
        effects,
        'with solver.backend = "petsc" (each rank draws its cells\' noise from streams keyed by '
        "global cell id, so the run does not depend on the ranks)",
    )


def _require_keyed_noise(effects: dict, why: str) -> None:
    """Refuse a noise effect whose generator is not "keyed"; ``why`` completes the message."""
    noise = effects.get("noise")
    if noise is not None and noise.get("generator", "sequential") != "keyed":
        raise SceneError("effects.noise.generator", f'must be "keyed" {why}')


def _check_agents(
    domain: dict, initial: dict, effects: dict, dt: float, given: Mapping, t_end: float = 0.0
) -> None:
    """Check an agent scene; ``given`` is the ``[initial]`` table as written (before defaults),
    so that cells given without an ``inoculum`` mean ``inoculum = "cells"``; ``t_end`` (h) is
    the time a point inoculum's colony must stay clear of its periodic images until."""
    if initial["cells"] is not None and "inoculum" not in given:
        initial["inoculum"] = "cells"
    if domain["fill"] and initial["inoculum"] != "line":
        raise SceneError(
            "domain.fill",
            f'applies to a line inoculum only (initial.inoculum = "{initial["inoculum"]}")',
        )
    Lx, Ly, d0 = domain["Lx"], domain["Ly"], initial["d0"]
    mech = effects.get("mechanics", {})
    if mech.get("tolerance", 0.0) > 0.1:
        raise SceneError("effects.mechanics.tolerance", "must be at most 0.1 (a fraction of d0)")
    if mech.get("max_move", 0.0) > 0.5:
        raise SceneError("effects.mechanics.max_move", "must be at most 0.5 (a fraction of d0)")
    if mech.get("line_contact", 0.0) > 1.0:
        raise SceneError("effects.mechanics.line_contact", "must be at most 1 (a |sin Δθ|)")
    l_max = effects.get("growth", {}).get("l_max", _effects.AgentGrowth.params["l_max"].default)
    if "growth" in effects and l_max <= d0:
        raise SceneError("effects.growth.l_max", f"must exceed the cell diameter initial.d0 = {d0}")
    if initial["length"] is None:
        initial["length"] = 0.5 * (l_max - d0) if l_max > d0 else d0
    if initial["length"] > l_max and "growth" in effects:
        raise SceneError("initial.length", f"must not exceed effects.growth.l_max = {l_max}")
    if 2.0 * (initial["length"] + d0) > min(Lx, Ly):
        raise SceneError("domain", "the box must be at least twice as long as a cell plus d0")
    if initial["n_cells"] is None:
        initial["n_cells"] = 1 if initial["inoculum"] == "point" else 300
    if initial["inoculum"] == "cells":
        if initial["cells"] is None:
            raise SceneError("initial.cells", 'is required with inoculum = "cells"')
        for i, (x, y, _, ln) in enumerate(initial["cells"]):
            if not (0.0 <= x < Lx and 0.0 <= y < Ly):
                raise SceneError(
                    f"initial.cells[{i}]", f"({x}, {y}) lies outside the box [0, {Lx}) x [0, {Ly})"
                )
            if ln < 0 or ("growth" in effects and ln > l_max):
                raise SceneError(f"initial.cells[{i}]", f"length {ln} is not in [0, l_max]")
    elif initial["cells"] is not None:
        raise SceneError(
            "initial.cells",
            f'is given but initial.inoculum = "{initial["inoculum"]}" says otherwise (drop one of '
            "the two)",
        )
    elif initial["inoculum"] == "point":
        _check_point_inoculum(domain, initial, effects, l_max, t_end)
    else:
        if initial["y0"] is None:
            initial["y0"] = 0.5 * Ly
        if not 0.0 <= initial["y0"] < Ly:
            raise SceneError("initial.y0", f"must lie inside the box [0, {Ly})")
        if initial["strip"] is None:
            initial["strip"] = l_max
        seam = seam_margin(l_max, d0)
        half = 0.5 * initial["strip"]
        if initial["y0"] - half < seam or initial["y0"] + half > Ly - seam:
            raise SceneError(
                "initial.y0",
                f"the inoculum strip comes within {seam:g} µm (l_max + d0) of the box's periodic "
                "seam y = 0 = Ly, where the colony's fronts cannot be told apart; move it inward",
            )


def _check_point_inoculum(
    domain: dict, initial: dict, effects: dict, l_max: float, t_end: float
) -> None:
    """Defaults and refusals of ``inoculum = "point"``: the centre inside the box, and a colony
    that stays clear of its own periodic images until ``t_end`` (`point_colony_reach`)."""
    Lx, Ly = domain["Lx"], domain["Ly"]
    if initial["x0"] is None:
        initial["x0"] = 0.5 * Lx
    if initial["y0"] is None:
        initial["y0"] = 0.5 * Ly
    if not 0.0 <= initial["x0"] < Lx:
        raise SceneError("initial.x0", f"must lie inside the box [0, {Lx})")
    if not 0.0 <= initial["y0"] < Ly:
        raise SceneError("initial.y0", f"must lie inside the box [0, {Ly})")
    if initial["spread"] is None:
        initial["spread"] = 0.0 if initial["n_cells"] == 1 else l_max
    seam = seam_margin(l_max, initial["d0"])
    room = 0.5 * min(Lx, Ly) - seam  # how far a cell centre may go from the centre
    key = "domain.Lx" if Lx <= Ly else "domain.Ly"
    if initial["spread"] > room:
        raise SceneError(
            "initial.spread",
            f"the inoculum disk (radius {initial['spread']:g} µm) comes within l_max + d0 = "
            f"{seam:g} µm of the box's periodic seam, half a box ({0.5 * min(Lx, Ly):g} µm) from "
            "its centre; make it smaller or the box larger",
        )
    reach = point_colony_reach(domain, initial, effects, t_end)
    if reach > room:
        raise SceneError(
            key,
            f"a colony from a point may grow to a radius of {reach:.4g} µm by scene.t_end = "
            f"{t_end:g} h (point_colony_reach), more than half the box less l_max + d0 "
            f"({room:.4g} µm), where it would meet its periodic image; make the box at least "
            f"{2.0 * (reach + seam):.4g} µm wide and high, or shorten scene.t_end",
        )


def point_colony_reach(domain: Mapping, initial: Mapping, effects: Mapping, t: float) -> float:
    r"""An upper bound (µm) of the radius of a colony from a point at time ``t`` (h), from the
    growth law: the refusal of a box the colony could wrap round in (docs/guide.md, "Agents
    from a point").

    The bound is :math:`s + l_{max} + \sqrt{A/\pi}`, ``spread`` s and a cell length round the
    disk of the colony's largest possible cell area A, the least of:

    - **unconstrained growth**: growth does not depend on pressure and the nutrient never
      exceeds :math:`C_0`, so the number of cells grows at most like a nutrient-rich colony's,
      at the Malthusian rate r of the growth-then-division cycle at :math:`f(C_0)`
      (`particles.population_growth_rate`): :math:`N \le K n e^{rt}` with :math:`K = 5`, above
      the 99.9 % quantile (4.5) of :math:`N e^{-rt}` for one newborn cell; no cell is larger
      than :math:`A_{max} = \pi r_0^2 + 2 r_0 l_{max}`, so :math:`A \le K n A_{max} e^{rt}`;
    - **the nutrient** (with ``consumption``): a cell's area grows at :math:`\alpha f A_i`
      (:math:`\alpha = 2 r_0\phi/\bar A`) while it takes up :math:`k_c A_i f`, growing or
      not, so every µm² of cells grown took :math:`k_c/\alpha` of nutrient, and the box holds
      :math:`C_0 L_x L_y`: :math:`A \le n A_{max} + (\alpha/k_c) C_0 L_x L_y`.

    It bounds a compact colony; a fingered one reaches further than its area's disk, and the
    run stops if it reaches the box's seam (`pdebact.models.agents.AgentModel.check_state`).

    Parameters
    ----------
    domain, initial, effects : mapping
        The resolved ``[domain]`` (``Lx``, ``Ly``), ``[initial]`` (``C0``, ``n_cells``,
        ``spread``, ``d0``, ``length``) and effect tables (``growth``, ``consumption``; their
        defaults where absent).
    t : float
        Time (h).

    Returns
    -------
    float
        The bound, µm.
    """
    import particles

    growth = effects.get("growth")
    d0, n, spread = initial["d0"], initial["n_cells"], initial["spread"]
    if growth is None:  # the cells do not grow: the mechanics at most packs them
        length = initial["length"]
        area = n * (math.pi * 0.25 * d0 * d0 + d0 * length)
        return spread + length + math.sqrt(area / math.pi)
    defaults = {k: p.default for k, p in _effects.AgentGrowth.params.items()}
    g = {**defaults, **growth}
    params = particles.CellParams(d0=d0, l_max=g["l_max"], phi=g["phi"], k_div=g["k_div"])
    r = particles.population_growth_rate(params, initial["C0"])
    a_max = float(params.area(params.l_max))
    area = math.inf if r * t > 700 else GROWTH_QUANTILE * n * a_max * math.exp(r * t)
    if "consumption" in effects:
        alpha = 2.0 * params.r0 * params.phi / params.area_mean  # 1/h
        fed = alpha / effects["consumption"]["k_c"] * initial["C0"] * domain["Lx"] * domain["Ly"]
        area = min(area, n * a_max + fed)
    return spread + params.l_max + math.sqrt(area / math.pi)


#: `point_colony_reach`: the factor over n e^{rt} that bounds the number of cells
GROWTH_QUANTILE = 5.0


def seam_margin(l_max: float, d0: float) -> float:
    """How close (µm) a cell centre of a colony grown from a line may come to the periodic seam
    y = 0 = L_y of its box before its upper and lower fronts can no longer be told apart; and a
    colony grown from a point to the box's edges half a box from its centre (x0 ± Lx/2,
    y0 ± Ly/2), where it meets its periodic images. (Cells given one by one may sit anywhere:
    their front is the caller's to interpret.)"""
    return l_max + d0


def load_scene(
    path_or_name: str | os.PathLike,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
    check_memory: bool = True,
) -> Scene:
    """Load a scene from a TOML file or by the name of a built-in scene.

    Parameters
    ----------
    path_or_name : str or path
        A TOML file, or a built-in scene name (``pdebact scenes`` lists them).
    overrides : mapping or iterable of ``"KEY=VALUE"``, optional
        Dotted-key overrides, e.g. ``{"domain.nx": 64}`` or ``["domain.nx=64"]``.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        The file is missing or not TOML, or the scene is refused.
    """
    path = Path(path_or_name)
    builtins = builtin_scenes()
    if path.is_file():
        name = path.stem
    elif str(path_or_name) in builtins:
        name = str(path_or_name)
        path = builtins[name]
    else:
        known = ", ".join(builtins)
        raise SceneError(str(path_or_name), f"no such file or built-in scene (built-ins: {known})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(str(path), f"is not valid TOML: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise SceneError(str(path), f"cannot be read: {exc}") from None
    return scene_from_dict(data, name=name, overrides=overrides, check_memory=check_memory)


# --------------------------------------------------------------------------- TOML writing


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            raise ValueError("a scene holds only finite numbers")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps_toml(data: Mapping[str, Any]) -> str:
    """Write nested dicts of scalars and lists as TOML tables (enough for scenes)."""
    lines: list[str] = []

    def table(prefix: str, tab: Mapping[str, Any]) -> None:
        scalars = {k: v for k, v in tab.items() if not isinstance(v, Mapping)}
        subs = {k: v for k, v in tab.items() if isinstance(v, Mapping)}
        if prefix and (scalars or not subs):
            lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            if v is not None:
                lines.append(f"{k} = {_toml_value(v)}")
        if prefix and (scalars or not subs):
            lines.append("")
        for k, v in subs.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", data)
    return "\n".join(lines).rstrip() + "\n"
