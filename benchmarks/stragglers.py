"""The wait-for-the-slowest cost of vmapped adaptive solves (part of section `sweep`).

A vmapped adaptive solve steps every member until the slowest is done. Lumped cables of
mass 0.002 … 0.2 kg (lighter is stiffer: more steps) solved with Tsit5, as one batch
and in chunks, the members shuffled against grouped by mass, and against fixed-step
RK4, which has no stragglers by construction.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from udeslung.solve import SolverConfig

from ._timing import time_call
from .config import BenchConfig
from .problems import lumped_setup, saved_times


def bench_stragglers(cfg: BenchConfig, progress=print) -> dict:
    """The JSON-ready figures: `cfg.straggler_members` members over
    `cfg.straggler_duration` s, in random order as one batch and in 4 chunks, shuffled
    against sorted by mass (grouping similar members); the useful fraction of the steps
    (the members' steps over the members times the slowest member's); fixed-step RK4
    (dt 0.2 ms) beside them."""
    from udeslung.studies.sweep import run_members

    dur = cfg.straggler_duration
    params, ref, cable, state0, _ = lumped_setup(dur, dt=1e-3)
    cable = eqx.tree_at(lambda c: c.min_bead_mass, cable, jnp.asarray(1e-4))
    ts = saved_times(dur)
    adaptive = SolverConfig(rtol=1e-6, atol=1e-8, max_steps=200_000)
    b = cfg.straggler_members
    masses = np.geomspace(0.002, 0.2, b)
    shuffled = np.random.default_rng(0).permutation(masses)
    run = lambda m, s=adaptive: run_members(jnp.asarray(m), params, ref, cable, state0, ts, s)
    reps = max(1, cfg.repeats // 2)
    tm_all, sol = time_call(lambda: run(shuffled), reps)
    steps = np.asarray(sol.num_steps)
    chunks = 4 if b % 4 == 0 and b >= 4 else 1
    c = b // chunks
    tm_shuf, _ = time_call(lambda: [run(shuffled[i * c : (i + 1) * c]) for i in range(chunks)], reps)
    tm_sort, _ = time_call(lambda: [run(masses[i * c : (i + 1) * c]) for i in range(chunks)], reps)
    useful = lambda st: float(np.sum(st) / (st.size * np.max(st)))
    sorted_steps = np.asarray([steps[np.argsort(shuffled)][i * c : (i + 1) * c] for i in range(chunks)])
    shuf_steps = np.asarray([steps[i * c : (i + 1) * c] for i in range(chunks)])
    fixed = SolverConfig(method="rk4", dt=2e-4)
    tm_fixed, fsol = time_call(lambda: run(shuffled, fixed), reps)
    out = {
        "members": b,
        "chunks": chunks,
        "duration_s": dur,
        "masses_kg": [0.002, 0.2],
        "steps_min": int(steps.min()),
        "steps_max": int(steps.max()),
        "steps_mean": float(steps.mean()),
        "useful_fraction_one_batch": useful(steps),
        "useful_fraction_shuffled_chunks": float(np.mean([useful(s) for s in shuf_steps])),
        "useful_fraction_sorted_chunks": float(np.mean([useful(s) for s in sorted_steps])),
        "one_batch_s": tm_all.median,
        "shuffled_chunks_s": tm_shuf.median,
        "sorted_chunks_s": tm_sort.median,
        "speedup_sorted_over_shuffled": tm_shuf.median / tm_sort.median,
        "fixed_rk4_dt": 2e-4,
        "fixed_rk4_s": tm_fixed.median,
        "fixed_rk4_all_succeeded": bool(np.all(np.asarray(fsol.success))),
        "adaptive_all_succeeded": bool(np.all(np.asarray(sol.success))),
    }
    progress(
        f"sweep: stragglers: steps {out['steps_min']}..{out['steps_max']}, useful fraction "
        f"{out['useful_fraction_one_batch']:.2f}; shuffled chunks {tm_shuf.median:.2f} s, "
        f"sorted {tm_sort.median:.2f} s, fixed RK4 {tm_fixed.median:.2f} s"
    )
    return out
