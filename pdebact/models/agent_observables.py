r"""Measurements of an agent colony, as the paper defines them.

- ``n_cells``: number of cells N;
- ``covered_area`` :math:`A_C`: area of the union of the cell shapes, rasterised with pixels of
  d0/4 (`particles.raster`);
- ``front_position``: the mean over x-bins of width :math:`l_d = (l_{max} - d_0)/2` of the largest
  centre height y of the cells whose x falls in the bin (the upper front; empty bins are left out);
- ``speed``: the backward difference of ``front_position`` between samples (NaN at the first);
- ``roughness`` :math:`\sigma_f`: the standard deviation of those bin heights;
- ``cell_density`` :math:`n_c = N/A_C`;
- ``nutrient_total``: :math:`\int c\,d\Omega`.

The paper's colony speed :math:`V = (1/(2L_x))\,dA_C/dt` per front (it grows up and down) follows
from ``covered_area``; the validation scripts report it next to ``speed``.
"""

from __future__ import annotations

import math

import numpy as np

AGENT_COLUMNS = (
    "t", "n_cells", "covered_area", "front_position", "speed", "roughness", "cell_density",
    "nutrient_total",
)  # fmt: skip


def bin_front_heights(x: np.ndarray, y: np.ndarray, Lx: float, width: float) -> np.ndarray:
    """Largest y per x-bin of width about ``width`` over [0, Lx) (NaN for an empty bin)."""
    nb = max(1, int(Lx // width))
    h = np.full(nb, -np.inf)
    if x.size:
        b = np.minimum((x / Lx * nb).astype(np.int64), nb - 1)
        np.maximum.at(h, b, y)
    h[np.isinf(h)] = np.nan
    return h


class AgentSampler:
    """Computes one row of an agent run's ``observables.csv``."""

    columns = AGENT_COLUMNS

    def __init__(self) -> None:
        self._last: tuple[float, float] | None = None

    def __call__(self, model) -> dict[str, float]:
        st, p = model.cells, model.params
        width = p.l_d if model.spec.growth is not None else max(model.scene.initial.length, p.d0)
        h = bin_front_heights(st.x, st.y, model.box.Lx, width)
        filled = h[np.isfinite(h)]
        xf = float(filled.mean()) if filled.size else math.nan
        speed = math.nan
        if self._last is not None and model.t > self._last[0]:
            speed = (xf - self._last[1]) / (model.t - self._last[0])
        self._last = (model.t, xf)
        area = model.covered_area()
        return {
            "t": float(model.t),
            "n_cells": int(st.n),
            "covered_area": area,
            "front_position": xf,
            "speed": speed,
            "roughness": float(filled.std()) if filled.size else math.nan,
            "cell_density": st.n / area if area > 0 else math.nan,
            "nutrient_total": float(model.c.sum() * model.grid.cell_volume),
        }

    def state(self) -> list[float]:
        return [] if self._last is None else list(self._last)

    def set_state(self, state) -> None:
        self._last = tuple(state) if len(state) else None
