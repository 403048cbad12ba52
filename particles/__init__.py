"""Agent-based model of rod-shaped non-motile bacteria (numba kernels + numpy references).

Cells are 2D spherocylinders (diameter d0, cylinder length l, centre r, orientation θ) in a
periodic box; units µm and hours. The package is pure functions on a struct-of-arrays
:class:`CellState` ("state in, state out"; the input state is donated, see
:mod:`particles.state`). It never imports ``pdebact``.

Modules: :mod:`~particles.params` (parameters), :mod:`~particles.state` (state, box),
:mod:`~particles.geometry` (closest points of segments), :mod:`~particles.neighbours` (cell list),
:mod:`~particles.forces` (Hertz contacts), :mod:`~particles.motion` (adaptive overdamped
relaxation), :mod:`~particles.growth` (growth and division), :mod:`~particles.grid`
(deposit/interpolate on a periodic grid), :mod:`~particles.colony` (one coupled step),
:mod:`~particles.bench` (throughput benchmark).
"""

from . import _cache  # noqa: F401  (first: numba caches keyed by all kernel sources)
from .colony import advance
from .forces import (
    contact_forces,
    contact_forces_reference,
    contact_stiffness,
    contact_stiffness_reference,
    forces,
)
from .geometry import segment_closest, segment_closest_many, segment_closest_reference
from .grid import (
    bilinear_weights,
    deposit,
    deposit_reference,
    interpolate,
    interpolate_reference,
)
from .growth import (
    divide,
    generation_time,
    grow,
    grow_lengths,
    grow_lengths_reference,
    growth_rate,
    monod,
    population_growth_rate,
)
from .motion import (
    RelaxInfo,
    chatter_after_division,
    no_chatter,
    relax,
    relax_reference,
    rkc_coefficients,
    rkc_stages,
    velocities,
)
from .neighbours import brute_force_pairs, cell_list_pairs
from .params import CellParams
from .state import Box, CellState

__all__ = [
    "Box",
    "CellParams",
    "CellState",
    "RelaxInfo",
    "advance",
    "bilinear_weights",
    "brute_force_pairs",
    "cell_list_pairs",
    "chatter_after_division",
    "contact_forces",
    "contact_forces_reference",
    "contact_stiffness",
    "contact_stiffness_reference",
    "deposit",
    "deposit_reference",
    "divide",
    "forces",
    "generation_time",
    "grow",
    "grow_lengths",
    "grow_lengths_reference",
    "growth_rate",
    "interpolate",
    "interpolate_reference",
    "monod",
    "no_chatter",
    "population_growth_rate",
    "relax",
    "relax_reference",
    "rkc_coefficients",
    "rkc_stages",
    "segment_closest",
    "segment_closest_many",
    "segment_closest_reference",
    "velocities",
]
