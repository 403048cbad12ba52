"""Time stepping shared by every model: equal steps that land exactly on a target time."""

from __future__ import annotations

import math
from collections.abc import Callable


def steps_in(span: float, dt: float) -> int:
    """Number of equal steps no longer than ``dt`` that cover ``span``."""
    return max(1, int(math.ceil(span / dt - 1e-9)))


def advance(model, t_target: float, dt: float, on_step: Callable[[float], None] | None = None):
    """Step ``model`` (anything with ``t`` and ``step(h)``) to ``t_target`` exactly.

    The span is cut into `steps_in` equal steps no longer than ``dt``; the model's time is set to
    ``t_target`` at the end, so that round-off in the accumulated steps never shifts output times.
    """
    span = t_target - model.t
    if span <= 0:
        return
    n = steps_in(span, dt)
    h = span / n
    for _ in range(n):
        model.step(h)
        if on_step is not None:
            on_step(h)
    model.t = float(t_target)
