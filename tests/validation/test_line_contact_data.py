"""The committed table of the line-contact comparison is what `validation.line_contact`
computes from the committed members (``validation/data/line_contact``), and every member is its
setting's scene."""

import csv
import json
import math
import tomllib

import pytest

from validation import line_contact


def test_committed_table_is_recomputed_from_the_committed_members():
    members = sorted(line_contact.DATA.glob("*_s*.csv"))
    assert members, "no member data committed"
    with open(line_contact.DATA / "table.csv") as fh:
        committed = list(csv.DictReader(fh))
    fresh = line_contact.table()
    assert sum(r["n"] for r in fresh) == len(members)
    assert [(r["setting"], int(r["n"])) for r in committed] == [
        (r["setting"], r["n"]) for r in fresh
    ]
    for old, new in zip(committed, fresh, strict=True):
        for key, value in new.items():
            if key == "setting":
                continue
            a, b = float(old[key]), float(value)
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=1e-9), key


def test_every_member_is_its_setting_and_ran_to_the_end():
    defaults = tomllib.loads((line_contact.DATA / "closest_s11.toml").read_text())["effects"][
        "mechanics"
    ]
    assert defaults["line_contact"] == 0.0 and defaults["tolerance"] == 2.5e-4
    for p in sorted(line_contact.DATA.glob("*_s*.json")):
        setting, seed = p.stem.rsplit("_s", 1)
        info = json.loads(p.read_text())
        scene = tomllib.loads(p.with_suffix(".toml").read_text())
        assert info["scene"] == "agents-paper" and info["seed"] == int(seed), p.name
        assert scene["scene"]["t_end"] == line_contact.T_END, p.name
        assert scene["effects"]["mechanics"] == {**defaults, **line_contact.SETTINGS[setting]}
        assert info["steps"] * info["dt"] == pytest.approx(line_contact.T_END), p.name


def test_member_scene_is_the_setting():
    sc = line_contact.member_scene("line_tight", 12)
    assert sc.seed == 12 and sc.t_end == line_contact.T_END
    mech = sc.effects["mechanics"]
    assert mech["line_contact"] == 0.3 and mech["tolerance"] == 5e-5
    assert line_contact.member_scene("closest", 11).effects["mechanics"]["line_contact"] == 0.0
