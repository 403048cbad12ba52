r"""A small distributed split-step run whose gathered result must not depend on the number of ranks.

Run as ``mpiexec -n P python tests/parallel/mpi_prototype.py --out result.npz`` (or without
``mpiexec`` for one rank). Rank 0 makes a reproducible initial (ny, nx) pair of fields
:math:`\rho_B, c` (with some cells at :math:`u = 0` and :math:`u = 1`), scatters the row blocks
(:func:`partition`), and every step each rank

1. exchanges one ghost row with its neighbours (:func:`exchange_halo`) and takes an
   explicit diffusion step of :math:`\rho_B` (five-point Laplacian, zero-flux edges,
   :math:`D\,dt/dx^2 = 0.2`): the partitioned-mesh part;
2. takes the keyed demographic-noise step on its block (:func:`noise_step`).

The fields are gathered to rank 0, which writes ``rho_b``, ``c``, ``nprocs`` and the global mass
(:func:`global_sum`) to an ``.npz`` file. The fields are identical, bit for bit,
for every ``P`` and equal to :func:`serial_reference`; the mass is a floating-point sum in rank
order and may differ in the last digits.

``--fipy`` runs the same split step with FiPy instead (:func:`fipy_check`): an implicit
diffusion solve of :math:`\rho_B` on a FiPy ``Grid2D`` (with ``mpiexec``: FiPy's PETSc or
Trilinos suite, e.g. ``FIPY_SOLVERS=petsc``), then the keyed noise step on every local
cell, ghosts included, with FiPy's global cell ids. The result then agrees between ``P`` values
to the linear solver's tolerance (not bit for bit: the parallel preconditioner depends on ``P``).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from pdebact.noise.keyed import keyed_demographic_step
from pdebact.parallel.comm import SerialComm, world  # noqa: F401 (the tests use both from here)

__all__ = [
    "exchange_halo", "fipy_check", "gather_field", "global_ids", "global_sum", "initial_fields",
    "main", "noise_step", "partition", "run_check", "scatter_field", "serial_reference",
]  # fmt: skip

# ----------------------------------------------------------------------------------------------
# the prototype's row-block partition: gather/scatter, halos, keyed noise step (pickle-based
# collectives; the partitioned run itself keeps its blocks in `pdebact.models.continuum.RankBlock`)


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

    Calls :func:`pdebact.noise.keyed.keyed_demographic_step` on the block with the global ids of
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


_KAPPA = 0.2  # D dt / dx^2 of the explicit diffusion step (stable below 0.25)
_SIGMA = 0.7
_DT = 0.05


def initial_fields(ny: int, nx: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Reproducible initial fields: uniform densities, with some cells at u = 0 or u = 1."""
    rng = np.random.default_rng(seed)
    rb = rng.uniform(0.0, 1.0, (ny, nx))
    c = rng.uniform(0.0, 1.0, (ny, nx))
    rb[rng.random((ny, nx)) < 0.1] = 0.0
    c[rng.random((ny, nx)) < 0.1] = 0.0
    return rb, c


def _diffuse(padded: np.ndarray) -> np.ndarray:
    """One explicit zero-flux diffusion step of the interior rows of a (rows + 2, nx) array."""
    mid = padded[1:-1]
    left = np.concatenate([mid[:, :1], mid[:, :-1]], axis=1)
    right = np.concatenate([mid[:, 1:], mid[:, -1:]], axis=1)
    lap = (padded[:-2] + padded[2:]) + (left + right) - 4.0 * mid
    return mid + _KAPPA * lap


