"""The rigid cables' tension solve: the O(n) Woodbury form against the dense n×n solve.

    python -m benchmarks.rigid_solve [--drones 2,4,8,16,24,32] [--rounds 21] [--out FILE.json]

`RigidCable` solves its n×n constraint system through the matrix's structure (the drones'
masses plus a rank-6 term through the load, `docs/theory.md`): one 6×6 solve by 3×3
blocks. `DenseRigidCable` below is the form it replaced: the matrix assembled by
`jax.jacfwd` of the (affine) constraint residual and solved by `jnp.linalg.solve` (LAPACK
LU). Both run in this process, on the suite's scaling problem (`ring(n)` at hover, RK4 dt
1 ms over 0.25 s), compiled first and then timed round-robin
(`benchmarks.suite.time_interleaved`). Reported per n: the median ms of both, their
ratio, and the largest tension difference at the two saved times (0 and 0.25 s).
"""

import argparse
import json

import jax
import jax.numpy as jnp

from benchmarks import suite
from udeslung import SlungLoadSystem, SolverConfig, hover, simulate
from udeslung.cables import CableForces, RigidCable
from udeslung.cables.rigid import _cable_geometry, constraint_residual
from udeslung.presets import ring


class DenseRigidCable(RigidCable):
    """`RigidCable` with its system assembled by `jax.jacfwd` and solved by LU (O(n³))."""

    def __call__(self, t, state, params, ext):
        _, _, length, q = _cable_geometry(params, state)
        residual = lambda tension: constraint_residual(params, state, ext, self.alpha, tension)
        zero = jnp.zeros_like(length)
        tension = jnp.linalg.solve(jax.jacfwd(residual)(zero), -residual(zero))
        on_drone = tension[:, None] * q
        return CableForces(on_drone=on_drone, on_load=-on_drone, tension=tension)


def run(drones=(2, 4, 8, 16, 24, 32), rounds: int = 21, duration: float = 0.25) -> dict:
    ts = jnp.asarray([0.0, duration])
    solver = SolverConfig(method="rk4", dt=1e-3)
    keys, fns = [], []
    for n in drones:
        params = ring(int(n))
        s0, inputs, _ = hover(params, elastic=False)
        for name, cable in (("woodbury", RigidCable()), ("dense", DenseRigidCable())):
            system = SlungLoadSystem(params=params, cable=cable, inputs=inputs)
            keys.append((int(n), name))
            fns.append(lambda system=system, s0=s0: simulate(system, s0, ts, solver))
    timings, sols = suite.time_interleaved(fns, rounds)
    by = {k: (tm, sol) for k, tm, sol in zip(keys, timings, sols, strict=True)}
    rows = []
    for n in drones:
        (tw, sw), (td, sd) = by[int(n), "woodbury"], by[int(n), "dense"]
        rows.append({
            "n": int(n),
            "woodbury": tw.as_dict("ms"),
            "dense": td.as_dict("ms"),
            "dense_over_woodbury": td.median / tw.median,
            "max_tension_diff_N": float(jnp.max(jnp.abs(sw.cable.tension - sd.cable.tension))),
            "max_tension_N": float(jnp.max(jnp.abs(sd.cable.tension))),
            "success": bool(sw.success) and bool(sd.success),
        })
    ns = [r["n"] for r in rows if r["n"] >= 4]
    fit = {name: suite.fit_exponent(ns, [r[name]["median_ms"] for r in rows if r["n"] >= 4])
           for name in ("woodbury", "dense")} if len(ns) >= 2 else {}
    return {"machine": suite.machine_info(), "duration_s": duration, "rounds": rounds,
            "solver": "rk4 dt=1e-3", "rows": rows, "exponents_n_ge_4": fit}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drones", default="2,4,8,16,24,32", help="comma list of drone counts >= 2")
    ap.add_argument("--rounds", type=int, default=21)
    ap.add_argument("--out", help="JSON results file")
    a = ap.parse_args(argv)
    drones = tuple(int(x) for x in a.drones.split(","))
    if min(drones) < 2 or a.rounds < 1:
        ap.error(f"--drones: counts >= 2 and --rounds >= 1, got {a.drones!r}, {a.rounds}")
    res = run(drones, a.rounds)
    for r in res["rows"]:
        print(f"n = {r['n']:3d}: woodbury {r['woodbury']['median_ms']:.2f} ms, dense "
              f"{r['dense']['median_ms']:.2f} ms, dense/woodbury {r['dense_over_woodbury']:.1f}x, "
              f"max |dT| {r['max_tension_diff_N']:.1e} N of {r['max_tension_N']:.2f} N")
    print("exponents (n >= 4):", ", ".join(f"{k} {v:.2f}" for k, v in res["exponents_n_ge_4"].items()))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(suite._jsonable(res), f, indent=1)
        print("wrote", a.out)


if __name__ == "__main__":
    main()
