"""Command-line values robodress accepts, checked before anything is loaded or moved.

Each converter takes the text typed (or a value passed by a caller) and returns the
value, or raises :class:`argparse.ArgumentTypeError` saying what it must be; as an
argparse ``type`` the parser then exits 2 naming the option. :func:`check` applies
one to a value a program passed (no parser) and raises :class:`OptionError`.
:class:`Parser` prints a refused option as one line.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, TypeVar

from robodress.errors import OptionError

T = TypeVar("T")


def _number(text: Any) -> float:
    try:
        value = float(text)
    except (TypeError, ValueError):
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text}")
    return value


def positive(text: Any) -> float:
    """A finite number > 0 (a duration [s])."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {value:g}")
    return value


def non_negative(text: Any) -> float:
    """A finite number >= 0 (a latency or a slack [ms])."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value:g}")
    return value


def fraction(text: Any) -> float:
    """A number in (0, 1] (a share of the speed limits)."""
    value = _number(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {value:g}")
    return value


def seed(text: Any) -> int:
    """A non-negative integer (a random generator's seed)."""
    try:
        value = int(str(text), 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


def _first_existing(path: Path) -> Path:
    for parent in (path, *path.parents):
        if parent.exists():
            return parent
    return Path(".")


def folder(text: Any) -> Path:
    """A folder, existing or to be created (nothing on its path is a file)."""
    path = Path(text)
    found = _first_existing(path)
    if not found.is_dir():
        what = "is a file" if found == path else f"lies inside {found}, which is a file"
        raise argparse.ArgumentTypeError(f"{path} {what}, not a folder")
    return path


def check(option: str, value: T | None, convert: Callable[[Any], Any]) -> T | None:
    """``convert(value)`` (None passes), a refusal raised as :class:`OptionError`."""
    if value is None:
        return None
    try:
        return convert(value)
    except argparse.ArgumentTypeError as exc:
        raise OptionError(option, str(exc)) from None


class Parser(argparse.ArgumentParser):
    """An argument parser whose refusals are one line: ``prog: error: message``."""

    def error(self, message: str) -> NoReturn:
        print(f"{self.prog}: error: {message} (see {self.prog} -h)", file=sys.stderr)
        raise SystemExit(2)
