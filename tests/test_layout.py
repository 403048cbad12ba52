"""The package's layers (docs/architecture.md): every import runs downward or within a layer,
`particles` never imports pdebact, and every subpackage is installed."""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "pdebact"

#: bottom to top; a module may import its own layer and the layers below it
LAYERS = (
    ("errors", "theory"),
    ("parallel",),
    ("noise",),
    ("solvers",),
    ("scene", "scenes"),
    ("io",),
    ("models",),
    ("runs",),
    ("cli", "__main__", "__init__"),
)
LEVEL = {name: i for i, names in enumerate(LAYERS) for name in names}


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _is_module(dotted: str) -> bool:
    p = ROOT.joinpath(*dotted.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _imports(path: Path) -> set[str]:
    """The pdebact/particles modules that ``path`` imports (at any depth: lazy imports too)."""
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names if _is_module(f"{mod}.{a.name}"))
    return {m for m in out if m.split(".")[0] in ("pdebact", "particles")}


def _level(dotted: str) -> int | None:
    parts = dotted.split(".")
    if parts[0] != "pdebact":
        return None
    if len(parts) == 1:
        return LEVEL["__init__"]
    return LEVEL[parts[1]]


def test_every_module_belongs_to_a_layer():
    names = {
        p.stem if p.is_file() else p.name
        for p in PKG.iterdir()
        if p.suffix == ".py" or (p.is_dir() and p.name != "__pycache__")
    }
    assert names <= set(LEVEL), names - set(LEVEL)


def test_imports_run_downward():
    upward = []
    for path in sorted(PKG.rglob("*.py")):
        me = _module_name(path)
        mine = _level(me)
        for target in _imports(path):
            if target == "pdebact" and me != "pdebact":
                target_level = None  # ``from .. import theory``: the module is counted itself
            else:
                target_level = _level(target)
            if target_level is not None and target_level > mine:
                upward.append(f"{me} -> {target}")
    assert not upward, upward


def test_particles_never_imports_pdebact():
    bad = [
        f"{_module_name(p)} -> {t}"
        for p in sorted((ROOT / "particles").rglob("*.py"))
        for t in _imports(p)
        if t.split(".")[0] == "pdebact"
    ]
    assert not bad, bad


def test_every_subpackage_is_installed():
    """``pip install .`` (as CI does) installs only the packages pyproject lists."""
    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    found = {_module_name(p.parent / "__init__.py") for p in PKG.rglob("__init__.py")}
    found |= {"pdebact.scenes", "particles"}
    assert found == listed
