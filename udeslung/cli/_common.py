"""Helpers shared by the subcommands (argument types, progress, output folders, the
compilation cache)."""

import argparse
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


def make_parent(flag: str, path: str) -> None:
    """Make the folder that will hold the output file `path` now, before the work, so
    that an output path that cannot be written fails at once: a `UserError` naming
    `flag` when a file is where a folder must go."""
    from . import UserError

    parent = os.path.dirname(os.path.abspath(path))
    there = parent
    while not os.path.exists(there):
        there = os.path.dirname(there)
    if not os.path.isdir(there):
        raise UserError(f"{flag}: cannot make the folder {parent}: {there} is a file")
    os.makedirs(parent, exist_ok=True)


def add_format_argument(p) -> None:
    """`--format` of the commands that draw figures (read with `figure_formats`)."""
    p.add_argument("--format", default="png,pdf", metavar="FORMATS",
                   help="figure formats, a comma list of png, pdf (default png,pdf)")


def figure_formats(args) -> tuple[str, ...]:
    """The formats of `--format`; `ValueError` (exit status 2) naming the allowed ones."""
    from ..plots._style import check_formats

    return check_formats(args.format.split(","))


def progress(args, msg: str) -> None:
    if not getattr(args, "quiet", False):
        print(msg, file=sys.stderr, flush=True)


def write_json(path, obj) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)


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
    problem compiles again (train, evaluate, plot, simulate, sweep). Off for the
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
