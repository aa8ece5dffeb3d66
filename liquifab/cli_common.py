"""What every ``liquifab`` subcommand shares: argument types, exit codes and the error guard.

Kept apart from :mod:`liquifab.cli` so that subcommand modules (``liquifab.report.cli``, ``liquifab.rig_cli``)
import it without importing the command tree that imports them.

    >>> guarded(False, lambda: load_project("x.toml"))   # a user error becomes "error: …" and exit code 1
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer

EXIT_USER_ERROR = 1
EXIT_INTERNAL_ERROR = 3
EXIT_INTERRUPTED = 130

STATE: dict[str, Any] = {"debug": False}

FileArgument = Annotated[Path, typer.Argument(help="Project file (TOML).", metavar="FILE", show_default=False)]
OutOption = Annotated[Path, typer.Option("--output", "-o", help="Output folder (created; written atomically).",
                                         show_default=False)]
DebugOption = Annotated[bool, typer.Option("--debug", help="Show the traceback of an error.")]
SchedulerOption = Annotated[str | None, typer.Option("--scheduler", metavar="ADDRESS", help=(
    "Where solves run: local (processes on this machine), serial (this process) or a Dask scheduler "
    "tcp://HOST:8786; default: [compute] scheduler, else local."), show_default=False)]

def _user_errors() -> tuple[type[BaseException], ...]:
    """What the user can act on: our own errors, and the operating system refusing a file or folder. Any other
    exception (a plain ValueError from numpy, say) is a bug and reported as one."""
    from bricks.errors import LiquifabError

    return (LiquifabError, OSError)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _describe(error: BaseException) -> str:
    if isinstance(error, OSError) and error.strerror:
        where = f"{error.filename}: " if error.filename else ""
        return f"{where}{error.strerror}"
    return str(error) or type(error).__name__


def fail(message: str) -> None:
    """Print ``message`` on stderr as one line."""
    typer.echo(_one_line(message), err=True)


def guarded(debug: bool, action: Callable[[], Any]) -> Any:
    """Run ``action`` turning errors into one-line messages and exit codes (see the module docstring)."""
    debug = debug or STATE["debug"]
    try:
        return action()
    except typer.Exit:
        raise
    except KeyboardInterrupt:
        fail("interrupted; nothing written")
        raise typer.Exit(EXIT_INTERRUPTED) from None
    except _user_errors() as error:
        if debug:
            traceback.print_exc()
        for line in _describe(error).splitlines() or [""]:  # several problems: one line each
            fail(f"error: {line}")
        raise typer.Exit(EXIT_USER_ERROR) from None
    except Exception as error:
        if debug:
            traceback.print_exc()
        fail(f"internal error: {type(error).__name__}: {error} (a bug in liquifab; rerun with --debug for the traceback)")
        raise typer.Exit(EXIT_INTERNAL_ERROR) from None
