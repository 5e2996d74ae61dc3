"""Wall time of one jitted 2.5 s `simulate` of the paper circle (seed preset), after
compile, for rigid and elastic cables with Tsit5 and RK4.

    python experiments/bench/simulate_walltime.py [--repeats 20] [--out FILE.json]

Each figure: median of `--repeats` calls with `block_until_ready` after one warm-up
call; compile time (first call minus the median) reported apart.
"""

import argparse
import json
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

import udeslung as u
from udeslung.control.flatness import FlatnessMap
from udeslung.control.trajectories import Circle


def cases():
    params = u.presets.seed()
    fm = FlatnessMap(params, Circle(radius=2.0, speed=5.0))
    ts = jnp.linspace(0.0, 2.5, 26)
    rigid0 = fm.state(0.0)
    # Elastic cables: stretch each cable by its flatness tension T l / EA along q_i.
    p, _ = u.attachment_points(params, rigid0.load)
    d = rigid0.drones.pos - p
    tension = fm.tensions(jnp.array([0.0]))[0]
    stretch = tension * params.cable_length / params.cable_ea
    elastic0 = u.SystemState(
        drones=u.BodyState(pos=rigid0.drones.pos + (stretch / jnp.linalg.norm(d, axis=-1))[:, None] * d,
                           vel=rigid0.drones.vel, quat=rigid0.drones.quat, omega=rigid0.drones.omega),
        load=rigid0.load)
    # Inputs: the exact flatness thrusts/moments sampled every 10 ms and interpolated
    # (cubic Hermite), as a user replaying a recorded dataset would.
    t_in = jnp.linspace(0.0, 2.5, 251)
    thrust, moment = jax.vmap(fm.thrust_moment)(t_in)
    inputs = u.SampledInputs(t_in, thrust, moment)
    for cable_name, cable, s0 in (("rigid", u.RigidCable(), rigid0), ("elastic", u.ElasticCable(), elastic0)):
        system = u.SlungLoadSystem(params=params, cable=cable, inputs=inputs)
        for solver_name, solver in (("tsit5 rtol=1e-6", u.SolverConfig(rtol=1e-6, atol=1e-8)),
                                    ("tsit5 rtol=1e-8", u.SolverConfig(rtol=1e-8, atol=1e-10)),
                                    ("rk4 dt=1e-3", u.SolverConfig(method="rk4", dt=1e-3))):
            yield cable_name, solver_name, system, s0, ts, solver


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rows = []
    for cable_name, solver_name, system, s0, ts, solver in cases():
        t0 = time.perf_counter()
        sol = jax.block_until_ready(u.simulate(system, s0, ts, solver))
        first = time.perf_counter() - t0
        sol.raise_if_failed()
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(u.simulate(system, s0, ts, solver))
            times.append(time.perf_counter() - t0)
        med = float(np.median(times))
        rows.append(dict(cable=cable_name, solver=solver_name, median_ms=1e3 * med,
                         compile_s=first - med, steps=int(sol.num_steps)))
        print(f"{cable_name:8s} {solver_name:16s} {1e3 * med:9.2f} ms  compile {first - med:6.2f} s  "
              f"steps {int(sol.num_steps)}", flush=True)
    meta = dict(machine=platform.processor() or platform.machine(), jax=jax.__version__,
                devices=[str(d) for d in jax.devices()])
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(meta=meta, rows=rows), f, indent=2)


if __name__ == "__main__":
    main()
