"""numba cache guard, run on ``import particles`` before any kernel module is imported."""

import hashlib as _hashlib
import os as _os

__all__: list[str] = []


def _numba_cache_guard() -> None:
    """Drop stale numba cache files after a kernel source changed.

    numba's ``cache=True`` keys each cached function on its own file only, so a kernel that
    inlines a function from another module (``_pairs``, ``_pair_forces`` and ``_relax_kernel``
    use ``geometry.closest_offset``) would keep running the old code after that module is
    edited. We hash the sources of the kernel modules and clear the package's
    ``__pycache__/*.nbi|nbc`` when the hash changes. Best effort: silently does nothing if the
    directory is not writable or ``NUMBA_CACHE_DIR`` points elsewhere.
    """
    here = _os.path.dirname(_os.path.abspath(__file__))
    cache = _os.path.join(here, "__pycache__")
    if _os.environ.get("NUMBA_CACHE_DIR"):
        return
    try:
        h = _hashlib.sha1()
        for name in sorted(_os.listdir(here)):
            if name.endswith(".py"):
                with open(_os.path.join(here, name), "rb") as f:
                    src = f.read()
                if b"numba.njit" in src:  # only the modules that hold kernels
                    h.update(name.encode() + b"\0" + src)
        digest = h.hexdigest()
        stamp = _os.path.join(cache, "numba_sources.sha1")
        if _os.path.exists(stamp):
            with open(stamp) as f:
                if f.read().strip() == digest:
                    return
        _os.makedirs(cache, exist_ok=True)
        for name in _os.listdir(cache):
            if name.endswith((".nbi", ".nbc")):
                _os.remove(_os.path.join(cache, name))
        with open(stamp, "w") as f:
            f.write(digest)
    except OSError:
        pass


_numba_cache_guard()
