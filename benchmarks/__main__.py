"""`python -m benchmarks [--quick | --tiny] [--sections S] --out FILE.json [--doc PAGE.md] [--quiet]`.

Runs the benchmark suite from a checkout (the repository root on `sys.path`, as
`python -m` from there puts it) and writes the result as JSON; with `--doc`, also
the Markdown page (`report.markdown`), e.g. `--doc docs/benchmarks.md`. Run it on an
otherwise idle machine: every figure is a wall time, and the load average at the start
and the end is recorded.

Before any JAX computation it calls `udeslung.configure()` (float64 and the XLA:CPU
settings, which act only before JAX's backend starts) and turns JAX's persistent
compilation cache off for the process, since the suite reports compile times.

Bad arguments, and a missing input file, exit with status 2 and one line on stderr.
"""

import argparse
import shlex
import sys

PROG = "python -m benchmarks"


class _UsageError(Exception):
    """An argument error, reported in one line with exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with its usage errors raised (one line, exit status 2, from `main`)."""

    def error(self, message):
        raise _UsageError(f"{message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    from .config import SECTIONS

    p = _Parser(prog=PROG, description="Measure performance (forward solve vs SciPy, gradients, training, "
                "vmapped sweeps, sharding, scaling, compile times) and write the results as JSON.")
    p.add_argument("--out", required=True, metavar="FILE.json", help="results file (.json)")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true",
                      help="smaller batches, grids, repeats and training runs (a few minutes)")
    size.add_argument("--tiny", action="store_true",
                      help="smoke-test sizes: checks that everything runs; figures meaningless")
    p.add_argument("--sections", default="all",
                   help=f"comma list of {','.join(SECTIONS)} (default: all)")
    p.add_argument("--doc", default=None, metavar="PAGE.md",
                   help="also write the Markdown page here (e.g. docs/benchmarks.md; default: none)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    return p


def command_line(args) -> str:
    """The command as the JSON result and the page record it (without `--doc`, `--quiet`)."""
    parts = PROG.split() + (["--quick"] if args.quick else ["--tiny"] if args.tiny else [])
    if args.sections.strip() != "all":
        parts += ["--sections", args.sections]
    return " ".join(shlex.quote(a) for a in [*parts, "--out", args.out])


def _error(message: str) -> int:
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


def main(argv=None) -> int:
    """Run the command line `argv` (default `sys.argv[1:]`); returns the exit status."""
    import udeslung

    udeslung.configure()  # before any JAX computation: float64 and the XLA:CPU settings
    from udeslung.cli import UserError
    from udeslung.cli._common import compile_cache, make_parent, write_json

    from .config import FULL, QUICK, TINY, parse_sections

    try:
        args = build_parser().parse_args(argv)
        sections = parse_sections(args.sections)
        if not args.out.endswith(".json"):
            raise ValueError(f"--out: expected a .json file, got {args.out!r}")
        if args.doc is not None and not args.doc.strip():
            raise ValueError("--doc: expected a file name, got ''")
        make_parent("--out", args.out)
        if args.doc:
            make_parent("--doc", args.doc)
    except (_UsageError, ValueError, UserError) as e:
        return _error(e)

    def progress(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    compile_cache(False)  # the suite reports compile times: a warm cache would make them cache loads
    from .report import markdown
    from .runner import run_benchmarks

    cfg = TINY if args.tiny else QUICK if args.quick else FULL
    command = command_line(args)
    try:
        res = run_benchmarks(cfg, sections, progress=progress)
    except FileNotFoundError as e:  # an input of the suite (an experiment configuration)
        return _error(e)
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    res["command"] = command
    write_json(args.out, res)
    progress(f"wrote {args.out}")
    if args.doc:
        with open(args.doc, "w", encoding="utf-8") as f:
            f.write(markdown(res, command))
        progress(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
