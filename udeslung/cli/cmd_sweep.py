"""`udeslung sweep --trajectory circle --cable-mass 0:0.3:64 --out DIR`: closed-loop
truth simulations with lumped-mass cables over a grid of cable masses (docs/cables.md)."""

import argparse
import csv
import hashlib
import json
import math
import os
import time

from .._threads import usable_cpus
from ..control.trajectories import TRAJECTORIES
from ..errors import SolverError
from ..files import atomic_open
from ..solve.solvers import SolverConfig
from ..system.presets import PRESETS, get_preset
from ._common import (
    add_cluster_arguments,
    add_format_argument,
    count_or_auto,
    figure_formats,
    live_bar,
    positive_float,
    prepare_output,
    progress,
    start_cluster,
    warn,
    whole_number,
    write_json,
)

HELP = "sweep cable mass: closed-loop lumped-cable simulations as one jitted vmap, one dataset each"

COLUMNS = ("cable_mass", "success", "num_steps", "drone_end_max", "drone_end_mean", "load_end_max",
           "load_end_mean", "end_difference_mean", "end_difference_max", "drone_tracking_max",
           "load_tracking_max")


MAX_AUTO_THREADS = 4  # as reproduce --jobs: each thread holds one chunk's states


def parse_threads(s) -> int:
    """`--threads`: a whole number >= 1, or `auto` (`usable_cpus(MAX_AUTO_THREADS)`)."""
    try:
        return count_or_auto(s, lambda: usable_cpus(MAX_AUTO_THREADS))
    except ValueError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def add_arguments(p):
    p.add_argument("--trajectory", choices=sorted(TRAJECTORIES), default="circle",
                   help="load trajectory (default circle: the paper's, r = 2 m at 5 m/s)")
    p.add_argument("--cable-mass", required=True,
                   help="kg per cable: START:STOP:COUNT (inclusive) or a comma list, e.g. 0:0.3:64")
    p.add_argument("--preset", choices=sorted(PRESETS), default="seed",
                   help="the system: drones, load and cables (default seed: the paper's)")
    p.add_argument("--radius", type=positive_float("radius"), help="circle radius, m")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed", type=positive_float("speed"), help="circle speed, m/s")
    speed.add_argument("--period", type=positive_float("period"), help="circle or figure-8 period, s")
    p.add_argument("--amplitude", type=positive_float("amplitude"), help="figure-8 amplitude, m")
    p.add_argument("--duration", type=positive_float("duration"), default=2.5, help="s (default 2.5)")
    p.add_argument("--dt", type=positive_float("dt"), default=0.01, help="save interval, s (default 0.01)")
    p.add_argument("--beads", type=whole_number("beads"), default=2, help="beads per cable (default 2)")
    p.add_argument("--solver", choices=("rk4", "tsit5"), default="rk4",
                   help="rk4: fixed step (default, fastest under vmap); tsit5: adaptive")
    p.add_argument("--step", type=positive_float("step"), default=1e-3, help="rk4 step, s (default 1e-3)")
    p.add_argument("--rtol", type=positive_float("rtol"), default=1e-6,
                   help="tsit5's relative tolerance (default 1e-6)")
    p.add_argument("--atol", type=positive_float("atol"), default=1e-8,
                   help="tsit5's absolute tolerance (default 1e-8)")
    p.add_argument("--min-bead-mass", type=positive_float("min-bead-mass"),
                   help="bead inertia floor, kg (default: the RK4 stability floor for --step, "
                        "1e-3 for tsit5)")
    p.add_argument("--batch", type=whole_number("batch"), default=64,
                   help="members per vmapped chunk (default 64)")
    p.add_argument("--threads", type=parse_threads, default="auto",
                   help=f"chunks solved at a time after the first, on threads: a whole number >= 1 or auto "
                        f"(default: the CPUs this process may use, at most {MAX_AUTO_THREADS}); the same "
                        "numbers, up to that many times faster on idle cores")
    p.add_argument("--no-datasets", action="store_true", help="write only the summary")
    p.add_argument("--out", required=True,
                   help="output folder; a rerun into it resumes: finished members (members/*.json) are "
                        "not solved again")
    add_format_argument(p)
    add_cluster_arguments(p, "chunks of members")


