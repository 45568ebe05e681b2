"""The ``symctl`` click group, error handling and exit codes."""

from __future__ import annotations

import functools
import importlib
import os
import sys

import click

from .. import __version__
from ..errors import EXIT_BAD_INPUT, EXIT_INTERNAL, SymctlError

EXIT_CODES = """\b
Exit codes:
  0  success
  1  a check found violations (verify)
  2  bad input: spec, options, or input file (missing, foreign, damaged, newer format)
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


#: The subcommands in the order ``symctl --help`` lists them: name -> (module
#: of :mod:`symctl.cli` that defines it, its one-line help).  A module is
#: imported only when its command runs (or its ``--help`` is asked for), so
#: that ``symctl --version``, ``--help`` and ``info`` never load numba.
COMMANDS = {
    "synthesize": ("synthesize", "Abstract a spec's plant and synthesize its controller file."),
    "info": ("info", "Describe a controller file: spec, grid, sizes, insertions."),
    "verify": ("verify", "Check a controller file independently of the solver."),
    "insert-obstacle": ("insert", "Insert a new obstacle into a controller file, in place."),
    "simulate": ("simulate", "Simulate the closed loop on the spec's real ODE."),
    "recognize": ("recognize", "Infer which candidate controller an observed agent follows."),
    "mission-plan": ("mission_plan", "Order the remaining targets by least total cost."),
    "mission-run": ("mission_run", "Run the two-UAV firefighting scenario."),
}


class LazyGroup(click.Group):
    """A click group that imports a subcommand's module only when the
    subcommand is looked up to run; ``--help`` lists every command from
    :data:`COMMANDS` without importing any of them."""

    def list_commands(self, ctx):
        return list(COMMANDS) + sorted(set(self.commands) - set(COMMANDS))

    def get_command(self, ctx, name):
        if name not in self.commands and name in COMMANDS:
            # the module registers its command on `cli` when imported
            importlib.import_module(f"{__package__}.{COMMANDS[name][0]}")
        cmd = self.commands.get(name)
        if cmd is not None and name in COMMANDS:
            cmd.short_help = COMMANDS[name][1]
        return cmd

    def format_commands(self, ctx, formatter):
        rows = []
        for name in self.list_commands(ctx):
            if name in COMMANDS:
                rows.append((name, COMMANDS[name][1]))
            else:
                cmd = self.commands[name]
                if not cmd.hidden:
                    rows.append((name, cmd.get_short_help_str(formatter.width - 6 - len(name))))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)


@click.group(cls=LazyGroup, epilog=EXIT_CODES,
             context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="symctl")
def cli():
    """symctl: sound symbolic controllers for nonlinear plants.

    \b
    Typical session:
      symctl synthesize specs/tiny/demo.yaml -o artifacts/demo.h5
      symctl info artifacts/demo.h5
    """


def run():
    """Run the command line and return its exit code (every error already
    reported on stderr)."""
    try:
        rv = cli.main(prog_name="symctl", standalone_mode=False)
    except click.UsageError as e:
        where = e.ctx.command_path if e.ctx is not None else "symctl"
        click.echo(f"symctl: error: {e.format_message()} (see '{where} --help')", err=True)
        return EXIT_BAD_INPUT
    except click.ClickException as e:
        click.echo(f"symctl: error: {e.format_message()}", err=True)
        return e.exit_code
    except click.Abort:
        click.echo("symctl: interrupted", err=True)
        return 130
    except SystemExit as e:
        code = e.code
        if code is None:
            return 0
        if not isinstance(code, int):
            print(code, file=sys.stderr)
            return 1
        return code
    return rv if isinstance(rv, int) else 0


def fast_exit(code):
    """End the process with ``code`` without the interpreter's tear-down.

    Once a command has finished, every file it wrote is closed and renamed
    and every cluster it started is shut down; what is left is Python
    freeing each module and object one by one, and numba's and LLVM's own
    clean-up: 0.1-0.35 s after a synthesis, a fifth of a small one.  The
    standard streams are flushed first.  Python's normal exit is kept when a
    Dask cluster was used in this process (its clean-up handlers stop what
    it may have left) and when ``SYMCTL_NORMAL_EXIT=1`` is set."""
    try:
        sys.stdout.flush()
    except (BrokenPipeError, OSError, ValueError):
        pass
    try:
        sys.stderr.flush()
    except (OSError, ValueError):
        pass
    if "distributed" in sys.modules or os.environ.get("SYMCTL_NORMAL_EXIT"):
        sys.exit(code)
    os._exit(code)


def main():
    """The ``symctl`` console script."""
    fast_exit(run())
