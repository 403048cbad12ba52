"""The README's Quick start is two command lines, and CI runs exactly those lines."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def quick_start_lines():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"^#+\s*Quick\s*start.*?$(.*?)^```[a-z]*\n(.*?)^```", text, re.S | re.M | re.I)
    assert m, "README.md has no Quick start code block"
    return [ln for ln in m.group(2).splitlines() if ln.strip() and not ln.strip().startswith("#")]


def test_quick_start_has_two_lines_install_run_then_test():
    lines = quick_start_lines()
    assert len(lines) == 2
    assert "pip install" in lines[0] and "pdebact run" in lines[0]
    assert ".[test]" in lines[1] and "pytest" in lines[1]


def test_ci_runs_the_readme_lines_verbatim():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    for line in quick_start_lines():
        assert line in ci, f"CI does not run the README line: {line}"


def test_readme_scene_names_exist():
    from pdebact.scene import builtin_scenes

    for line in quick_start_lines():
        m = re.search(r"pdebact run (\S+)", line)
        if m:
            assert m.group(1) in builtin_scenes()
