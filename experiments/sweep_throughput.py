"""Throughput of closed-loop lumped-cable simulations (simulated s per wall s).

1. Solver comparison for one member (seed preset, paper circle, cable mass 0.1 kg,
   4 beads): steps and wall time per simulated second for Tsit5 (adaptive), Kvaerno5
   (implicit, adaptive) and RK4 (fixed step), after compilation.
2. Sweep throughput against batch size: `cable_mass_sweep` (RK4, 1 ms, 2 beads) over
   `--members` masses in chunks of each batch size; compile time reported separately.

    python experiments/sweep_throughput.py [--duration 2.5] [--members 64]
        [--batches 1,4,16,64] [--solver-duration 1.0] [--skip-solvers] [--out results.json]

Timings: `timeit`-style, `jax.block_until_ready`, best of `--repeat` after one warm-up
(compile) call. The machine is shared: report the load average with the numbers.
"""

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

import udeslung as u
from udeslung.cables.lumped import rk4_bead_mass_floor
from udeslung.control.geometric import ControllerGains, GeometricController
from udeslung.control.trajectories import Circle
from udeslung.dynamics import SlungLoadSystem
from udeslung.studies.sweep import cable_mass_sweep, closed_loop_setup, run_members


def best(fn, repeat):
    out = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        out.append(time.perf_counter() - t0)
    return min(out)


def solver_comparison(duration, repeat):
    p = u.presets.seed(cable_mass=0.1)
    traj = Circle(radius=2.0, speed=5.0)
    fm, ref, cable, s0 = closed_loop_setup(p, traj, beads=4, duration=duration, min_bead_mass=1e-3)
    ctrl = GeometricController(ref, ControllerGains.default(p))
    system = SlungLoadSystem(params=p, cable=cable, inputs=ctrl)
    ts = jnp.linspace(0.0, duration, int(round(duration / 0.01)) + 1)
    configs = {
        "tsit5 rtol=1e-6": u.SolverConfig("tsit5", rtol=1e-6, atol=1e-8, max_steps=10**6),
        "kvaerno5 rtol=1e-6": u.SolverConfig("kvaerno5", rtol=1e-6, atol=1e-8, max_steps=10**6),
        "rk4 dt=5e-4": u.SolverConfig("rk4", dt=5e-4, max_steps=10**7),
        "rk4 dt=2.5e-4": u.SolverConfig("rk4", dt=2.5e-4, max_steps=10**7),
    }
    ref_sol = u.simulate(system, s0, ts, u.SolverConfig("tsit5", rtol=1e-10, atol=1e-12, max_steps=10**7))
    t_ref = np.linalg.norm(np.asarray(ref_sol.cable.on_drone), axis=-1)
    rows = []
    for name, cfg in configs.items():
        t0 = time.perf_counter()
        sol = jax.block_until_ready(u.simulate(system, s0, ts, cfg))
        first = time.perf_counter() - t0
        wall = best(lambda cfg=cfg: u.simulate(system, s0, ts, cfg), repeat)
        t_d = np.linalg.norm(np.asarray(sol.cable.on_drone), axis=-1)
        rows.append({"solver": name, "success": bool(sol.success),
                     "steps_per_sim_s": int(sol.num_steps) / duration,
                     "wall_per_sim_s": wall / duration, "first_call_s": first,
                     "tension_err_vs_tsit5_1e-10": float(np.max(np.abs(t_d - t_ref)) / np.max(t_ref))})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def sweep_throughput(duration, members, batches, repeat):
    p = u.presets.seed()
    traj = Circle(radius=2.0, speed=5.0)
    masses = np.linspace(0.0, 0.3, members)
    solver = u.SolverConfig("rk4", dt=1e-3, max_steps=10**7)
    floor = rk4_bead_mass_floor(p, 2, 1e-3)
    fm, ref, cable, s0 = closed_loop_setup(p, traj, beads=2, duration=duration,
                                           min_bead_mass=jnp.asarray(floor))
    ts = jnp.asarray(np.arange(0.0, duration + 0.005, 0.01))
    rows = []
    for b in batches:
        chunk = jnp.asarray(masses[:b])
        t0 = time.perf_counter()
        jax.block_until_ready(run_members(chunk, p, ref, cable, s0, ts, solver))
        compile_s = time.perf_counter() - t0
        wall_chunk = best(lambda chunk=chunk: run_members(chunk, p, ref, cable, s0, ts, solver), repeat)
        nchunks = -(-members // b)
        row = {"batch": b, "compile_plus_first_s": compile_s, "wall_per_chunk_s": wall_chunk,
               "sim_s_per_wall_s": b * duration / wall_chunk,
               "projected_wall_s_for_members": nchunks * wall_chunk, "members": members}
        rows.append(row)
        print(json.dumps(row), flush=True)
    # end to end, as the CLI runs it (includes tabulation and compile)
    t0 = time.perf_counter()
    r = cable_mass_sweep(p, traj, masses, duration=duration, batch=max(batches))
    e2e = time.perf_counter() - t0
    print(json.dumps({"end_to_end_s": e2e, "solve_wall_s": r.wall_s, "members": members,
                      "ok": int(np.sum(r.success))}), flush=True)
    return rows, {"end_to_end_s": e2e, "solve_wall_s": r.wall_s}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=2.5)
    ap.add_argument("--members", type=int, default=64)
    ap.add_argument("--batches", default="1,4,16,64")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--solver-duration", type=float, default=1.0, help="s, for the solver comparison")
    ap.add_argument("--skip-solvers", action="store_true")
    ap.add_argument("--out", default=None, help="write the results as JSON")
    a = ap.parse_args()
    info = {"load_average": os.getloadavg(), "cpu_count": os.cpu_count(), "jax": jax.__version__,
            "device": str(jax.devices()[0])}
    print(json.dumps(info), flush=True)
    res = {"info": info}
    if not a.skip_solvers:
        res["solvers"] = solver_comparison(a.solver_duration, a.repeat)
    res["sweep"], res["end_to_end"] = sweep_throughput(a.duration, a.members,
                                                       [int(x) for x in a.batches.split(",")], a.repeat)
    if a.out:
        with open(a.out, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
