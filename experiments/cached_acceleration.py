"""Reproduction of the paper's defect: a right-hand side with a cached acceleration.

The paper's UDE fed its tension network the relative acceleration of the cable's
attachment points. That acceleration depends on the tension being predicted, so the
code took it from a preallocated cache holding the acceleration computed by the
*previous call* of the right-hand side — a cache that lives in a mutable structure
around the ODE function, is overwritten on every call, and is never reset between
solves. The loss then depends on the history of calls, not only on the weights:

- the same weights evaluated twice give different losses;
- a 1e-7 change in one weight moves the loss by far more than 1e-7 relative;
- two finite-difference "packages" (different stencils, steps and evaluation
  orders) disagree by percent.

This script builds exactly that (deliberately impure: a Python dict mutated by the
right-hand side, called from a Python-loop Tsit5 with fixed dt = 0.1 s like the
paper's), a variant that resets the cache at the start of every solve (so the loss
is a function of the weights again, but still fed the wrong, one-stage-old
acceleration), and the pure version (the network sees the acceleration the bodies
would have *without* the cable forces, a function of the state and inputs; same
integrator, same network architecture, same data), and measures the three effects.

Physics and network come from the library (`vector_field`, `TensionNetwork`); only
the cache and the Python-side integration loop live here.

    python experiments/cached_acceleration.py --out out/cached_acceleration.json
"""

import argparse
import json
import os
import sys
import time

import diffrax
import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
import optax

import udeslung as u
from udeslung.cables import AbstractCableModel, CableForces
from udeslung.control.flatness import generate_dataset
from udeslung.control.trajectories import Circle
from udeslung.dynamics import external_wrenches, forces_and_accelerations, vector_field
from udeslung.system.kinematics import attachment_acceleration
from udeslung.ude import ModelSpec, TensionNetwork, relative_motion, split, state_error
from udeslung.ude.features import fit_normalisation


class GivenAccelerationCable(AbstractCableModel):
    """The paper's network with its acceleration input supplied from outside
    (`acc`, (n, 3) m/s², load frame): position and velocity inputs from the state."""

    net: TensionNetwork
    acc: jax.Array

    def __call__(self, t, state, params, ext):
        r, v, _ = relative_motion(params, state, ext)
        z = jax.vmap(self.net.mlp)(self.net.norm(jnp.concatenate([r, v, self.acc], axis=-1)))
        on_drone = jnp.einsum("ij,nj->ni", state.load.rot, self.net.norm.force_scale * z)
        return CableForces(on_drone=on_drone, on_load=-on_drone, tension=jnp.linalg.norm(on_drone, axis=-1))


def actual_relative_acceleration(params, state, acc):
    """Relative acceleration drone − attachment point (n, 3), load frame, from the
    bodies' accelerations *with* the cable forces (what the paper's data held)."""
    pdd = attachment_acceleration(params, state.load, acc.load_acc, acc.load_alpha)
    return jnp.einsum("ji,nj->ni", state.load.rot, acc.drone_acc - pdd)


def build(horizon: float, iterations: int, seed: int):
    params = u.get_preset("seed")
    ts = np.arange(0.0, horizon + 0.05, 0.1)
    ds = generate_dataset(params, Circle(radius=2.0, speed=5.0), ts)
    body = lambda pre: u.BodyState(**{k: jnp.asarray(getattr(ds, f"{pre}_{k}"))
                                      for k in ("pos", "vel", "quat", "omega")})
    target = u.SystemState(drones=body("drone"), load=body("load"))
    inputs = u.SampledInputs(ds.t, ds.thrust, ds.moment)
    spec = ModelSpec()
    rms_t = float(np.sqrt(np.mean(np.sum(ds.tension_drone**2, axis=-1))))
    rot_l = u.rotations.quat_to_rot(jnp.asarray(ds.load_quat))
    labels = jnp.einsum("tji,tnj->tni", rot_l, jnp.asarray(ds.tension_drone))  # R_Lᵀ T: load frame

    def ext_of(state, thrust, moment):
        return external_wrenches(params, state, thrust, moment)

    exts = jax.vmap(ext_of)(target, jnp.asarray(ds.thrust), jnp.asarray(ds.moment))
    free = jax.vmap(lambda s, e: jnp.concatenate(relative_motion(params, s, e), -1))(target, exts)
    actual = jnp.concatenate([jnp.asarray(ds.extras["rel_pos"]), jnp.asarray(ds.extras["rel_vel"]),
                              jnp.asarray(ds.extras["rel_acc"])], -1)  # (T, n, 9) the paper's inputs
    nets = {}
    for name, x in (("cached", actual), ("pure", free)):
        norm = fit_normalisation(np.asarray(x).reshape(-1, 9), rms_t, use_accel=True, cable_inputs=False)
        theta, static = split(TensionNetwork(spec, norm, key=jax.random.PRNGKey(seed)))

        def direct(th, x=x, static=static):
            net = eqx.combine(th, static)
            z = jax.vmap(jax.vmap(net.mlp))(net.norm(x)) * net.norm.force_scale
            return jnp.mean(jnp.sum((z - labels) ** 2, -1)) / rms_t**2

        opt = optax.adam(1e-2)

        @jax.jit
        def step(th, st, direct=direct, opt=opt):
            val, g = jax.value_and_grad(direct)(th)
            upd, st = opt.update(g, st, th)
            return optax.apply_updates(th, upd), st, val

        st = opt.init(theta)
        for _ in range(iterations):
            theta, st, val = step(theta, st)
        nets[name] = (theta, static, float(direct(theta)))
    return params, ds, target, inputs, nets


