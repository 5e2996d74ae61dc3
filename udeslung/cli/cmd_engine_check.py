"""`udeslung engine-check --out FILE.json`: udeslung's cable models against an
independent engine (MuJoCo, `udeslung.engines`), closed loop, the same system,
controller, reference and start."""

import numpy as np

from ._common import prepare_output, progress, write_json

HELP = ("fly one trajectory in the MuJoCo scene and in udeslung (link chain and spring beads) and "
        "compare end forces and positions (needs the mujoco extra)")


def add_arguments(p):
    p.add_argument("--out", required=True, help="results file (.json)")
    p.add_argument("--beads", type=int, default=8, help="beads per cable of udeslung's models (default 8)")
    p.add_argument("--links", type=int, default=15, help="rigid links per cable in MuJoCo (default 15)")
    p.add_argument("--cable-mass", type=float, default=0.2, help="kg per cable (default 0.2)")
    p.add_argument("--radius", type=float, default=1.5, help="circle radius, m (default 1.5)")
    p.add_argument("--speed", type=float, default=2.0, help="load speed on the circle, m/s (default 2)")
    p.add_argument("--ramp", type=float, default=2.0, help="hover-to-circle ramp, s (default 2)")
    p.add_argument("--duration", type=float, default=4.0, help="flight time, s (default 4)")


def run(args) -> int:
    import udeslung as u

    from ..control.trajectories import HoverThenCircle
    from ..engines import agreement, mujoco_record, udeslung_counterpart
    from ..errors import ConfigError

    if not (np.isfinite(args.cable_mass) and args.cable_mass > 0):
        raise ConfigError(f"--cable-mass: must be a finite number > 0 kg, got {args.cable_mass}",
                          field="cable_mass")
    if args.beads < 1:
        raise ConfigError(f"--beads: must be an integer >= 1, got {args.beads}", field="beads")
    prepare_output("--out", args.out, suffix=".json")
    params = u.presets.seed(cable_mass=args.cable_mass)
    traj = HoverThenCircle(radius=args.radius, speed=args.speed, ramp=args.ramp)
    progress(args, f"MuJoCo: {args.links} links per cable, {args.duration:g} s ...")
    ds = mujoco_record(params, traj, duration=args.duration, links=args.links)
    rows = {}
    for name, cable, solver in (
            ("chain", u.RigidChainCable(beads=args.beads), u.SolverConfig(method="rk4", dt=1e-3)),
            ("lumped", u.LumpedCable(beads=args.beads),
             u.SolverConfig(method="tsit5", rtol=1e-7, atol=1e-9))):
        progress(args, f"udeslung: {type(cable).__name__}(beads={args.beads}) ...")
        a = agreement(ds, udeslung_counterpart(params, traj, cable, duration=args.duration, solver=solver))
        rows[name] = a
        progress(args, f"  {name}: end forces {100 * a['drone_force']:.3g} % / "
                       f"{100 * a['load_force']:.3g} %, load {1000 * a['load_pos']:.3g} mm, "
                       f"drone {1000 * a['drone_pos']:.3g} mm")
    keys = ("beads", "links", "cable_mass", "radius", "speed", "ramp", "duration")
    write_json(args.out, {"settings": {k: getattr(args, k) for k in keys},
                          "mujoco": ds.meta["settings"].get("mujoco_version"), **rows})
    return 0
