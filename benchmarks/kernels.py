"""What bounds the 1 ms forward solve: XLA CPU kernels launched per Tsit5 solve, and what one costs.

    python -m benchmarks.kernels [--out FILE.json]

1. The paper's 2.5 s circle with its tension network (`benchmarks.problems.paper_problem`),
   solved by `udeslung.solve.simulate` with Tsit5 (rtol 1e-6), as in section 1 of the suite.
   In a child process with XLA's per-kernel trace events on
   (`--xla_cpu_enable_xprof_traceme`, which slows execution, so nothing is timed
   there), ten solves run under `jax.profiler.trace` and the kernel events are counted
   by how often each kernel ran. Kernels that run once per right-hand-side evaluation
   (6 per Tsit5 step, plus the first) are the vector field and diffrax's per-stage
   work; those that run once per step are the step control and saving.
2. The cost of one kernel on this CPU: a `lax.fori_loop` whose body is a chain of k
   dependent reductions of 9 numbers, next to no arithmetic (each a kernel: XLA does
   not fuse a reduction into its consumer), timed in this process for several k and
   divided by the kernel count per iteration (counted in the child as above). The cost
   per kernel grows with the number of kernels in the loop body, so the estimate for
   the solve takes the chain closest in size to one right-hand-side evaluation. (Below
   about 1 kB of loop state XLA compiles a whole loop as one kernel, so the chains
   start at k = 16.)

Their product is compared with the solve time measured in this process. The timing
rule of the suite applies (`benchmarks._timing.time_call`: warm-up, median of repeats,
`block_until_ready`).

Launches are what XLA's runtime does with loops above its small-loop threshold (1 kB per
iteration). `udeslung.configure()` raises the threshold (`udeslung._setup`), so that the
loops over one trajectory run as one compiled function each and launch next to nothing;
this script pins XLA's own threshold (`XLA_RUNTIME_LOOPS`, unless `XLA_FLAGS` sets backend
options) to count and cost the launches that setting removes (`benchmarks.loops` times
both), and takes udeslung's other setting from `configure()`.
"""

import argparse
import collections
import glob
import gzip
import json
import os
import subprocess
import sys
import tempfile

XLA_RUNTIME_LOOPS = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1024"
if "xla_backend_extra_options" not in os.environ.get("XLA_FLAGS", ""):  # before JAX's backend starts
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {XLA_RUNTIME_LOOPS}".strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import udeslung as u  # noqa: E402  (enables float64)
from benchmarks._timing import time_call  # noqa: E402
from benchmarks.problems import elementwise_layers, paper_problem  # noqa: E402

_TRACE_FLAG = "--xla_cpu_enable_xprof_traceme=true"
_CHAINS = (16, 32, 64)

_NOT_KERNELS = ("ThunkExecutor", "Execute", "while", "call", "conditional")


def kernel_counts(fn, *args, calls: int = 10) -> collections.Counter:
    """How many times each XLA CPU kernel ran per call of the compiled `fn(*args)`,
    from a profiler trace of `calls` calls (Python frames and executor events dropped)."""
    jax.block_until_ready(fn(*args))
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(calls):
                jax.block_until_ready(fn(*args))
        (path,) = glob.glob(os.path.join(d, "**", "perfetto_trace.json.gz"), recursive=True)
        with gzip.open(path) as f:
            trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    counts = collections.Counter()
    for e in events:
        name = e.get("name", "")
        if e.get("ph") == "X" and not name.startswith("$") and not name.startswith(_NOT_KERNELS):
            counts[name] += 1
    return collections.Counter({k: v / calls for k, v in counts.items()})


def _solve():
    pp = paper_problem()
    solver = u.SolverConfig(rtol=1e-6, atol=1e-8)
    system = elementwise_layers(pp.system)  # as section 1
    solve = jax.jit(lambda s0: u.simulate(system, s0, pp.ts, solver))
    return solve, pp.state0


