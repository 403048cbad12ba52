"""``pdebact --help`` and every subcommand's help explain every option in one line."""

import argparse

import pytest

from pdebact import cli


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action
    raise AssertionError("pdebact has no subcommands")


def _documented(parser):
    """(option, help) of every visible argument, the positional ones included."""
    return [
        (a.option_strings[0] if a.option_strings else a.dest, a.help)
        for a in parser._actions
        if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
        and a.help != argparse.SUPPRESS
    ]


SUB = _subparsers(cli._parser())


def test_every_subcommand_has_a_one_line_help():
    helps = {c.dest: c.help for c in SUB._choices_actions}
    assert set(helps) == set(SUB.choices)
    for name, text in helps.items():
        assert text and "\n" not in text, name


@pytest.mark.parametrize("name", sorted(SUB.choices))
def test_every_option_of_a_subcommand_is_explained(name):
    for option, text in _documented(SUB.choices[name]):
        assert text and text.strip() and "\n" not in text, f"pdebact {name} {option}"


def test_help_lists_every_option(capsys):
    for name, parser in SUB.choices.items():
        text = parser.format_help()
        for option, _ in _documented(parser):
            assert option in text, f"pdebact {name} --help lacks {option}"
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert all(name in out for name in SUB.choices)
