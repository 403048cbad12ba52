"""Errors that the package reports to its users as one clear line."""

from __future__ import annotations


class SceneError(ValueError):
    """A scene that is refused before any work starts.

    Parameters
    ----------
    key : str
        Dotted path of the offending scene key, e.g. ``"domain.nx"`` (or a file name).
    reason : str
        What is wrong with it, in a few words.
    """

    def __init__(self, key: str, reason: str) -> None:
        self.key = key
        self.reason = reason
        super().__init__(f"{key}: {reason}" if key else reason)

    def __reduce__(self):  # picklable (sent between MPI ranks and Dask workers)
        return (type(self), (self.key, self.reason))


class DivergenceError(RuntimeError):
    """A run whose state broke an invariant (NaN, negative density, mass error)."""


class SolverError(DivergenceError):
    """A linear solve that did not converge, or whose result broke its mass budget.

    Ends a run as a divergence does (exit status 3, the last good checkpoint kept).

    Parameters
    ----------
    equation : str
        The field whose equation failed (``"c"``, ``"rho_B"``).
    detail : str
        What happened, with the residual, e.g. ``"did not converge: residual 3e-05 ..."``.
    advice : str
        Which scene key to change.
    """

    def __init__(self, equation: str, detail: str, advice: str) -> None:
        self.equation, self.detail, self.advice = equation, detail, advice
        super().__init__(f"the {equation} solve {detail}; {advice}")

    def at(self, t: float) -> SolverError:
        """The same error with the model time in its message."""
        err = SolverError(self.equation, f"{self.detail} at t = {t:.6g}", self.advice)
        err.report = getattr(self, "report", None)
        return err

    def __reduce__(self):  # picklable (sent between MPI ranks)
        return (type(self), (self.equation, self.detail, self.advice))
