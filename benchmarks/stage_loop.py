"""Does diffrax's loop over Runge–Kutta stages bound the solve? An in-process A/B.

    python -m benchmarks.stage_loop [--repeats 40]

diffrax computes the stages of an explicit Runge–Kutta step in a loop (one stage per
iteration, the stage derivatives in a buffer, `AbstractRungeKutta.step`). On a CPU each
iteration adds a loop condition and a few small kernels. `UnrolledERK` below is the
same method with its stages written out one after another (a Butcher tableau, as
`udeslung.RK4` is), so XLA sees one straight-line step. This script times both on the
suite's problems, in the same process, alternating calls:

- the paper's 2.5 s circle with its tension network, `udeslung.solve.simulate`, Tsit5 (rtol
  1e-6) and RK4 (dt 1e-3);
- the UDE trajectory loss of `udeslung.ude.paper_ude_problem` (2.5 s) and its
  reverse-mode gradient, RK4 (dt 0.01) and Tsit5 (rtol 1e-6).

All programs are compiled first, then timed round-robin (`--repeats` rounds of
`benchmarks._timing.time_interleaved`). It prints medians, compile times, the ratio
unrolled / diffrax and the largest relative difference of the results (the same method:
rounding only). The solver is a measurement device here, not part of the toolkit
(`docs/benchmarks.md`, *Notes*).
"""

import argparse
import json
import sys
import time
from typing import ClassVar

import diffrax
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from diffrax._solver.runge_kutta import ButcherTableau
from diffrax._solver.tsit5 import _tsit5_tableau, _Tsit5Interpolation

import udeslung as u
from benchmarks._timing import time_interleaved
from benchmarks.problems import paper_problem

solvers = sys.modules["udeslung.solve.solvers"]
gc = sys.modules["udeslung.gradcheck"]


def _combine(y0, coeffs, ks):
    """`y0 + Σ_j a_j k_j` leaf by leaf over the nonzero `a_j` (`y0=None`: the sum alone)."""
    used = [(float(a), k) for a, k in zip(coeffs, ks, strict=True) if a != 0]

    def leaf(y, *kl):
        acc = None
        for (a, _), k in zip(used, kl, strict=True):
            acc = a * k if acc is None else acc + a * k
        return y if acc is None else (acc if y is None else y + acc)

    if y0 is None:
        return jtu.tree_map(lambda *kl: leaf(None, *kl), *[k for _, k in used])
    return jtu.tree_map(leaf, y0, *[k for _, k in used])


class UnrolledERK(diffrax.AbstractAdaptiveSolver):
    """An explicit Runge–Kutta method of `tableau`, stages unrolled. FSAL tableaus keep
    the last stage's derivative for the next step (recomputed after a jump)."""

    tableau: ClassVar[ButcherTableau]
    term_structure: ClassVar = diffrax.AbstractTerm

    def init(self, terms, t0, t1, y0, args):
        return terms.vf(t0, y0, args) if self.tableau.fsal else None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        tab = self.tableau
        control = terms.contr(t0, t1)
        if tab.fsal:
            f = jax.lax.cond(eqxi.unvmap_any(made_jump), lambda: terms.vf(t0, y0, args), lambda: solver_state)
        else:
            f = terms.vf(t0, y0, args)
        ks = [terms.prod(f, control)]
        for a_i, c_i in zip(tab.a_lower, tab.c, strict=True):
            yi = _combine(y0, a_i, ks)
            f = terms.vf(t0 + c_i * (t1 - t0), yi, args)
            ks.append(terms.prod(f, control))
        y1 = yi if tab.ssal else _combine(y0, tab.b_sol, ks)
        y_error = (_combine(None, tab.b_error, ks) if np.any(tab.b_error)
                   else jtu.tree_map(jnp.zeros_like, y0))
        k = jtu.tree_map(lambda *kk: jnp.stack(kk), *ks)
        return (y1, y_error, dict(y0=y0, y1=y1, k=k), f if tab.fsal else None,
                diffrax.RESULTS.successful)


