"""`udeslung generate TRAJECTORY ... --out FILE.npz`: exact training data by differential
flatness (see docs/flatness.md and docs/dataset.md)."""

import dataclasses
import math

import numpy as np

from ..control.trajectories import TRAJECTORIES, LoadAttitude, make_trajectory
from ..data.dataset import MAX_SAMPLES
from ..system.presets import PRESETS, get_preset
from . import UserError
from ._common import compile_cache, live_bar, positive_float, prepare_output, progress

HELP = "generate an exact dataset for a load trajectory by differential flatness"

POLICY_CHOICES = ("min-norm", "pretension", "min-tension")

# which trajectory takes which option (anything else is an error naming the option)
_OPTIONS = {
    "hover": {"height"},
    "circle": {"radius", "speed", "period", "height", "phase"},
    "hover-then-circle": {"radius", "speed", "period", "ramp", "height", "phase"},
    "figure8": {"amplitude", "period", "height"},
    "lissajous": {"height"},
    "rest-to-rest": {"height"},
}


def add_arguments(p):
    p.add_argument("trajectory", metavar="TRAJECTORY", choices=sorted(TRAJECTORIES),
                   help=f"one of {', '.join(sorted(TRAJECTORIES))}")
    system = p.add_mutually_exclusive_group()
    system.add_argument("--preset", choices=sorted(PRESETS), help="system preset (default seed)")
    system.add_argument("--params", metavar="FILE",
                        help="system parameters instead of a preset: a .json or .toml file of SystemParams "
                             "fields, or preset = NAME plus fields that override it (docs/import.md)")
    p.add_argument("--radius", type=positive_float("radius"), help="circle radius, m (default 2)")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--speed", type=positive_float("speed"), help="circle speed, m/s (default 5)")
    speed.add_argument("--period", type=positive_float("period"), help="circle or figure-8 period, s")
    p.add_argument("--amplitude", type=positive_float("amplitude"), help="figure-8 amplitude, m (default 2)")
    p.add_argument("--ramp", type=positive_float("ramp"), help="hover-then-circle spin-up, s (default 2)")
    p.add_argument("--height", type=float, help="load height (world z), m (default 0)")
    p.add_argument("--phase", type=float, help="circle phase at t = 0, rad (default 0)")
    p.add_argument("--yaw-rate", type=float, default=0.0, help="load yaw rate, rad/s")
    p.add_argument("--tilt", type=float, default=0.0, help="load tilt oscillation amplitude, rad")
    p.add_argument("--tilt-freq", type=float, default=1.0, help="load tilt oscillation frequency, rad/s")
    p.add_argument("--duration", type=positive_float("duration"),
                   help="s (default: one period for circles and figure-8, ramp + one period for "
                        "hover-then-circle, the move for rest-to-rest, else 5)")
    p.add_argument("--dt", type=positive_float("dt"), default=0.1, help="sample interval, s (default 0.1)")
    p.add_argument("--internal-force", choices=POLICY_CHOICES, default="min-norm",
                   help="internal-force policy (default min-norm, the paper's)")
    p.add_argument("--pretension", type=float, help="N, for --internal-force pretension (default 0)")
    p.add_argument("--min-tension", type=positive_float("min-tension"), default=1e-3,
                   help="N: every cable must stay above it (default 1e-3); the target of min-tension")
    p.add_argument("--drone-yaw", type=float, default=0.0, help="drone heading, rad (all drones)")
    p.add_argument("--cable-model", choices=("rigid", "lumped"), default="rigid",
                   help="rigid: exact flatness data (default); lumped: closed-loop truth simulation "
                        "with cables that have mass (docs/cables.md)")
    p.add_argument("--cable-mass", type=float, help="kg per cable, --cable-model lumped (default: preset's)")
    p.add_argument("--beads", type=int, help="beads per cable, --cable-model lumped (default 2)")
    p.add_argument("--step", type=positive_float("step"),
                   help="RK4 step bound, s, --cable-model lumped (default: the largest step <= 1 ms, a whole "
                        "fraction of --dt, that resolves every axial mode of the chains with their true bead "
                        "mass; docs/cables.md)")
    p.add_argument("--out", required=True, help="output dataset (.npz)")


