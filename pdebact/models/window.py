r"""A co-moving window: the grid follows a planar front along y.

A front that runs for a long time over a tall plate spends most of its cells on an inert colony
behind it and on untouched nutrient far ahead of it. With ``domain.window = true`` the grid held
in memory (``domain.Ly`` by ``domain.ny`` rows) is a window onto a plate that is unbounded
above. After every step:

1. the lowest row that still holds an *active* cell is found, ``j_low``: a cell that is not
   colonised (:math:`u = \rho_B/\rho \le \tfrac12`, i.e. :math:`\rho_B \le c`) and whose
   nutrient is not exhausted (:math:`c > 10^{-4} C_0`, `EXHAUSTED`). An exhausted cell can
   neither grow (rate :math:`\gamma c`) nor, in sNBNL, pass bacteria on (diffusivity
   :math:`D_B c`): the fjords that sNBNL fingers leave behind are frozen, and would otherwise
   pin the window to the run's start;
2. if ``j_low`` exceeds ``behind_rows`` (``domain.window_behind`` / dy, rounded up), the
   ``k = j_low - behind_rows`` bottom rows are *retired*: their sums of :math:`u`,
   :math:`\rho_B` and c are added to the retired totals and they are dropped, the other rows
   move down by k, and k rows of the far-field state (:math:`\rho_B = 0`, :math:`c = C_0`) are
   added at the top. The window's bottom edge is then at the lab height ``offset`` · dy;
3. if the highest colonised row comes within ``ahead_rows`` of the top, the run stops with a
   `DivergenceError`: the window is too short for this front.

Retired rows are frozen from then on. In the lab frame they would convert what nutrient they
still hold into bacteria (within a time of order :math:`1/(\gamma\rho_B)`) and keep exchanging
mass with the window across its bottom edge; `Window` records the largest nutrient density of a
retired cell and the largest jumps of :math:`\rho_B` and c across the bottom edge at each shift,
which bound that influence (`Window.front_error_bound`).

Lab-frame observables (`pdebact.models.observables.ContinuumSampler`): a retired colonised cell
counts as fully colonised, u = 1 (its nutrient converted), a retired exhausted one as empty, so the
front position adds ``retired_colonised`` cells (the offset height, when the window retired
colonised rows only); a column whose cells in the window are all uncolonised (the bottom of a
frozen fjord was retired) has its front at the top edge of its highest retired colonised cell,
``retired_top`` (to a row, not to sub-cell precision); the masses add the retired masses. Mass
is exact in the lab frame,

.. math:: \sum_{window}(\rho_B + c) + \sum_{retired}(\rho_B + c)
          = \sum_{t=0}(\rho_B + c) + \sum_{added} C_0 .

Noise is keyed by the lab-frame cell id ``(row + offset) * nx + column``
(``effects.noise.generator = "keyed"``), so a windowed run sees the same draws in the same lab
cells as a run on the whole plate.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DivergenceError

#: checkpoint layout of `Window.state` (floats; integers are exact in float64 far beyond use),
#: followed by ``retired_top`` (``nx`` values)
_STATE = (
    "offset", "shifts", "retired_u", "retired_rho_b", "retired_c", "added_c", "max_retired_c",
    "max_edge_step", "max_edge_c", "retired_colonised",
)  # fmt: skip
#: a cell whose nutrient is below this fraction of C0 is exhausted (inactive, may be retired)
EXHAUSTED = 1e-4


class Window:
    """The bookkeeping of a co-moving window over a grid of ``nx`` by ``ny`` cells.

    Parameters
    ----------
    nx, ny : int
        Grid cells along x and y (the window's rows are the grid's rows).
    dy : float
        Row height, length units.
    behind : float
        Height of fully colonised rows kept below the lowest uncolonised cell, length units.
    ahead : float
        Smallest allowed distance between the highest colonised cell and the window's top,
        length units.
    C0 : float
        Far-field nutrient of the rows added ahead.
    """

    def __init__(self, nx: int, ny: int, dy: float, behind: float, ahead: float, C0: float):
        self.nx, self.ny, self.dy = int(nx), int(ny), float(dy)
        self.behind_rows = max(1, math.ceil(behind / dy - 1e-9))
        self.ahead_rows = max(1, math.ceil(ahead / dy - 1e-9))
        if self.behind_rows + self.ahead_rows >= self.ny:
            raise ValueError(
                f"a window of {ny} rows cannot keep {self.behind_rows} rows behind and "
                f"{self.ahead_rows} ahead of the front"
            )
        self.C0 = float(C0)
        self.offset = 0  # rows retired so far = lab row of the window's bottom row
        self.shifts = 0
        self.retired_u = 0.0  # Σ u over retired cells
        self.retired_rho_b = 0.0  # Σ ρ_B over retired cells
        self.retired_c = 0.0  # Σ c over retired cells
        self.added_c = 0.0  # Σ c of the rows added ahead
        self.max_retired_c = 0.0  # largest c of a retired cell
        self.max_edge_step = 0.0  # largest |ρ_B(row k) − ρ_B(row k−1)| at a shift's new edge
        self.max_edge_c = 0.0  # largest |c(row k) − c(row k−1)| at a shift's new edge
        self.retired_colonised = 0  # retired cells with ρ_B > c
        self.retired_top = np.zeros(self.nx)  # per column: lab top edge of its highest retired
        # colonised cell (0: none)
        self.gids = np.arange(self.nx * self.ny, dtype=np.int64)  # lab-frame cell ids

    @property
    def y0(self) -> float:
        """Lab height of the window's bottom edge."""
        return self.offset * self.dy

    def update(self, rho_b: np.ndarray, c: np.ndarray, t: float) -> int:
        """Shift the fields (flat, x fastest, modified in place) if the front has moved on.

        Returns the number of rows retired (0 if none). Raises `DivergenceError` if the front
        has come within ``ahead_rows`` of the top, or if no cell of the window is active.
        """
        nx = self.nx
        open_ = rho_b <= c
        active = open_ & (c > EXHAUSTED * self.C0)
        first = int(np.argmax(active))
        if not active[first]:
            raise DivergenceError(
                f"the colony fills the whole window at t = {t:.6g}; the front ran past its top "
                "(enlarge domain.Ly or lower domain.window_behind)"
            )
        j_low = first // nx
        k = j_low - self.behind_rows
        if k > 0:
            self._shift(rho_b, c, k)
        closed = ~open_ if k <= 0 else rho_b > c
        last = closed.size - 1 - int(np.argmax(closed[::-1]))
        if closed[last] and last // nx >= self.ny - self.ahead_rows:
            ahead = (self.ny - 1 - last // nx) * self.dy
            raise DivergenceError(
                f"the front came within {ahead:.4g} of the window's top at t = {t:.6g} "
                f"(allowed: {self.ahead_rows * self.dy:.4g}); the window is too short for this "
                "front's roughness: enlarge domain.Ly, or lower domain.window_behind"
            )
        return max(k, 0)

    def _shift(self, rho_b: np.ndarray, c: np.ndarray, k: int) -> None:
        n = k * self.nx
        rb_out, c_out = rho_b[:n], c[:n]
        rho = rb_out + c_out
        u = np.divide(rb_out, rho, out=np.zeros_like(rho), where=rho > 0)
        self.retired_u += float(u.sum())
        colonised = (rb_out > c_out).reshape(k, self.nx)
        self.retired_colonised += int(colonised.sum())
        has = colonised.any(axis=0)
        top = k - 1 - np.argmax(colonised[::-1], axis=0)  # highest colonised retired row
        self.retired_top[has] = (self.offset + top[has] + 1) * self.dy
        self.retired_rho_b += float(rb_out.sum())
        self.retired_c += float(c_out.sum())
        self.max_retired_c = max(self.max_retired_c, float(c_out.max()))
        edge = np.abs(rho_b[n : n + self.nx] - rho_b[n - self.nx : n])
        self.max_edge_step = max(self.max_edge_step, float(edge.max()))
        edge = np.abs(c[n : n + self.nx] - c[n - self.nx : n])
        self.max_edge_c = max(self.max_edge_c, float(edge.max()))
        rho_b[:-n] = rho_b[n:]
        c[:-n] = c[n:]
        rho_b[-n:] = 0.0
        c[-n:] = self.C0
        self.added_c += self.C0 * n
        self.offset += k
        self.shifts += 1
        self.gids += n

    # ------------------------------------------------------------------ lab-frame totals

    def mass_outside(self) -> float:
        r"""What to add to :math:`\sum_{window}(\rho_B + c)` to compare it with its initial value:
        the retired sums less what the added rows brought (sum units, no cell volume)."""
        return self.retired_rho_b + self.retired_c - self.added_c

    def front_error_bound(
        self, t: float, D_B: float, D: float, cell_volume: float, Lx: float
    ) -> float:
        r"""An estimate of how far freezing the retired rows can move the lab front by time t.

        A retired cell is counted as fully colonised; in the lab frame it gets there only as its
        nutrient is consumed, so at any time it may count up to :math:`c/\rho_B` too much; and
        bacteria and nutrient cross the window's bottom edge, at most at the rates
        :math:`D_B|\Delta\rho_B|/dy` and :math:`D|\Delta c|/dy` per unit length (the largest
        jumps between the two rows at the edge, at any shift). With n retired
        cells of mean :math:`\bar\rho_B` (colonised: :math:`u > 1/2`),

        .. math:: \delta x_f \lesssim \frac{n V c_{max}}{\bar\rho_B L_x}
                  + \frac{(D_B |\Delta\rho_B|_{max} + D |\Delta c|_{max})\, t}{dy\,\bar\rho_B}.
        """
        n = self.offset * self.nx
        if n == 0:
            return 0.0
        rb_mean = self.retired_rho_b / n
        conv = n * cell_volume * self.max_retired_c / (rb_mean * Lx)
        edge = (D_B * self.max_edge_step + D * self.max_edge_c) * t / (self.dy * rb_mean)
        return conv + edge

    def summary(self) -> dict[str, float]:
        """What run.json records of the window (sums in mass units need the cell volume)."""
        return {k: getattr(self, k) for k in _STATE} | {
            "y0": self.y0,
            "behind_rows": self.behind_rows,
            "ahead_rows": self.ahead_rows,
            "behind": self.behind_rows * self.dy,
            "ahead": self.ahead_rows * self.dy,
        }

    def state(self) -> np.ndarray:
        """The window's state for checkpoints."""
        return np.concatenate([[float(getattr(self, k)) for k in _STATE], self.retired_top])

    def set_state(self, state: np.ndarray) -> None:
        """Restore `state` output (also a state saved before ``retired_colonised`` and
        ``retired_top`` were kept, when only colonised rows were retired)."""
        vals = np.asarray(state, dtype=float)
        n = len(_STATE)
        if vals.shape not in ((n + self.nx,), (n - 1,)):
            raise ValueError(f"a window state has {n} + {self.nx} values, got shape {vals.shape}")
        old = vals.shape == (n - 1,)
        for k, v in zip(_STATE, vals, strict=False):
            setattr(self, k, float(v))
        self.offset, self.shifts = int(vals[0]), int(vals[1])
        if old:
            self.retired_colonised = self.offset * self.nx
            self.retired_top = np.full(self.nx, self.offset * self.dy if self.offset else 0.0)
        else:
            self.retired_colonised = int(vals[n - 1])
            self.retired_top = vals[n:].copy()
        self.gids = np.arange(self.nx * self.ny, dtype=np.int64) + self.offset * self.nx
