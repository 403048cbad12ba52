"""Test configuration: single-threaded BLAS and numba (the tests run a file per core), and the
numba kernels compiled once before the workers start."""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("MPLBACKEND", "Agg")


def pytest_sessionstart(session):
    """With pytest-xdist workers, compile the numba kernels once in the controller before they
    start (`tests.helpers.warm_numba_caches`): they then load them from numba's cache instead of
    each compiling them (on a fresh machine, minutes of CPU per worker). A run in one process
    compiles them on demand as before."""
    config = session.config
    if hasattr(config, "workerinput") or not config.getoption("numprocesses", None):
        return
    from tests.helpers import warm_numba_caches

    warm_numba_caches()