def serial_reference(ny: int, nx: int, steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """The same run on one process without any communicator (the whole grid at once)."""
    rb, c = initial_fields(ny, nx, seed)
    for k in range(steps):
        padded = np.concatenate([rb[:1], rb, rb[-1:]], axis=0)
        rb = _diffuse(padded)
        rb, c = keyed_demographic_step(rb, c, _SIGMA, _DT, seed=seed, step=k)
    return rb, c


def run_check(comm, ny: int, nx: int, steps: int, seed: int, scheme: str = "even"):
    """Run the distributed check on ``comm``; returns ``(rho_b, c, mass)`` on rank 0, else None.

    Collective: every rank of ``comm`` must call it with the same arguments.
    """
    parts = partition(ny, nx, comm.size, scheme)
    full = initial_fields(ny, nx, seed) if comm.rank == 0 else (None, None)
    rb = scatter_field(comm, full[0], parts)
    c = scatter_field(comm, full[1], parts)
    for k in range(steps):
        padded = exchange_halo(comm, rb, parts)
        if rb.shape[0]:
            rb = _diffuse(padded)
        rb, c = noise_step(comm, rb, c, _SIGMA, _DT, seed=seed, step=k, parts=parts, nx=nx)
    mass = global_sum(comm, float(rb.sum() + c.sum()))
    rb_all = gather_field(comm, rb, parts)
    c_all = gather_field(comm, c, parts)
    if comm.rank != 0:
        return None
    return rb_all, c_all, mass


def fipy_check(ny: int, nx: int, steps: int, seed: int, tolerance: float = 1e-14):
    """The split step with FiPy: implicit diffusion solve, then keyed noise on FiPy's local cells.

    Imports FiPy, which picks its solver suite as usual (``FIPY_SOLVERS``, else PETSc, Trilinos,
    then SciPy - serial only). Collective: under ``mpiexec`` every rank calls it.

    It shows how to wire the keyed noise into a partitioned FiPy mesh:
    ``mesh._globalOverlappingCellIDs`` are the global ids (row-major, as
    :func:`global_ids`) of the rank's cells *including* its ghost cells. The noise
    is applied to all of them: a ghost cell has its owner's value after the solve and the same
    global id, so it gets its owner's new value without any communication.

    Returns
    -------
    (rho_b, c) on rank 0 (flat arrays of ny*nx values in global id order, FiPy's
    ``globalValue``), None on the other ranks; and the number of ranks.
    """
    import fipy as fp
    from fipy.tools import parallelComm

    mesh = fp.Grid2D(nx=nx, ny=ny, dx=1.0, dy=1.0)
    gids = np.asarray(mesh._globalOverlappingCellIDs, dtype=np.int64)
    rb0, c0 = initial_fields(ny, nx, seed)  # every rank makes the (small) whole field
    rb = fp.CellVariable(mesh=mesh, value=rb0.reshape(-1)[gids])
    c = fp.CellVariable(mesh=mesh, value=c0.reshape(-1)[gids])
    eq = fp.TransientTerm(var=rb) == fp.DiffusionTerm(coeff=_KAPPA, var=rb)
    solver = fp.LinearCGSolver(tolerance=tolerance, criterion="initial", iterations=10_000)
    for k in range(steps):
        eq.solve(var=rb, dt=1.0, solver=solver)
        new_rb, new_c = keyed_demographic_step(
            np.asarray(rb.value), np.asarray(c.value), _SIGMA, _DT, seed=seed, step=k, gids=gids
        )
        rb.setValue(new_rb)
        c.setValue(new_c)
    g_rb, g_c = np.asarray(rb.globalValue), np.asarray(c.globalValue)  # collective
    if parallelComm.procID != 0:
        return None, parallelComm.Nproc
    return (g_rb, g_c), parallelComm.Nproc


def main(argv: list[str] | None = None) -> int:
    """Command line: ``python tests/parallel/mpi_prototype.py [--ny N] [--nx N] [--steps N] [--seed
    N] [--scheme even|fipy] --out FILE.npz``. Returns the exit status."""
    ap = argparse.ArgumentParser(prog="python tests/parallel/mpi_prototype.py", description=__doc__)
    ap.add_argument("--ny", type=int, default=29)
    ap.add_argument("--nx", type=int, default=17)
    ap.add_argument("--steps", type=int, default=5)
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--scheme", choices=("even", "fipy"), default="even")
    ap.add_argument("--fipy", action="store_true", help="FiPy solve + keyed noise (fipy_check)")
    ap.add_argument("--out", required=True, help="npz file written by rank 0")
    args = ap.parse_args(argv)
    if args.fipy:
        res, nprocs = fipy_check(args.ny, args.nx, args.steps, args.seed)
        if res is not None:
            np.savez(args.out, rho_b=res[0], c=res[1], nprocs=nprocs)
            print(f"mpi_prototype --fipy: P={nprocs} wrote {args.out}")
        return 0
    comm = world()
    res = run_check(comm, args.ny, args.nx, args.steps, args.seed, args.scheme)
    if res is not None:
        rb, c, mass = res
        np.savez(args.out, rho_b=rb, c=c, mass=mass, nprocs=comm.size)
        print(f"mpi_prototype: P={comm.size} wrote {args.out}, mass {mass!r}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
