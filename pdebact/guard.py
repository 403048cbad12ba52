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

Every step, two more nets (raised as `SolverError`, reported as a divergence):

- every linear solve reports how it ended (`SolveReport`); one that did not converge ends the run
  (`not_converged`);
- the mass fix-up after each solve (negatives clipped, total rescaled by k to what it must be)
  is recorded per equation (`FixUpLog`); a |k − 1| larger than the solve's residual allows
  (`SolveReport.mass_budget`) ends the run, so the fix-up cannot hide a failed solve.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import DivergenceError, SolverError

#: relative error of the total mass that counts as a failure (conservation is exact to round-off)
MASS_TOLERANCE = 1e-10

ADVICE = "rerun with a smaller scene.dt or a finer grid (domain.nx, domain.ny)"


def where(grid, bad: np.ndarray) -> str:
    """Where on the grid the mask ``bad`` is true: count and first cell centre."""
    k = int(np.flatnonzero(bad)[0])
    x = (k % grid.nx + 0.5) * grid.dx
    y = (k // grid.nx + 0.5) * grid.dy
    return f"in {int(bad.sum())} cells (first at x = {x:.4g}, y = {y:.4g})"


SOLVER_ADVICE = (
    "raise solver.max_iterations, or rerun with a smaller scene.dt (a better conditioned system)"
)

_EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class SolveReport:
    r"""How one linear solve of :math:`A x = b` ended, in the model's scaling.

    The model's scaling: :math:`b = f^{old} + \Delta t\,s`,
    :math:`A = 1 + \Delta t\,k - \Delta t\,\nabla\cdot\Gamma\nabla` (dimensionless, diagonal ≥ 1).

    Attributes
    ----------
    method : str
        ``"pcg"``, ``"cg"`` (iterative), ``"direct"``, ``"lu"``, ``"tridiagonal"``, ``"diagonal"``
        (direct), ``"zero"`` (nothing to solve).
    converged : bool
        False when an iterative solve stopped at its iteration limit or broke down.
    iterations : int
    residual : float or None
        Final :math:`\|b - Ax\|_2 / \|b - Ax^{old}\|_2` (iterative solves; None for direct).
    allowed : float
        The residual norm :math:`\|r\|_2` the solve was allowed to stop at: tolerance ×
        :math:`\|r_0\|_2` (or the round-off floor), or the final residual if that is larger
        (a converged CG whose true residual drifted above its recurrence); 0 for a direct
        solve.
    rhs_sum : float
        :math:`\sum b`.
    norm_A : float
        An upper bound of :math:`\|A\|_\infty` (max diagonal + the face coefficients).
    n : int
        Number of unknowns.
    """

    method: str
    converged: bool = True
    iterations: int = 0
    residual: float | None = None
    allowed: float = 0.0
    rhs_sum: float = 0.0
    norm_A: float = 1.0
    n: int = 1

    @property
    def mass_budget(self) -> float:
        r"""The largest relative change of the total that the fix-up may make after this solve.

        The operators conserve their field, so the solve's total misses its target by
        :math:`|\sum r| \le \sqrt n\,\|r\|_2`; the values it leaves negative are errors
        :math:`e = A^{-1}r` with :math:`\|A^{-1}\|_2 \le 1`, so the mass clipped is at most
        :math:`\sqrt n\,\|r\|_2` too. With :math:`\|r\|_2 \le` ``allowed`` (the solver
        tolerance) and the round-off of a backward-stable solve and of the sums,
        :math:`64\,\varepsilon\log_2(2n)(1 + \|A\|_\infty)\sum b`:

        .. math:: |k - 1| \le 2\,\frac{\sqrt n\;\text{allowed}
                  + 64\,\varepsilon\log_2(2n)\,(1 + \|A\|_\infty)\sum b}{\sum b}.
        """
        if not self.rhs_sum > 0.0:
            return math.inf
        roundoff = 64.0 * _EPS * math.log2(2.0 * self.n) * (1.0 + self.norm_A)
        return 2.0 * (math.sqrt(self.n) * self.allowed / self.rhs_sum + roundoff)

    def as_dict(self) -> dict[str, Any]:
        return {
            "method": self.method, "converged": self.converged, "iterations": self.iterations,
            "residual": self.residual,
        }  # fmt: skip


def not_converged(equation: str, report: SolveReport, tolerance: float, max_iterations: int):
    """The `SolverError` of a solve that did not converge (one line, with its residual)."""
    res = "not finite" if report.residual is None else f"{report.residual:.3g} of the initial"
    err = SolverError(
        equation,
        f"did not converge ({report.method}): residual {res} after {report.iterations} "
        f"iterations (solver.tolerance = {tolerance:g}, solver.max_iterations = "
        f"{max_iterations})",
        SOLVER_ADVICE,
    )
    err.report = report
    return err


class SolveStats:
    """Per equation: solves, iterations, the largest final relative residual, the last report.

    ``solves`` counts linear solves (the ``"zero"`` and ``"diagonal"`` shortcuts are not)."""

    def __init__(self) -> None:
        self.solves = 0
        self.iterations = 0
        self.max_residual = 0.0
        self.unconverged = 0
        self.last: SolveReport | None = None

    def add(self, report: SolveReport) -> None:
        self.last = report
        if report.method in ("zero", "diagonal"):
            return
        self.solves += 1
        self.iterations += report.iterations
        if report.residual is not None:
            self.max_residual = max(self.max_residual, report.residual)
        if not report.converged:
            self.unconverged += 1

    def as_dict(self) -> dict[str, Any]:
        return {
            "solves": self.solves, "iterations": self.iterations,
            "max_residual": self.max_residual, "unconverged": self.unconverged,
        }  # fmt: skip


class FixUpLog:
    """What the mass fix-up did, per equation, and the check that it stayed within budget.

    For each equation: the largest |k − 1| of the rescale, the largest raw conservation error
    of the solve ``|Σ raw − target| / target`` (before clipping and rescaling), the largest mass
    clipped (relative to the target), and the largest ratio of |k − 1| to the solve's
    `SolveReport.mass_budget`. A ratio above 1 raises `SolverError`.
    """

    def __init__(self) -> None:
        self.stats: dict[str, dict[str, float]] = {}
        #: per equation, the last fix-up: raw_error, clipped, rescale (|k − 1|), budget
        self.last: dict[str, dict[str, float]] = {}

    def record(
        self, equation: str, raw: float, k: float, target: float, report: SolveReport | None
    ) -> None:
        """Record one fix-up: ``raw`` the solver output's (weighted) total, ``k`` the rescale
        applied after clipping, ``target`` the total it must have."""
        if not (target > 0.0 and k > 0.0) or report is None or report.method == "zero":
            return
        s = self.stats.setdefault(
            equation,
            {"max_rescale": 0.0, "max_raw_error": 0.0, "max_clipped": 0.0, "max_budget_used": 0.0,
             "fixups": 0},
        )  # fmt: skip
        dev = abs(k - 1.0)
        clipped_total = target / k
        budget = report.mass_budget
        used = dev / budget if budget > 0 else math.inf
        s["fixups"] += 1
        raw_error = abs(raw - target) / target
        clipped = max(clipped_total - raw, 0.0) / target
        self.last[equation] = {
            "raw_error": raw_error, "clipped": clipped, "rescale": dev, "budget": budget,
        }  # fmt: skip
        s["max_rescale"] = max(s["max_rescale"], dev)
        s["max_raw_error"] = max(s["max_raw_error"], raw_error)
        s["max_clipped"] = max(s["max_clipped"], clipped)
        s["max_budget_used"] = max(s["max_budget_used"], used)
        if not dev <= budget:
            err = SolverError(
                equation,
                f"left its total off by {raw_error:.3g} (relative) and {clipped:.3g} negative; "
                f"the fix-up's rescale "
                f"|k - 1| = {dev:.3g} is more than its residual allows ({budget:.3g})",
                "the solver did not solve its system: rerun with a tighter solver.tolerance "
                'or solver.method = "lu"',
            )
            err.report = report
            raise err

    def as_dict(self) -> dict[str, dict[str, float]]:
        return {k: dict(v) for k, v in self.stats.items()}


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
