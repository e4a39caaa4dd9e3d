"""`--help` is the documentation: every option of every subcommand carries a help text."""

from __future__ import annotations

import argparse

import pytest

from cobev.cli.main import SUBCOMMANDS, build_parser, main


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_every_subcommand_is_registered():
    assert set(_subparsers()) == set(SUBCOMMANDS)


@pytest.mark.parametrize("name", SUBCOMMANDS)
def test_every_option_has_help(name):
    sub = _subparsers()[name]
    assert sub.description, f"cobev {name} has no description"
    undocumented = [
        "/".join(a.option_strings) for a in sub._actions
        if a.option_strings and not isinstance(a, argparse._HelpAction)
        and (not a.help or a.help == argparse.SUPPRESS)
    ]
    assert undocumented == [], f"cobev {name}: options without help: {undocumented}"


def test_help_exits_cleanly(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in SUBCOMMANDS:
        assert name in out