def _chain(k: int, n: int = 1000):
    def body(i, x):
        for _ in range(k):
            x = x + 1e-3 * jnp.sum(x * x)
        return x
    return jax.jit(lambda x: jax.lax.fori_loop(0, n, body, x))


def count_kernels(n: int = 1000) -> dict:
    """(In the child, under the trace flag.) Kernel counts of the solve and the chains."""
    solve, s0 = _solve()
    steps = int(solve(s0).num_steps)  # accepted and rejected: each evaluates 6 stages
    evaluations = 6 * steps + 1
    counts = kernel_counts(lambda s: solve(s).states.load.pos, s0)
    by_rate = collections.Counter()
    for rate in counts.values():
        by_rate[rate] += 1
    x = jnp.ones(9)
    return {"steps": steps, "rhs_evaluations": evaluations,
            "kernels_per_solve": round(sum(counts.values())),
            "kernels_per_evaluation": sum(k for r, k in by_rate.items() if r >= evaluations - 1),
            "kernels_per_step_only": sum(k for r, k in by_rate.items() if steps <= r < evaluations - 1),
            "kernels_by_rate": {str(r): k for r, k in sorted(by_rate.items(), key=lambda kv: -kv[0])},
            "chain_kernels_per_iteration": {str(k): sum(kernel_counts(_chain(k, n), x, calls=3).values()) / n
                                            for k in _CHAINS}}


def main(argv=None) -> dict:
    u.configure()  # udeslung's XLA:CPU settings but the loop threshold pinned above
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    ap.add_argument("--counts", action="store_true", help=argparse.SUPPRESS)  # the child
    args = ap.parse_args(argv)
    if args.counts:
        print(json.dumps(count_kernels()))
        return {}
    env = dict(os.environ, XLA_FLAGS=(os.environ.get("XLA_FLAGS", "") + " " + _TRACE_FLAG).strip())
    child = subprocess.run([sys.executable, "-m", "benchmarks.kernels", "--counts"], env=env,
                           capture_output=True, text=True, check=True)
    s = json.loads(child.stdout.strip().splitlines()[-1])
    solve, s0 = _solve()
    s["solve_ms"] = 1e3 * time_call(lambda: solve(s0).states.load.pos, 50)[0].median
    n, x, rows = 1000, jnp.ones(9), []
    for k in _CHAINS:
        timing, _ = time_call(lambda f=_chain(k, n): f(x), 20)
        rows.append({"chain": k, "kernels_per_iteration": s["chain_kernels_per_iteration"][str(k)],
                     "us_per_iteration": 1e6 * timing.median / n})
    for r in rows:
        r["ns_per_kernel"] = 1e3 * r["us_per_iteration"] / r["kernels_per_iteration"]
    # the cost of a kernel grows with the number in the loop body: take the chain
    # closest in size to one right-hand-side evaluation of the solve
    near = min(rows, key=lambda r: abs(r["kernels_per_iteration"] - s["kernels_per_evaluation"]))
    res = {"solve": s, "kernel_cost": rows, "ns_per_kernel_used": near["ns_per_kernel"],
           "launch_bound_ms": 1e-6 * s["kernels_per_solve"] * near["ns_per_kernel"],
           "machine": {"cpus": os.cpu_count(), "jax": jax.__version__, "backend": jax.default_backend()}}
    print(f"Tsit5 solve: {s['steps']} steps, {s['rhs_evaluations']} right-hand-side evaluations, "
          f"{s['kernels_per_solve']} kernels ({s['kernels_per_evaluation']} per evaluation, "
          f"{s['kernels_per_step_only']} more per step), {s['solve_ms']:.2f} ms")
    print("one kernel in a loop body of " + ", ".join(
        f"{r['kernels_per_iteration']:.0f} kernels: {r['ns_per_kernel']:.0f} ns" for r in rows))
    print(f"kernels x {near['ns_per_kernel']:.0f} ns: {res['launch_bound_ms']:.2f} ms "
          f"of the {s['solve_ms']:.2f} ms solve")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
    return res


if __name__ == "__main__":
    main()
