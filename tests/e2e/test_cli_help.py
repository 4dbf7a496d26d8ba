"""The ``--help`` audit: every option of every ``labgyro`` command says what it is, in which
units, and what it is when not given.

The test builds each command of :data:`labgyro.cli.COMMANDS` with its real adder (the same
parser ``main`` builds for it) and walks it and every sub-command (``run NAME``, ``sim
serve`` ...). For each option: a help text; when it takes a value and has a default, the
default in its help; when it takes a number, its units in brackets (``[Hz]``, ``[°/s]``,
``[dimensionless]``, ``[integer]`` for counts and seeds).
"""

from __future__ import annotations

import argparse
import importlib
import re
from collections.abc import Iterator

import pytest

from labgyro.cli import COMMANDS
from labgyro.cli._parser import LabgyroParser

_SKIP = (argparse._HelpAction, argparse._VersionAction, argparse._SubParsersAction)


def _command_parser(name: str) -> argparse.ArgumentParser:
    root = LabgyroParser(prog="labgyro")
    sub = root.add_subparsers(dest="command", required=True, parser_class=LabgyroParser)
    command = COMMANDS[name]
    getattr(importlib.import_module(command.module), command.adder)(sub)
    parser: argparse.ArgumentParser = sub.choices[name]
    return parser


def _walk(parser: argparse.ArgumentParser, path: str) -> Iterator[tuple[str, argparse.Action]]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _walk(child, f"{path} {name}")
        elif not isinstance(action, _SKIP):
            yield path, action


def _problems(action: argparse.Action) -> list[str]:
    text = action.help or ""
    if not text.strip() or text == argparse.SUPPRESS:
        return ["no help text"]
    out = []
    takes_value = action.nargs != 0
    stated = "default" in text
    if takes_value and action.option_strings and action.default is not None and not stated:
        out.append(f"its default ({action.default!r}) is not stated")
    if takes_value and action.type in (int, float) and not re.search(r"\[[^\]]+\]", text):
        out.append("a number without its units in brackets")
    return out


@pytest.mark.parametrize("command", list(COMMANDS))
def test_every_option_has_help_with_units_and_default(command: str) -> None:
    found = {
        f"{path} {'/'.join(action.option_strings) or action.dest}": problems
        for path, action in _walk(_command_parser(command), f"labgyro {command}")
        if (problems := _problems(action))
    }
    assert found == {}


def test_the_audit_sees_every_procedure_and_catches_a_bare_option() -> None:
    from procedures import registered_procedures

    walked = {path for path, _ in _walk(_command_parser("run"), "labgyro run")}
    assert {f"labgyro run {s.name}" for s in registered_procedures()} <= walked
    bare = argparse.ArgumentParser().add_argument("--gain", type=float, default=2.0, help="x")
    assert _problems(bare) == [
        "its default (2.0) is not stated",
        "a number without its units in brackets",
    ]