def trajectory_from_args(args):
    """The trajectory named by `args.trajectory` with the options given."""
    name = args.trajectory
    given = {k for k in ("radius", "speed", "period", "amplitude", "ramp", "height", "phase")
             if getattr(args, k, None) is not None}
    extra = given - _OPTIONS[name]
    if extra:
        opts = ", ".join(f"--{k}" for k in sorted(extra))
        raise UserError(f"{opts} does not apply to trajectory {name!r} "
                        f"(it takes {', '.join('--' + k for k in sorted(_OPTIONS[name])) or 'no options'})")
    kw = {k: getattr(args, k) for k in given}
    attitude = LoadAttitude(yaw_rate=args.yaw_rate, tilt=args.tilt, tilt_freq=args.tilt_freq)
    if name == "hover":
        return make_trajectory(name, pos=(0.0, 0.0, kw.get("height", 0.0)), attitude=attitude)
    if name == "lissajous":
        return make_trajectory(name, center=(0.0, 0.0, kw.get("height", 0.0)), attitude=attitude)
    if name == "rest-to-rest":
        h = kw.get("height", 0.0)
        return make_trajectory(name, start=(0.0, 0.0, h), end=(2.0, 0.0, h + 1.0),
                               duration=args.duration or 3.0, attitude=attitude)
    return make_trajectory(name, attitude=attitude, **kw)


def default_duration(traj) -> float:
    name = type(traj).__name__
    if name in ("Circle", "Figure8"):
        return 2 * math.pi / float(traj.omega)
    if name == "HoverThenCircle":
        return float(traj.ramp) + 2 * math.pi / float(traj.omega)
    if name == "RestToRest":
        return float(traj.duration)
    return 5.0


def sample_times(duration: float, dt: float) -> np.ndarray:
    """`0, dt, 2dt, …` up to `duration` (the paper: 0:0.1:2.513, 26 samples)."""
    count = math.floor(duration / dt + 1e-9) + 1
    if count < 2:
        raise UserError(f"--duration {duration} s is shorter than one --dt {dt} s: need at least 2 samples")
    if count > MAX_SAMPLES:
        raise UserError(f"--duration {duration:g} s (default: the trajectory's own) at --dt {dt:g} s is "
                        f"{count:.3g} samples, more than a dataset holds ({MAX_SAMPLES:g}); choose a shorter "
                        "--duration or a larger --dt")
    return dt * np.arange(count)


def _check_applicable(args, lumped: bool) -> None:
    """Options that the chosen data generator would ignore are errors, not silently dropped."""
    if not lumped:
        for opt, value in (("--cable-mass", args.cable_mass), ("--beads", args.beads), ("--step", args.step)):
            if value is not None:
                raise UserError(f"{opt} applies to --cable-model lumped only (the rigid flatness data has "
                                "massless cables)")
    if args.pretension is not None and args.internal_force != "pretension":
        raise UserError(f"--pretension applies to --internal-force pretension only, got --internal-force "
                        f"{args.internal_force}")


BALANCE_TOL = 0.01
"""Largest relative momentum imbalance of a lumped-cable record's end forces
(`udeslung.cables.lumped.end_force_balance`) that `generate` writes."""


def system_params(args):
    """`(SystemParams, label)` of `--params FILE` or `--preset NAME` (default seed)."""
    if getattr(args, "params", None):
        from ..data.importing import load_params_file

        return load_params_file(args.params), f"params file {args.params}"
    name = args.preset or "seed"
    return get_preset(name), f"preset {name}"


SEGMENT_S = 5.0
"""Simulated seconds per time segment of a lumped-cable record (`cable_mass_sweep(
segments=...)`, each segment from the last state of the one before: the one solve's
numbers to rounding, tests/test_sweep.py): a record of T s is solved in round(T / 5 s)
segments, the live bar's steps; a record of 7.5 s or less in one solve (the segments'
programs take a few seconds longer to compile than one solve's). The segments depend on
the record alone, never on whether a bar is drawn."""


def record_segments(duration: float) -> int | None:
    """The time segments of a lumped-cable record of `duration` s (`SEGMENT_S`); None: one solve."""
    k = int(round(duration / SEGMENT_S))
    return k if k > 1 else None


