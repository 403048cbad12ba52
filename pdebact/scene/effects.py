r"""The registry of physical effects: one small class per effect, per kind of scene.

A scene lists effects under ``[effects.NAME]``; `pdebact.build` assembles the model from exactly
those. Each effect class declares its parameters (a schema of `Param`), the effects it needs, and
what it adds to the model.

Continuum effects (fields :math:`\rho_B` bacteria, c nutrient):

========================  =====================================================================
``nutrient_diffusion``    :math:`\partial_t c \mathrel{+}= D\nabla^2 c`
``bacteria_diffusion``    :math:`\partial_t\rho_B \mathrel{+}= D_B\nabla^2\rho_B`, or with
                          ``nonlinear = true`` :math:`D_B\nabla\cdot(c\nabla\rho_B)`
``growth``                :math:`\partial_t c \mathrel{-}= \gamma\rho_B c`,
                          :math:`\partial_t\rho_B \mathrel{+}= \gamma\rho_B c`
``noise``                 :math:`\mu\sqrt{\rho_B c}\,\eta` moved from c to :math:`\rho_B`
========================  =====================================================================
"""

from __future__ import annotations

from typing import Any, ClassVar

from .params import Param
from .terms import Consumption, ContinuumSpec, DemographicNoise, Diffusion, Transfer

_REGISTRY: dict[str, dict[str, type[Effect]]] = {}


class Effect:
    """Base class of an effect. Subclasses set `name`, `kind`, `params` and `requires`."""

    name: ClassVar[str]
    kind: ClassVar[str]
    params: ClassVar[dict[str, Param]] = {}
    requires: ClassVar[tuple[str, ...]] = ()

    def __init__(self, **values: Any) -> None:
        self.values = dict(values)

    def __getattr__(self, item: str) -> Any:
        try:
            return self.__dict__["values"][item]
        except KeyError:
            raise AttributeError(item) from None

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.values.items())
        return f"{type(self).__name__}({args})"

    def contribute(self, spec: Any) -> None:  # pragma: no cover - abstract
        """Add this effect's terms to a model specification."""
        raise NotImplementedError


def register(cls: type[Effect]) -> type[Effect]:
    """Class decorator: add an effect class to the registry of its kind."""
    table = _REGISTRY.setdefault(cls.kind, {})
    if cls.name in table:
        raise ValueError(f"effect {cls.kind}/{cls.name} registered twice")
    table[cls.name] = cls
    return cls


def effects_for(kind: str) -> dict[str, type[Effect]]:
    """The registered effect classes of one kind of scene, by name."""
    return dict(_REGISTRY.get(kind, {}))


# --------------------------------------------------------------------------- continuum effects


@register
class NutrientDiffusion(Effect):
    r"""Nutrient diffusion :math:`D\nabla^2 c`, implicit (backward Euler)."""

    name = "nutrient_diffusion"
    kind = "continuum"
    params = {"D": Param("float", bound="positive", doc="nutrient diffusivity, length²/time")}

    def contribute(self, spec: ContinuumSpec) -> None:
        spec.add("c", Diffusion(self.D))


@register
class BacteriaDiffusion(Effect):
    r"""Bacteria diffusion :math:`D_B\nabla^2\rho_B`, or :math:`D_B\nabla\cdot(c\nabla\rho_B)`.

    The nonlinear form is the mass-consistent one in :math:`(\rho_B, c)`: the bacteria flux
    :math:`D_B c\nabla\rho_B` appears in the equations of both :math:`\rho_B` and
    :math:`\rho = \rho_B + c` (the paper writes :math:`D_B\nabla^2\rho_B` in the equation of
    :math:`\rho`, which would let c gain the difference).
    """

    name = "bacteria_diffusion"
    kind = "continuum"
    params = {
        "D_B": Param("float", bound="positive", doc="bacteria diffusivity, length²/time"),
        "nonlinear": Param("bool", default=False, doc="true: D_B div(c grad rho_B)"),
    }

    def contribute(self, spec: ContinuumSpec) -> None:
        spec.add("rho_b", Diffusion(self.D_B, weight="c" if self.nonlinear else None))


@register
class Growth(Effect):
    r"""Growth on the nutrient: :math:`\gamma\rho_B c` moved from c to :math:`\rho_B`.

    The loss of c is implicit in c (c stays non-negative for any dt); the bacteria gain exactly
    what the nutrient lost, explicitly, so that :math:`\int(\rho_B + c)` is conserved.
    """

    name = "growth"
    kind = "continuum"
    params = {
        "gamma": Param("float", bound="positive", doc="growth rate per unit nutrient, 1/time")
    }

    def contribute(self, spec: ContinuumSpec) -> None:
        spec.add("c", Consumption(self.gamma, by="rho_b"))
        spec.add("rho_b", Transfer(source="c"))


