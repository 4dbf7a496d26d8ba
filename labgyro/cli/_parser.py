"""The argument parser of every ``labgyro`` command: no prefix abbreviations, and "did you
mean" for a mistyped option or choice."""

from __future__ import annotations

import argparse
import difflib
import re
from typing import Any, NoReturn

__all__ = ["LabgyroParser", "suggest"]


def suggest(word: str, candidates: list[str]) -> str | None:
    """The closest of ``candidates`` to ``word`` (None if none is close)."""
    close = difflib.get_close_matches(word, candidates, n=1, cutoff=0.6)
    return close[0] if close else None


def _all_options(parser: argparse.ArgumentParser) -> set[str]:
    """The long options of ``parser`` and of all its sub-commands (the top-level parser
    reports a sub-command's unknown option)."""
    found = {o for o in parser._option_string_actions if o.startswith("--")}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                found |= _all_options(sub)
    return found


class LabgyroParser(argparse.ArgumentParser):
    """:class:`argparse.ArgumentParser` with ``allow_abbrev=False`` by default (``--form``
    is not ``--format``) and an error message that names the closest option or choice."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        """Exit 2 with ``message`` and, for an unknown option or choice, the closest one."""
        hints: list[str] = []
        m = re.search(r"unrecognized arguments: (.*)", message)
        if m:
            options = sorted(_all_options(self))
            for token in m.group(1).split():
                flag = token.split("=", 1)[0]
                if flag.startswith("-") and (near := suggest(flag, options)):
                    hints.append(f"{flag}: did you mean {near}?")
        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            choices = [c.strip().strip("'") for c in m.group(2).split(",")]
            if near := suggest(m.group(1), choices):
                hints.append(f"did you mean {near!r}?")
        super().error(message + ("" if not hints else " (" + "; ".join(hints) + ")"))
