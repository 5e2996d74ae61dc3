"""Helpers shared by the subcommands (argument types, progress, output folders, the
compilation cache)."""

import argparse
import contextlib
import json
import math
import os
import sys


def positive_float(name):
    """argparse `type` of `--name`: a finite number > 0. Its errors are `ArgumentTypeError`s,
    whose text argparse prints after the option's name (a `ValueError` there would
    become argparse's own "invalid parse value")."""

    def parse(s):
        try:
            v = float(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {s!r}") from None
        if not 0 < v < math.inf:
            raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {v}")
        return v

    return parse


def whole_number(name, minimum: int = 1):
    """argparse `type` of `--name`: a whole number >= `minimum` (errors as `positive_float`'s)."""

    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
        if v < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {v}")
        return v

    return parse


def add_cluster_arguments(p, what: str = "members") -> None:
    """`--devices`, `--coordinator`, `--num-processes`, `--process-id`, `--distributed`
    (`start_cluster`; docs/scale.md)."""
    g = p.add_argument_group("devices and processes (docs/scale.md)")
    g.add_argument("--devices", type=whole_number("devices"),
                   help=f"devices this process spreads its {what} over (default: all it has); on a CPU, "
                        "that many host devices are made")
    g.add_argument("--coordinator", metavar="HOST:PORT",
                   help="join a multi-process run whose process 0 serves HOST:PORT (with --num-processes "
                        "and --process-id); every process gets the same command")
    g.add_argument("--num-processes", type=whole_number("num-processes"), help="processes in the run")
    g.add_argument("--process-id", type=whole_number("process-id", 0), help="this process: 0 .. N-1")
    g.add_argument("--distributed", choices=("auto",),
                   help="auto: join the run a cluster launcher set up (SLURM, Open MPI, Cloud TPU), "
                        "as jax.distributed.initialize() detects it")


def start_cluster(args):
    """Ask for `--devices` and join the run of `--coordinator` … (or `--distributed auto`)
    before JAX starts its backend; the `udeslung.distributed.Cluster` this process is in."""
    from ..distributed import initialize, use_devices

    use_devices(args.devices)
    return initialize(args.coordinator, args.num_processes, args.process_id,
                      auto=args.distributed == "auto")


def count_or_auto(value, auto) -> int:
    """A count option (`--jobs`, `--threads`): a whole number >= 1, or `auto` (any case,
    spaces ignored), which returns `auto()`. Raises `ValueError` with a one-line reason."""
    if str(value).strip().lower() == "auto":
        return auto()
    try:
        v = int(str(value).strip())
    except ValueError:
        raise ValueError(f"expected a whole number >= 1 or 'auto', got {value!r}") from None
    if v < 1:
        raise ValueError(f"must be >= 1 or 'auto', got {v}")
    return v


def make_parent(flag: str, path: str, create: bool = True) -> None:
    """Make the folder that will hold the output file `path` now, before the work, so
    that an output path that cannot be written fails at once: a `UserError` naming
    `flag` when a file is where a folder must go. `create=False`: only check."""
    from . import UserError

    parent = os.path.dirname(os.path.abspath(path))
    there = parent
    while not os.path.exists(there):
        there = os.path.dirname(there)
    if not os.path.isdir(there):
        raise UserError(f"{flag}: cannot make the folder {parent}: {there} is a file")
    if create:
        os.makedirs(parent, exist_ok=True)


def prepare_output(flag: str, path: str | None, *, inputs=(), suffix: str | None = None,
                   folder: bool = False) -> None:
    """Check an output before any work, so that a command that cannot write its result
    fails at once and writes nothing: `path` (None: not given, nothing to check) ends
    with `suffix`, is a folder (`folder=True`; made by the work) or not one, its folder can be
    made, and it is none of the command's `inputs` (pairs `(option, path)`) nor a run
    folder's own file (`udeslung.files.check_outputs`; a folder output: none of the run
    files it would hold is an input). A `UserError` naming `flag` otherwise."""
    from ..files import RUN_FILES, check_outputs
    from . import UserError

    if path is None:
        return
    if suffix is not None and not path.endswith(suffix):
        raise UserError(f"{flag}: expected a {suffix} path, got {path!r}")
    if folder:
        if os.path.exists(path) and not os.path.isdir(path):
            raise UserError(f"{flag}: {path} exists and is not a folder")
        for name in RUN_FILES:  # the files a run writes there must not be inputs
            check_outputs({flag: os.path.join(path, name)}, inputs, run_folder_ok=[flag])
        make_parent(flag, os.path.join(path, "x"), create=False)  # made when the work writes
        return
    if os.path.isdir(path):
        raise UserError(f"{flag}: {path} is a folder, expected a file path")
    check_outputs({flag: path}, inputs)
    make_parent(flag, path)


def run_inputs(run_dir: str) -> list[tuple[str, str]]:
    """The files of a run folder (or a model's `.json`/`.eqx` pair) that a command reading
    the run takes as inputs, as `(option, path)` pairs."""
    from ..files import RUN_FILES

    if os.path.isdir(run_dir):
        return [("RUN_DIR", os.path.join(run_dir, name)) for name in RUN_FILES]
    stem = run_dir[:-5] if run_dir.endswith(".json") else run_dir
    return [("RUN_DIR", stem + ".json"), ("RUN_DIR", stem + ".eqx")]


def warn(args, msg: str) -> None:
    """A warning or a failure the user must see: printed even under `--quiet` (above the
    live bar if one is drawn)."""
    say_line(f"udeslung {getattr(args, 'command', '')}: {msg}".replace("udeslung : ", "udeslung: "))


def say_line(msg: str, file=None) -> None:
    """`msg` as a line on `file` (default stderr), above the live bars if any are drawn
    (`live_bar`: they are cleared, the line written, and they are drawn again below it)."""
    file = sys.stderr if file is None else file
    if _BARS:
        _BARS[-1].write(msg, file=file)
    else:
        print(msg, file=file, flush=True)


def add_format_argument(p) -> None:
    """`--format` of the commands that draw figures (read with `figure_formats`)."""
    p.add_argument("--format", default="png,pdf", metavar="FORMATS",
                   help="figure formats, a comma list of png, pdf (default png,pdf)")


def figure_formats(args) -> tuple[str, ...]:
    """The formats of `--format`; `ValueError` (exit status 2) naming the allowed ones."""
    from ..plots._style import check_formats

    return check_formats(args.format.split(","))


def progress(args, msg: str) -> None:
    """A progress line on stderr (none under `--quiet`), above the live bar if one is
    drawn (`live_bar`)."""
    if getattr(args, "quiet", False):
        return
    say_line(msg)


_BARS: list = []  # the live bars drawn now, innermost last


def draws_bar(args) -> bool:
    """`live_bar` draws a bar: stderr is a terminal and not `--quiet`."""
    return not getattr(args, "quiet", False) and sys.stderr.isatty()


@contextlib.contextmanager
def live_bar(args, total: int, unit: str, desc: str, initial: int = 0):
    """A live progress bar on stderr (tqdm: done/total, rate, elapsed, time to go) while
    the block runs, when stderr is a terminal and not `--quiet`; else nothing (the
    progress lines alone). Yields `update(done, **postfix)` (done: the count reached).
    A bar opened while another is drawn (a `reproduce` step's own bar) is drawn below it."""
    if not draws_bar(args):
        yield lambda done, **postfix: None
        return
    import shutil

    from tqdm import tqdm

    size = shutil.get_terminal_size((100, 24))  # a terminal of unknown size: 100 × 24
    bar = tqdm(total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr,
               ncols=min(size.columns if size.columns > 0 else 100, 120),
               nrows=size.lines if size.lines > 0 else 24, leave=True, smoothing=0.3)
    _BARS.append(bar)

    def update(done, **postfix):
        bar.n = min(int(done), total)
        if postfix:
            bar.set_postfix(postfix, refresh=False)
        bar.refresh()

    try:
        yield update
    finally:
        _BARS.remove(bar)
        bar.close()


def write_json(path, obj) -> None:
    """Write `obj` as strict JSON (non-finite numbers as `null`), atomically."""
    from ..files import atomic_write

    atomic_write(path, json.dumps(strict_json(obj), indent=2, sort_keys=True, allow_nan=False) + "\n")


def strict_json(obj):
    """`obj` with every non-finite float replaced by None (JSON `null`): Python's `NaN`
    and `Infinity` are not JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: strict_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [strict_json(v) for v in obj]
    if hasattr(obj, "dtype") and getattr(obj, "shape", None) == () and obj.dtype.kind == "f":
        v = float(obj)
        return v if math.isfinite(v) else None
    return obj


CACHE_ENV = "UDESLUNG_CACHE"
CACHE_MIN_COMPILE_S = 1.0


def cache_dir() -> str | None:
    """The persistent compilation cache folder: `$UDESLUNG_CACHE`, default
    `~/.cache/udeslung/jax`; None if that is `off` (or `0`, `none`, empty)."""
    where = os.environ.get(CACHE_ENV, os.path.expanduser("~/.cache/udeslung/jax"))
    return None if where.strip().lower() in ("off", "0", "none", "") else where


def compile_cache(enabled: bool) -> str | None:
    """Turn JAX's persistent compilation cache on (at `cache_dir()`, programs that
    took >= 1 s to compile) or off, for the rest of this process; returns the folder
    in use (None: off).

    On for the commands whose programs a rerun, a resume or an evaluation of the same
    problem compiles again (train, evaluate, plot, simulate, sweep, generate, records). Off for the
    commands that report compile times (gradcheck, the benchmarks): a warm cache would turn
    those into cache loads. Commands of `udeslung reproduce` run one after another
    in one process, so each sets it for itself."""
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    where = cache_dir() if enabled else None
    if (jax.config.jax_compilation_cache_dir == where
            and jax.config.jax_enable_compilation_cache == (where is not None)):
        return where
    jax.config.update("jax_compilation_cache_dir", where)
    jax.config.update("jax_enable_compilation_cache", where is not None)
    if where is not None:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_S)
    compilation_cache.reset_cache()  # JAX decides once per process whether to use it
    return where


def parse_grid(spec: str):
    """`--cable-mass`: `"START:STOP:COUNT"` (inclusive linspace) or a comma list of
    values, kg, ≥ 0, as a NumPy array; a `UserError` otherwise."""
    import numpy as np

    from . import UserError

    try:
        if ":" in spec:
            a, b, k = spec.split(":")
            k = int(k)
            if k < 1:
                raise ValueError
            out = np.linspace(float(a), float(b), k)
        else:
            out = np.array([float(x) for x in spec.split(",")])
    except ValueError:
        raise UserError(f"--cable-mass: expected START:STOP:COUNT or a comma list, got {spec!r}") from None
    if out.size == 0 or not np.all(np.isfinite(out)) or np.any(out < 0):
        raise UserError(f"--cable-mass: masses must be finite and >= 0 kg, got {spec!r}")
    return out
