"""`udeslung train CONFIG --seeds 0-7 [--grid KEY=V1,V2 ...] --out DIR`: an ensemble of
trainings (`udeslung.ude.ensemble`; docs/scale.md).

DIR receives one run folder per member (`member_000/`, …, each what `udeslung train`
writes for one run), a completion marker per finished member (`members/member_000.json`,
written atomically once the member's run folder is complete: the ensemble's identity,
the member's seed and settings, and its figures), and, from process 0 once every member
is finished, `ensemble.json` and `ensemble.csv`: every member's figures and their spread
(mean, standard deviation, min, max). A rerun into DIR trains only what is not finished:
a member with a marker is skipped, one with a checkpoint and no marker resumes from it,
so a killed ensemble (or a lost process) continues, on as many processes as the rerun
has.

The members are shared over the processes of a multi-process run (`--coordinator` …,
round robin) and trained `--jobs` at a time in each process, on threads: the members of
one process share their compiled programs, which is what makes an ensemble faster than
as many separate commands. With several local devices (GPUs, or `--devices` on a CPU),
the threads take turns over them (`jax.default_device`). A member's result does not
depend on which process or thread trained it: its run folder is the one `udeslung
train --seed S` writes.
"""

import argparse
import concurrent.futures
import csv
import hashlib
import json
import os
import signal
import threading
import time

from ..errors import ConfigError, DataError, SolverError
from . import UserError
from ._common import add_cluster_arguments, count_or_auto, progress, warn, write_json

MARKERS = "members"
SUMMARY = "ensemble.json"
MAX_AUTO_JOBS = 4


def parse_seeds(s: str) -> list[int]:
    """`--seeds`: `A-B` (every seed from A to B, inclusive) or a comma list of distinct
    whole numbers >= 0."""
    try:
        if "-" in s.strip().lstrip("-"):
            a, b = (int(x) for x in s.split("-"))
            if b < a:
                raise ValueError
            seeds = list(range(a, b + 1))
        else:
            seeds = [int(x) for x in s.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected A-B (inclusive) or a comma list of seeds, "
                                         f"got {s!r}") from None
    if any(x < 0 for x in seeds) or len(set(seeds)) != len(seeds):
        raise argparse.ArgumentTypeError(f"expected distinct seeds >= 0, got {s!r}")
    return seeds


def _split_values(s: str) -> list[str]:
    """`V1,V2,…` split at the commas outside brackets and quotes (a value may be a list)."""
    out, depth, quote, cur = [], 0, None, ""
    for ch in s:
        if quote:
            quote = None if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def parse_grid_option(s: str) -> tuple[str, list[str]]:
    """`--grid KEY=V1,V2,…`: a config key and its values (TOML literals)."""
    key, eq, values = s.partition("=")
    vals = _split_values(values) if eq else []
    if not key.strip() or not vals or any(not v for v in vals):
        raise argparse.ArgumentTypeError(f"expected KEY=V1,V2,... (e.g. model.width=10,20), got {s!r}")
    return key.strip(), vals


def parse_jobs(s) -> int:
    try:
        from .._threads import usable_cpus

        return count_or_auto(s, lambda: usable_cpus(MAX_AUTO_JOBS))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_ensemble_arguments(p) -> None:
    g = p.add_argument_group("ensembles (docs/scale.md)")
    g.add_argument("--seeds", type=parse_seeds, metavar="A-B|S1,S2,...",
                   help="train an ensemble: one member per seed (A-B inclusive, or a comma list), each "
                        "in its own run folder under --out, with one summary of their spread")
    g.add_argument("--grid", action="append", type=parse_grid_option, default=[], metavar="KEY=V1,V2,...",
                   help="ensemble members over these values of a config key too (repeatable: every "
                        "combination, times the seeds)")
    g.add_argument("--jobs", type=parse_jobs, default="auto",
                   help=f"ensemble members trained at a time in this process, on threads: a whole number "
                        f">= 1 or auto (default: the CPUs this process may use, at most {MAX_AUTO_JOBS})")
    add_cluster_arguments(p, "ensemble members")


