"""`udeslung bench [--quick] --out FILE.json`: the performance benchmarks of issue 8
(`benchmarks/suite.py` of the source tree, outside the library package), written as JSON
and as the markdown table `docs/benchmarks.md`.

Run it on an otherwise idle machine: every figure is a wall time. The load average at
the start and the end is recorded in both outputs.
"""

import importlib
import os
import shlex
import sys

from . import UserError
from ._common import make_parent, progress, write_json

HELP = (
    "measure performance (forward solve vs SciPy, gradients, training, vmapped sweeps, "
    "sharding, scaling, compile times); JSON + docs/benchmarks.md"
)


def add_arguments(p):
    p.add_argument("--out", required=True, help="results file (.json)")
    size = p.add_mutually_exclusive_group()
    size.add_argument(
        "--quick",
        action="store_true",
        help="smaller batches, grids, repeats and training runs (a few minutes)",
    )
    size.add_argument(
        "--tiny",
        action="store_true",
        help="smoke-test sizes: checks that everything runs; figures meaningless",
    )
    p.add_argument(
        "--sections",
        default="all",
        help="comma list of forward,gradient,training,sweep,scaling,compile (default: all)",
    )
    p.add_argument(
        "--doc",
        default=os.path.join("docs", "benchmarks.md"),
        help="markdown output (default docs/benchmarks.md; '' to skip)",
    )


def suite():
    """The benchmark module `benchmarks/suite.py` next to this package's source tree
    (an editable install, `pip install -e .`, or a checkout); a clear error elsewhere."""
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if not os.path.exists(os.path.join(root, "benchmarks", "suite.py")):
        raise UserError("udeslung bench: the benchmark suite (benchmarks/suite.py) lives in the source "
                        "tree, which is not next to this installation; run it from a checkout "
                        "installed with `pip install -e .`")
    if root not in sys.path:
        sys.path.insert(0, root)
    return importlib.import_module("benchmarks.suite")


def _sections(spec: str):
    known = suite().SECTIONS
    if spec.strip() == "all":
        return known
    names = tuple(s.strip() for s in spec.split(",") if s.strip())
    bad = [s for s in names if s not in known]
    if bad or not names:
        raise UserError(f"--sections: expected 'all' or a comma list of {', '.join(known)}, got {spec!r}")
    return names


def run(args) -> int:
    from ._common import compile_cache

    sections = _sections(args.sections)
    if not args.out.endswith(".json"):
        raise UserError(f"--out: expected a .json file, got {args.out!r}")
    make_parent("--out", args.out)
    compile_cache(False)  # it reports compile times
    b = suite()
    cfg = b.TINY if args.tiny else b.QUICK if args.quick else b.FULL
    parts = ["udeslung", "bench"] + (["--quick"] if args.quick else ["--tiny"] if args.tiny else [])
    if args.sections.strip() != "all":
        parts += ["--sections", args.sections]
    command = " ".join(shlex.quote(a) for a in [*parts, "--out", args.out])
    res = b.run_benchmarks(cfg, sections, progress=lambda m: progress(args, m))
    res["command"] = command
    write_json(args.out, res)
    progress(args, f"wrote {args.out}")
    if args.doc:
        os.makedirs(os.path.dirname(os.path.abspath(args.doc)), exist_ok=True)
        with open(args.doc, "w") as f:
            f.write(b.markdown(res, command))
        progress(args, f"wrote {args.doc}")
    return 0
