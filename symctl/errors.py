"""Exception families of the symctl core.

Each failure family has one exception type.  The command line turns them into
one-line messages and the exit codes below; the core never prints.
"""

#: Exit codes of the ``symctl`` command (also listed in ``symctl --help``).
EXIT_OK = 0
EXIT_CHECK_FAILED = 1      # a check ran and found violations (``verify``)
EXIT_BAD_INPUT = 2         # a user mistake: spec, options, input files
EXIT_IO = 3                # an output could not be written
EXIT_INTERNAL = 4          # a bug in symctl (please report it)
EXIT_CLUSTER = 5           # the dask cluster failed (scheduler unreachable, workers lost)


class SymctlError(Exception):
    """Base class of every error symctl raises on purpose."""

    exit_code = EXIT_BAD_INPUT


class SpecError(SymctlError):
    """A specification (YAML) is malformed.

    Parameters
    ----------
    key : str
        Key path of the offending entry, e.g. ``"states[2].width"``.
    message : str
        What is wrong and what was expected.
    source : str, optional
        File name of the spec.
    """

    def __init__(self, key, message, source=None):
        self.key = key
        self.message = message
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key}: {message}" if key else f"{where}{message}")


class ExpressionError(SpecError):
    """An expression in a spec cannot be parsed or uses a forbidden construct."""


class ArtifactError(SymctlError):
    """A controller file is missing, foreign, damaged or of a newer format."""


class ArtifactWriteError(SymctlError):
    """An artifact could not be written (disk full, permissions)."""

    exit_code = EXIT_IO


class OutputError(SymctlError):
    """An output file (CSV, figure) could not be written."""

    exit_code = EXIT_IO


class SynthesisError(SymctlError):
    """The abstraction or the solver cannot proceed (e.g. non-finite dynamics)."""


class InputError(SymctlError):
    """A command-line value (a box, a state, an option) is malformed."""


class ClusterError(SymctlError):
    """The dask cluster failed: the scheduler cannot be reached, or workers
    died more often than Dask retries (``--workers``/``--scheduler``)."""

    exit_code = EXIT_CLUSTER