class UnrolledTsit5(UnrolledERK):
    tableau: ClassVar = _tsit5_tableau
    interpolation_cls: ClassVar = _Tsit5Interpolation

    def order(self, terms):
        return 5


class UnrolledRK4(UnrolledERK):
    tableau: ClassVar = solvers._RK4_TABLEAU
    interpolation_cls: ClassVar = solvers._RK4Interpolation.from_k

    def order(self, terms):
        return 4


def _programs(pp, prob):
    out = {}

    def add(name, fn, x):
        t0 = time.perf_counter()
        c = jax.jit(fn).lower(x).compile()
        out[name] = (c, x, time.perf_counter() - t0)

    for case, sv in (("simulate tsit5 rtol=1e-6", u.SolverConfig(rtol=1e-6, atol=1e-8)),
                     ("simulate rk4 dt=1e-3", u.SolverConfig(method="rk4", dt=1e-3))):
        add(case, lambda s0, sv=sv: u.simulate(pp.system, s0, pp.ts, sv).states.load.pos, pp.state0)
    flat = gc.FlatParams(prob.theta)
    for case, sv in (("loss rk4 dt=0.01", u.SolverConfig(method="rk4", dt=0.01)),
                     ("loss tsit5 rtol=1e-6", u.SolverConfig(rtol=1e-6, atol=1e-8))):
        f = gc.flat_loss(prob.loss(sv), flat)
        add(case, f, flat.x0)
        add(case.replace("loss", "gradient"), jax.grad(f), flat.x0)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=40)
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    u.configure()  # before any JAX computation: the XLA:CPU settings the suite runs with
    pp = paper_problem()
    prob = u.ude.paper_ude_problem(horizon=2.5)
    progs = {"diffrax": _programs(pp, prob)}
    original = solvers.SolverConfig.solver
    unrolled = {"tsit5": UnrolledTsit5, "rk4": UnrolledRK4}
    solvers.SolverConfig.solver = lambda self: unrolled[self.method]() if self.method in unrolled \
        else original(self)
    try:
        jax.clear_caches()  # `simulate` is jitted on the solver configuration: trace it again
        progs["unrolled"] = _programs(pp, prob)
    finally:
        solvers.SolverConfig.solver = original
    keys = [(k, n) for k, v in progs.items() for n in v]
    calls = [lambda c=progs[k][n][0], x=progs[k][n][1]: c(x) for k, n in keys]
    timings, _ = time_interleaved(calls, args.repeats)
    median = {key: tm.median for key, tm in zip(keys, timings, strict=True)}
    rows = []
    print(f"{'':26s} {'diffrax ms':>10s} {'unrolled ms':>11s} {'ratio':>6s} "
          f"{'compile s (d / u)':>18s} {'max rel diff':>12s}")
    for n in progs["diffrax"]:
        (cd, x, kd), (cu, _, ku) = progs["diffrax"][n], progs["unrolled"][n]
        md, mu = median["diffrax", n], median["unrolled", n]
        a, b = np.asarray(cd(x)), np.asarray(cu(x))
        diff = float(np.max(np.abs(a - b)) / np.max(np.abs(a)))
        rows.append({"case": n, "diffrax_ms": 1e3 * md, "unrolled_ms": 1e3 * mu, "ratio": mu / md,
                     "compile_diffrax_s": kd, "compile_unrolled_s": ku, "max_rel_diff": diff})
        print(f"{n:26s} {1e3 * md:10.3f} {1e3 * mu:11.3f} {mu / md:6.2f} {kd:8.2f} / {ku:6.2f} {diff:12.1e}")
    for k in progs:
        r = {s: median[k, f"gradient {s}"] / median[k, f"loss {s}"]
             for s in ("rk4 dt=0.01", "tsit5 rtol=1e-6")}
        print(f"{k}: gradient / loss " + ", ".join(f"{s} {v:.2f}" for s, v in r.items()))
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"rows": rows, "repeats": args.repeats, "jax": jax.__version__,
                       "diffrax": diffrax.__version__}, f, indent=1)


if __name__ == "__main__":
    main()
