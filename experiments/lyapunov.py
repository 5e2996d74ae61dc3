"""Open-loop error growth and the largest Lyapunov exponent of the paper's circle.

The seed preset flies the paper's circle (r = 2 m, 5 m/s, period 2.513 s) open loop,
with rigid cables, from the exact flatness state at t = 0:

1. exact flatness inputs (functions of time): position error against the reference;
2. inputs sampled at dt = 0.1 s (the paper's rate) and interpolated (cubic Hermite,
   and linear): position error against the reference;
3. the linearised flow: the Jacobian Φ(t) = ∂x(t)/∂x(0) of the solution with respect
   to the initial state, by forward-mode autodiff through `simulate`
   (`jax.jacfwd`, diffrax `ForwardMode`), on the constraint-consistent subspace
   (perturbations of the load pose and twist, the cable angles and rates, and the
   drones' attitudes and body rates; see `perturb`). The largest
   singular value σ₁(t) of Φ restricted to that subspace measures the worst-case
   amplification of an initial error; log σ₁(t) / t over the horizon, and the slope of
   log σ₁ against t over the last period, estimate the largest Lyapunov exponent.
4. a nonlinear check: a 1e-7 perturbation along the top singular vector, simulated,
   against the linear prediction σ₁(t) · 1e-7.

Usage: `python experiments/lyapunov.py [--periods P] [--out runs/lyapunov]`
writes `lyapunov.json` (and `lyapunov.png`) under the run folder (never committed).
"""

import argparse
import json
import math
import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import udeslung  # noqa: F401  (float64)
from udeslung import presets
from udeslung.cables import RigidCable
from udeslung.control.flatness import FlatnessMap, sample
from udeslung.control.trajectories import Circle
from udeslung.dynamics import SlungLoadSystem
from udeslung.solve.simulate import simulate
from udeslung.solve.solvers import SolverConfig
from udeslung.system.inputs import SampledInputs
from udeslung.system.rotations import quat_mul, quat_to_rot
from udeslung.system.state import BodyState, SystemState


def perturb(state: SystemState, params, z):
    """A constraint-consistent perturbation of `state` by z (12 + 12n,): load position,
    velocity (world), attitude (body rotation vector), body rate (3 each); then per
    cable a rotation vector (world) of the cable about its attachment point and an
    added cable angular rate (3n each); then drone attitudes (body rotation vectors) and
    body rates (3n each). The load's attitude change moves the drones rigidly with it.
    Cable lengths and length rates stay exact."""
    n = state.drones.pos.shape[0]
    dl_pos, dl_vel, dl_att, dl_w = z[0:3], z[3:6], z[6:9], z[9:12]
    dc_rot, dc_w, dd_att, dd_w = (z[12 + 3 * n * k:12 + 3 * n * (k + 1)].reshape(n, 3) for k in range(4))

    def small_rot(q, v):
        dq = jnp.concatenate([jnp.ones(v.shape[:-1] + (1,)), 0.5 * v], axis=-1)
        q = quat_mul(q, dq)
        return q / jnp.linalg.norm(q, axis=-1, keepdims=True)

    rl = state.load.rot
    load_q = small_rot(state.load.quat, dl_att)
    load = BodyState(pos=state.load.pos + dl_pos, vel=state.load.vel + dl_vel, quat=load_q,
                     omega=state.load.omega + dl_w)
    r_new = load.rot
    rot_delta = r_new @ rl.T
    rho_old = jnp.einsum("ij,nj->ni", rl, params.attach)
    w_old = rl @ state.load.omega
    d = state.drones.pos - state.load.pos[None] - rho_old  # attachment → drone, world
    rel = state.drones.pos - state.load.pos[None]
    res = state.drones.vel - state.load.vel[None] - jnp.cross(w_old[None], rel)  # ⟂ d
    rc = quat_to_rot(small_rot(jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0, 0.0]), (n, 4)), dc_rot))
    turn = jnp.einsum("nij,jk->nik", rc, rot_delta)  # exact rotations: lengths kept
    d_new = jnp.einsum("nij,nj->ni", turn, d)
    rho_new = jnp.einsum("ij,nj->ni", r_new, params.attach)
    w_new = r_new @ load.omega
    drone_pos = load.pos[None] + rho_new + d_new
    drone_vel = (load.vel[None] + jnp.cross(w_new[None], drone_pos - load.pos[None])
                 + jnp.einsum("nij,nj->ni", turn, res) + jnp.cross(dc_w, d_new))
    drones = BodyState(pos=drone_pos, vel=drone_vel, quat=small_rot(state.drones.quat, dd_att),
                       omega=state.drones.omega + dd_w)
    return SystemState(drones=drones, load=load)


