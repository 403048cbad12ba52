r"""The processes a run has: MPI's world for a partitioned run, or one serial rank.

`world` returns ``mpi4py.MPI.COMM_WORLD`` (mpi4py is imported only there, so importing
:mod:`pdebact` never needs it); `SerialComm` is the one-rank stand-in with the same lower-case,
pickle-based methods (``bcast``, ``gather``, ``allgather``, ``allreduce``, ``Barrier``), so the
code that runs on every rank is the same code in a serial run. `launched_ranks` and
`launched_ranks_here` read the launcher's environment (before MPI is started) so that a scene
can be refused before any work starts. The partitioned continuum run's own seam (owned rows,
gathers, reductions) is `pdebact.models.continuum.RankBlock`.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = ["SerialComm", "launched_ranks", "launched_ranks_here", "world"]


class SerialComm:
    """A one-rank communicator with mpi4py's lower-case semantics (no MPI needed).

    ``rank == 0``, ``size == 1``; ``gather`` returns ``[obj]``, ``scatter`` returns ``objs[0]``,
    ``bcast`` and ``allreduce`` return ``obj``, ``sendrecv`` to/from oneself returns ``obj``.
    """

    rank = 0
    size = 1

    def Get_rank(self) -> int:  # noqa: N802 - mpi4py's spelling
        return 0

    def Get_size(self) -> int:  # noqa: N802
        return 1

    def gather(self, obj, root: int = 0):
        return [obj]

    def scatter(self, objs, root: int = 0):
        return objs[0]

    def bcast(self, obj, root: int = 0):
        return obj

    def allreduce(self, obj, op=None):
        return obj

    def sendrecv(self, sendobj, dest: int, sendtag: int = 0, source: int = 0, recvtag: int = 0):
        return sendobj

    def Barrier(self) -> None:  # noqa: N802
        return None

    barrier = Barrier


def world() -> Any:
    """``mpi4py.MPI.COMM_WORLD`` if mpi4py imports, else a :class:`SerialComm`.

    Imports mpi4py here (and only here), so a missing MPI gives a one-rank run, not an error.
    """
    try:
        from mpi4py import MPI
    except ImportError:
        return SerialComm()
    return MPI.COMM_WORLD


#: environment variables in which MPI launchers give the number of ranks: Open MPI's mpiexec,
#: and MPICH's (Hydra) and Intel MPI's, and srun with PMI
RANK_COUNT_VARIABLES = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE")


def launched_ranks(environ: dict | None = None) -> int:
    """The number of MPI ranks this process was started among, from the launcher's environment.

    Reads `RANK_COUNT_VARIABLES` without importing mpi4py (so it is cheap and safe before FiPy
    is imported); 1 when none is set, i.e. a plain ``python`` or ``pdebact`` start.
    """
    env = os.environ if environ is None else environ
    for name in RANK_COUNT_VARIABLES:
        value = env.get(name, "")
        if value.strip().isdigit():
            return max(1, int(value))
    return 1


#: the number of ranks on this machine: Open MPI's and MPICH's (Hydra) names
LOCAL_RANK_COUNT_VARIABLES = ("OMPI_COMM_WORLD_LOCAL_SIZE", "MPI_LOCALNRANKS")


def launched_ranks_here(environ: dict | None = None) -> int:
    """How many of the `launched_ranks` run on this machine, from the launcher's environment;
    all of them when the launcher does not say (the safe guess for a memory estimate)."""
    env = os.environ if environ is None else environ
    for name in LOCAL_RANK_COUNT_VARIABLES:
        value = env.get(name, "")
        if value.strip().isdigit():
            return max(1, min(int(value), launched_ranks(env)))
    return launched_ranks(env)
