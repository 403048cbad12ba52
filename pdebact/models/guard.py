"""The divergence guard: invariants every run checks at each output time.

A run whose state breaks one stops before anything of that state is written (so the last
checkpoint is the last good state) with a `DivergenceError`: one line saying which quantity
failed, where, at what time, and how to rerun.

The guard asks the state what to check and never what kind of model it is: its own checks
(``check_state``), its fields (``checked_fields``: finite and ≥ 0) and one guarded total
(``invariant``: conserved within `MASS_TOLERANCE` of the run's first state, kept in the
checkpoint by `Guard.state`; or never increasing). Continuum: ρ_B and c, the total mass
∫(ρ_B + c), conserved. Agents: cell coordinates and lengths finite, lengths in [0, l_max], ids
unique; c; the total nutrient, never increasing (beyond round-off).

Every step, two more nets check the solvers (`pdebact.solvers.reports`: a solve that did not
converge, a mass fix-up larger than the solve's residual allows); they raise `SolverError`,
which the run loop reports as a divergence.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import DivergenceError

#: relative error of the total mass that counts as a failure (conservation is exact to round-off)
MASS_TOLERANCE = 1e-10

ADVICE = "rerun with a smaller scene.dt or a finer grid (domain.nx, domain.ny)"


def where(grid, bad: np.ndarray) -> str:
    """Where on the grid the mask ``bad`` is true: count and first cell centre."""
    k = int(np.flatnonzero(bad)[0])
    if hasattr(grid, "volumes"):  # an unstructured mesh (a disk): its cell centroids
        x, y = float(grid.x[k]), float(grid.y[k])
    else:
        x = (k % grid.nx + 0.5) * grid.dx
        y = (k // grid.nx + 0.5) * grid.dy
    return f"in {int(bad.sum())} cells (first at x = {x:.4g}, y = {y:.4g})"


class Guard:
    """Checks one model's invariants; remembers what it needs from the first check.

    ``state`` / ``set_state`` carry that memory through a checkpoint, so that after a resume the
    mass is still compared with the run's first state.
    """

    def __init__(self) -> None:
        self.reference: float | None = None

    def state(self) -> np.ndarray:
        """The reference as an array for the checkpoint (NaN: none yet)."""
        return np.float64(np.nan if self.reference is None else self.reference)

    def set_state(self, value) -> None:
        v = float(value)
        self.reference = None if math.isnan(v) else v

    def __call__(self, view) -> None:
        """Check a state: its own checks (``view.check_state()``), its fields (finite, ≥ 0:
        ``view.checked_fields()``) and its guarded total (``view.invariant()``: conserved to
        `MASS_TOLERANCE` of the first check, or never increasing beyond round-off)."""
        view.check_state()
        self._fields(view, view.checked_fields())
        name, rule, total = view.invariant()
        t = view.t
        ref = self.reference
        if rule == "conserved":
            if ref is None:
                self.reference = total
            elif abs(total - ref) > MASS_TOLERANCE * max(abs(ref), 1e-300):
                rel = abs(total - ref) / max(abs(ref), 1e-300)
                raise DivergenceError(
                    f"{name} changed by {rel:.3g} (relative; allowed {MASS_TOLERANCE:g}) at "
                    f"t = {t:.6g}; {ADVICE}"
                )
        elif rule == "non-increasing":
            if ref is not None and total > ref * (1 + 1e-12) + 1e-300:
                raise DivergenceError(f"{name} increased at t = {t:.6g}; {ADVICE}")
            self.reference = total
        else:  # pragma: no cover - a model's programming error
            raise ValueError(f"unknown invariant rule {rule!r}")

    def fields(self, view) -> None:
        """Only the fields' checks (finite, ≥ 0), no total: for a state caught mid-step."""
        self._fields(view, view.checked_fields())

    def _fields(self, model, fields) -> None:
        t = model.t
        for name, f in fields:
            bad = ~np.isfinite(f)
            if bad.any():
                raise DivergenceError(
                    f"{name} is not finite {where(model.grid, bad)} at t = {t:.6g}; {ADVICE}"
                )
            bad = f < 0
            if bad.any():
                raise DivergenceError(
                    f"{name} is negative {where(model.grid, bad)} at t = {t:.6g}; {ADVICE}"
                )