def sweep_solver(args) -> SolverConfig:
    """The sweep's `SolverConfig` from `--solver`, `--step`, `--rtol`, `--atol` and
    `--duration`. RK4 keeps the library's default step budget where it suffices, so
    the program is a library sweep's with the default solver (the same
    persistent-cache entry), and doubles the steps the run needs otherwise."""
    if args.solver != "rk4":
        return SolverConfig(method="tsit5", rtol=args.rtol, atol=args.atol, max_steps=10**6)
    solver = SolverConfig(method="rk4", dt=args.step)
    steps = math.ceil(args.duration / args.step) + 1
    return solver if steps <= solver.max_steps else SolverConfig(method="rk4", dt=args.step,
                                                                max_steps=2 * steps)


MEMBERS = "members"  # the folder of the per-member completion markers, below --out


def sweep_id(args, masses, batch: int, solver: SolverConfig, traj, params) -> str:
    """What makes two sweeps the same (and their finished members reusable): SHA-256 of
    the grid, the chunk size, the system, the trajectory, the solver and the options."""
    from ..control.flatness import _settings_of

    what = {"masses": [float(m) for m in masses], "batch": int(batch), "params": params.to_dict(),
            "trajectory": _settings_of(traj), "solver": repr(solver), "duration": args.duration,
            "dt": args.dt, "beads": args.beads, "min_bead_mass": args.min_bead_mass,
            "datasets": not args.no_datasets}
    return hashlib.sha256(json.dumps(what, sort_keys=True).encode()).hexdigest()


def _marker(out: str, member: int, width: int) -> str:
    return os.path.join(out, MEMBERS, f"member_{member:0{width}d}.json")


def finished_members(out: str, ident: str, size: int, width: int) -> dict[int, dict]:
    """The members of this sweep already finished in `out` (its completion markers,
    `members/member_*.json`): member → summary row. A marker of another sweep, or one
    that does not read, is a `UserError` (one line)."""
    from . import UserError

    folder = os.path.join(out, MEMBERS)
    names = sorted(n for n in os.listdir(folder) if n.startswith("member_") and n.endswith(".json")) \
        if os.path.isdir(folder) else []
    done = {}
    for name in names:
        path = os.path.join(folder, name)
        try:
            with open(path) as f:
                marker = json.load(f)
            row, theirs, m = marker["row"], marker["sweep"], int(marker["member"])
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise UserError(f"--out: {path} is not a sweep member's marker ({e}); delete it or choose "
                            "another --out") from None
        if theirs != ident or path != _marker(out, m, width) or not 0 <= m < size:
            raise UserError(f"--out: {out} holds members of another sweep ({path}: other masses, system or "
                            "options); choose another --out, or delete its members/ folder to start over")
        done[m] = row
    return done


