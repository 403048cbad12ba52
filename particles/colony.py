"""One coupled step of the colony at a given nutrient field (convenience composition).

``advance`` = :func:`~particles.growth.grow` → :func:`~particles.growth.divide` →
:func:`~particles.motion.relax` over the same ``dt`` (first-order operator splitting). The
nutrient ``c`` at the cells is supplied by the caller (e.g. :func:`particles.grid.interpolate` of
a field solved elsewhere) and held fixed over the step.
"""

from __future__ import annotations

import numpy as np

from .growth import divide, grow
from .motion import RelaxInfo, relax
from .params import CellParams
from .state import Box, CellState

__all__ = ["advance"]


def advance(
    state: CellState,
    c,
    params: CellParams,
    box: Box,
    dt: float,
    rng: np.random.Generator,
    *,
    mechanics: bool = True,
    max_steps: int | None = None,
    threads: int | None = None,
) -> tuple[CellState, np.ndarray, RelaxInfo | None]:
    """Grow at nutrient ``c`` (scalar or per cell), divide, then relax, all over ``dt`` hours.

    Donates ``state``; ``max_steps`` and ``threads`` go to :func:`~particles.motion.relax`.
    Returns ``(state, mothers, info)``: the ids of the mothers that divided and the
    :class:`~particles.motion.RelaxInfo` of the mechanics (None if ``mechanics`` is False).
    """
    state = grow(state, c, params, dt)
    state, mothers = divide(state, params, box, dt, rng)
    info = None
    if mechanics:
        state, info = relax(state, params, box, dt, max_steps=max_steps, threads=threads)
    return state, mothers, info
