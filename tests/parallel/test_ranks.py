"""The parallel seam (`pdebact.parallel.ranks.Ranks`) on one rank and on fake ranks in threads."""

from __future__ import annotations

import pytest

from pdebact.parallel.comm import SerialComm
from pdebact.parallel.ranks import Ranks, abort_job, job_rank, job_size, ranks_for
from tests.parallel.test_mpi import run_ranks


def test_serial_ranks_only_call():
    r = ranks_for("spectral")
    assert isinstance(r.comm, SerialComm) and (r.rank, r.size, r.root) == (0, 1, True)
    assert r.on_root(lambda: 7) == 7
    assert r.agree(True) and not r.agree(False)
    assert r.share("x") == "x"
    r.barrier()
    with pytest.raises(ValueError, match="bad") as info:
        r.on_root(lambda: (_ for _ in ()).throw(ValueError("bad")))
    assert info.value.collective
    assert (job_size(), job_rank()) == (1, 0)
    abort_job(3)  # a serial process: nothing happens


def test_root_work_reaches_every_rank_and_so_does_its_error():
    def body(comm):
        r = Ranks(comm)
        calls = []
        got = r.on_root(lambda: calls.append(comm.rank) or comm.rank + 10)
        try:
            r.on_root(lambda: (_ for _ in ()).throw(KeyError("disk")))
        except KeyError as exc:
            err = (type(exc).__name__, exc.collective)
        return got, calls, err

    out = run_ranks(3, body)
    assert [o[0] for o in out] == [10, 10, 10]  # rank 0's result on every rank
    assert [o[1] for o in out] == [[0], [], []]  # computed on rank 0 only
    assert all(o[2] == ("KeyError", True) for o in out)


def test_a_stop_request_on_one_rank_stops_all_and_root_shares_its_value():
    def body(comm):
        r = Ranks(comm)
        stop = r.agree(comm.rank == 2)
        r.barrier()
        return stop, r.share(f"folder of rank {comm.rank}"), r.agree(False)

    out = run_ranks(3, body)
    assert all(o == (True, "folder of rank 0", False) for o in out)


def test_an_error_that_does_not_pickle_arrives_as_its_message():
    class Local(Exception):
        def __reduce__(self):
            raise TypeError("not picklable")

    def body(comm):
        try:
            Ranks(comm).on_root(lambda: (_ for _ in ()).throw(Local("held a lock")))
        except Exception as exc:  # noqa: BLE001
            return type(exc).__name__, str(exc)

    out = run_ranks(2, body)
    assert out == [("RuntimeError", "Local: held a lock")] * 2
