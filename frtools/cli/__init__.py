"""The `frtools` command line: thin Typer commands over library functions.

Each command lives in its own module (registered with `command`), parses options into a typed
config, calls one library function and prints its result. Library errors (FrtoolsError) become
one line on stderr and a non-zero exit; FRTOOLS_DEBUG=1 shows the traceback instead. Ctrl-C
becomes "frtools: interrupted" and exit 130.
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import typer

from frtools.errors import FrtoolsError

app = typer.Typer(
    name="frtools",
    help="Record runs, build datasets, train and evaluate FutureRay offline.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT), as shells report a process killed by it."""


class Interrupted(BaseException):
    """Ctrl-C inside a command, carried past Typer to main().

    Typer releases differ in what they make of a KeyboardInterrupt (older ones: click's Abort,
    "Aborted!" and exit 1; newer ones: exit 130 without a word), and none of them catches this.
    A BaseException, like KeyboardInterrupt, so that no `except Exception` swallows it.
    """


CommandFunc = TypeVar("CommandFunc", bound=Callable[..., None])


def command(name: str) -> Callable[[CommandFunc], CommandFunc]:
    """`@app.command(name)`, with a KeyboardInterrupt in the command raised as Interrupted."""

    def register(func: CommandFunc) -> CommandFunc:
        @functools.wraps(func)  # Typer reads the options from the wrapped signature
        def run(*args: Any, **kwargs: Any) -> None:
            try:
                func(*args, **kwargs)
            except KeyboardInterrupt as err:
                raise Interrupted from err

        app.command(name)(run)
        return func

    return register


def _register() -> None:
    # Imported for their @command side effect; each module is one command.
    from frtools.cli import build_dataset, inspect, record, replay_eval, train  # noqa: F401  imported to register their commands


def debug_enabled() -> bool:
    """FRTOOLS_DEBUG=1 shows tracebacks instead of one-line errors."""
    return os.environ.get("FRTOOLS_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point. Returns the exit code (and exits with it when run).

    Typer runs in standalone mode, so the CLI framework itself reports usage errors (usage line,
    the option or argument named, exit 2) and --help. This function adds the one-line
    FrtoolsError report, the internal-error fallback, and Ctrl-C: a command interrupted while
    it runs prints "frtools: interrupted" and exits 130 under any Typer release, since
    `command` turns the KeyboardInterrupt into Interrupted before Typer sees it (an interrupt
    while Typer itself parses the arguments is left to Typer: exit 130, or 1 on old releases).
    """
    _register()
    try:
        app(args=argv, prog_name="frtools", standalone_mode=True)
    except SystemExit as done:  # standalone mode ends every run, a successful one too, so
        code = _exit_status(done.code)
        if code == INTERRUPTED:  # Typer's own exit for a Ctrl-C outside a command
            typer.echo("frtools: interrupted", err=True)
    except (Interrupted, KeyboardInterrupt):
        typer.echo("frtools: interrupted", err=True)
        code = INTERRUPTED
    except FrtoolsError as err:
        if debug_enabled():
            raise
        typer.secho(f"frtools: error: {err}", err=True, fg=typer.colors.RED)
        code = err.exit_code
    except Exception as err:  # a bug: one line unless FRTOOLS_DEBUG asks for the traceback
        if debug_enabled():
            raise
        typer.secho(f"frtools: internal error: {type(err).__name__}: {err} "
                    "(set FRTOOLS_DEBUG=1 for the traceback)", err=True, fg=typer.colors.RED)
        code = INTERNAL_ERROR
    if argv is None:
        sys.exit(code)
    return code


INTERNAL_ERROR = 70
"""Exit status of an unexpected exception (EX_SOFTWARE): a bug to report, never bad input."""


def _exit_status(code: object) -> int:
    """SystemExit.code as a process exit status (None is success, a message is failure)."""
    if code is None:
        return 0
    return code if isinstance(code, int) else 1
