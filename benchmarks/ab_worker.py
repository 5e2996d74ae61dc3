"""One side of `python -m benchmarks.ab`: run as a script with the udeslung under test
first on `sys.path`, it builds every figure's function with that version's API, prints
`ready NAME|NAME|...`, then for each line NAME on stdin runs that function once
(`block_until_ready`) and prints its wall time in seconds.

The figures are the forward solves, the losses and gradients through the solver, and
the batched solves of the benchmark suite's sections 1, 2 and 4, on the paper's circle
(2.5 s) with its tension network at its initialisation (the same weights in every
version: the same PRNG seed). Versions before `udeslung.configure()` existed (flat
modules, `simulate_fixed`, the gradient check's own `paper_ude_problem`) are driven
through their own names.
"""

import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import udeslung as u
from udeslung import gradcheck as gc

LAYERED = hasattr(u, "configure")
if LAYERED:
    u.configure()
    from udeslung.control.trajectories import Circle
    from udeslung.studies.sweep import cable_mass_sweep

    problem = u.ude.paper_ude_problem(horizon=2.5)
else:  # the flat package: importing it set its XLA flags
    from udeslung.sweep import cable_mass_sweep
    from udeslung.trajectories import Circle

    problem = gc.paper_ude_problem(horizon=2.5)


def figures() -> dict:
    """`{name: function}` of every figure, each returning something to block on."""
    system = problem.make_system(problem.theta)
    s0, ts = problem.state0, jnp.asarray(problem.ts)
    flat = gc.FlatParams(problem.theta)
    S = u.SolverConfig
    tsit5, rk4 = S(rtol=1e-6, atol=1e-8), S(method="rk4", dt=0.01)
    fine, coarse = S(method="rk4", dt=1e-3), S(method="rk4", dt=0.1)
    per = int(round(float(ts[1] - ts[0]) / 1e-3))
    out = {
        "forward, tsit5 rtol=1e-6": lambda: u.simulate(system, s0, ts, tsit5),
        "forward, rk4 dt=1e-3": lambda: u.simulate(system, s0, ts, fine),
        "forward, rk4 dt=0.1": lambda: u.simulate(system, s0, ts, coarse),
    }
    if LAYERED:
        scan = S(method="rk4", dt=1e-3, loop="scan")
        out["forward, scan RK4 dt=1e-3"] = lambda: u.simulate(system, s0, ts, scan, per)
        losses = {"tsit5": problem.loss(tsit5), "rk4": problem.loss(rk4),
                  "rk4 scan rollout": problem.loss(S(method="rk4", dt=0.01, loop="scan"))}
    else:
        out["forward, scan RK4 dt=1e-3"] = lambda: u.simulate_fixed(system, s0, ts, per)
        losses = {"tsit5": problem.loss(tsit5), "rk4": problem.loss(rk4),
                  "rk4 scan rollout": problem.loss(rk4, "scan")}
    for name, loss in losses.items():
        f = gc.flat_loss(loss, flat)
        value, grad = jax.jit(f), jax.jit(jax.grad(f))
        out[f"loss, {name}"] = lambda value=value: value(flat.x0)
        out[f"gradient, {name}"] = lambda grad=grad: grad(flat.x0)
    batched = jax.vmap(u.simulate, in_axes=(None, 0, None, None))
    for b in (1, 8, 64):
        states = jax.tree_util.tree_map(lambda x, b=b: jnp.stack([x] * b), s0)
        out[f"UDE under vmap, batch {b}"] = lambda states=states: batched(system, states, ts, tsit5)
    params, masses = u.presets.seed(), np.linspace(0.0, 0.2, 8)
    out["cable-mass sweep of 8, 0.5 s"] = lambda: cable_mass_sweep(
        params, Circle(), masses, duration=0.5, save_dt=0.02, beads=2, batch=8,
        solver=S(method="rk4", dt=1e-3)).drone_pos
    return out


def main() -> None:
    fns = figures()
    print("ready " + "|".join(fns), flush=True)
    for line in sys.stdin:
        t0 = time.perf_counter()
        jax.block_until_ready(fns[line.strip()]())
        print(time.perf_counter() - t0, flush=True)


if __name__ == "__main__":
    main()
