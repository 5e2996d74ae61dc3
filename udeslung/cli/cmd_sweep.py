"""`udeslung sweep --trajectory circle --cable-mass 0:0.3:64 --out DIR`: closed-loop
truth simulations with lumped-mass cables over a grid of cable masses (docs/cables.md)."""

import argparse
import csv
import math
import os

from .._threads import usable_cpus
from ..control.trajectories import TRAJECTORIES
from ..errors import SolverError
from ..files import atomic_open
from ..solve.solvers import SolverConfig
from ..system.presets import PRESETS, get_preset
from ._common import (
    add_format_argument,
    count_or_auto,
    figure_formats,
    positive_float,
    prepare_output,
    progress,
    warn,
    write_json,
)

HELP = "sweep cable mass: closed-loop lumped-cable simulations as one jitted vmap, one dataset each"

COLUMNS = ("cable_mass", "success", "num_steps", "drone_end_max", "drone_end_mean", "load_end_max",
           "load_end_mean", "end_difference_mean", "end_difference_max", "drone_tracking_max",
           "load_tracking_max")


def _positive_int(name):
    """argparse `type` of `--name`: a whole number >= 1 (errors as `positive_float`'s)."""

    def parse(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {s!r}") from None
        if v < 1:
            raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
        return v

    return parse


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
    p.add_argument("--preset", choices=sorted(PRESETS), default="seed")
    p.add_argument("--radius", type=positive_float("radius"), help="circle radius, m")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed", type=positive_float("speed"), help="circle speed, m/s")
    speed.add_argument("--period", type=positive_float("period"), help="circle or figure-8 period, s")
    p.add_argument("--amplitude", type=positive_float("amplitude"), help="figure-8 amplitude, m")
    p.add_argument("--duration", type=positive_float("duration"), default=2.5, help="s (default 2.5)")
    p.add_argument("--dt", type=positive_float("dt"), default=0.01, help="save interval, s (default 0.01)")
    p.add_argument("--beads", type=_positive_int("beads"), default=2, help="beads per cable (default 2)")
    p.add_argument("--solver", choices=("rk4", "tsit5"), default="rk4",
                   help="rk4: fixed step (default, fastest under vmap); tsit5: adaptive")
    p.add_argument("--step", type=positive_float("step"), default=1e-3, help="rk4 step, s (default 1e-3)")
    p.add_argument("--rtol", type=positive_float("rtol"), default=1e-6)
    p.add_argument("--atol", type=positive_float("atol"), default=1e-8)
    p.add_argument("--min-bead-mass", type=positive_float("min-bead-mass"),
                   help="bead inertia floor, kg (default: the RK4 stability floor for --step, "
                        "1e-3 for tsit5)")
    p.add_argument("--batch", type=_positive_int("batch"), default=64,
                   help="members per vmapped chunk (default 64)")
    p.add_argument("--threads", type=parse_threads, default="auto",
                   help=f"chunks solved at a time after the first, on threads: a whole number >= 1 or auto "
                        f"(default: the CPUs this process may use, at most {MAX_AUTO_THREADS}); the same "
                        "numbers, up to that many times faster on idle cores")
    p.add_argument("--no-datasets", action="store_true", help="write only the summary")
    p.add_argument("--out", required=True, help="output folder")
    add_format_argument(p)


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


def run(args) -> int:
    from ..studies.sweep import cable_mass_sweep
    from ._common import compile_cache, parse_grid
    from .cmd_generate import trajectory_from_args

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
    progress(args, f"sweep: {masses.size} cable masses {masses.min():.4g}–{masses.max():.4g} kg, "
                   f"{args.trajectory} on {args.preset}, {args.duration:g} s, {args.beads} beads, "
                   f"{args.solver}, batches of {min(args.batch, masses.size)}, {args.threads} at a time "
                   f"(the first chunk compiles) ...")
    res = cable_mass_sweep(params, traj, masses, duration=args.duration, save_dt=args.dt, beads=args.beads,
                           solver=solver, batch=args.batch, min_bead_mass=args.min_bead_mass,
                           threads=args.threads, progress=lambda m: progress(args, m))
    rows = res.summary()
    width = len(str(masses.size - 1))
    for b, row in enumerate(rows):
        row["dataset"] = ""
        if row["success"] and not args.no_datasets:
            name = f"member_{b:0{width}d}.npz"
            from ..data.dataset import save_dataset

            save_dataset(os.path.join(args.out, name), res.dataset(b))
            row["dataset"] = name
    with atomic_open(os.path.join(args.out, "summary.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*COLUMNS, "dataset"])
        w.writeheader()
        w.writerows(rows)
    failed = [r for r in rows if not r["success"]]
    sim_s = masses.size * args.duration
    write_json(os.path.join(args.out, "summary.json"), {
        "settings": res.settings, "preset": args.preset, "members": rows,
        "failed": [r["cable_mass"] for r in failed], "wall_s": res.wall_s, "threads": args.threads,
        "throughput_sim_s_per_wall_s": sim_s / res.wall_s,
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
    progress(args, f"sweep: {len(rows) - len(failed)}/{len(rows)} members ok, {res.wall_s:.1f} s wall "
                   f"(incl. compile), {sim_s / res.wall_s:.1f} simulated s per wall s; wrote {args.out}")
    return 0
