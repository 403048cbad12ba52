"""numba caches cannot go stale across modules, and are not deleted under other processes.

A cached kernel ``caller.g`` calls ``callee.f`` from another module. numba alone keys the cache
of ``g`` on ``caller.py`` only, so after ``callee.py`` changes ``g`` keeps returning the old
result (the control below shows it on this numba); with the folder registered by
`particles._cache.key_caches_by_sources` the edit makes ``g`` recompile.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CALLER = """
import os
{register}
from numba import njit
from .callee import f

@njit(cache=True)
def g():
    return f()
"""


def _package(tmp_path: Path, name: str, register: bool) -> Path:
    pkg = tmp_path / name
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    reg = ""
    if register:
        reg = (
            "from particles._cache import key_caches_by_sources\n"
            "key_caches_by_sources(os.path.dirname(os.path.abspath(__file__)))"
        )
    (pkg / "caller.py").write_text(CALLER.format(register=reg))
    _callee(pkg, 1)
    return pkg


def _callee(pkg: Path, value: int) -> None:
    src = f"from numba import njit\n\n@njit\ndef f():\n    return {value}\n"
    (pkg / "callee.py").write_text(src)


def _call(pkg: Path) -> tuple[int, int]:
    """g() in a fresh process, and how many of its signatures came from the cache."""
    code = textwrap.dedent(f"""
        from {pkg.name}.caller import g
        v = g()
        print(v, sum(g.stats.cache_hits.values()))
    """)
    env = {**os.environ, "PYTHONPATH": f"{pkg.parent}{os.pathsep}{ROOT}"}
    env.pop("NUMBA_CACHE_DIR", None)
    env["NUMBA_DISABLE_JIT"] = "0"
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    value, hits = out.stdout.split()
    return int(value), int(hits)


@pytest.mark.parametrize("register", [True, False], ids=["source-keyed", "numba-alone"])
def test_editing_a_callee_invalidates_the_callers_cache(tmp_path, register):
    pkg = _package(tmp_path, "kpkg_" + ("on" if register else "off"), register)
    assert _call(pkg) == (1, 0)  # compiled and cached
    assert _call(pkg) == (1, 1)  # from the cache
    _callee(pkg, 2)
    if register:
        assert _call(pkg) == (2, 0)  # the edit made the cache stale: recompiled
        assert _call(pkg) == (2, 1)  # and cached again
    else:  # the control: numba alone serves the stale code (why the locator exists)
        assert _call(pkg) == (1, 1)


def test_package_caches_are_source_keyed(tmp_path):
    """The cross-module callers of both packages use the source-keyed locator, whose stamp
    changes with any kernel module of the folder; importing deletes no cache file (several
    workers importing at once cannot remove each other's files)."""
    from particles import _cache, geometry
    from pdebact import kernels, keyed_noise

    for disp in (keyed_noise._demographic_kernel, kernels.put_minority, geometry.closest_offset):
        assert isinstance(disp._cache._impl.locator, _cache.SourceKeyedLocator)
    pkg = _package(tmp_path, "kpkg_stamp", True)
    before = _cache.package_digest(pkg)
    _callee(pkg, 3)
    assert _cache.package_digest(pkg) != before
    cache_dir = ROOT / "pdebact" / "__pycache__"
    files = sorted(p.name for p in cache_dir.glob("*.nb[ic]"))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", "import pdebact.keyed_noise"], env=env, check=True)
    after = {p.name for p in cache_dir.glob("*.nb[ic]")}
    assert set(files) <= after
