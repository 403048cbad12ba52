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
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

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


def _call(*pkgs: Path) -> list[tuple[int, int]]:
    """g() of each package in one fresh process, and how many of its signatures came from the
    cache."""
    lines = [f"from {p.name}.caller import g as g{i}" for i, p in enumerate(pkgs)]
    lines += [f"print(g{i}(), sum(g{i}.stats.cache_hits.values()))" for i in range(len(pkgs))]
    env = {**os.environ, "PYTHONPATH": f"{pkgs[0].parent}{os.pathsep}{ROOT}"}
    env.pop("NUMBA_CACHE_DIR", None)
    env["NUMBA_DISABLE_JIT"] = "0"
    out = subprocess.run(
        [sys.executable, "-c", "\n".join(lines)], env=env, capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    return [tuple(int(v) for v in line.split()) for line in out.stdout.splitlines()]


def test_editing_a_callee_invalidates_the_callers_cache(tmp_path):
    """``on``: the folder is registered; ``off``: numba alone (the control)."""
    on = _package(tmp_path, "kpkg_on", True)
    off = _package(tmp_path, "kpkg_off", False)
    assert _call(on, off) == [(1, 0), (1, 0)]  # compiled and cached
    assert _call(on, off) == [(1, 1), (1, 1)]  # from the cache
    _callee(on, 2)
    _callee(off, 2)
    # registered: the edit made the cache stale, recompiled; numba alone serves the stale code
    # (why the locator exists)
    assert _call(on, off) == [(2, 0), (1, 1)]
    assert _call(on) == [(2, 1)]  # and cached again


def test_package_caches_are_source_keyed(tmp_path):
    """The cross-module callers of both packages use the source-keyed locator, whose stamp
    changes with any kernel module of the folder; importing deletes no cache file (several
    workers importing at once cannot remove each other's files)."""
    from particles import _cache, geometry
    from pdebact.noise import kernels
    from pdebact.noise import keyed as keyed_noise

    for disp in (keyed_noise._demographic_kernel, kernels.put_minority, geometry.closest_offset):
        assert isinstance(disp._cache._impl.locator, _cache.SourceKeyedLocator)
    pkg = _package(tmp_path, "kpkg_stamp", True)
    before = _cache.package_digest(pkg)
    _callee(pkg, 3)
    assert _cache.package_digest(pkg) != before
    cache_dir = ROOT / "pdebact" / "noise" / "__pycache__"
    files = sorted(p.name for p in cache_dir.glob("*.nb[ic]"))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-c", "import pdebact.noise.keyed"], env=env, check=True)
    after = {p.name for p in cache_dir.glob("*.nb[ic]")}
    assert set(files) <= after
