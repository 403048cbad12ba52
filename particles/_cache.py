"""numba caches keyed by the sources of a whole package, run on ``import particles`` first.

numba's ``cache=True`` keys a cached function on its own file only: a kernel that calls a
function of another module (``_pairs``, ``_pair_forces`` and ``_relax_kernel`` use
``geometry.closest_offset``, ``_pair_forces`` also ``geometry.line_contact_point``;
``pdebact.keyed_noise`` uses ``pdebact.kernels.put_minority``) would keep running the
callee's old code after that module is edited. `key_caches_by_sources` makes every cached
function of a package folder key its cache index on the sources of *all* the folder's kernel
modules (the ``.py`` files that mention numba) as well as its own: an edit to any of them makes
every index of the folder stale, and numba then recompiles and rewrites it.

Nothing is deleted, so several processes importing at once (Dask workers, MPI ranks) cannot
race: numba writes each index and data file to a temporary name and renames it into place
(``numba.core.caching._CacheFile._open_for_write``), and a stale index is only ever replaced.
The cache stays where numba puts it (``__pycache__`` beside the module, or
``NUMBA_CACHE_DIR``).
"""

from __future__ import annotations

import functools
import hashlib
import os

from numba.core import caching

__all__ = ["SourceKeyedLocator", "key_caches_by_sources", "package_digest"]

_FOLDERS: set[str] = set()
# the class whose ``_locator_classes`` numba tries in turn (named ``_CacheImpl`` before 0.61)
_IMPL = getattr(caching, "CacheImpl", None) or caching._CacheImpl


def _kernel_files(folder: str) -> tuple[tuple[str, int, int], ...]:
    out = []
    for name in sorted(os.listdir(folder)):
        if name.endswith(".py"):
            st = os.stat(os.path.join(folder, name))
            out.append((name, st.st_mtime_ns, st.st_size))
    return tuple(out)


@functools.cache
def _digest(folder: str, stamps: tuple) -> str:
    h = hashlib.sha256()
    for name, _, _ in stamps:
        with open(os.path.join(folder, name), "rb") as fh:
            src = fh.read()
        if b"numba" in src:  # the modules that hold or call kernels
            h.update(name.encode() + b"\0" + src + b"\0")
    return h.hexdigest()


def package_digest(folder: str | os.PathLike) -> str:
    """SHA-256 of the sources of the kernel modules in ``folder`` (re-read when one changes)."""
    folder = os.path.abspath(folder)
    return _digest(folder, _kernel_files(folder))


class SourceKeyedLocator(caching._CacheLocator):
    """numba cache locator for the functions of registered folders: numba's own locator (the
    first of ``numba.core._IMPL._locator_classes`` that takes the function) with
    the source stamp extended by `package_digest` of the function's folder."""

    def __init__(self, inner: caching._CacheLocator, folder: str) -> None:
        self._inner = inner
        self._folder = folder

    def ensure_cache_path(self) -> None:
        self._inner.ensure_cache_path()

    def get_cache_path(self) -> str:
        return self._inner.get_cache_path()

    def get_disambiguator(self) -> str:
        return self._inner.get_disambiguator()

    def get_source_stamp(self):
        return (self._inner.get_source_stamp(), package_digest(self._folder))

    @classmethod
    def from_function(cls, py_func, py_file):
        folder = os.path.dirname(os.path.abspath(py_file))
        if folder not in _FOLDERS:
            return None
        for other in _IMPL._locator_classes:
            if other is cls:
                continue
            inner = other.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner, folder)
        return None


def key_caches_by_sources(folder: str | os.PathLike) -> None:
    """Key the numba caches of the functions defined in ``folder`` by all its kernel sources.

    Call it before the folder's kernel modules are imported (numba picks a function's cache
    locator when ``@njit(cache=True)`` decorates it).
    """
    _FOLDERS.add(os.path.abspath(folder))
    if SourceKeyedLocator not in _IMPL._locator_classes:
        _IMPL._locator_classes.insert(0, SourceKeyedLocator)


key_caches_by_sources(os.path.dirname(os.path.abspath(__file__)))
