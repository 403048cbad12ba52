r"""Row-block partition of a 2-D grid over MPI ranks: gather/scatter, halos, keyed noise step.

Helpers for running one (ny, nx) grid on ``P`` MPI ranks. Each rank owns a block of whole rows
(FiPy's ``Grid2D`` splits the same way, along y); cell ``(i, j)`` has the global id
:math:`\text{gid} = i\,n_x + j` (row-major, the same as FiPy's cell ids), and the noise step
(:func:`noise_step`) draws every cell's randomness from :mod:`pdebact.keyed_noise` keyed by that
id, so the result does not depend on ``P``.

mpi4py is imported only inside :func:`world`; every other function takes the communicator as an
argument and uses only its ``rank``/``size`` attributes and the methods ``gather``, ``scatter``,
``bcast``, ``allreduce``, ``send``, ``recv`` and ``sendrecv`` (mpi4py's lower-case, pickle-based
API), so the functions work with ``mpi4py.MPI.COMM_WORLD``, with :class:`SerialComm` (one rank,
no MPI) and with any in-process stand-in with those semantics. Importing :mod:`pdebact` never
needs mpi4py.

The pickle-based collectives are meant for output and checks (fields up to a few hundred MB on
rank 0), not for exchanging whole fields every step: a solver keeps its blocks on the ranks and
only exchanges halos (:func:`exchange_halo`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .keyed_noise import keyed_demographic_step

__all__ = [
    "SerialComm",
    "exchange_halo",
    "gather_field",
    "global_ids",
    "global_sum",
    "launched_ranks",
    "launched_ranks_here",
    "noise_step",
    "partition",
    "scatter_field",
    "world",
]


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


def partition(ny: int, nx: int, nprocs: int, scheme: str = "even") -> list[slice]:
    r"""Split the rows ``0..ny-1`` of an (ny, nx) grid into ``nprocs`` contiguous blocks.

    Parameters
    ----------
    ny, nx : int
        Grid shape (rows, columns), ``ny >= 1``, ``nx >= 1``. Row :math:`i`, column :math:`j`
        is the cell with global id :math:`i\,n_x + j`.
    nprocs : int
        Number of ranks ``P >= 1``.
    scheme : {"even", "fipy"}
        ``"even"``: as equal as possible, the first ``ny % P`` blocks one row longer
        (``numpy.array_split``). ``"fipy"``: FiPy's ``Grid2D`` slabs (overlap 2):
        ``k = max(ny // P, min(2, ny))`` rows per rank, ``min(ny // k, P)`` ranks occupied, the
        last occupied rank takes the remainder. With either scheme, ranks beyond ``ny`` get an
        empty slice.

    Returns
    -------
    list of slice
        ``P`` row slices ``slice(start, stop)``, in rank order, covering ``0..ny-1`` once.
    """
    ny, nx, nprocs = int(ny), int(nx), int(nprocs)
    if ny < 1 or nx < 1:
        raise ValueError(f"partition: grid shape must be >= 1, got ({ny}, {nx})")
    if nprocs < 1:
        raise ValueError(f"partition: nprocs must be >= 1, got {nprocs}")
    if scheme == "even":
        base, extra = divmod(ny, nprocs)
        sizes = [base + (r < extra) for r in range(nprocs)]
    elif scheme == "fipy":
        per = max(ny // nprocs, min(2, ny))
        occupied = min(ny // per, nprocs)
        sizes = [per if r < occupied else 0 for r in range(nprocs)]
        sizes[occupied - 1] += ny - per * occupied
    else:
        raise ValueError(f"partition: scheme must be 'even' or 'fipy', got {scheme!r}")
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    return [slice(int(bounds[r]), int(bounds[r + 1])) for r in range(nprocs)]


def global_ids(part: slice, nx: int) -> np.ndarray:
    r"""Global ids :math:`i\,n_x + j` of the cells of row block ``part``: (rows, nx) int64."""
    rows = np.arange(part.start, part.stop, dtype=np.int64)
    return rows[:, None] * int(nx) + np.arange(int(nx), dtype=np.int64)[None, :]


def _check_parts(comm, parts: Sequence[slice]) -> None:
    if len(parts) != comm.size:
        raise ValueError(f"{len(parts)} parts for a communicator of size {comm.size}")


def gather_field(comm, local: ArrayLike, parts: Sequence[slice], root: int = 0):
    """Assemble the row blocks of all ranks into the whole field on ``root``.

    Parameters
    ----------
    comm : communicator
        mpi4py communicator (or a stand-in, see the module docstring). Collective: every rank
        must call.
    local : array_like, shape (rows of this rank's part, nx, ...)
        This rank's block.
    parts : sequence of slice
        :func:`partition` result, one slice per rank.
    root : int, optional
        Rank that receives the field. Default 0.

    Returns
    -------
    numpy.ndarray or None
        On ``root`` the (ny, nx, ...) field (a new array); ``None`` on the other ranks.
    """
    _check_parts(comm, parts)
    loc = np.asarray(local)
    own = parts[comm.rank]
    if loc.ndim < 1 or loc.shape[0] != own.stop - own.start:
        raise ValueError(
            f"gather_field: rank {comm.rank} block has {loc.shape[:1]} rows, "
            f"its part {own.start}:{own.stop} has {own.stop - own.start}"
        )
    blocks = comm.gather(loc, root=root)
    if comm.rank != root:
        return None
    return np.concatenate(blocks, axis=0)


def scatter_field(comm, field: ArrayLike | None, parts: Sequence[slice], root: int = 0):
    """Send each rank its row block of ``field`` (given on ``root``; ignored elsewhere).

    Parameters
    ----------
    comm : communicator
        Collective: every rank must call.
    field : array_like or None
        The (ny, ...) field on ``root``; anything (e.g. None) on the other ranks.
    parts : sequence of slice
        :func:`partition` result.
    root : int, optional
        Rank that holds the field. Default 0.

    Returns
    -------
    numpy.ndarray
        This rank's block ``field[parts[rank]]`` (a copy).
    """
    _check_parts(comm, parts)
    blocks = None
    if comm.rank == root:
        full = np.asarray(field)
        if full.ndim < 1 or full.shape[0] != parts[-1].stop:
            raise ValueError(
                f"scatter_field: field has {full.shape[:1]} rows, parts cover {parts[-1].stop}"
            )
        blocks = [np.array(full[p], copy=True) for p in parts]
    return np.asarray(comm.scatter(blocks, root=root))


def global_sum(comm, local: ArrayLike) -> np.ndarray | float:
    """Sum over all ranks of ``local`` (a number or an array of equal shape on every rank).

    The sum is taken in rank order on every rank (``allreduce``); floating-point sums can
    therefore differ from a one-rank sum in the last digits.
    """
    return comm.allreduce(local)


def exchange_halo(comm, local: ArrayLike, parts: Sequence[slice], width: int = 1) -> np.ndarray:
    """This rank's block with ``width`` ghost rows above and below, filled from its neighbours.

    Ghost rows beyond the domain edge (rank without a neighbour) repeat the edge row (a
    zero-flux boundary for a centred stencil). Empty blocks are skipped: a rank's neighbour is
    the nearest rank with rows. Collective: every rank must call.

    Parameters
    ----------
    comm : communicator
    local : array_like, shape (rows, nx, ...)
        This rank's block, ``rows >= width`` unless it is empty.
    parts : sequence of slice
        :func:`partition` result.
    width : int, optional
        Ghost rows per side, >= 1. Default 1.

    Returns
    -------
    numpy.ndarray
        Shape (rows + 2 width, nx, ...); rows ``width:-width`` are ``local``.
    """
    _check_parts(comm, parts)
    loc = np.asarray(local)
    rank = comm.rank
    nonempty = [r for r, p in enumerate(parts) if p.stop > p.start]
    if rank not in nonempty:
        return np.concatenate([loc[:0]] * 3, axis=0)
    if loc.shape[0] < width:
        raise ValueError(f"exchange_halo: block of {loc.shape[0]} rows < halo width {width}")
    pos = nonempty.index(rank)
    below = nonempty[pos - 1] if pos > 0 else None  # lower rows (smaller i)
    above = nonempty[pos + 1] if pos + 1 < len(nonempty) else None
    # Two phases so that every send is matched: first upwards (send top rows, receive from below),
    # then downwards. sendrecv with oneself is never needed.
    lo_ghost = hi_ghost = None
    # phase 1: pass the last rows up the chain
    if above is not None and below is not None:
        lo_ghost = comm.sendrecv(loc[-width:], dest=above, sendtag=1, source=below, recvtag=1)
    elif above is not None:
        comm.send(loc[-width:], dest=above, tag=1)
    elif below is not None:
        lo_ghost = comm.recv(source=below, tag=1)
    # phase 2: pass the first rows down the chain
    if above is not None and below is not None:
        hi_ghost = comm.sendrecv(loc[:width], dest=below, sendtag=2, source=above, recvtag=2)
    elif below is not None:
        comm.send(loc[:width], dest=below, tag=2)
    elif above is not None:
        hi_ghost = comm.recv(source=above, tag=2)
    if lo_ghost is None:
        lo_ghost = np.repeat(loc[:1], width, axis=0)
    if hi_ghost is None:
        hi_ghost = np.repeat(loc[-1:], width, axis=0)
    return np.concatenate([np.asarray(lo_ghost), loc, np.asarray(hi_ghost)], axis=0)


def noise_step(
    comm,
    rho_b: np.ndarray,
    c: np.ndarray,
    sigma: ArrayLike,
    dt: float,
    *,
    seed: int,
    step: int,
    parts: Sequence[slice],
    nx: int,
    out: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Advance this rank's block by one keyed demographic-noise step (no communication).

    Calls :func:`pdebact.keyed_noise.keyed_demographic_step` on the block with the global ids of
    ``parts[comm.rank]``, so that all ranks together compute exactly the whole-grid step
    ``keyed_demographic_step(RHO_B, C, sigma, dt, seed=seed, step=step)`` for any ``P``.

    Parameters
    ----------
    comm : communicator
        Only ``comm.rank`` is used.
    rho_b, c : numpy.ndarray, shape (rows, nx)
        This rank's block of the two fields (without ghost rows).
    sigma : float or array_like
        Noise amplitude (scalar, or an array of the block's shape).
    dt : float
        Step length.
    seed, step : int
        Run seed and step number, equal on all ranks.
    parts : sequence of slice
        :func:`partition` result.
    nx : int
        Number of columns of the grid.
    out : tuple of two arrays, optional
        As in :func:`keyed_demographic_step` (may be the inputs, for an in-place update).

    Returns
    -------
    (rho_b_new, c_new) : tuple of numpy.ndarray
    """
    _check_parts(comm, parts)
    gids = global_ids(parts[comm.rank], nx)
    return keyed_demographic_step(rho_b, c, sigma, dt, seed=seed, step=step, gids=gids, out=out)
