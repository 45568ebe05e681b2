"""The ``symctl`` click group, error handling and exit codes."""

from __future__ import annotations

import functools
import os
import sys

import click

from .. import __version__
from ..errors import EXIT_BAD_INPUT, EXIT_INTERNAL, SymctlError

EXIT_CODES = """\b
Exit codes:
  0  success
  1  a check found violations (verify)
  2  bad input: spec, options, or input file (missing, foreign, newer format)
  3  an output could not be written
  4  internal error (a bug in symctl: please report it)
  5  the Dask cluster failed (--workers/--scheduler)
  130 interrupted (Ctrl-C)
"""


def handle_errors(fn):
    """Turn symctl errors into one-line messages and documented exit codes."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SymctlError as e:
            click.echo(f"symctl: error: {e}", err=True)
            sys.exit(e.exit_code)
        except KeyboardInterrupt:
            click.echo("symctl: interrupted", err=True)
            sys.exit(130)
        except BrokenPipeError:
            # downstream of a pipeline closed early (e.g. `| head`)
            try:
                sys.stdout = open(os.devnull, "w")
            except OSError:
                pass
            sys.exit(0)
        except click.exceptions.Exit:
            raise
        except click.ClickException:
            raise
        except Exception as e:  # pragma: no cover - a bug
            if os.environ.get("SYMCTL_DEBUG"):
                raise
            click.echo(f"symctl: internal error: {type(e).__name__}: {e} "
                       "(set SYMCTL_DEBUG=1 for a traceback)", err=True)
            sys.exit(EXIT_INTERNAL)

    return wrapper


@click.group(epilog=EXIT_CODES,
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="symctl")
def cli():
    """symctl: sound symbolic controllers for nonlinear plants.

    \b
    Typical session:
      symctl synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
      symctl info artifacts/demo.h5
    """


def main():
    from . import (info, insert, mission_plan, mission_run, recognize,  # noqa: F401
                   simulate, synthesize, verify)

    try:
        rv = cli.main(prog_name="symctl", standalone_mode=False)
    except click.UsageError as e:
        where = e.ctx.command_path if e.ctx is not None else "symctl"
        click.echo(f"symctl: error: {e.format_message()} (see '{where} --help')", err=True)
        sys.exit(EXIT_BAD_INPUT)
    except click.ClickException as e:
        click.echo(f"symctl: error: {e.format_message()}", err=True)
        sys.exit(e.exit_code)
    except click.Abort:
        click.echo("symctl: interrupted", err=True)
        sys.exit(130)
    sys.exit(rv if isinstance(rv, int) else 0)
