"""The README's Quick start is two command lines that stand alone, and CI runs exactly those lines.

Line 1 makes a virtual environment, activates it, installs the package and runs the main job;
line 2 activates the same environment (so it works in a new shell), installs the test extras and
runs the tests. `.ci/run` runs both verbatim, in that order, with the PETSc environment between.
"""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def quick_start_lines():
    text = (ROOT / "README.md").read_text()
    m = re.search(r"^#+\s*Quick\s*start.*?$(.*?)^```[a-z]*\n(.*?)^```", text, re.S | re.M | re.I)
    assert m, "README.md has no Quick start code block"
    return [ln for ln in m.group(2).splitlines() if ln.strip() and not ln.strip().startswith("#")]


def _venv(line):
    m = re.search(r"python3? -m venv (\S+)", line)
    return m.group(1) if m else None


def test_quick_start_has_two_lines_venv_install_run_then_test():
    lines = quick_start_lines()
    assert len(lines) == 2
    first, second = lines
    venv = _venv(first)
    assert venv, "line 1 must make the virtual environment"
    steps = [s.strip() for s in first.split("&&")]
    assert steps[0].startswith("python3 -m venv"), "only python3 exists on a fresh machine"
    assert steps[1] == f". {venv}/bin/activate"
    assert any("pip install ." in s for s in steps[2:]) and "pdebact run" in steps[-1]
    # line 2 stands alone in a new shell: it activates the same environment first
    assert second.split("&&")[0].strip() == f". {venv}/bin/activate"
    assert ".[test]" in second and "pytest" in second


def test_ci_runs_the_readme_lines_verbatim_in_order():
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    first, second = quick_start_lines()
    for line in (first, second):
        assert line in ci, f"CI does not run the README line: {line}"
    i, j = ci.index(first), ci.index(second)
    assert i < j
    between = "\n".join(ci[i + 1 : j])
    assert ".ci/petsc-env" in between and "PDEBACT_PETSC_PYTHON" in between


def test_readme_scene_names_exist():
    from pdebact.scene.schema import builtin_scenes

    for line in quick_start_lines():
        m = re.search(r"pdebact run (\S+)", line)
        if m:
            assert m.group(1) in builtin_scenes()
