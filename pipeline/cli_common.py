"""What every ``mmx`` command shares: which errors are the user's, and how they end a command.

An error in user input (a bad spec, an output folder that cannot be written, a stored file
that cannot be read) exits with code 2 and one paragraph, ``mmx: error: ...``, without a
traceback.

Nothing heavy is imported here: ``mmx --help`` and ``mmx --version`` load this module, and
the storage (xarray, netCDF4) is imported only when a command needs it, so
:func:`user_errors` names the error classes when an exception is being matched
(``except user_errors() as e:``).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:  # pragma: no cover
    from rich.console import Console

__all__ = ["USER_ERRORS", "user_errors", "fail", "err_console", "plural"]


def user_errors() -> tuple[type[Exception], ...]:
    """The errors of user input: :class:`SpecError`, :class:`OutputError`, :class:`StoreError`."""
    from pipeline.spec import SpecError
    from pipeline.store import OutputError, StoreError

    return (SpecError, OutputError, StoreError)


def __getattr__(name: str):
    if name == "USER_ERRORS":  # the tuple, for callers that import it by name
        return user_errors()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def plural(count: int, word: str, words: str | None = None) -> str:
    """``1 case``, ``2 cases``, ``0 cases`` (``words``: an irregular plural)."""
    return f"{count} {word if count == 1 else (words or word + 's')}"


def err_console() -> "Console":
    """A console on standard error (progress bars and notes), no highlighting."""
    from rich.console import Console

    return Console(stderr=True, highlight=False, soft_wrap=True)


def fail(e: Exception, code: int = 2) -> None:
    """Print ``mmx: error: <e>`` to standard error and exit with ``code``."""
    typer.echo(f"mmx: error: {e}", err=True)
    raise typer.Exit(code)
