"""Mistakes of the user's: a bad path, a bad param, an unknown id or preset.

They are answered by one line that names the bad value and, where it can, what would be
right, and a non-zero exit: the command line and every DVC stage print the line, not a
traceback (``animehair -v`` shows the traceback).
"""

from __future__ import annotations

import difflib
import functools
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

#: set (to anything) to see a mistake's traceback where it would be one line
VERBOSE_ENV = "ANIMEHAIR_VERBOSE"


class UserError(ValueError):
    """A mistake in what the user gave; its message is one line for the user."""


def nearest(word: str, choices: Iterable[str], n: int = 3) -> str:
    """``" (nearest: a, b)"`` for the choices most like ``word``, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=n, cutoff=0.4)
    return f" (nearest: {', '.join(close)})" if close else ""


def existing_dir(path: str | Path, what: str) -> Path:
    """``path`` as a folder that exists, or a :class:`UserError` that says so."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{what} {path} does not exist")
    if not path.is_dir():
        raise UserError(f"{what} {path} is not a folder")
    return path


def existing_file(path: str | Path, what: str) -> Path:
    """``path`` as a file that exists, or a :class:`UserError` that says so."""
    path = Path(path)
    if not path.is_file():
        raise UserError(
            f"{what} {path} does not exist" if not path.exists() else f"{what} {path} is not a file"
        )
    return path


def one_line(prog: str, exc: BaseException) -> str:
    """The line a mistake prints: ``prog: error: message``."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{prog}: error: {text}"


def stage_entry(name: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """A DVC stage's ``main``: a :class:`UserError` ends it with its line and exit 2,
    as the command line does (``ANIMEHAIR_VERBOSE=1`` shows the traceback)."""

    def wrap(main: Callable[..., None]) -> Callable[..., None]:
        @functools.wraps(main)
        def run(*args, **kwargs) -> None:
            try:
                main(*args, **kwargs)
            except UserError as exc:
                if os.environ.get(VERBOSE_ENV):
                    raise
                print(one_line(f"stage {name}", exc), file=sys.stderr)  # noqa: T201
                raise SystemExit(2) from None

        return run

    return wrap
