"""The `udeslung` command line. Each subcommand lives in a module `cmd_<name>.py` of
this package defining `HELP`, `add_arguments(parser)` and `run(args) -> int`.

Bad input (missing file, bad value, invalid dataset or config) exits with status 2
and one line naming the problem; a failed solve (`SolverError`) with status 1 and one
line; `--debug` shows the traceback instead.
"""

import argparse
import errno
import importlib
import pkgutil
import sys


class UserError(Exception):
    """An error in what the user asked for: reported in one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors in one line (exit status 2), like every other error."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _commands():
    pkg = sys.modules[__name__]
    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if m.name.startswith("cmd_"))
    return {n[4:].replace("_", "-"): f"{__name__}.{n}" for n in names}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="udeslung",
        description="Universal differential equations for multi-quadrotor slung-load cable tensions.",
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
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
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("udeslung: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # noqa: BLE001 - translated to a one-line message below
        from ..data.dataset import DatasetError

        if args.debug:
            raise
        # an OSError naming a file (exists, is a directory, permission) is about the user's paths
        path_error = isinstance(e, OSError) and getattr(e, "filename", None) is not None
        from ..solve.simulate import SolverError

        one_line = " ".join(str(e).split())
        if path_error and e.errno in _PATH_REASONS:
            one_line += f" ({_PATH_REASONS[e.errno]})"
        if path_error or isinstance(e, UserError | DatasetError | ValueError | FileNotFoundError):
            print(f"udeslung {args.command}: error: {one_line}", file=sys.stderr)
            return 2
        if isinstance(e, SolverError):  # the run failed, reported as such: not a bug, not bad input
            print(f"udeslung {args.command}: error: {one_line}", file=sys.stderr)
            return 1
        print(f"udeslung {args.command}: internal error: {type(e).__name__}: {e} "
              "(rerun with --debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
