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
