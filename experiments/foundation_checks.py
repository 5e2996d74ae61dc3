"""The physics figures of the foundation checks, printed as JSON.

    python experiments/foundation_checks.py [--out FILE.json]

- energy and momentum drift over 5 s without gravity and thrust (rigid and elastic
  cables, the spinning system of tests/test_dynamics.py), Tsit5 at rtol = atol = 1e-12;
- rigid cable-length error over 5 s of a swinging motion (seed preset);
- hover drift over 5 s for n = 2, 3, 4, 6;
- the RK4 convergence slope (fit of log error against log dt).
"""

import argparse
import json
import os
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import udeslung as u

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "tests"))
from test_dynamics import TIGHT, spinning_state, swinging  # noqa: E402


def conservation(model):
    params = u.presets.ring(3, g=0.0, cable_damping=0.0, cable_ea=5.0e3)
    state = spinning_state(params)
    cable = u.RigidCable() if model == "rigid" else u.ElasticCable()
    if model == "elastic":
        r = jnp.linalg.norm(state.drones.pos[:, :2], axis=-1)
        stretch = params.drone_mass * 9.0 * r * params.cable_length / params.cable_ea
        radial = state.drones.pos * jnp.array([[1.0, 1.0, 0.0]]) / r[:, None]
        state = eqx.tree_at(lambda s: s.drones.pos, state, state.drones.pos + stretch[:, None] * radial)
    zero = u.ConstantInputs(thrust=jnp.zeros(3), moment=jnp.zeros((3, 3)))
    ts = jnp.linspace(0.0, 5.0, 51)
    sol = u.simulate(u.SlungLoadSystem(params=params, cable=cable, inputs=zero), state, ts, TIGHT)
    sol.raise_if_failed()
    states = [jax.tree_util.tree_map(lambda x, i=i: x[i], sol.states) for i in range(len(ts))]
    e = np.array([u.kinetic_energy(params, s) + cable.potential_energy(params, s) for s in states])
    lin, ang = (np.array(x) for x in zip(*[u.momenta(params, s) for s in states], strict=True))
    return {"energy_rel_drift": float(np.max(np.abs(e / e[0] - 1))),
            "linear_momentum_drift": float(np.max(np.abs(lin - lin[0]))),
            "angular_momentum_rel_drift": float(np.max(np.abs(ang - ang[0])) / np.abs(ang[0]).max()),
            "min_tension_N": float(jnp.min(sol.cable.tension))}


def rigid_length():
    params = u.presets.seed()
    state, inputs = swinging(params)
    sol = u.simulate(u.SlungLoadSystem(params=params, cable=u.RigidCable(), inputs=inputs), state,
                     jnp.linspace(0.0, 5.0, 501), TIGHT)
    p, _ = jax.vmap(u.attachment_points, in_axes=(None, 0))(params, sol.states.load)
    return float(jnp.max(jnp.abs(jnp.linalg.norm(sol.states.drones.pos - p, axis=-1) - 1.0)))


def hover_drift():
    out = {}
    for n in (2, 3, 4, 6):
        for name, cable in (("rigid", u.RigidCable()), ("elastic", u.ElasticCable())):
            params = u.presets.ring(n)
            state, inputs, _ = u.hover(params, elastic=name == "elastic")
            sol = u.simulate(u.SlungLoadSystem(params=params, cable=cable, inputs=inputs), state,
                             jnp.linspace(0.0, 5.0, 11), u.SolverConfig(rtol=1e-10, atol=1e-12))
            out[f"n{n}_{name}"] = float(max(jnp.max(jnp.abs(sol.states.drones.pos - state.drones.pos[None])),
                                            jnp.max(jnp.abs(sol.states.load.pos - state.load.pos[None]))))
    return out


def rk4_slope():
    params = u.presets.seed()
    state, inputs = swinging(params)
    system = u.SlungLoadSystem(params=params, cable=u.RigidCable(), inputs=inputs)
    flat = lambda s: jnp.concatenate([x[-1].ravel() for x in jax.tree_util.tree_leaves(s)])
    ref = flat(u.simulate(system, state, jnp.array([0.0, 1.0]),
                          u.SolverConfig(method="dopri8", rtol=1e-13, atol=1e-13)).states)

    def end(steps):  # RK4 with `steps` equal steps over 1 s
        sol = u.simulate(system, state, jnp.array([0.0, 1.0]), u.SolverConfig(method="rk4", dt=1 / steps),
                         substeps=steps)
        return flat(sol.states)

    dts = np.array([1 / 25, 1 / 50, 1 / 100, 1 / 200])
    errs = np.array([float(jnp.max(jnp.abs(end(int(round(1 / dt))) - ref))) for dt in dts])
    return {"dts": dts.tolist(), "errors": errs.tolist(),
            "slope": float(np.polyfit(np.log(dts), np.log(errs), 1)[0])}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    args = ap.parse_args()
    res = {"conservation_rigid": conservation("rigid"), "conservation_elastic": conservation("elastic"),
           "rigid_length_error_m": rigid_length(), "hover_drift_m": hover_drift(), "rk4": rk4_slope()}
    print(json.dumps(res, indent=2))
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
