"""Agent scenes: ``initial.cells`` given means ``inoculum = "cells"`` unless the scene says
otherwise explicitly."""

import pytest

import pdebact
from pdebact.errors import SceneError

CELLS = [[10.0, 10.0, 0.0, 1.0], [12.0, 10.0, 0.5, 1.5]]


def _scene(**initial):
    return {
        "scene": {"kind": "agents", "t_end": 1.0, "dt": 0.01},
        "domain": {"Lx": 20.0, "Ly": 20.0, "nx": 20, "ny": 20},
        "initial": {"C0": 10.0, **initial},
        "effects": {"mechanics": {}, "growth": {}},
    }


def test_cells_without_inoculum_mean_cells():
    sc = pdebact.scene_from_dict(_scene(cells=CELLS))
    assert sc.initial.inoculum == "cells"
    assert [list(c) for c in sc.initial.cells] == CELLS
    model = pdebact.build(sc)
    assert model.cells.n == 2
    # the resolved scene says so, and reads back to the same scene
    again = pdebact.scene_from_dict(sc.to_dict(), name=sc.name)
    assert again == sc and 'inoculum = "cells"' in sc.to_toml()


def test_cells_with_explicit_cells_inoculum_still_accepted():
    assert pdebact.scene_from_dict(_scene(cells=CELLS, inoculum="cells")).initial.n_cells


def test_cells_with_explicit_line_inoculum_refused():
    with pytest.raises(SceneError, match=r'^initial\.cells: .*inoculum = "line"'):
        pdebact.scene_from_dict(_scene(cells=CELLS, inoculum="line"))


def test_no_cells_keeps_the_line_default():
    sc = pdebact.scene_from_dict(_scene())
    assert sc.initial.inoculum == "line" and sc.initial.cells is None


def test_explicit_cells_inoculum_without_cells_refused():
    with pytest.raises(SceneError, match=r"^initial\.cells: is required"):
        pdebact.scene_from_dict(_scene(inoculum="cells"))


def test_cells_given_by_override_on_a_scene_without_inoculum():
    sc = pdebact.scene_from_dict(_scene(), overrides={"initial.cells": CELLS})
    assert sc.initial.inoculum == "cells"
