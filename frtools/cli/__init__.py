"""The `frtools` command line: thin Typer commands over library functions.

Each command lives in its own module, parses options into a typed config, calls one library
function and prints its result. Library errors (FrtoolsError) become one line on stderr and a
non-zero exit; FRTOOLS_DEBUG=1 shows the traceback instead.
"""

from __future__ import annotations

import os
import sys

import typer

from frtools.errors import FrtoolsError

app = typer.Typer(
    name="frtools",
    help="Record runs, build datasets, train and evaluate FutureRay offline.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _register() -> None:
    # Imported for their @app.command side effect; each module is one command.
    from frtools.cli import build_dataset, inspect, record, replay_eval, train  # noqa: F401


def debug_enabled() -> bool:
    """FRTOOLS_DEBUG=1 shows tracebacks instead of one-line errors."""
    return os.environ.get("FRTOOLS_DEBUG", "") not in ("", "0")


def main(argv: list[str] | None = None) -> int:
    """Console-script entry point. Returns the exit code (and exits with it when run)."""
    _register()
    try:
        app(args=argv, standalone_mode=False)
    except FrtoolsError as err:
        if debug_enabled():
            raise
        typer.secho(f"frtools: error: {err}", err=True, fg=typer.colors.RED)
        code = err.exit_code
    except KeyboardInterrupt:
        typer.secho("frtools: interrupted", err=True, fg=typer.colors.RED)
        code = 130
    except Exception as err:  # click's own usage errors and aborts
        import click

        if isinstance(err, click.exceptions.ClickException):
            err.show()
            code = err.exit_code
        elif isinstance(err, click.exceptions.Exit):
            code = err.exit_code
        elif isinstance(err, click.exceptions.Abort):
            typer.secho("frtools: aborted", err=True, fg=typer.colors.RED)
            code = 1
        else:
            if debug_enabled():
                raise
            typer.secho(f"frtools: internal error: {type(err).__name__}: {err} "
                        "(set FRTOOLS_DEBUG=1 for the traceback)", err=True,
                        fg=typer.colors.RED)
            code = 70
    else:
        code = 0
    if argv is None:
        sys.exit(code)
    return code
