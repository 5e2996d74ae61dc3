"""The error family: whose mistake a failure is, so that it is reported as what it is.

- `ConfigError`: a value the user gave is invalid (a configuration field, a function
  argument, a command-line value). The message is one line that names the field, what
  was found and what is allowed. A `ValueError`.
- `DataError`: a file or record the user gave is unreadable or inconsistent (a
  dataset, an import, a model file, a checkpoint). The message names the file. A
  `ValueError`.
- `SolverError`: a numerical failure of a correct request: a solve ran out of steps
  or went non-finite, a rigid cable went slack, a training loss or gradient became
  non-finite. The message says what diverged and what to try. A `RuntimeError`.
- `ClusterError`: a multi-process run lost one of its processes, or could not reach
  it (`udeslung.distributed`). The message says what is kept and how to go on. A
  `RuntimeError`.

All four derive from `UdeslungError`, whose `field` names the value at fault where
there is one. The library's messages name fields and files, never command-line
options: the command line adds the option of a field. It reports the first two as
bad input (exit status 2) and a `SolverError` or a `ClusterError` with exit status 3,
each in one line;
any other exception is a fault of udeslung's (exit status 1). `DataWarning`: a doubtful
but readable record, a warning, not an error.
"""

__all__ = ["ClusterError", "ConfigError", "DataError", "DataWarning", "SolverError", "UdeslungError"]


class UdeslungError(Exception):
    """Base of the errors udeslung raises on purpose. `field`: the name of the value
    at fault, where there is one (the command line names its option)."""

    def __init__(self, *args, field: str | None = None):
        super().__init__(*args)
        self.field = field


class ConfigError(UdeslungError, ValueError):
    """An invalid value given by the user (one line naming the field)."""


class DataError(UdeslungError, ValueError):
    """An unreadable or inconsistent file or record given by the user (one line
    naming the file)."""


class SolverError(UdeslungError, RuntimeError):
    """A numerical failure: divergence, a step budget spent, a slack rigid cable, a
    non-finite training loss."""


class ClusterError(UdeslungError, RuntimeError):
    """A multi-process run that lost a process, or could not reach one."""


class DataWarning(UserWarning):
    """A record that is readable but doubtful (a sample rate outside 1 Hz–100 kHz, a
    quantity near the edge of what is physical): issued with `warnings.warn`; the
    command line prints it as one line and goes on."""
