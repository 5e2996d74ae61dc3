"""udeslung's cable models against the MuJoCo engine (`udeslung.engines`), closed loop.

The same system (seed preset, cables of `--cable-mass` kg), the same load trajectory
(`HoverThenCircle`: from rest into a circle of `--radius` m at `--speed` m/s over
`--ramp` s), the same geometric controller, reference and gains, the same start (the
static hover at the trajectory's start), flown for `--duration` s:

- in MuJoCo, each cable a chain of `--links` rigid rods on ball joints
  (`mujoco_record`, timestep `--timestep`);
- in udeslung (`udeslung_counterpart`): `RigidChainCable(beads=B)` at RK4 1 ms and
  `LumpedCable(beads=B)` (the preset's EA and damping, pre-tensioned start) at Tsit5,
  for every B of `--beads` (`--lumped` lists the bead counts for the lumped model).

Prints, per model and bead count, the relative RMS end-force errors (RMS over samples
and cables of |F_udeslung − F_mujoco| over the RMS of |F_mujoco|, drone end and load
end) and the largest load- and drone-position differences (m), the samples every
0.01 s. With `--links2` it also compares MuJoCo at `--links` against MuJoCo at
`--links2` links and at half the timestep (the engine's own convergence).

    python experiments/engine_check.py [--cable-mass 0.2] [--radius 1.5] [--speed 2]
        [--ramp 2] [--duration 4] [--links 15] [--timestep 5e-4] [--beads 2,4,8,15]
        [--lumped 2,4,8] [--links2 30] [--out results.json]
"""

import argparse
import json

import numpy as np

import udeslung as u
from udeslung.control.trajectories import HoverThenCircle
from udeslung.engines import agreement, mujoco_record, udeslung_counterpart


def _ints(text):
    return [int(v) for v in text.split(",") if v.strip()]


def _row(name, a):
    return (f"{name:<28} {100 * a['drone_force']:9.3f} % {100 * a['load_force']:9.3f} % "
            f"{1000 * a['load_pos']:9.2f} mm {1000 * a['drone_pos']:9.2f} mm")


def _self_agreement(ds, base):
    rel = lambda a, b: float(np.sqrt(np.mean(np.sum((a - b) ** 2, -1))) / np.sqrt(np.mean(np.sum(b**2, -1))))
    return {"drone_force": rel(ds.tension_drone, base.tension_drone),
            "load_force": rel(ds.tension_load, base.tension_load),
            "load_pos": float(np.max(np.linalg.norm(ds.load_pos - base.load_pos, axis=-1))),
            "drone_pos": float(np.max(np.linalg.norm(ds.drone_pos - base.drone_pos, axis=-1)))}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cable-mass", type=float, default=0.2)
    ap.add_argument("--radius", type=float, default=1.5)
    ap.add_argument("--speed", type=float, default=2.0)
    ap.add_argument("--ramp", type=float, default=2.0)
    ap.add_argument("--duration", type=float, default=4.0)
    ap.add_argument("--links", type=int, default=15)
    ap.add_argument("--timestep", type=float, default=5e-4)
    ap.add_argument("--beads", type=_ints, default=[2, 4, 8, 15])
    ap.add_argument("--lumped", type=_ints, default=[2, 4, 8])
    ap.add_argument("--links2", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    u.configure()

    params = u.presets.seed(cable_mass=args.cable_mass)
    traj = HoverThenCircle(radius=args.radius, speed=args.speed, ramp=args.ramp)
    ds = mujoco_record(params, traj, duration=args.duration, links=args.links, timestep=args.timestep)
    print(f"seed preset, {args.cable_mass:g} kg cables, HoverThenCircle(radius={args.radius:g}, "
          f"speed={args.speed:g}, ramp={args.ramp:g}), {args.duration:g} s; MuJoCo {args.links} links, "
          f"timestep {args.timestep:g} s, loop gap max {ds.meta['settings']['loop_gap_max']:.2g} m")
    print(f"{'model':<28} {'drone end':>11} {'load end':>11} {'load pos':>12} {'drone pos':>12}")
    results = {"settings": vars(args), "loop_gap_max": ds.meta["settings"]["loop_gap_max"], "rows": []}

    def report(name, a):
        print(_row(name, a), flush=True)
        results["rows"].append({"model": name, **a})

    if args.links2:
        fine = mujoco_record(params, traj, duration=args.duration, links=args.links2, timestep=args.timestep)
        report(f"mujoco {args.links2} links", _self_agreement(fine, ds))
        report(f"mujoco timestep {args.timestep / 2:g}", _self_agreement(
            mujoco_record(params, traj, duration=args.duration, links=args.links,
                          timestep=args.timestep / 2), ds))
    for b in args.beads:
        sol = udeslung_counterpart(params, traj, u.RigidChainCable(beads=b), duration=args.duration)
        report(f"RigidChainCable beads={b}", agreement(ds, sol))
    for b in args.lumped:
        sol = udeslung_counterpart(params, traj, u.LumpedCable(beads=b), duration=args.duration,
                                   solver=u.SolverConfig(method="tsit5", rtol=1e-7, atol=1e-9))
        report(f"LumpedCable beads={b}", agreement(ds, sol))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
