"""Physical and numerical parameters of the agent-based model.

Units throughout the package: lengths in µm, times in hours (h), stresses in Pa.
Because the model is two-dimensional and overdamped, only the ratio ``E / zeta`` (1/h) enters the
dynamics: a rod of cylinder length ``l`` pressed by a Hertz force moves at
``v = E d0^{1/2} h^{3/2} / (zeta l)`` (µm/h).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

__all__ = ["CellParams"]


@dataclass(frozen=True)
class CellParams:
    """Parameters of the rod-shaped cells (the paper's Table I).

    Parameters
    ----------
    d0 : float
        Cell diameter (µm); the end caps have radius ``r0 = d0/2``.
    l_max : float
        Cylinder length (µm) at which a cell stops growing and becomes ready to divide. Must exceed
        ``d0`` so that the daughter length ``l_d = (l_max - d0)/2`` is positive.
    phi : float
        Linear growth rate φ (µm/h) in ``dl/dt = φ (A/Ā) f(c)``.
    k_div : float
        Division rate (1/h) of a ready cell.
    E : float
        Hertz modulus (Pa) in ``F = E d0^{1/2} h^{3/2}``.
    zeta : float
        Friction per unit length (Pa·h) in ``dr/dt = F/(ζ l)``, ``ω = 12 τ/(ζ l³)``.
    kick : float
        Half-width (rad) of the uniform random orientation kick of each daughter, in ``[0, π]``.
    tolerance : float
        Local error allowed per mechanics step (``motion``): the embedded estimate of each cell's
        position error (centre plus cap tip by rotation) must stay below ``tolerance d0``
        (dimensionless). The default is chosen by measurement (README, Performance): a relaxing
        Hertz pair ends within 2% of the exact overlap; the global error falls like
        ``tolerance^{2/3}`` (second-order steps, error per step controlled).
    max_move : float
        Cap on the step: no cell centre, and no cap tip by rotation, moves more than
        ``max_move d0`` at the velocities of the start of a step (fraction of d0). Accuracy is
        set by ``tolerance``; the cap only keeps a step from jumping far into new contacts.
    line_contact : float
        Width W (in |sin Δθ| of a pair) of the line contact of nearly parallel rods
        (:mod:`particles.geometry`): a contact acts at the load centroid of the overlap of the
        two rods' projections while ``|sin Δθ| <= W/3``, blends smoothly into the closest points
        up to ``W`` and is the closest-point contact beyond. ``0`` (default) is the paper's
        closest-point contact everywhere. In ``[0, 1]``.
    skin : float
        Verlet skin (µm): a pair is kept in the contact list while its segment distance is below
        ``d0 + skin``; the list is rebuilt when cells have moved enough to invalidate it.
    """

    d0: float = 1.0
    l_max: float = 3.0
    phi: float = 1.5
    k_div: float = 0.1
    E: float = 3e5
    zeta: float = 200.0
    kick: float = 0.1
    tolerance: float = 2.5e-4
    max_move: float = 0.1
    line_contact: float = 0.0
    skin: float = 0.3

    def __post_init__(self) -> None:
        for name in self.__dataclass_fields__:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise TypeError(f"CellParams.{name} must be a real number, got {v!r}")
            if not math.isfinite(v):
                raise ValueError(f"CellParams.{name} must be finite, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.d0 <= 0:
            raise ValueError(f"d0 must be > 0, got {self.d0}")
        if self.l_max <= self.d0:
            raise ValueError(
                f"l_max must exceed d0 (daughter length (l_max - d0)/2 > 0), got "
                f"l_max={self.l_max}, d0={self.d0}"
            )
        for name in ("phi", "k_div", "E"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.zeta <= 0:
            raise ValueError(f"zeta must be > 0, got {self.zeta}")
        if not 0 <= self.kick <= math.pi:
            raise ValueError(f"kick must be in [0, pi], got {self.kick}")
        if not 0 < self.tolerance <= 0.1:
            raise ValueError(
                f"tolerance must be in (0, 0.1] (fraction of d0 per step), got {self.tolerance}"
            )
        if not 0 < self.max_move <= 0.5:
            raise ValueError(f"max_move must be in (0, 0.5] (fraction of d0), got {self.max_move}")
        if not 0 <= self.line_contact <= 1:
            raise ValueError(f"line_contact must be in [0, 1] (|sin Δθ|), got {self.line_contact}")
        if self.skin < 0:
            raise ValueError(f"skin must be >= 0, got {self.skin}")

    @property
    def r0(self) -> float:
        """Cap radius ``d0/2`` (µm)."""
        return 0.5 * self.d0

    @property
    def l_d(self) -> float:
        """Daughter cylinder length ``(l_max - d0)/2`` (µm)."""
        return 0.5 * (self.l_max - self.d0)

    @property
    def area_mean(self) -> float:
        """Mean cell area ``Ā = π r0² + (3/2) r0 l_max`` (µm²)."""
        r0 = self.r0
        return math.pi * r0 * r0 + 1.5 * r0 * self.l_max

    def area(self, length: float | np.ndarray) -> float | np.ndarray:
        """Cell area ``A = π r0² + 2 r0 l`` (µm²) for cylinder length(s) ``l``."""
        r0 = self.r0
        return math.pi * r0 * r0 + 2.0 * r0 * length