def run(args) -> int:
    import numpy as np

    from ..distributed import allgather, barrier, share
    from ..studies.sweep import cable_mass_sweep, sweep_chunks
    from ._common import compile_cache, parse_grid
    from .cmd_generate import trajectory_from_args

    cluster = start_cluster(args)  # before anything starts JAX's backend
    formats = figure_formats(args)
    compile_cache(True)

    masses = parse_grid(args.cable_mass)
    params = get_preset(args.preset)
    for k in ("ramp", "height", "phase"):
        setattr(args, k, None)
    args.yaw_rate, args.tilt, args.tilt_freq = 0.0, 0.0, 1.0
    traj = trajectory_from_args(args)
    prepare_output("--out", args.out, folder=True)
    solver = sweep_solver(args)
    batch = min(args.batch, masses.size)
    chunks = sweep_chunks(masses.size, batch)
    width = len(str(masses.size - 1))
    ident = sweep_id(args, masses, batch, solver, traj, params)
    done = finished_members(args.out, ident, masses.size, width)
    pending = [c for c, members in enumerate(chunks) if not all(int(m) in done for m in members)]
    barrier("udeslung-sweep-listed")  # every process has read the same markers
    mine = share(pending, cluster)
    who = f"[{cluster.describe()}] " if cluster.num_processes > 1 else ""
    say = lambda m: progress(args, who + m)
    say(f"sweep: {masses.size} cable masses {masses.min():.4g}–{masses.max():.4g} kg, "
        f"{args.trajectory} on {args.preset}, {args.duration:g} s, {args.beads} beads, {args.solver}, "
        f"chunks of {batch}"
        + (f", {len(done)} members finished before" if done else "")
        + f"; {len(mine)} of {len(pending)} chunks to solve here on {cluster.describe().split(', ')[-1]}, "
          f"{args.threads} at a time (the first compiles) ...")
    solved = 0
    os.makedirs(os.path.join(args.out, MEMBERS), exist_ok=True)

    def write_members(res) -> None:  # each round's members as soon as they are solved
        nonlocal solved
        for b, row in enumerate(res.summary()):
            m = res.member(b)
            if m in done:
                continue
            row["dataset"] = ""
            if row["success"] and not args.no_datasets:  # this process owns the member: it writes it
                from ..data.dataset import save_dataset

                row["dataset"] = f"member_{m:0{width}d}.npz"
                save_dataset(os.path.join(args.out, row["dataset"]), res.dataset(b))
            write_json(_marker(args.out, m, width), {"sweep": ident, "member": m, "row": row,
                                                     "settings": res.settings})
            solved += 1

    wall = 0.0
    if mine:  # each round written as it comes, none kept: memory holds --threads rounds
        t0 = time.perf_counter()
        here = sum(chunks[c].size for c in mine)
        with live_bar(args, here, "members", "sweep") as update:
            solved_here = [0]

            def on_round(res):
                write_members(res)
                solved_here[0] += res.masses.size
                update(solved_here[0])

            cable_mass_sweep(params, traj, masses, duration=args.duration, save_dt=args.dt, beads=args.beads,
                             solver=solver, batch=batch, min_bead_mass=args.min_bead_mass,
                             threads=args.threads, devices=cluster.devices, chunks=mine, on_round=on_round,
                             collect=False, progress=say)
        wall = time.perf_counter() - t0
    counts = allgather(np.asarray([solved, wall]))  # every process's share, in process order
    barrier("udeslung-sweep-solved")
    if not cluster.is_main:
        say(f"sweep: solved {solved} members here in {wall:.1f} s; process 0 writes the summary")
        return 0
    done = finished_members(args.out, ident, masses.size, width)
    missing = [m for m in range(masses.size) if m not in done]
    if missing:
        raise SolverError(f"sweep members {missing[:5]}{' ...' if len(missing) > 5 else ''} have no marker "
                          f"in {args.out}/{MEMBERS} after every process finished")
    rows = [done[m] for m in range(masses.size)]
    with open(_marker(args.out, 0, width)) as f:
        settings = json.load(f)["settings"]
    with atomic_open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*COLUMNS, "dataset"])
        w.writeheader()
        w.writerows(rows)
    failed = [r for r in rows if not r["success"]]
    solved_total, wall_max = int(counts[:, 0].sum()), float(counts[:, 1].max())
    sim_s = solved_total * args.duration
    write_json(os.path.join(args.out, "summary.json"), {
        "settings": settings, "preset": args.preset, "members": rows,
        "failed": [r["cable_mass"] for r in failed], "sweep": ident,
        "run": {"wall_s": wall_max, "threads": args.threads, "processes": cluster.num_processes,
                "devices_per_process": len(cluster.devices), "platform": cluster.platform,
                "members_solved": solved_total,
                "members_solved_per_process": counts[:, 0].astype(int).tolist(),
                "members_finished_before": masses.size - solved_total,
                "throughput_sim_s_per_wall_s": sim_s / wall_max if wall_max > 0 else None},
    })
    try:  # tension_vs_mass.png / .pdf (`udeslung plot DIR` redraws it)
        from ..plots.run import plot_sweep

        plot_sweep(args.out, formats=formats)
    except Exception as e:  # noqa: BLE001 - a figure must never lose a finished sweep
        warn(args, f"warning: sweep figures not written ({type(e).__name__}: {e})")
    for r in failed:  # failures are printed under --quiet too
        warn(args, f"member with cable mass {r['cable_mass']:.6g} kg FAILED (not written)")
    if len(failed) == len(rows):
        raise SolverError(f"every one of the {len(rows)} members failed (diverged or ran out of steps); "
                          f"{args.out}/summary.json lists them; try a smaller --step or fewer beads")
    rate = f", {sim_s / wall_max:.1f} simulated s per wall s" if wall_max > 0 else ""
    say(f"sweep: {len(rows) - len(failed)}/{len(rows)} members ok ({solved_total} solved in this run), "
        f"{wall_max:.1f} s wall (incl. compile){rate}; wrote {args.out}")
    return 0
