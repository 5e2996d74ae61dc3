"""The `udeslung` command line. Each subcommand lives in a module `cmd_<name>.py` of
this package defining `HELP`, `add_arguments(parser)` and `run(args) -> int`.

Exit status and message (`udeslung.errors`): bad input (a missing or unwritable file,
a bad value, an invalid dataset or config: `ConfigError`, `DataError`, a path
`OSError`) exits with status 2 and one line naming the problem, the option of the
field at fault added where the library names a field; a numerical failure
(`SolverError`: a diverged or failed solve, a non-finite training loss) and a lost
process of a multi-process run (`ClusterError`, after which the process exits at once
rather than wait for the lost one) with status 3 and one line; anything else is a
fault of udeslung's, status 1. `--debug` shows the traceback instead.
"""

import argparse
import errno
import importlib
import os
import pkgutil
import re
import sys
import warnings

from ..errors import ClusterError, ConfigError, DataError, DataWarning, SolverError, UdeslungError
from ._common import say_line  # a line above the live bar of a `reproduce` running this in-process


class UserError(ConfigError):
    """An error in what the user asked for on the command line: one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors in one line (exit status 2), like every other error.

    A value that starts with a minus sign and a digit (`-0.1`, `-0.1:0.3:4`, `-1,2`) is a
    value, not an option: no option of udeslung's starts so, and a range with a negative
    end then gets its own message (`parse_grid`), not "expected one argument"."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")  # argparse's hook for negative values

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _commands():
    pkg = sys.modules[__name__]
    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("cmd_"))
    return {n[4:].replace("_", "-"): f"{__name__}.{n}" for n in names}


def _version() -> str:
    """The installed distribution's version (the source tree's when not installed)."""
    import importlib.metadata

    try:
        return importlib.metadata.version("udeslung")
    except importlib.metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="udeslung",
        description="Universal differential equations for multi-quadrotor slung-load cable tensions.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--version", action="version", version=f"udeslung {_version()}",
                        help="print udeslung's version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=_Parser)
    for name, modname in _commands().items():
        mod = importlib.import_module(modname)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                       help="show tracebacks on errors")
        p.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                       help="no progress output")
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


_PATH_REASONS = {errno.EEXIST: "a file is where the output needs a folder",
                 errno.ENOTDIR: "a part of the path is a file, not a folder"}


def main(argv=None) -> int:
    from .. import configure

    configure()  # before any JAX computation: float64 and the XLA:CPU settings
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        with warnings.catch_warnings():
            warnings.showwarning = lambda message, category, *a, **k: _warn(args.command, message)
            warnings.simplefilter("always", DataWarning)
            return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("udeslung: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - translated to a one-line message below
        if args.debug:
            raise
        code = _report(e, args.command, _subparser(parser, args.command))
        if isinstance(e, ClusterError):  # JAX's runtime would wait for the lost process at exit, then abort
            sys.stderr.flush()
            sys.stdout.flush()
            os._exit(code)
        return code


def _warn(command: str, message) -> None:
    """A warning as one line on stderr (printed under --quiet too: it is about the user's data)."""
    say_line(f"udeslung {command}: warning: {' '.join(str(message).split())}")


EXIT_BAD_INPUT = 2
EXIT_SOLVER = 3
EXIT_INTERNAL = 1


def _subparser(parser: argparse.ArgumentParser, command: str) -> argparse.ArgumentParser | None:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices.get(command)


def with_option(message: str, field: str | None, parser: argparse.ArgumentParser | None) -> str:
    """`message` naming the command-line option of `field` where the command has one
    (`'dt'` → `'dt' (--dt)`, else `(--dt)` appended)."""
    if field is None or parser is None:
        return message
    flags = [o for a in parser._actions if a.dest == field for o in a.option_strings if o.startswith("--")]
    if not flags:
        return message
    quoted = f"'{field}'"
    if quoted in message:
        return message.replace(quoted, f"{quoted} ({flags[0]})", 1)
    return f"{message} ({flags[0]})"


def _report(e: Exception, command: str, parser) -> int:
    """Print the one line for `e` and return the exit status (module docstring)."""
    # an OSError naming a file (exists, is a directory, permission) is about the user's paths
    path_error = isinstance(e, OSError) and getattr(e, "filename", None) is not None
    one_line = " ".join(str(e).split())
    if isinstance(e, UdeslungError):
        one_line = with_option(one_line, e.field, parser)
    if path_error and e.errno in _PATH_REASONS:
        one_line += f" ({_PATH_REASONS[e.errno]})"
    if path_error or isinstance(e, ConfigError | DataError | FileNotFoundError):
        say_line(f"udeslung {command}: error: {one_line}")
        return EXIT_BAD_INPUT
    if isinstance(e, SolverError | ClusterError):  # the run failed, as such: not a bug, not bad input
        say_line(f"udeslung {command}: error: {one_line}")
        return EXIT_SOLVER
    say_line(f"udeslung {command}: internal error: {type(e).__name__}: {e} "
             "(rerun with --debug for the traceback)")
    return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
