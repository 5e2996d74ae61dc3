"""`run_benchmarks`: the sections of a benchmark run, in one process, as one JSON-ready dict."""

import dataclasses
import os
import time
from collections.abc import Callable

from ._timing import jsonable, machine_info, now
from .compile_times import bench_compile
from .config import FULL, SECTIONS, BenchConfig
from .forward import bench_forward
from .gradient import bench_gradient
from .peers import bench_peers
from .problems import paper_problem
from .scaling import bench_scaling
from .sweep import bench_sweep
from .training import bench_training, check_configs

NEEDS_PAPER_PROBLEM = ("forward", "gradient", "sweep", "compile", "peers")
"""The sections that time the forward problem (`problems.paper_problem`), built once for all."""


def run_benchmarks(
    cfg: BenchConfig = FULL, sections=SECTIONS, progress: Callable[[str], None] = print
) -> dict:
    """Run `sections` (a subset of `SECTIONS`, run in that order) with sizes `cfg`; a
    JSON-ready dict with `machine` (recorded before, and as `machine_after` after: the
    load average matters on a shared machine), `config`, one entry per section, and
    each section's wall time (s) in `section_wall_s` (`setup`: the forward problem).
    `ValueError` for an unknown section; `FileNotFoundError` naming a missing experiment
    configuration of the training section, before anything runs."""
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise ValueError(f"sections: expected a subset of {SECTIONS}, got {bad}")
    if "training" in sections:
        check_configs(cfg)
    out: dict = {"machine": machine_info(), "config": dataclasses.asdict(cfg), "section_wall_s": {}}
    pp = None
    if any(s in sections for s in NEEDS_PAPER_PROBLEM):
        t0 = time.perf_counter()
        progress(f"setup: the paper's tension network, {cfg.direct_iterations} direct-training iterations")
        pp = paper_problem(direct_iterations=cfg.direct_iterations)
        out["section_wall_s"]["setup"] = time.perf_counter() - t0
    fns = {
        "forward": lambda: bench_forward(cfg, pp, progress),
        "gradient": lambda: bench_gradient(cfg, pp, progress),
        "training": lambda: bench_training(cfg, progress),
        "sweep": lambda: bench_sweep(cfg, pp, progress),
        "scaling": lambda: bench_scaling(cfg, progress),
        "compile": lambda: bench_compile(cfg, pp, progress),
        "peers": lambda: bench_peers(cfg, pp, progress),
    }
    for s in SECTIONS:
        if s in sections:
            t0 = time.perf_counter()
            out[s] = fns[s]()
            out["section_wall_s"][s] = time.perf_counter() - t0
    out["machine_after"] = {"load_average": list(os.getloadavg()), "date": now()}
    return jsonable(out)
