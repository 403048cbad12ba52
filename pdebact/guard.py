"""The divergence guard: invariants every run checks at each output time.

A run whose state breaks one stops before anything of that state is written (so the last
checkpoint is the last good state) with a `DivergenceError`: one line saying which quantity
failed, where, at what time, and how to rerun.

Continuum: ρ_B and c finite and ≥ 0; total mass ∫(ρ_B + c) equal to its initial value within
`MASS_TOLERANCE` (relative). Agents: cell coordinates and lengths finite, lengths in [0, l_max],
ids unique, total nutrient never increasing (beyond round-off).
"""

from __future__ import annotations

import numpy as np

from .errors import DivergenceError

#: relative error of the total mass that counts as a failure (conservation is exact to round-off)
MASS_TOLERANCE = 1e-10

ADVICE = "rerun with a smaller scene.dt or a finer grid (domain.nx, domain.ny)"


def _where(grid, bad: np.ndarray) -> str:
    k = int(np.flatnonzero(bad)[0])
    x = (k % grid.nx + 0.5) * grid.dx
    y = (k // grid.nx + 0.5) * grid.dy
    return f"in {int(bad.sum())} cells (first at x = {x:.4g}, y = {y:.4g})"


class Guard:
    """Checks one model's invariants; remembers what it needs from the first check."""

    def __init__(self) -> None:
        self.reference: float | None = None

    def __call__(self, model, kind: str) -> None:
        if kind == "agents":
            self._agents(model)
        else:
            self._continuum(model)

    def _continuum(self, model) -> None:
        t = model.t
        for name, f in (("rho_B", model.rho_b), ("c", model.c)):
            bad = ~np.isfinite(f)
            if bad.any():
                raise DivergenceError(
                    f"{name} is not finite {_where(model.grid, bad)} at t = {t:.6g}; {ADVICE}"
                )
            bad = f < 0
            if bad.any():
                raise DivergenceError(
                    f"{name} is negative {_where(model.grid, bad)} at t = {t:.6g}; {ADVICE}"
                )
        mass = float((model.rho_b + model.c).sum())
        if self.reference is None:
            self.reference = mass
        elif abs(mass - self.reference) > MASS_TOLERANCE * max(abs(self.reference), 1e-300):
            rel = abs(mass - self.reference) / max(abs(self.reference), 1e-300)
            raise DivergenceError(
                f"total mass changed by {rel:.3g} (relative; allowed {MASS_TOLERANCE:g}) at "
                f"t = {t:.6g}; {ADVICE}"
            )

    def _agents(self, model) -> None:
        t, st = model.t, model.cells
        for name in ("x", "y", "theta", "length"):
            a = getattr(st, name)
            if not np.isfinite(a).all():
                n = int((~np.isfinite(a)).sum())
                raise DivergenceError(
                    f"cell {name} is not finite for {n} cells at t = {t:.6g}; "
                    "rerun with a smaller effects.mechanics.tolerance or scene.dt"
                )
        l_max = model.params.l_max
        if st.n and (st.length.min() < 0 or st.length.max() > l_max * (1 + 1e-12)):
            raise DivergenceError(f"a cell length left [0, l_max = {l_max}] at t = {t:.6g}")
        if np.unique(st.id).size != st.n:
            raise DivergenceError(f"cell ids are not unique at t = {t:.6g}")
        c = model.c
        if not np.isfinite(c).all() or c.min() < 0:
            bad = ~np.isfinite(c) | (c < 0)
            raise DivergenceError(
                f"nutrient c is negative or not finite {_where(model.grid, bad)} "
                f"at t = {t:.6g}; {ADVICE}"
            )
        total = float(c.sum())
        if self.reference is not None and total > self.reference * (1 + 1e-12) + 1e-300:
            raise DivergenceError(f"total nutrient increased at t = {t:.6g}; {ADVICE}")
        self.reference = total
