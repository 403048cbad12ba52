"""Backend-free descriptions of the terms a continuum model is made of.

Effects (`pdebact.scene.effects`) add these to a `ContinuumSpec`; the continuum model
(`pdebact.models.continuum`) turns them into FiPy terms. Keeping the description separate from FiPy
lets a test inspect exactly what a scene asked for, and lets a faster solver layer consume the
same description.
"""

from __future__ import annotations

from dataclasses import dataclass, field

FIELDS = ("c", "rho_b")


@dataclass(frozen=True)
class Diffusion:
    r"""Diffusion of a field, implicit.

    ``weight is None``: :math:`D \nabla^2 f`; ``weight = "c"``: :math:`D \nabla\cdot(c \nabla f)`
    with the face value of :math:`\max(c, 0)` (arithmetic mean of the two cells).
    ``coeff`` is D in length²/time.
    """

    coeff: float
    weight: str | None = None


@dataclass(frozen=True)
class Consumption:
    r"""Loss :math:`-\gamma\,\rho_B^{old} f`, implicit in the consumed field f (keeps f >= 0)."""

    rate: float
    by: str = "rho_b"


@dataclass(frozen=True)
class Transfer:
    """Gain of exactly what field ``source`` lost to `Consumption` in the same step (explicit)."""

    source: str = "c"


@dataclass(frozen=True)
class DemographicNoise:
    r"""Noise :math:`\mu\sqrt{\rho_B c}\,\eta` moved from c to :math:`\rho_B` (Dornic step).

    ``generator``: ``"sequential"`` draws from one numpy Generator over the active cells
    (`pdebact.noise.stream`); ``"keyed"`` makes every draw a function of (seed, step, global cell
    id) (`pdebact.noise.keyed`), so a run split over MPI ranks does not depend on their number.
    """

    mu: float
    scaling: str = "lattice"
    generator: str = "sequential"


@dataclass
class ContinuumSpec:
    """What a continuum model is made of: the terms of each field's equation, and the noise."""

    terms: dict[str, list] = field(default_factory=lambda: {f: [] for f in FIELDS})
    noise: DemographicNoise | None = None

    def add(self, field_name: str, term: object) -> None:
        """Append a term to the equation of ``field_name`` (``"c"`` or ``"rho_b"``)."""
        if field_name not in self.terms:
            raise KeyError(f"unknown field {field_name!r}; fields are {FIELDS}")
        self.terms[field_name].append(term)

    def has(self, field_name: str, term_type: type) -> bool:
        """Whether the equation of ``field_name`` holds a term of ``term_type``."""
        return any(isinstance(t, term_type) for t in self.terms[field_name])
