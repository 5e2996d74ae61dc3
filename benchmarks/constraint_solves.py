"""The inextensible cables' constraint solves: structured (O(n), O(n N)) against dense.

    python -m benchmarks.constraint_solves [--drones 2,4,8,16,24,32] [--beads 1,2,4,8,16]
                                           [--rounds 7] [--out FILE.json]

`RigidCable` and `RigidChainCable` solve their constraint systems through the matrices'
structure (`docs/theory.md`, `docs/cables.md`): the drones' and beads' masses (diagonal,
tridiagonal along a chain) plus a rank-6 term through the load, one 6×6 solve by 3×3
blocks, no LAPACK call. The `Dense*` models below are the dense alternative, kept here
for the comparison: the matrix assembled by `jax.jacfwd` of the (affine) constraint
residual and solved by `jnp.linalg.solve` (LAPACK LU, O(k³) for k unknowns).

Both run in this process, each `simulate` inside a compiled program (the drone-end
forces and the success flag its only outputs), compiled first, then timed round-robin,
`--rounds` rounds of 5 calls (`benchmarks._timing.time_interleaved`), RK4 dt 1 ms over 0.25 s:

- rigid cables: the suite's scaling problem, `ring(n)` at hover;
- link chains: the seed preset (3 drones, cable mass 0.1 kg) with N beads per cable,
  every chain hanging straight up at rest at hover thrust
  (`udeslung.cables.chain.hanging_chains`).

Reported per size: the median ms of both, their ratio, and the largest difference of the
solved forces at the two saved times (0 and 0.25 s).
"""

import argparse
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import udeslung
from benchmarks._timing import fit_exponent, jsonable, machine_info, time_interleaved
from udeslung import SlungLoadSystem, SolverConfig, hover, simulate
from udeslung.cables import CableForces, RigidCable, RigidChainCable
from udeslung.cables.chain import ChainSolution, _accelerations, _chain, _forces
from udeslung.cables.rigid import cable_geometry, constraint_residual
from udeslung.scenarios import hanging_chains
from udeslung.system.presets import ring, seed


def _dense(residual, shape):
    """Solution (shape) of the affine `residual(x) = 0`, its matrix by `jacfwd`, LU."""
    flat = lambda x: residual(x.reshape(shape)).reshape(-1)
    zero = jnp.zeros(int(np.prod(shape)))
    return jnp.linalg.solve(jax.jacfwd(flat)(zero), -flat(zero)).reshape(shape)


class DenseRigidCable(RigidCable):
    """`RigidCable` with its n×n system assembled and solved densely."""

    def __call__(self, t, state, params, ext):
        _, _, length, q = cable_geometry(params, state)
        tension = _dense(lambda x: constraint_residual(params, state, ext, self.alpha, x), length.shape)
        on_drone = tension[:, None] * q
        return CableForces(on_drone=on_drone, on_load=-on_drone, tension=tension)


class DenseRigidChainCable(RigidChainCable):
    """`RigidChainCable` with its n(N+1) × n(N+1) system assembled and solved densely."""

    def solve(self, state, params, ext):
        ch = _chain(self, state, params)
        f = _dense(lambda x: self.link_residual(state, params, ext, x), ch.rest.shape)
        on_drone, _, on_load = _forces(ch, f)
        _, bead_acc, _ = _accelerations(ch, params, state, ext, f)
        return ChainSolution(segment=f, on_drone=on_drone, on_load=on_load, bead_acc=bead_acc)


def run(drones=(2, 4, 8, 16, 24, 32), beads=(1, 2, 4, 8, 16), rounds: int = 7,
        duration: float = 0.25) -> dict:
    ts = jnp.asarray([0.0, duration])
    solver = SolverConfig(method="rk4", dt=1e-3)
    keys, fns = [], []
    for n in drones:
        params = ring(int(n))
        s0, inputs, _ = hover(params, elastic=False)
        for name, cable in (("structured", RigidCable()), ("dense", DenseRigidCable())):
            keys.append(("rigid", int(n), name))
            fns.append((SlungLoadSystem(params=params, cable=cable, inputs=inputs), s0))
    params = seed()
    for nb in beads:
        s0, inputs = hanging_chains(params, int(nb))
        for name, cable in (("structured", RigidChainCable(beads=int(nb))),
                            ("dense", DenseRigidChainCable(beads=int(nb)))):
            keys.append(("chain", int(nb), name))
            fns.append((SlungLoadSystem(params=params, cable=cable, inputs=inputs), s0))
    @eqx.filter_jit
    def run(system, s0):
        sol = simulate(system, s0, ts, solver)
        return sol.cable.on_drone, sol.success

    calls = [lambda system=system, s0=s0: run(system, s0) for system, s0 in fns]
    timings, outs = time_interleaved(calls, rounds, burst=5)
    by = {k: (tm, out) for k, tm, out in zip(keys, timings, outs, strict=True)}
    out = {"machine": machine_info(), "duration_s": duration, "rounds": rounds,
           "solver": "rk4 dt=1e-3", "rigid": [], "chain": [], "exponents_n_ge_4": {}}
    for model, sizes, size_key in (("rigid", drones, "n"), ("chain", beads, "beads")):
        for k in sizes:
            (ts_, (fs, oks)), (td, (fd, okd)) = by[model, int(k), "structured"], by[model, int(k), "dense"]
            out[model].append({
                size_key: int(k),
                "structured": ts_.as_dict("ms"),
                "dense": td.as_dict("ms"),
                "dense_over_structured": td.median / ts_.median,
                "max_force_diff_N": float(jnp.max(jnp.abs(fs - fd))),
                "max_force_N": float(jnp.max(jnp.abs(fd))),
                "success": bool(oks) and bool(okd),
            })
    rows = [r for r in out["rigid"] if r["n"] >= 4]
    if len(rows) >= 2:
        out["exponents_n_ge_4"] = {
            name: fit_exponent([r["n"] for r in rows], [r[name]["median_ms"] for r in rows])
            for name in ("structured", "dense")}
    return out


def _ints(spec, name, low):
    try:
        v = tuple(int(x) for x in spec.split(","))
    except ValueError:
        v = ()
    if not v or min(v) < low:
        raise SystemExit(f"--{name}: a comma list of integers >= {low}, got {spec!r}")
    return v


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", default="2,4,8,16,24,32", help="rigid cables: drone counts >= 2")
    ap.add_argument("--beads", default="1,2,4,8,16", help="link chains: beads per cable >= 1")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--out", help="JSON results file")
    a = ap.parse_args(argv)
    udeslung.configure()  # before any JAX computation: the XLA:CPU settings the suite runs with
    if a.rounds < 1:
        raise SystemExit(f"--rounds: >= 1, got {a.rounds}")
    res = run(_ints(a.drones, "drones", 2), _ints(a.beads, "beads", 1), a.rounds)
    for model, key in (("rigid", "n"), ("chain", "beads")):
        for r in res[model]:
            print(f"{model} {key} = {r[key]:3d}: structured {r['structured']['median_ms']:.2f} ms, dense "
                  f"{r['dense']['median_ms']:.2f} ms, dense/structured {r['dense_over_structured']:.1f}x, "
                  f"max |dF| {r['max_force_diff_N']:.1e} N of {r['max_force_N']:.2f} N")
    print("rigid exponents (n >= 4):",
          ", ".join(f"{k} {v:.2f}" for k, v in res["exponents_n_ge_4"].items()))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(jsonable(res), f, indent=1)
        print("wrote", a.out)


if __name__ == "__main__":
    main()
