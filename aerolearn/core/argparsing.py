"""Command-line parsing the house way: one line per error, every default in the help.

:class:`Parser` is an :class:`argparse.ArgumentParser` whose errors are one line on stderr
(``aerolearn train: --epochs: must be an integer >= 1, got '0'``) with exit status 2 — no
usage block — and whose help shows each option's default. :func:`int_in` builds
range-checked integer option types, so a bad number is refused while parsing, before any
work starts.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from typing import NoReturn

EXIT_USAGE = 2


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Keeps the description's layout and appends ``(default: X)`` where there is one."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "%(default)" in text or default in (None, argparse.SUPPRESS) or isinstance(
            default, bool
        ):
            return text
        return f"{text} (default: %(default)s)"


class Parser(argparse.ArgumentParser):
    """ArgumentParser with one-line errors (exit 2) and defaults shown in the help."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def error(self, message: str) -> NoReturn:
        line = " ".join(message.split())
        self.exit(EXIT_USAGE, f"{self.prog}: {line} (see {self.prog} --help)\n")


def int_in(lo: int, hi: int | None = None) -> Callable[[str], int]:
    """An option type: an integer in [lo, hi], else a one-line parse error naming the bounds."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            bound = f">= {lo}" if hi is None else f"in {lo}..{hi}"
            raise argparse.ArgumentTypeError(f"must be an integer {bound}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def float_in(lo: float, hi: float) -> Callable[[str], float]:
    """An option type: a finite number in [lo, hi], else a one-line parse error."""

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be a number, got {text!r}") from None
        if not (math.isfinite(value) and lo <= value <= hi):
            raise argparse.ArgumentTypeError(f"must be a number in {lo:g}..{hi:g}, got {text!r}")
        return value

    parse.__name__ = "number"
    return parse


def one_line(text: object) -> str:
    """``text`` on one line (messages that embed values may carry newlines)."""
    return " ".join(str(text).split())


def print_error(prog: str, exc: object) -> int:
    """Print ``prog: message`` on one stderr line; return the usage exit status."""
    print(f"{prog}: {one_line(exc)}", file=sys.stderr)
    return EXIT_USAGE
