"""Section `sweep`: batch sweeps under `vmap`, the cable-mass sweep, stragglers, sharding.

- Throughput of the closed-loop lumped-cable truth simulator (`problems.lumped_setup`)
  and of the UDE (`problems.ude_batch`, perturbed initial states) against the batch size.
- The cable-mass sweep (`udeslung.studies.sweep.cable_mass_sweep`) of `sweep_members`
  members, on the threads `udeslung sweep --threads auto` uses, and compiled, one thread
  against those threads (`bench_cable_mass_sweep`).
- The wait-for-the-slowest cost of vmapped adaptive solves (`stragglers`).
- The batch axis sharded across forced host devices, in a subprocess (`sharding`).
"""

import time

import jax.numpy as jnp
import numpy as np

from udeslung.solve import SolverConfig

from ._timing import Timing, time_call
from .config import BenchConfig
from .problems import PaperProblem, lumped_setup, perturbed_states, saved_times, ude_batch
from .sharding import bench_sharding
from .stragglers import bench_stragglers


def throughput_row(batch: int, tm: Timing, duration: float) -> dict:
    """One row of a throughput table: the batch, its timing (s), trajectories per wall
    second and simulated seconds (`duration` s per member) per wall second."""
    return {
        "batch": batch,
        **tm.as_dict("s"),
        "trajectories_per_s": batch / tm.median,
        "simulated_s_per_wall_s": batch * duration / tm.median,
    }


def _repeats(cfg: BenchConfig, batch: int) -> int:
    """Timed calls for a batch of `batch`: fewer for the large, slow batches."""
    return max(1, cfg.repeats if batch <= 64 else cfg.repeats // 3 if batch < 1024 else 1)


def bench_sweep(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """The section's JSON-ready dict: `lumped` and `ude` (throughput rows per batch size),
    `cable_mass_sweep` (unless `cfg.sweep_members` is 0), `stragglers`, and `sharding`
    (with `cfg.shard_devices` ≥ 2)."""
    from udeslung.studies.sweep import fixed_substeps, run_members

    out: dict = {}
    dur = cfg.sweep_duration
    params, ref, cable, state0, solver = lumped_setup(dur)
    ts = saved_times(dur)
    sub = fixed_substeps(float(ts[1] - ts[0]), solver)  # as cable_mass_sweep steps
    rows = []
    for b in cfg.sweep_batches:
        masses = jnp.linspace(0.0, 0.2, int(b))
        tm, sol = time_call(
            lambda masses=masses: run_members(masses, params, ref, cable, state0, ts, solver, None, sub),
            _repeats(cfg, b),
        )
        rows.append(
            {**throughput_row(int(b), tm, dur), "all_succeeded": bool(np.all(np.asarray(sol.success)))}
        )
        progress(f"sweep: lumped batch {b}: {tm.median:.3f} s, {b / tm.median:.1f} trajectories/s")
    out["lumped"] = {
        "model": "LumpedCable(beads=2) + geometric controller, paper circle, RK4 dt=1 ms",
        "duration_s": dur,
        "rows": rows,
    }

    if cfg.sweep_members:
        out["cable_mass_sweep"] = bench_cable_mass_sweep(cfg, params, progress)

    # the UDE under vmap: perturbed initial states of the forward problem
    ude_rows = []
    usolver = SolverConfig(rtol=1e-6, atol=1e-8)
    for b in cfg.sweep_batches:
        states = perturbed_states(pp.state0, int(b))
        tm, sol = time_call(lambda states=states: ude_batch(pp.system, states, pp.ts, usolver),
                            _repeats(cfg, b))
        steps = np.asarray(sol.num_steps)
        ude_rows.append(
            {
                **throughput_row(int(b), tm, float(pp.ts[-1])),
                "steps_mean": float(steps.mean()),
                "steps_max": int(steps.max()),
            }
        )
        progress(f"sweep: UDE batch {b}: {tm.median:.4f} s, {b / tm.median:.1f} trajectories/s")
    out["ude"] = {
        "model": "paper network, Tsit5 rtol 1e-6, 2.5 s, initial load offsets up to 2 cm",
        "rows": ude_rows,
    }
    out["stragglers"] = bench_stragglers(cfg, progress)
    if cfg.shard_devices >= 2:
        out["sharding"] = bench_sharding(cfg, progress)
    return out


def bench_cable_mass_sweep(cfg: BenchConfig, params, progress=print, duration: float = 2.5) -> dict:
    """The cable-mass sweep: `cfg.sweep_members` masses 0–0.2 kg on the paper circle,
    `duration` s each, in chunks of `cfg.sweep_chunk`, on the threads
    `udeslung sweep --threads auto` uses (compile included: the target figure); then,
    compiled, one thread against those threads in this process (`threads_ab`), where
    there are at least 3 chunks (with 2 the second has none to run beside)."""
    from udeslung._threads import usable_cpus
    from udeslung.control.trajectories import Circle
    from udeslung.studies.sweep import cable_mass_sweep

    masses = np.linspace(0.0, 0.2, cfg.sweep_members)
    threads = usable_cpus(4)  # what `udeslung sweep --threads auto` uses
    run = lambda k: cable_mass_sweep(
        params, Circle(radius=2.0, speed=5.0), masses, duration=duration, batch=cfg.sweep_chunk, threads=k
    )
    t0 = time.perf_counter()
    res = run(threads)
    wall = time.perf_counter() - t0
    row = {
        "members": cfg.sweep_members,
        "chunk": cfg.sweep_chunk,
        "duration_s": duration,
        "threads": threads,
        "wall_s": wall,
        "solve_wall_s": res.wall_s,
        "succeeded": int(np.sum(res.success)),
    }
    progress(
        f"sweep: cable_mass_sweep of {cfg.sweep_members} members on {threads} threads: {wall:.1f} s "
        f"({int(np.sum(res.success))} succeeded)"
    )
    if threads > 1 and -(-cfg.sweep_members // cfg.sweep_chunk) >= 3:
        # compiled now: one thread against `threads`, alternating, in this process
        walls, rounds = {1: [], threads: []}, 2 if cfg.sweep_members <= 256 else 1
        for _ in range(rounds):
            for k in walls:
                walls[k].append(run(k).wall_s)
        one, many = min(walls[1]), min(walls[threads])
        row["threads_ab"] = {
            "runs_each": rounds, "one_thread_s": one, "threads_s": many,
            "speedup": one / many,
        }
        progress(f"sweep: compiled, best of {rounds}: one thread {one:.1f} s, "
                 f"{threads} threads {many:.1f} s ({one / many:.2f}x)")
    return row