def make_integrator(dt: float):
    """Tsit5 with a fixed step (adaptive off), as the paper ran it; a Python loop
    calling `rhs(t, y)` stage by stage, in the order a solver calls it (6 calls per
    step: the 7th stage is reused as the next step's first, FSAL)."""
    tab = diffrax.Tsit5.tableau
    c = np.concatenate([[0.0], np.asarray(tab.c)])
    a = [np.asarray(r) for r in tab.a_lower]
    b = np.asarray(tab.b_sol)
    add = lambda y, ks, w: jax.tree_util.tree_map(
        lambda y0, *k: y0 + sum(wi * ki for wi, ki in zip(w, k, strict=True)), y, *ks)

    def solve(rhs, y0, t_save):
        ys, y, t = [y0], y0, float(t_save[0])
        k_first = rhs(t, y)
        for t_next in t_save[1:]:
            while t < t_next - 1e-12:
                h = min(dt, float(t_next) - t)
                ks = [k_first]
                for j, row in enumerate(a):
                    ks.append(rhs(t + c[j + 1] * h, add(y, ks, h * row)))
                y = add(y, ks, h * b)
                k_first = ks[-1]  # first same as last: the last stage is f(t + h, y_new)
                t += h
            ys.append(y)
        return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *ys)

    return solve


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=float, default=1.0, help="s of the circle in the loss (paper: 2.5)")
    ap.add_argument("--iterations", type=int, default=500, help="direct training iterations (Adam 1e-2)")
    ap.add_argument("--weights", type=int, default=12, help="number of weights in the FD comparison")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="out/cached_acceleration.json")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    params, ds, target, inputs, nets = build(args.horizon, args.iterations, args.seed)
    solve = make_integrator(0.1)
    state0 = jax.tree_util.tree_map(lambda x: x[0], target)
    ts = np.asarray(ds.t)

    th_c, static_c, dl_c = nets["cached"]
    th_p, static_p, dl_p = nets["pure"]
    flat_c, unravel_c = jax.flatten_util.ravel_pytree(th_c)
    flat_p, unravel_p = jax.flatten_util.ravel_pytree(th_p)

    @jax.jit
    def rhs_cached_jit(t, y, x, acc_in):
        cable = GivenAccelerationCable(net=eqx.combine(unravel_c(x), static_c), acc=acc_in)
        system = u.SlungLoadSystem(params=params, cable=cable, inputs=inputs)
        _, _, _, acc = forces_and_accelerations(t, y, system)
        return vector_field(t, y, system), actual_relative_acceleration(params, y, acc)

    @jax.jit
    def rhs_pure_jit(t, y, x):
        system = u.SlungLoadSystem(params=params, cable=eqx.combine(unravel_p(x), static_p), inputs=inputs)
        return vector_field(t, y, system)

    cache = {"acc": jnp.zeros((params.n, 3))}  # the paper's preallocated cache: never reset

    def loss_cached(x, reset=False):
        if reset:
            cache["acc"] = jnp.zeros((params.n, 3))

        def rhs(t, y):
            ydot, cache["acc"] = rhs_cached_jit(t, y, x, cache["acc"])  # deliberately impure
            return ydot

        return float(state_error(solve(rhs, state0, ts), target))

    def loss_pure_array(x):
        return state_error(solve(lambda t, y: rhs_pure_jit(t, y, x), state0, ts), target)

    def loss_pure(x):
        return float(loss_pure_array(x))

    out = {"horizon_s": args.horizon, "solver": "Tsit5, fixed dt = 0.1 s (Python loop)",
           "direct_training": {"iterations": args.iterations, "loss_cached_inputs": dl_c,
                               "loss_pure_inputs": dl_p}}
    rng = np.random.default_rng(args.seed)
    variants = (("cached", loss_cached, flat_c),
                ("cached_reset_per_solve", lambda x: loss_cached(x, reset=True), flat_c),
                ("pure", loss_pure, flat_p))
    for name, loss, x in variants:
        x = jnp.asarray(x)
        repeat = [loss(x) for _ in range(3)]
        k = int(np.argmax(np.abs(np.asarray(x))))
        jumps = []
        for kk in [k, *rng.choice(x.shape[0], 4, replace=False).tolist()]:
            base = loss(x)
            moved = loss(x.at[kk].add(1e-7))
            jumps.append({"weight": int(kk), "loss": base, "loss_moved": moved,
                          "relative_change": abs(moved - base) / abs(base)})
        idx = rng.choice(x.shape[0], args.weights, replace=False)
        # forward differences, f(x) once then f(x + h e_i), h = sqrt(eps)·max(1, |x_i|);
        # "package 1": central differences, h = cbrt(eps)·max(1, |x_i|) (FiniteDiff.jl's default);
        # "package 2": 5-point central differences, h = 1e-5 (the best step of the gradcheck sweep)
        eps = np.finfo(np.float64).eps
        f0 = loss(x)
        ga, gb, gc_ = [], [], []
        for i in idx:
            s = max(1.0, abs(float(x[i])))
            h = np.sqrt(eps) * s
            ga.append((loss(x.at[i].add(h)) - f0) / h)
            h = np.cbrt(eps) * s
            gb.append((loss(x.at[i].add(h)) - loss(x.at[i].add(-h))) / (2 * h))
            h = 1e-5
            gc_.append((loss(x.at[i].add(-2 * h)) - 8 * loss(x.at[i].add(-h)) + 8 * loss(x.at[i].add(h))
                        - loss(x.at[i].add(2 * h))) / (12 * h))
        ga, gb, gc_ = map(np.asarray, (ga, gb, gc_))
        rel = lambda p, q: float(np.linalg.norm(p - q) / np.linalg.norm(q))
        per = lambda p, q: np.abs(p - q) / np.maximum(np.abs(q), 1e-300)
        if name == "pure":  # a pure loss can be differentiated: reverse mode through the same loop
            g_ad = np.asarray(jax.grad(loss_pure_array)(x))[idx]
            extra = {"reverse_mode": g_ad.tolist(), "central_vs_reverse_mode": rel(gb, g_ad),
                     "five_point_vs_reverse_mode": rel(gc_, g_ad), "forward_vs_reverse_mode": rel(ga, g_ad)}
        else:
            extra = {}
        out[name] = {
            "loss_repeated_3_times": repeat,
            "repeat_spread_relative": (max(repeat) - min(repeat)) / abs(np.mean(repeat)),
            "jump_1e-7": jumps,
            "fd_weights": idx.tolist(),
            "fd_forward_sqrt_eps": ga.tolist(), "fd_central_cbrt_eps": gb.tolist(),
            "fd_five_point_1e-5": gc_.tolist(),
            "disagreement_forward_vs_central": rel(ga, gb),
            "disagreement_central_vs_five_point": rel(gb, gc_),
            "median_componentwise_disagreement_central_vs_five_point": float(np.median(per(gb, gc_))),
            **extra,
        }
        jump_txt = ", ".join(f"{j['relative_change']:.1e}" for j in jumps)
        print(f"{name}: loss ×3 {repeat}; 1e-7 jumps {jump_txt}; "
              f"FD disagreement fwd/central {rel(ga, gb):.2e}, central/5-point {rel(gb, gc_):.2e}",
              file=sys.stderr, flush=True)
    out["wall_s"] = time.perf_counter() - t0
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=2)
    print(f"wrote {args.out} ({out['wall_s']:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
