"""Section `gradient`: reverse mode against one forward evaluation and central differences.

The loss is the UDE training loss of the forward problem's network
(`udeslung.ude.losses.trajectory_loss`: per-channel scaled errors of the drone and load
positions and velocities at the saved times, the whole record as one window), through
Tsit5 (rtol 1e-6), RK4 (dt 0.01 s, the training solver) through diffrax, and the same
RK4 steps by the scan RK4 (`SolverConfig(loop="scan")`). Its gradient by reverse mode
is timed against one evaluation and against central finite differences (2p
evaluations, vmapped in chunks as the gradient check runs them, and sequential); what
one reverse step costs against one forward step is `pullback_costs`.
"""

import time

import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from udeslung.dynamics import vector_field
from udeslung.gradcheck._fd import _batched_eval
from udeslung.solve import SolverConfig, flat_term, rk4_step

from ._timing import feed_loop, time_call
from .config import BenchConfig
from .problems import PaperProblem, elementwise_layers


def pullback_costs(prob, loops: int = 400, repeats: int = 5) -> dict:
    """What one reverse step costs against one forward step, for the problem's
    network and system on the flat state (`prob` a `udeslung.ude.UDEProblem`): µs per vector-field
    evaluation, per evaluation plus its VJP (the pull-back of a state cotangent to
    the state and the network's arrays, as the reverse pass does), per RK4 step
    (dt 0.01 s) and per RK4 step plus its VJP; each in a compiled loop of `loops`
    iterations feeding the next, at times 2.5 ms apart (`feed_loop`). One
    trajectory, so the network's layers are elementwise, as the losses of this section
    compute them (`LossStatic.dense = "auto"`). Returns µs per call and the ratios."""
    term, y0, _ = flat_term(vector_field, prob.state0)
    th = prob.theta
    ts = 2.5e-3 * jnp.arange(loops, dtype=y0.dtype)

    def f(theta, t, y):
        return term.vector_field(t, y, elementwise_layers(prob.make_system(theta)))

    def step(theta, t, y):
        return rk4_step(lambda tt, yy: f(theta, tt, yy), t, y, 0.01)

    def forward(fn):
        return lambda theta, y: feed_loop(fn, theta, y, ts)

    def pullback(fn):
        def run(theta, y):
            def body(carry, t):
                lam, g = carry
                _, vjp = jax.vjp(lambda a, b: fn(a, t, b), theta, y + 1e-6 * lam)
                gt, gy = vjp(lam)
                return (lam + 1e-6 * gy, jtu.tree_map(jnp.add, g, gt)), None
            return jax.lax.scan(body, (y, jtu.tree_map(jnp.zeros_like, theta)), ts)[0]
        return run

    out = {"loops": loops}
    for name, fn in (("vector_field", f), ("rk4_step", step)):
        tf, _ = time_call(lambda run=jax.jit(forward(fn)): run(th, y0), repeats)
        tb, _ = time_call(lambda run=jax.jit(pullback(fn)): run(th, y0), repeats)
        out[f"{name}_us"] = 1e6 * tf.median / loops
        out[f"{name}_vjp_us"] = 1e6 * tb.median / loops
        out[f"{name}_vjp_over_eval"] = tb.median / tf.median
    return out


def bench_gradient(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """The section's JSON-ready dict: `parameters` (p), `cases` (one row per solver:
    forward, reverse and finite-difference timings, their ratios, the finite differences
    against reverse mode) and `pullback`. RK4 through diffrax stores every step
    (`adjoint_checkpoints` = the step count), as training does; its row also times the
    same gradient storing half the steps, the others recomputed backwards
    (`other_checkpoints`)."""
    from udeslung import gradcheck as gc

    prob = pp.problem
    flat = gc.FlatParams(prob.theta)
    x = flat.x0
    p = flat.size
    out: dict = {"parameters": p, "cases": []}
    steps = prob.num_steps(SolverConfig(method="rk4", dt=0.01))
    rk4 = SolverConfig(method="rk4", dt=0.01, adjoint_checkpoints=steps)
    half = SolverConfig(method="rk4", dt=0.01, adjoint_checkpoints=(steps + 1) // 2)
    for name, solver in (
        ("tsit5 rtol=1e-6", SolverConfig(rtol=1e-6, atol=1e-8)),
        ("rk4 dt=0.01", rk4),
        ("rk4 dt=0.01, lax.scan rollout", SolverConfig(method="rk4", dt=0.01, loop="scan")),
    ):
        loss = prob.loss(solver)
        floss = gc.flat_loss(loss, flat)
        f = jax.jit(floss)
        g = jax.jit(jax.grad(floss))
        tf, val = time_call(lambda f=f: f(x), cfg.repeats)
        tg, grad = time_call(lambda g=g: g(x), cfg.repeats)
        chunk = min(64, 2 * p)
        ev = _batched_eval(gc.flat_loss(loss.for_vmap, flat), chunk)  # as check_gradients vmaps it
        pts, hv = gc.fd_points(x, 1e-6, "central")
        tfd, fvals = time_call(lambda ev=ev, pts=pts: ev(pts), max(1, cfg.repeats // 2))
        g_fd = np.asarray(gc.fd_combine(fvals, hv, "central"))
        row = {
            "solver": name,
            "loss": float(val),
            "forward": tf.as_dict("ms"),
            "reverse": tg.as_dict("ms"),
            "fd_central_vmapped": {**tfd.as_dict("ms"), "evaluations": 2 * p, "chunk": chunk},
            "ratio_reverse_over_forward": tg.median / tf.median,
            "ratio_fd_vmapped_over_reverse": tfd.median / tg.median,
            "ratio_fd_sequential_estimate_over_reverse": 2 * p * tf.median / tg.median,
            "fd_vs_reverse": gc.compare(g_fd, np.asarray(grad)),
        }
        if solver is rk4:
            # the same gradient storing half the steps (the others recomputed backwards)
            g_all = jax.jit(jax.grad(gc.flat_loss(prob.loss(half), flat)))
            tga, grad_all = time_call(lambda g=g_all: g(x), cfg.repeats)
            row["other_checkpoints"] = {
                "steps": steps,
                "checkpoints": half.adjoint_checkpoints,
                "checkpoints_default": rk4.adjoint_checkpoints,
                "reverse": tga.as_dict("ms"),
                "ratio_reverse_over_forward": tga.median / tf.median,
                "ratio_over_default_reverse": tga.median / tg.median,
                "vs_default_gradient": gc.compare(np.asarray(grad_all), np.asarray(grad)),
            }
        if cfg.fd_sequential:
            t0 = time.perf_counter()
            for i in range(2 * p):
                jax.block_until_ready(f(pts[i]))
            row["fd_central_sequential_ms"] = 1e3 * (time.perf_counter() - t0)
            row["ratio_fd_sequential_over_reverse"] = row["fd_central_sequential_ms"] / 1e3 / tg.median
        out["cases"].append(row)
        progress(
            f"gradient: {name}: forward {1e3 * tf.median:.2f} ms, reverse {1e3 * tg.median:.2f} ms "
            f"({tg.median / tf.median:.1f}x), central FD (vmapped) {1e3 * tfd.median:.0f} ms"
        )
    out["pullback"] = pullback_costs(prob, loops=cfg.pullback_loops, repeats=cfg.repeats)
    pb = out["pullback"]
    progress(f"gradient: vector field {pb['vector_field_us']:.1f} us, with its VJP "
             f"{pb['vector_field_vjp_us']:.1f} us; RK4 step {pb['rk4_step_us']:.1f} us, with its VJP "
             f"{pb['rk4_step_vjp_us']:.1f} us")
    return out
