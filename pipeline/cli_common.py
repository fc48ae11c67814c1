"""What every ``mmx`` command shares: which errors are the user's, and how they end a command.

An error in user input (a bad spec, an output folder that cannot be written, a stored file
that cannot be read) exits with code 2 and one paragraph, ``mmx: error: ...``, without a
traceback.
"""
from __future__ import annotations

import typer
from rich.console import Console

from pipeline.spec import SpecError
from pipeline.store import OutputError, StoreError

__all__ = ["USER_ERRORS", "fail", "err_console"]

USER_ERRORS = (SpecError, OutputError, StoreError)


def err_console() -> Console:
    """A console on standard error (progress bars and notes), no highlighting."""
    return Console(stderr=True, highlight=False, soft_wrap=True)


def fail(e: Exception, code: int = 2) -> None:
    """Print ``mmx: error: <e>`` to standard error and exit with ``code``."""
    typer.echo(f"mmx: error: {e}", err=True)
    raise typer.Exit(code)
