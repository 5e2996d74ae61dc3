import argparse
import pathlib

from udeslung.cli import build_parser

DOC = pathlib.Path(__file__).resolve().parent.parent / "docs" / "cli.md"


def test_cli_reference_lists_every_command_and_option():
    """docs/cli.md is generated (`python -m udeslung.cli._reference > docs/cli.md`);
    this fails when a command or option is added without regenerating it."""
    text = DOC.read_text()
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    for name, parser in sub.choices.items():
        assert f"## `udeslung {name}`" in text, name
        for action in parser._actions:
            for opt in action.option_strings:
                assert opt in text, (name, opt)


def test_every_option_says_what_it_does():
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    silent = [(name, a.option_strings[0]) for name, parser in sub.choices.items() for a in parser._actions
              if a.option_strings and not a.help]
    assert silent == []
