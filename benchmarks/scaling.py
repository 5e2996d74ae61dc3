"""Section `scaling`: cost per simulated second against the number of drones and of beads.

RK4 (dt 1 ms) at hover: `ring(n)` with elastic, rigid and UDE cables against the number
of drones n, and the seed preset with `LumpedCable` against the beads per cable (0 beads
is `ElasticCable`), with the fitted exponents (`fit_exponent`: log-log least squares
over the points with n ≥ 4, or N ≥ 4 beads, where per-call overheads no longer
dominate). All points are compiled first, each inside a compiled program, then timed
round-robin (`time_interleaved`), so that the machine's slow spells do not bend the
fitted slopes.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from udeslung.dynamics import SlungLoadSystem
from udeslung.solve import SolverConfig, simulate

from ._timing import fit_exponent, time_interleaved
from .config import BenchConfig


def _scaling_points(cases, duration, repeats, burst) -> list[dict]:
    """RK4 (dt 1 ms) over `duration` s for every `(system, state0)`, timed round-robin
    inside a compiled program (`simulate` jitted with the final load position, step
    count and success flag as its only outputs), so that the per-call dispatch of a
    whole `Solution`, the same at every size, does not flatten the fitted slopes."""
    ts = jnp.asarray([0.0, duration])
    solver = SolverConfig(method="rk4", dt=1e-3)

    @eqx.filter_jit
    def run(system, s0):
        sol = simulate(system, s0, ts, solver)
        return sol.states.load.pos[-1], sol.num_steps, sol.success

    fns = [lambda system=system, s0=s0: run(system, s0) for system, s0 in cases]
    timings, outs = time_interleaved(fns, repeats, burst)
    return [
        {
            **tm.as_dict("ms"),
            "cost_per_simulated_s": tm.median / duration,
            "us_per_step": 1e6 * tm.median / int(steps),
            "success": bool(ok),
        }
        for tm, (_, steps, ok) in zip(timings, outs, strict=True)
    ]


def _ude_scaling_model(n_features: int = 9, seed: int = 0):
    """The paper-sized network (20 tanh) with the structured elastic head, near-zero
    last layer: costs what a UDE costs and stays at hover."""
    from udeslung.ude import ModelSpec, Normalisation, TensionNetwork

    spec = ModelSpec(output="structured", physics="elastic", final_init=0.01)
    return TensionNetwork(spec, Normalisation.identity(n_features, 1.0), key=jax.random.PRNGKey(seed))


def bench_scaling(cfg: BenchConfig, progress=print) -> dict:
    """The section's JSON-ready dict: `drones` (per n, a row per cable model), `beads` (a
    row per bead count), `drone_exponents` (per model), `bead_exponent`, and the timing
    plan: `cfg.repeats` rounds of 5 calls of every point (`rounds`, `burst`)."""
    from udeslung.cables import ElasticCable, RigidCable
    from udeslung.cables.lumped import LumpedCable, rk4_bead_mass_floor
    from udeslung.scenarios import hover, lumped_hover
    from udeslung.system.presets import ring, seed

    dur = cfg.scaling_duration
    out: dict = {"duration_s": dur, "drones": [], "beads": []}
    ude = _ude_scaling_model()
    models = (("elastic", ElasticCable(), True), ("rigid", RigidCable(), False), ("ude", ude, True))
    keys, cases = [], []
    for n in cfg.drones:
        params = ring(int(n))
        for name, cable, elastic in models:
            s0, inputs, _ = hover(params, elastic=elastic)
            keys.append(("drones", int(n), name))
            cases.append((SlungLoadSystem(params=params, cable=cable, inputs=inputs), s0))
    params = seed()
    for nb in cfg.beads:
        nb = int(nb)
        if nb == 0:
            s0, inputs, _ = hover(params, elastic=True)
            cable = ElasticCable()
        else:
            cable = LumpedCable(beads=nb, min_bead_mass=rk4_bead_mass_floor(params, nb, 1e-3))
            s0, inputs, _, _ = lumped_hover(params, cable)
        keys.append(("beads", nb, None))
        cases.append((SlungLoadSystem(params=params, cable=cable, inputs=inputs), s0))
    rounds, burst = cfg.repeats, 5
    progress(f"scaling: {len(cases)} systems, timed round-robin ({rounds} rounds of {burst} calls)")
    points = dict(zip(keys, _scaling_points(cases, dur, rounds, burst), strict=True))
    out["rounds"], out["burst"] = rounds, burst
    for n in cfg.drones:
        row = {"n": int(n), **{name: points["drones", int(n), name] for name, _, _ in models}}
        out["drones"].append(row)
        progress(
            f"scaling: n = {n}: "
            + ", ".join(f"{k} {row[k]['us_per_step']:.1f} us/step" for k in ("elastic", "rigid", "ude"))
        )
    fits = {}
    for name, _, _ in models:
        pts = [(r["n"], r[name]["cost_per_simulated_s"]) for r in out["drones"]]
        big = [p for p in pts if p[0] >= 4]
        use = big if len(big) >= 2 else pts
        if len(use) >= 2:
            fits[name] = fit_exponent(*zip(*use, strict=True))
    out["drone_exponents"] = fits
    for nb in cfg.beads:
        row = {"beads": int(nb), **points["beads", int(nb), None]}
        out["beads"].append(row)
        progress(f"scaling: {int(nb)} beads: {row['us_per_step']:.1f} us/step")
    pts = [(r["beads"], r["cost_per_simulated_s"]) for r in out["beads"] if r["beads"] >= 4]
    if len(pts) < 2:
        pts = [(r["beads"], r["cost_per_simulated_s"]) for r in out["beads"] if r["beads"] >= 1]
    out["bead_exponent"] = fit_exponent(*zip(*pts, strict=True)) if len(pts) >= 2 else None
    return out
