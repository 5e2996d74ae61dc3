"""Small loops as one kernel: udeslung's XLA:CPU loop threshold against XLA's own.

    python -m benchmarks.loops [--rounds 3] [--out FILE.json]

XLA:CPU compiles a loop whose body moves less than `xla_cpu_small_while_loop_byte_threshold`
bytes per iteration as one function; a larger one runs its body as a sequence of kernels,
each launched by XLA's runtime (`benchmarks/kernels.py` counts and costs them). XLA's
threshold is 1 kB; `udeslung.configure()` raises it to `udeslung._setup.LOOP_BYTES` on
jaxlib 0.10. XLA reads the option once, when JAX starts its backend, and a per-jit compiler option
cannot set it, so the two settings run in child processes, alternating, `--rounds` each.

Each child builds the forward problem of the suite (`benchmarks.problems.paper_problem`)
and times, with the suite's rule (`benchmarks._timing.time_call`: warm-up call, median of
repeats, `block_until_ready`; the warm-up minus the median reported as compile):

- the section-1 solves of the 2.5 s circle: Tsit5 (rtol 1e-6) and RK4 (dt 1e-3);
- the section-2 loss and its reverse pass, Tsit5 and RK4 (dt 0.01), in alternating
  rounds (`reverse / loss` is the ratio of the medians);
- batches under `vmap`, as section 4 runs them: a chunk of the lumped truth simulator
  (`udeslung.studies.sweep.run_members`, 64 cable masses, 0.5 s) and the UDE solve of 1024 perturbed initial
  states (Tsit5).

The children's load trajectories and gradients are compared with those of the first child
of XLA's setting.
"""

import argparse
import json
import os
import subprocess
import sys

XLA_LOOP_BYTES = 1024
_OPTION = "xla_cpu_small_while_loop_byte_threshold"


def measure(repeats: int = 100) -> dict:
    """(In the child, with its loop threshold in `XLA_FLAGS`.) The timings of the module
    docstring (ms; compile s), with the results to compare."""
    import udeslung as u

    u.configure()  # udeslung's other XLA:CPU setting; the threshold is the child's own

    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    from benchmarks._timing import time_call
    from benchmarks.problems import (
        elementwise_layers,
        lumped_setup,
        paper_problem,
        perturbed_states,
        saved_times,
        ude_batch,
    )
    from udeslung import gradcheck as gc
    from udeslung.solve.solvers import SolverConfig
    from udeslung.studies.sweep import fixed_substeps, run_members

    out: dict = {"xla_flags": os.environ.get("XLA_FLAGS", ""), "timings": {}, "results": {}}
    tm, res = out["timings"], out["results"]
    pp = paper_problem()
    system = elementwise_layers(pp.system)  # as section 1
    for name, solver in (("solve tsit5 rtol=1e-6", SolverConfig(rtol=1e-6, atol=1e-8)),
                         ("solve rk4 dt=1e-3", SolverConfig(method="rk4", dt=1e-3))):
        solve = jax.jit(lambda s0, solver=solver: u.simulate(system, s0, pp.ts, solver).states.load.pos)
        n = repeats if "tsit5" in name else repeats // 10
        timing, _ = time_call(lambda solve=solve: solve(pp.state0), n)
        tm[name] = {"median_ms": 1e3 * timing.median, "compile_s": timing.first - timing.median}
        res[name] = np.asarray(solve(pp.state0)).tolist()

    prob = pp.problem
    flat = gc.FlatParams(prob.theta)
    x = flat.x0
    steps = prob.num_steps(SolverConfig(method="rk4", dt=0.01))
    for name, solver in (("tsit5 rtol=1e-6", SolverConfig(rtol=1e-6, atol=1e-8)),
                         ("rk4 dt=0.01", SolverConfig(method="rk4", dt=0.01,
                                                      adjoint_checkpoints=steps))):
        floss = gc.flat_loss(prob.loss(solver), flat)
        loss, grad = jax.jit(floss), jax.jit(jax.grad(floss))
        fl = time_call(lambda loss=loss: loss(x), 1)[0].first
        fg = time_call(lambda grad=grad: grad(x), 1)[0].first
        ml, mg = [], []
        for _ in range(15):  # alternating, so that both see the same moments of the machine
            ml.append(time_call(lambda loss=loss: loss(x), 10)[0].median)
            mg.append(time_call(lambda grad=grad: grad(x), 10)[0].median)
        tl, tg = float(np.median(ml)), float(np.median(mg))
        tm[name] = {"loss_ms": 1e3 * tl, "reverse_ms": 1e3 * tg, "reverse_over_loss": tg / tl,
                    "loss_compile_s": fl - tl, "reverse_compile_s": fg - tg}
        res[name] = np.asarray(grad(x)).tolist()

    params, ref, cable, state0, solver = lumped_setup(0.5)
    ts = saved_times(0.5)
    sub = fixed_substeps(float(ts[1] - ts[0]), solver)
    masses = jnp.linspace(0.0, 0.2, 64)
    timing, _ = time_call(
        lambda: run_members(masses, params, ref, cable, state0, ts, solver, None, sub).states.load.pos, 5)
    tm["lumped sweep, 64 members, 0.5 s"] = {"median_ms": 1e3 * timing.median,
                                             "compile_s": timing.first - timing.median}
    states = perturbed_states(pp.state0, 1024)
    usolver = SolverConfig(rtol=1e-6, atol=1e-8)
    batch = eqx.filter_jit(ude_batch)
    timing, _ = time_call(lambda: batch(pp.system, states, pp.ts, usolver).states.load.pos, 3)
    tm["UDE under vmap, 1024 members, Tsit5"] = {"median_ms": 1e3 * timing.median,
                                                 "compile_s": timing.first - timing.median}
    return out


