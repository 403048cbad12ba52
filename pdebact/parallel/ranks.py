"""The one seam between a run and its processes: `Ranks`.

A run has one `Ranks`: one serial rank (`SerialComm`) or, with ``solver.backend = "petsc"``,
MPI's world. The run loop and the command line use only what it offers (which rank is root,
root-only work whose result or error every rank gets, an agreed stop flag, a value shared from
root, a barrier, aborting the job); a partitioned model receives it and keeps its own rows in
its ``comm`` (`pdebact.models.continuum.RankBlock`). A serial run goes through the same calls,
which then do nothing but call.
"""

from __future__ import annotations

import pickle
import sys
from collections.abc import Callable
from typing import Any, TypeVar

from .comm import SerialComm, world

__all__ = ["Ranks", "abort_job", "job_rank", "job_size", "ranks_for"]

T = TypeVar("T")


class Ranks:
    """The processes of one run and what they agree on.

    Parameters
    ----------
    comm : communicator
        ``mpi4py.MPI.COMM_WORLD`` or a `SerialComm` (mpi4py's lower-case methods).
    """

    def __init__(self, comm: Any = None) -> None:
        self.comm = SerialComm() if comm is None else comm

    @property
    def rank(self) -> int:
        return int(self.comm.rank)

    @property
    def size(self) -> int:
        return int(self.comm.size)

    @property
    def root(self) -> bool:
        """Whether this process is rank 0, which alone checks, samples and writes."""
        return self.rank == 0

    def on_root(self, fn: Callable[[], T]) -> T:
        """Run ``fn`` on rank 0 only; every rank returns its result or raises its error, so that
        all ranks leave a collective section together. An error raised this way is marked
        ``collective`` (every rank has it; `pdebact.cli` reports it once, without MPI_Abort)."""
        result, error = None, None
        if self.root:
            try:
                result = fn()
            except Exception as exc:  # noqa: BLE001 - handed to every rank, re-raised below
                error = exc
        if self.size > 1:
            if error is not None:
                try:
                    pickle.dumps(error)
                except Exception:  # noqa: BLE001 - an error that does not pickle: its message
                    error = RuntimeError(f"{type(error).__name__}: {error}")
            result, error = self.comm.bcast((result, error), root=0)
        if error is not None:
            error.collective = True
            raise error
        return result

    def agree(self, flag: bool) -> bool:
        """True on every rank if it is true on any (a stop request that reached some ranks)."""
        if self.size == 1:
            return bool(flag)
        return bool(self.comm.allreduce(int(bool(flag))))

    def share(self, value: T) -> T:
        """Rank 0's ``value`` on every rank."""
        return value if self.size == 1 else self.comm.bcast(value, root=0)

    def barrier(self) -> None:
        """Wait until every rank has come here."""
        if self.size > 1:
            self.comm.Barrier()


def ranks_for(backend: str) -> Ranks:
    """The ranks a run on ``backend`` has: MPI's world for ``"petsc"`` (one grid split over
    the ranks ``mpiexec`` started, or one rank without it), one serial rank otherwise."""
    return Ranks(world() if backend == "petsc" else SerialComm())


def _started_world() -> Any | None:
    mod = sys.modules.get("mpi4py.MPI")
    if mod is None or not mod.Is_initialized() or mod.Is_finalized():
        return None
    return mod.COMM_WORLD


def job_size() -> int:
    """The size of MPI's world if this process has started MPI (mpi4py imported), else 1."""
    w = _started_world()
    return 1 if w is None else int(w.Get_size())


def job_rank() -> int:
    """This process's rank in MPI's world if it has started MPI, else 0."""
    w = _started_world()
    return 0 if w is None else int(w.Get_rank())


def abort_job(code: int) -> None:
    """End every rank of a job of several (MPI_Abort), so that none is left waiting in a
    collective for one that has gone; nothing in a serial process."""
    w = _started_world()
    if w is not None and w.Get_size() > 1:
        sys.stderr.flush()
        w.Abort(code)