def ensemble_id(args, cfg_text: bytes, members) -> str:
    """What makes two ensembles the same: SHA-256 of the base configuration file's
    bytes, the command line's overrides and every member's overrides."""
    what = {"config": hashlib.sha256(cfg_text).hexdigest(), "set": list(args.set),
            "iterations": args.iterations, "members": [m.overrides for m in members]}
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()


def _read_markers(out: str, ident: str, size: int) -> dict[int, dict]:
    folder = os.path.join(out, MARKERS)
    done = {}
    if not os.path.isdir(folder):
        return done
    for name in sorted(os.listdir(folder)):
        if not (name.startswith("member_") and name.endswith(".json")):
            continue
        path = os.path.join(folder, name)
        try:
            with open(path) as f:
                marker = json.load(f)
            theirs, m = marker["ensemble"], int(marker["member"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise UserError(f"--out: {path} is not an ensemble member's marker ({e}); delete it or choose "
                            "another --out") from None
        if theirs != ident or not 0 <= m < size:
            raise UserError(f"--out: {out} holds members of another ensemble ({path}: another config, seeds "
                            "or grid); choose another --out, or delete its members/ folder to start over")
        done[m] = marker
    return done


def run_ensemble(args) -> int:
    import numpy as np

    from ..distributed import allgather, barrier, share
    from ..ude.config import load_config
    from ..ude.ensemble import FIGURES, ensemble_spread, members
    from ..ude.training import CHECKPOINT
    from ._common import compile_cache, prepare_output, start_cluster
    from .cmd_train import check_run, train_run

    if args.resume:
        raise UserError("--resume: an ensemble resumes by itself; run the same command into the same --out")
    if args.seed is not None:
        raise UserError("--seed: give the ensemble's seeds with --seeds")
    cluster = start_cluster(args)  # before anything starts JAX's backend
    seeds = args.seeds if args.seeds is not None else [None]
    grid = dict(args.grid)
    if len(grid) != len(args.grid):
        raise UserError("--grid: each key at most once")
    base = [*args.set] + ([f"training.iterations={args.iterations}"] if args.iterations is not None else [])
    if seeds == [None]:  # a grid alone: the config's own seed for every member
        seeds = [load_config(args.config, base).seed]
    mem = members(seeds, grid)
    width = max(3, len(str(len(mem) - 1)))
    prepare_output("--out", args.out, folder=True, inputs=[("CONFIG", args.config)])
    with open(args.config, "rb") as f:
        ident = ensemble_id(args, f.read(), mem)
    done = _read_markers(args.out, ident, len(mem))
    configs = {}
    for m in mem:  # every member's configuration and folder checked before any trains
        try:
            cfg = load_config(args.config, [*base, *m.overrides])
        except (ConfigError, DataError) as e:
            raise UserError(f"--grid/--seeds: member {m.index} ({' '.join(m.overrides)}): {e}") from None
        run_dir = os.path.join(args.out, m.name(width))
        resume = os.path.exists(os.path.join(run_dir, CHECKPOINT))
        if m.index not in done:
            check_run(args, cfg, run_dir, resume)
        configs[m.index] = (cfg, run_dir, resume)
    pending = [m for m in mem if m.index not in done]
    barrier("udeslung-ensemble-listed")
    mine = share(pending, cluster)
    who = f"[{cluster.describe()}] " if cluster.num_processes > 1 else ""
    jobs = max(1, min(args.jobs, len(mine)))
    progress(args, f"{who}ensemble: {len(mem)} members ({len(seeds)} seed(s)"
                   + (f" × {', '.join(f'{k} ({len(v)})' for k, v in grid.items())}" if grid else "")
                   + f"), {len(done)} finished before; {len(mine)} to train here, {jobs} at a time "
                     f"on {cluster.describe().split(', ')[-1]} ...")
    compile_cache(True)
    stop = threading.Event()

    def on_sigint(signum, frame):
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        progress(args, "SIGINT: every member stops after its iteration (press again to abort) ...")

    def train(slot_member):
        import jax

        slot, m = slot_member
        cfg, run_dir, resume = configs[m.index]
        label = f"{who}[{m.name(width)} seed {m.seed}{''.join(f' {k}={v}' for k, v in m.settings)}] "
        say = lambda msg: progress(args, label + msg)
        with jax.default_device(cluster.devices[slot % len(cluster.devices)]):
            try:
                metrics = train_run(args, cfg, run_dir, resume, stop.is_set, say, bar=False)
            except SolverError as e:  # the member failed as a training: the others go on
                warn(args, f"{label}FAILED: {e}")
                return m, {"failed": str(e)}
        if metrics is None:
            return m, None
        marker = {"ensemble": ident, "member": m.index, "seed": m.seed, "settings": dict(m.settings),
                  "run_dir": m.name(width), "figures": {k: metrics.get(k) for k in FIGURES},
                  "iterations": metrics["iterations"]}
        write_json(os.path.join(args.out, MARKERS, f"{m.name(width)}.json"), marker)
        return m, marker

    old = signal.signal(signal.SIGINT, on_sigint)
    t0 = time.perf_counter()
    trained, failed_here = 0, 0
    try:
        os.makedirs(os.path.join(args.out, MARKERS), exist_ok=True)
        with concurrent.futures.ThreadPoolExecutor(jobs, thread_name_prefix="udeslung-member") as pool:
            free = list(range(jobs))  # device slots: each running member holds one
            lock = threading.Lock()

            def slotted(m):
                with lock:
                    slot = free.pop(0)
                try:
                    return train((slot, m))
                finally:
                    with lock:
                        free.append(slot)

            for _, marker in pool.map(slotted, mine):
                if marker is not None and "failed" not in marker:
                    trained += 1
                elif marker is not None:
                    failed_here += 1
    finally:
        signal.signal(signal.SIGINT, old)
    wall = time.perf_counter() - t0
    if stop.is_set():
        progress(args, f"{who}stopped: rerun the same command into {args.out} to continue the ensemble")
        return 130
    counts = allgather(np.asarray([trained, failed_here, wall]))
    barrier("udeslung-ensemble-trained")
    if not cluster.is_main:
        progress(args, f"{who}ensemble: trained {trained} members here in {wall:.1f} s; process 0 writes "
                       "the summary")
        return 0
    done = _read_markers(args.out, ident, len(mem))
    rows = []
    for m in mem:
        marker = done.get(m.index)
        figures = (marker or {}).get("figures")
        rows.append({"member": m.index, "seed": m.seed, **{k: v for k, v in m.settings},
                     "run_dir": m.name(width), "finished": marker is not None, **(figures or {})})
    spread = ensemble_spread([r if r["finished"] else None for r in rows])
    missing = [r["member"] for r in rows if not r["finished"]]
    write_json(os.path.join(args.out, SUMMARY), {
        "ensemble": ident, "config": os.path.abspath(args.config), "overrides": base, "seeds": seeds,
        "grid": grid, "members": rows, "spread": spread, "unfinished": missing,
        "run": {"wall_s": float(counts[:, 2].max()), "jobs": jobs, "processes": cluster.num_processes,
                "members_trained": int(counts[:, 0].sum()),
                "members_trained_per_process": counts[:, 0].astype(int).tolist(),
                "members_finished_before": len(mem) - len(pending)},
    })
    keys = ["member", "seed", *grid, "run_dir", "finished", *FIGURES]
    from ..files import atomic_open

    with atomic_open(os.path.join(args.out, "ensemble.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, restval="", extrasaction="ignore")
        w.writeheader()
        w.writerows({k: ("" if v is None else v) for k, v in r.items()} for r in rows)
    fmt = lambda s: ("n/a" if s["mean"] is None
                     else f"{s['mean']:.4g} ± {s['std']:.2g} ({s['min']:.3g}–{s['max']:.3g})")
    for k in FIGURES:
        progress(args, f"  {k:>24}: {fmt(spread[k])} over {spread[k]['n']} members")
    progress(args, f"ensemble: {len(mem) - len(missing)}/{len(mem)} members finished "
                   f"({int(counts[:, 0].sum())} trained in this run, {float(counts[:, 2].max()):.1f} s) "
                   f"-> {args.out}/{SUMMARY}")
    if missing:
        raise SolverError(f"ensemble members {missing[:5]}{' ...' if len(missing) > 5 else ''} failed; "
                          f"{args.out}/{SUMMARY} lists them")
    return 0