def _flags(loop_bytes: int) -> str:
    """XLA_FLAGS for a child: this process's, with the loop threshold `loop_bytes` instead
    of any backend options (the child's `udeslung.configure()` adds udeslung's other
    setting)."""
    flags = os.environ.get("XLA_FLAGS", "").split()
    theirs = " ".join(f for f in flags if "xla_backend_extra_options" not in f)
    return f"{theirs} --xla_backend_extra_options={_OPTION}={loop_bytes}".strip()


def _child(loop_bytes: int) -> dict:
    env = dict(os.environ, XLA_FLAGS=_flags(loop_bytes), UDESLUNG_CACHE="off")
    env.pop("UDESLUNG_XLA_DEFAULTS", None)
    run = subprocess.run([sys.executable, "-m", "benchmarks.loops", "--child"], env=env,
                         capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def _max_abs_diff(a, b) -> float:
    import numpy as np

    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))))


def main(argv=None) -> dict:
    import numpy as np

    from udeslung import _setup as _xla

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=3, help="children of each setting (default 3)")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(measure()))
        return {}
    settings = {"xla": XLA_LOOP_BYTES, "udeslung": _xla.LOOP_BYTES}
    runs: dict = {k: [] for k in settings}
    for r in range(args.rounds):
        for name, loop_bytes in settings.items():
            runs[name].append(_child(loop_bytes))
            print(f"round {r + 1}/{args.rounds}, {name}: "
                  + ", ".join(f"{k} {v.get('median_ms', v.get('loss_ms')):.3g} ms"
                              for k, v in runs[name][-1]["timings"].items()), flush=True)
    ref = runs["xla"][0]["results"]
    cases = list(ref)
    table = {}
    for case in runs["xla"][0]["timings"]:
        row = {}
        for name in settings:
            ts = [run["timings"][case] for run in runs[name]]
            row[name] = {k: float(np.median([t[k] for t in ts])) for k in ts[0]}
        key = "median_ms" if "median_ms" in row["xla"] else "loss_ms"
        row["speedup"] = row["xla"][key] / row["udeslung"][key]
        if "reverse_ms" in row["xla"]:
            row["reverse_speedup"] = row["xla"]["reverse_ms"] / row["udeslung"]["reverse_ms"]
        table[case] = row
    agreement = {case: max(_max_abs_diff(run["results"][case], ref[case])
                           for name in settings for run in runs[name]) for case in cases}
    res = {"loop_bytes": {"xla": XLA_LOOP_BYTES, "udeslung": _xla.LOOP_BYTES}, "rounds": args.rounds,
           "flags": {name: runs[name][0]["xla_flags"] for name in settings},
           "cases": table, "max_abs_difference": agreement}
    for case, row in table.items():
        extra = (f", reverse {row['xla']['reverse_ms']:.3g} -> {row['udeslung']['reverse_ms']:.3g} ms, "
                 f"reverse / loss {row['xla']['reverse_over_loss']:.2f} -> "
                 f"{row['udeslung']['reverse_over_loss']:.2f}") if "reverse_ms" in row["xla"] else ""
        print(f"{case}: {row['speedup']:.2f}x faster{extra}")
    print("largest difference from XLA's setting:", json.dumps(agreement))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()