@register
class Noise(Effect):
    r"""Demographic noise :math:`\mu\sqrt{\rho_B c}\,\eta` (explicit Dornic split step).

    ``scaling = "lattice"`` uses :math:`\sigma = \mu` per grid cell, as the paper does;
    ``"continuum"`` uses :math:`\sigma^2 = \mu^2/V_{cell}`, the grid-independent discretisation
    of white noise. ``generator = "keyed"`` draws every cell's numbers from a Philox stream keyed
    by (seed, step, cell id) (`pdebact.noise.keyed`): the same law, other numbers, and the same
    run whatever the partition of the grid (required by ``solver.backend = "petsc"``).
    """

    name = "noise"
    kind = "continuum"
    requires = ("growth",)
    params = {
        "mu": Param("float", bound="positive", doc="noise strength"),
        "scaling": Param(
            "str", default="lattice", choices=("lattice", "continuum"), doc="per-cell convention"
        ),
        "generator": Param(
            "str",
            default="sequential",
            choices=("sequential", "keyed"),
            doc="random numbers: one stream over the cells, or keyed by (seed, step, cell id)",
        ),
    }

    def contribute(self, spec: ContinuumSpec) -> None:
        spec.noise = DemographicNoise(self.mu, self.scaling, self.generator)


# --------------------------------------------------------------------------- agent effects
# Units: µm, hours, Pa. Defaults are the paper's Table I.


@register
class Mechanics(Effect):
    r"""Hertz repulsion between overlapping rods, overdamped motion.

    :math:`F = E d_0^{1/2} h^{3/2}` between the closest points of the axes (overlap h),
    :math:`\dot{\bm r} = \bm F/(\zeta l)`, :math:`\omega = 12\tau/(\zeta l^3)`; stabilised
    explicit (Runge–Kutta–Chebyshev) steps whose estimated position error per step, as an RMS
    over the moving cells, stays below ``tolerance`` × d0 (`particles.motion`). These are the
    defaults of `particles.CellParams` too (a test checks that they agree).
    """

    name = "mechanics"
    kind = "agents"
    params = {
        "E": Param("float", default=3e5, bound="positive", doc="elastic modulus, Pa"),
        "zeta": Param("float", default=200.0, bound="positive", doc="friction per length, Pa·h"),
        "tolerance": Param(
            "float",
            default=2.5e-4,
            bound="positive",
            doc="RMS over the cells of the estimated position error per step, fraction of d0",
        ),
        "max_move": Param(
            "float",
            default=0.1,
            bound="positive",
            doc="cap on a cell's move per step at its start velocity, fraction of d0",
        ),
        "line_contact": Param(
            "float",
            default=0.0,
            bound="nonnegative",
            doc="|sin Δθ| below which nearly parallel rods push at the centroid of their line "
            "contact (0: the paper's closest points)",
        ),
    }

    def contribute(self, spec: Any) -> None:
        spec.mechanics = dict(self.values)


@register
class AgentGrowth(Effect):
    r"""Growth :math:`dl/dt = \phi (A/\bar A) f(c)` up to ``l_max``, division at rate ``k_div``."""

    name = "growth"
    kind = "agents"
    params = {
        "phi": Param("float", default=1.5, bound="positive", doc="linear growth rate, µm/h"),
        "l_max": Param("float", default=3.0, bound="positive", doc="length at division, µm"),
        "k_div": Param("float", default=0.1, bound="positive", doc="division rate, 1/h"),
        "kick": Param(
            "float", default=0.1, bound="nonnegative", doc="daughter kick half-width, rad"
        ),
    }

    def contribute(self, spec: Any) -> None:
        spec.growth = dict(self.values)


@register
class AgentConsumption(Effect):
    r"""Nutrient uptake :math:`k_c A_i f(c(\bm r_i))` by every cell, implicit (linearised Monod)."""

    name = "consumption"
    kind = "agents"
    params = {"k_c": Param("float", default=6.0, bound="positive", doc="consumption rate, 1/h")}

    def contribute(self, spec: Any) -> None:
        spec.consumption = dict(self.values)


@register
class AgentNutrientDiffusion(Effect):
    r"""Nutrient diffusion :math:`D\nabla^2 c` on the doubly periodic nutrient grid, implicit."""

    name = "nutrient_diffusion"
    kind = "agents"
    params = {"D": Param("float", default=1.0, bound="positive", doc="diffusivity, µm²/h")}

    def contribute(self, spec: Any) -> None:
        spec.nutrient_diffusion = dict(self.values)
