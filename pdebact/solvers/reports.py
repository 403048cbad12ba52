"""How the linear solves of a step ended, and the check that the mass fix-up hides no failure.

Every step, two nets (each raises `SolverError`; the run loop reports it as a divergence):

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

from ..errors import SolverError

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