def lumped_record(args, params, traj, ts, settings):
    """The closed-loop lumped-cable record, its RK4 step and bead inertia floor from the
    chain's axial modes (`rk4_step_and_floor`), checked afterwards
    (`end_force_balance`): a `SolverError` if the end forces do not balance. Simulated in
    `record_segments` time segments; on a terminal a live bar over the saved samples."""
    import equinox as eqx
    import jax.numpy as jnp

    from ..cables.lumped import end_force_balance, rk4_step_and_floor
    from ..errors import SolverError
    from ..solve.solvers import SolverConfig
    from ..studies.sweep import cable_mass_sweep

    beads = 2 if args.beads is None else args.beads
    if beads < 1:
        raise UserError(f"--beads: must be >= 1, got {beads}")
    masses = np.asarray(params.cable_mass, float)
    if args.cable_mass is None and not np.all(masses == masses[0]):
        raise UserError(f"--cable-model lumped gives every cable one mass; the system's cable_mass differs "
                        f"between cables ({masses.tolist()} kg): choose one with --cable-mass")
    mass = float(masses[0]) if args.cable_mass is None else args.cable_mass
    if not 0 <= mass < math.inf:
        raise UserError(f"--cable-mass: must be a finite number >= 0 kg, got {mass}")
    member = eqx.tree_at(lambda q: q.cable_mass, params, jnp.full((params.n,), mass))
    dt = float(ts[1] - ts[0])
    step, floor = rk4_step_and_floor(member, beads, dt, step=args.step)
    progress(args, f"lumped cables: {beads} beads of {mass / beads:.4g} kg, RK4 step {step:.4g} s, "
                   f"bead inertia floor {floor:.4g} kg")
    with live_bar(args, ts.size, "samples", "simulating") as update:
        res = cable_mass_sweep(params, traj, [mass], duration=float(ts[-1]), save_dt=dt, beads=beads,
                               solver=SolverConfig(method="rk4", dt=step), batch=1, min_bead_mass=floor,
                               segments=record_segments(float(ts[-1])),
                               on_segment=lambda k: update(k, t=f"{ts[k - 1]:.6g}/{ts[-1]:.6g} s"))
    if not res.success[0]:
        raise SolverError(f"closed-loop simulation with {mass:g} kg cables failed (solver failure or "
                          "non-finite state)")
    ds = res.dataset(0, settings)
    inertia = max(mass / beads, floor)
    off = end_force_balance(ds.t, ds.tension_drone, ds.tension_load, ds.extras["cable_bead_vel"], member,
                            inertia)
    worst = int(np.argmax(off))
    if not off[worst] <= BALANCE_TOL:
        scale = "its weight" if mass > 0 else "its mean tension"
        raise SolverError(f"the lumped-cable record does not balance: cable {worst + 1}'s end forces differ "
                          f"from its weight and momentum change by {100 * off[worst]:.3g} % of {scale} "
                          f"(allowed {100 * BALANCE_TOL:g} %) at RK4 step {step:.4g} s: the chain is not "
                          "resolved; choose a smaller --step")
    settings = dict(ds.meta["settings"], end_force_balance=float(off[worst]))
    return dataclasses.replace(ds, meta={**ds.meta, "settings": settings}), mass, step


def run(args) -> int:
    from ..control.flatness import generate_dataset
    from ..data.dataset import save_dataset

    prepare_output("--out", args.out, suffix=".npz", inputs=[("--params", getattr(args, "params", None))])
    compile_cache(True)  # a second record of the same kind compiles nothing
    lumped = getattr(args, "cable_model", "rigid") == "lumped"
    _check_applicable(args, lumped)
    params, system = system_params(args)
    traj = trajectory_from_args(args)
    ts = sample_times(args.duration or default_duration(traj), args.dt)
    progress(args, f"generating {args.trajectory} on {system}: {ts.size} samples, "
                   f"t = 0 … {ts[-1]:.6g} s ...")
    settings = {"cli": {k: v for k, v in vars(args).items() if not k.startswith("_")},
                "preset": None if getattr(args, "params", None) else (args.preset or "seed")}
    if getattr(args, "params", None):
        settings["params_file"] = args.params
    if lumped:
        ds, mass, step = lumped_record(args, params, traj, ts, settings)
        save_dataset(args.out, ds)
        progress(args, f"wrote {args.out} ({ts.size} samples, closed loop, {mass:g} kg lumped cables, "
                       f"end forces balance to {100 * ds.meta['settings']['end_force_balance']:.2g} %)")
        return 0
    pretension = 0.0 if args.pretension is None else args.pretension
    ds = generate_dataset(params, traj, ts, internal_force=args.internal_force, pretension=pretension,
                          min_tension=args.min_tension, drone_yaw=args.drone_yaw, settings=settings)
    save_dataset(args.out, ds)
    tension = ds.extras["tension"]
    progress(args, f"wrote {args.out} ({ts.size} samples, n={ds.n}, tension {tension.min():.4g}–"
                   f"{tension.max():.4g} N, thrust {ds.thrust.min():.4g}–{ds.thrust.max():.4g} N)")
    return 0