def flat(state: SystemState):
    """Positions and velocities of every body (world), stacked: the error measure."""
    return jnp.concatenate([state.load.pos, state.load.vel, state.drones.pos.ravel(),
                            state.drones.vel.ravel()])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=float, default=1.0, help="horizon in circle periods (default 1)")
    ap.add_argument("--out", default="runs/lyapunov", help="run folder")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    params = presets.seed()
    circle = Circle(radius=2.0, speed=5.0)
    fm = FlatnessMap(params, circle)
    period = float(circle.period)
    horizon = args.periods * period
    ts = jnp.linspace(0.0, horizon, int(round(40 * args.periods)) + 1)
    solver = SolverConfig(rtol=1e-10, atol=1e-12)
    ref = sample(fm, ts)
    state0 = eqx.filter_jit(fm.state)(0.0)
    result = {"preset": "seed", "trajectory": "Circle(radius=2, speed=5)", "period_s": period,
              "horizon_s": horizon, "solver": "tsit5 rtol 1e-10 atol 1e-12", "cable": "RigidCable(alpha=10)"}

    def pos_err(sol):
        e_load = np.linalg.norm(np.asarray(sol.states.load.pos - ref.load.pos), axis=-1)
        e_drone = np.max(np.linalg.norm(np.asarray(sol.states.drones.pos - ref.drones.pos), axis=-1), axis=-1)
        return e_load, e_drone

    t0 = time.time()
    system = SlungLoadSystem(params=params, cable=RigidCable(), inputs=fm.inputs())
    exact = simulate(system, state0, ts, solver)
    exact.raise_if_failed()
    e_load, e_drone = pos_err(exact)
    i05 = int(np.argmin(np.abs(np.asarray(ts) - 0.5)))
    result["exact_inputs"] = {"load_err_0.5s_m": float(e_load[i05]), "drone_err_0.5s_m": float(e_drone[i05]),
                              "load_err_end_m": float(e_load[-1]), "drone_err_end_m": float(e_drone[-1])}
    print("exact inputs:", result["exact_inputs"], f"({time.time() - t0:.0f} s)", flush=True)

    ts_data = 0.1 * np.arange(int(math.floor(horizon / 0.1 + 1e-9)) + 1)
    data = sample(fm, ts_data)
    for kind in ("cubic", "linear"):
        inputs = SampledInputs(ts_data, data.drones.thrust, data.drones.moment, kind=kind)
        ts_i = jnp.asarray(ts_data)
        replay = SlungLoadSystem(params=params, cable=RigidCable(), inputs=inputs)
        sol = simulate(replay, state0, ts_i, solver)
        el = np.linalg.norm(np.asarray(sol.states.load.pos - data.load.pos), axis=-1)
        ed = np.max(np.linalg.norm(np.asarray(sol.states.drones.pos - data.drones.pos), axis=-1), axis=-1)
        j05 = int(np.argmin(np.abs(ts_data - 0.5)))
        result[f"sampled_inputs_dt0.1_{kind}"] = {
            "load_err_0.5s_m": float(el[j05]), "drone_err_0.5s_m": float(ed[j05]),
            "load_err_end_m": float(el[-1]), "drone_err_end_m": float(ed[-1]),
            "load_err_series_m": el.tolist(), "t": ts_data.tolist(), "success": bool(sol.success),
            "slack": bool(sol.slack)}
        print(f"sampled inputs ({kind}):", {k: v for k, v in result[f"sampled_inputs_dt0.1_{kind}"].items()
                                           if not isinstance(v, list)}, flush=True)

    n = params.n
    dim = 12 + 12 * n
    fwd = SolverConfig(rtol=1e-10, atol=1e-12, adjoint="forward")

    @eqx.filter_jit
    def flow(z):
        sol = simulate(system, perturb(state0, params, z), ts, fwd)
        return jax.vmap(flat)(sol.states)

    t0 = time.time()
    jac = np.asarray(jax.jacfwd(flow)(jnp.zeros(dim)))  # (T, 6 + 6n, dim)
    print(f"Jacobian of the flow: {jac.shape} ({time.time() - t0:.0f} s)", flush=True)
    sig = np.array([np.linalg.svd(j, compute_uv=False)[0] for j in jac])
    sig0 = sig[0]
    tt = np.asarray(ts)
    growth = sig / sig0
    last = tt >= tt[-1] - min(period, tt[-1] / 2)
    slope = float(np.polyfit(tt[last], np.log(growth[last]), 1)[0])
    result["linearised"] = {
        "sigma1_over_sigma1_0": growth.tolist(), "t": tt.tolist(),
        "lambda_max_mean_per_s": float(np.log(growth[-1]) / tt[-1]),
        "lambda_max_slope_last_period_per_s": slope,
        "amplification_end": float(growth[-1]),
        "powerlaw_exponent_last_period": float(np.polyfit(np.log(tt[last]), np.log(growth[last]), 1)[0]),
        "slope_per_period_per_s": [
            float(np.polyfit(tt[m], np.log(growth[m]), 1)[0])
            for k in range(int(math.ceil(args.periods)))
            if np.sum(m := (tt >= k * period - 1e-9) & (tt <= (k + 1) * period + 1e-9)) >= 3
        ],
    }
    scalars = {k: v for k, v in result["linearised"].items() if not isinstance(v, list)}
    print("linearised:", scalars, flush=True)

    _, _, vt = np.linalg.svd(jac[-1])
    eps = 1e-7
    pert = np.asarray(flow(jnp.asarray(eps * vt[0])))
    base = np.asarray(flow(jnp.zeros(dim)))
    nonlinear = np.linalg.norm(pert - base, axis=-1) / eps
    linear = np.linalg.norm(np.einsum("tij,j->ti", jac, vt[0]), axis=-1)
    result["nonlinear_check"] = {"eps": eps, "ratio_end": float(nonlinear[-1] / linear[-1])}
    print("nonlinear/linear amplification at the end:", result["nonlinear_check"]["ratio_end"], flush=True)

    with open(os.path.join(args.out, "lyapunov.json"), "w") as f:
        json.dump(result, f, indent=1)
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        ax[0].semilogy(tt, np.maximum(e_load, 1e-16), label="exact inputs, load")
        for kind in ("cubic", "linear"):
            r = result[f"sampled_inputs_dt0.1_{kind}"]
            ax[0].semilogy(r["t"], np.maximum(r["load_err_series_m"], 1e-16), label=f"dt 0.1 {kind}, load")
        ax[0].set_xlabel("t (s)")
        ax[0].set_ylabel("position error (m)")
        ax[0].legend()
        ax[1].semilogy(tt, growth)
        ax[1].set_xlabel("t (s)")
        ax[1].set_ylabel("σ₁(Φ(t)) / σ₁(Φ(0))")
        fig.tight_layout()
        fig.savefig(os.path.join(args.out, "lyapunov.png"), dpi=120)
    except Exception as e:  # noqa: BLE001 - the figure is optional
        print("no figure:", e)
    print("wrote", os.path.join(args.out, "lyapunov.json"))


if __name__ == "__main__":
    main()
