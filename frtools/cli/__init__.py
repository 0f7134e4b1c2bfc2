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
    """Console-script entry point. Returns the exit code (and exits with it when run).

    Typer runs in standalone mode, so the CLI framework itself reports usage errors (usage line,
    the option or argument named, exit 2), --help, aborts and Ctrl-C (exit 130), whatever Typer
    release and whichever click it bundles; this function adds the one-line FrtoolsError report
    and the internal-error fallback.
    """
    _register()
    try:
        app(args=argv, prog_name="frtools", standalone_mode=True)
    except SystemExit as done:
        code = _exit_status(done.code)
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
    else:
        code = 0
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
