"""Section `forward`: one solve of the paper's 2.5 s circle, against SciPy and against its floors.

The forward problem (`problems.paper_problem`: the paper's tension network embedded as
the cable model) solved by `simulate` with Tsit5 (rtol 1e-6) and RK4 (dt 1e-3 and the
paper's 0.1 s), and by the kernel's scan RK4 (`SolverConfig(loop="scan")`), each
against an rtol 1e-11 reference; the Tsit5 solve inside one compiled program (what a
`simulate` call adds) and with the network's layers as matrix products. Against it:

- the same model written in NumPy (`problems.NumpyPaperModel`) and integrated by
  `scipy.integrate.solve_ivp` (RK45, same tolerances), checked to give the same
  right-hand side and trajectory (reported as missing without SciPy);
- the per-step cost of diffrax's RK4 against the scan RK4 of the same vector field,
  and the cost of one vector-field evaluation inside a compiled loop (the floor);
- diffrax's own Tsit5 machinery for the same steps on a trivial vector field.
"""

import statistics
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from udeslung.dynamics import SlungLoadSystem, vector_field
from udeslung.solve import SolverConfig, flat_term, integrate, simulate
from udeslung.system.state import SystemState

from ._timing import feed_loop, time_call
from .config import BenchConfig
from .problems import NumpyPaperModel, PaperProblem, elementwise_layers, scipy_solve_ivp


def scan_rk4(system: SlungLoadSystem, state0: SystemState, t0, dt: float, intervals: int, per: int):
    """Classical RK4 by the kernel's scan RK4 (`SolverConfig(loop="scan")`), without
    `simulate`'s force evaluation at the saved times: `intervals` saves of `per`
    steps of `dt` s each. Returns the states at `t0 + k·per·dt`, k = 1 … intervals."""
    ts = t0 + dt * per * jnp.arange(intervals + 1, dtype=float)
    out = integrate(vector_field, state0, ts, SolverConfig(method="rk4", dt=dt, loop="scan"), system,
                    substeps=per)
    return jax.tree_util.tree_map(lambda x: x[1:], out.ys)


_scan_rk4 = eqx.filter_jit(scan_rk4)


@eqx.filter_jit
def _vf_loop(system, y, k: int):
    """`k` vector-field evaluations in a compiled loop (`feed_loop`) on the flat
    state, as the solves integrate it (`flat_term`)."""
    term, y0, _ = flat_term(vector_field, y)
    return feed_loop(lambda _, t, x: term.vector_field(t, x, system), None, y0,
                     2.5e-3 * jnp.arange(k, dtype=y0.dtype))


def bench_forward(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """The section's JSON-ready dict (see the module docstring): `problem`, `cases`
    (one row per solver), `in_program`, `layers`, `scipy`, `per_step`, `solver_floor`."""
    s0, ts = pp.state0, pp.ts
    # one trajectory: the network's layers elementwise (`TensionNetwork.dense`), the
    # default matrix products timed beside it
    system = elementwise_layers(pp.system)
    out: dict = {
        "problem": dict(pp.problem.info, direct_loss=pp.direct_loss, saved_times=int(ts.shape[0])),
        "cases": [],
    }
    rtol, atol = 1e-6, 1e-8
    solvers = [
        ("tsit5 rtol=1e-6", SolverConfig(rtol=rtol, atol=atol)),
        ("rk4 dt=1e-3", SolverConfig(method="rk4", dt=1e-3)),
        ("rk4 dt=0.1", SolverConfig(method="rk4", dt=0.1)),
    ]
    ref = simulate(system, s0, ts, SolverConfig(rtol=1e-11, atol=1e-13))
    ref.raise_if_failed()
    sols = {}
    for name, solver in solvers:
        # sub-ms calls: more repeats than the other sections, for a stable median
        tm, sol = time_call(lambda solver=solver: simulate(system, s0, ts, solver), 8 * cfg.repeats)
        sol.raise_if_failed()
        steps = int(sol.num_steps)
        sols[name] = sol
        dev = float(jnp.max(jnp.abs(sol.states.load.pos - ref.states.load.pos)))
        out["cases"].append(
            {
                "solver": name,
                **tm.as_dict("ms"),
                "steps": steps,
                "us_per_step": 1e6 * tm.median / steps,
                "load_pos_error_vs_tight_m": dev,
            }
        )
        progress(f"forward: {name}: {1e3 * tm.median:.3f} ms, {steps} steps, compile {tm.compile:.1f} s")
    jax_tsit5 = out["cases"][0]["median_ms"] / 1e3
    # the same solve inside one compiled program that returns only the load's positions:
    # what a call of `simulate` adds is its dispatch, the arrays in and out
    inner = jax.jit(lambda s: simulate(system, s, ts, solvers[0][1]).states.load.pos)
    tm_in, _ = time_call(lambda: inner(s0), 8 * cfg.repeats)
    out["in_program"] = {
        "solver": solvers[0][0],
        "median_ms": 1e3 * tm_in.median,
        "simulate_call_ms": out["cases"][0]["median_ms"],
        "arrays_in": len(jax.tree_util.tree_leaves((system, s0, ts))),
        "arrays_out": len(jax.tree_util.tree_leaves(sols[solvers[0][0]])),
    }
    progress(f"forward: {solvers[0][0]} inside one compiled program: {1e3 * tm_in.median:.3f} ms")
    tm_dot, sol_dot = time_call(lambda: simulate(pp.system, s0, ts, solvers[0][1]), cfg.repeats)
    out["layers"] = {
        "solver": solvers[0][0],
        "elementwise_ms": out["cases"][0]["median_ms"],
        "dot_ms": 1e3 * tm_dot.median,
        "ratio_dot_over_elementwise": tm_dot.median / jax_tsit5,
        "load_pos_diff_m": float(jnp.max(jnp.abs(sol_dot.states.load.pos
                                         - sols[solvers[0][0]].states.load.pos))),
    }
    progress(f"forward: {solvers[0][0]} with the network's layers as matrix products: "
             f"{1e3 * tm_dot.median:.3f} ms ({tm_dot.median / jax_tsit5:.2f}x the elementwise layers)")
    per = int(round(float(ts[1] - ts[0]) / 1e-3))
    scan = SolverConfig(method="rk4", dt=1e-3, loop="scan")
    tm, sol = time_call(lambda: simulate(system, s0, ts, scan, per), cfg.repeats)
    dev = float(jnp.max(jnp.abs(sol.states.load.pos - ref.states.load.pos)))
    out["cases"].append(
        {
            "solver": "rk4 dt=1e-3, scan RK4 (lax.scan)",
            **tm.as_dict("ms"),
            "steps": int(sol.num_steps),
            "us_per_step": 1e6 * tm.median / int(sol.num_steps),
            "load_pos_error_vs_tight_m": dev,
        }
    )
    progress(f"forward: scan RK4 dt=1e-3: {1e3 * tm.median:.3f} ms")

    out["scipy"] = scipy_baseline(cfg, system, s0, ts, ref, sols["tsit5 rtol=1e-6"], jax_tsit5, progress)

    # per-step overhead: diffrax's RK4 against the scan RK4 of the same vector field, without
    # `simulate`'s force evaluation at the saved times
    dt, intervals = 1e-3, int(ts.shape[0]) - 1
    per = int(round(float(ts[1] - ts[0]) / dt))
    tm_scan, ys = time_call(lambda: _scan_rk4(system, s0, ts[0], dt, intervals, per), cfg.repeats)
    d_rk4 = sols["rk4 dt=1e-3"]
    scan_dev = float(jnp.max(jnp.abs(ys.load.pos - d_rk4.states.load.pos[1:])))
    n_steps = intervals * per
    tm_vf, _ = time_call(lambda: _vf_loop(system, s0, 1000), cfg.repeats)
    diffrax_step = out["cases"][1]["median_ms"] / 1e3 / n_steps
    out["per_step"] = {
        # `simulate` with the scan RK4 (the last case above)
        "simulate_fixed_us_per_step": out["cases"][-1]["us_per_step"],
        "dt": dt,
        "steps": n_steps,
        "scan_rk4_ms": 1e3 * tm_scan.median,
        "scan_rk4_compile_s": tm_scan.compile,
        "scan_us_per_step": 1e6 * tm_scan.median / n_steps,
        "diffrax_rk4_us_per_step": 1e6 * diffrax_step,
        "ratio_diffrax_over_scan": diffrax_step * n_steps / tm_scan.median,
        "scan_vs_diffrax_load_pos_diff_m": scan_dev,
        "vector_field_us": 1e6 * tm_vf.median / 1000,
        "rk4_floor_us_per_step": 4e6 * tm_vf.median / 1000,
    }
    progress(
        f"forward: per RK4 step diffrax {1e6 * diffrax_step:.1f} us, scan "
        f"{1e6 * tm_scan.median / n_steps:.1f} us, vector field {1e6 * tm_vf.median / 1000:.2f} us"
    )
    ts5 = out["cases"][0]
    n_state = _state_size(s0)
    h_floor = float(ts[-1] - ts[0]) / ts5["steps"]
    tm_floor, floor_steps = time_call(lambda: _tsit5_floor(n_state, ts, ts5["steps"], h_floor), cfg.repeats)
    out["solver_floor"] = {
        "what": "diffrax Tsit5 + PIDController(rtol 1e-6, atol 1e-8, dtmax = T/steps) + SaveAt(ts) "
                "on dy/dt = -0.3 y of the same state size",
        "steps": int(floor_steps),
        "median_ms": 1e3 * tm_floor.median,
        "us_per_step": 1e6 * tm_floor.median / int(floor_steps),
        "fraction_of_tsit5_solve": 1e3 * tm_floor.median / ts5["median_ms"],
    }
    progress(f"forward: diffrax's own Tsit5 machinery for {int(floor_steps)} steps (trivial vector field): "
             f"{1e3 * tm_floor.median:.3f} ms")
    return out


def scipy_baseline(cfg: BenchConfig, system, s0, ts, ref, tsit5, jax_tsit5: float, progress=print) -> dict:
    """The SciPy baseline: the same model in NumPy (`NumpyPaperModel`) integrated by
    `solve_ivp` (RK45, rtol 1e-6, atol 1e-8) from `s0` over the saved times `ts`, against
    the rtol 1e-11 solution `ref` and the JAX Tsit5 solution `tsit5` (`jax_tsit5` s per
    solve): its wall time (median of `cfg.scipy_repeats`), right-hand-side calls and cost,
    and how closely right-hand side and trajectory agree. `{"missing": why}` without SciPy."""
    solve_ivp = scipy_solve_ivp()
    if solve_ivp is None:
        return {"missing": "scipy is not installed (pip install 'udeslung[test]'): no baseline"}
    rtol, atol = 1e-6, 1e-8
    model = NumpyPaperModel(system)
    y0 = model.flatten_state(s0)
    rhs_np = model(0.37, y0)
    dj = model.flatten_state(vector_field(0.37, s0, system))
    rhs_err = float(np.max(np.abs(rhs_np - dj)) / np.max(np.abs(dj)))
    tts = np.asarray(ts)
    times, res = [], None
    for _ in range(cfg.scipy_repeats):
        t0 = time.perf_counter()
        res = solve_ivp(model, (tts[0], tts[-1]), y0, method="RK45", rtol=rtol, atol=atol, t_eval=tts)
        times.append(time.perf_counter() - t0)
    sp = statistics.median(times)
    load_sp = np.stack([model.unflatten(res.y[:, k])[1][0] for k in range(res.y.shape[1])])
    dev_ref = float(np.max(np.abs(load_sp - np.asarray(ref.states.load.pos))))
    dev_jax = float(np.max(np.abs(load_sp - np.asarray(tsit5.states.load.pos))))
    t_rhs = [time.perf_counter(), None]
    for _ in range(200):
        model(0.37, y0)
    t_rhs[1] = time.perf_counter()
    out = {
        "method": "RK45",
        "rtol": rtol,
        "atol": atol,
        "success": bool(res.success),
        "median_s": sp,
        "min_s": min(times),
        "nfev": int(res.nfev),
        "rhs_us": 1e6 * (t_rhs[1] - t_rhs[0]) / 200,
        "rhs_rel_error_vs_jax": rhs_err,
        "load_pos_diff_vs_tight_m": dev_ref,
        "load_pos_diff_vs_jax_tsit5_m": dev_jax,
        "ratio_scipy_over_jax_tsit5": sp / jax_tsit5,
    }
    progress(
        f"forward: scipy RK45 {sp:.3f} s ({sp / jax_tsit5:.0f}x the JAX Tsit5 solve), "
        f"trajectories differ by {dev_jax:.2e} m"
    )
    return out


def _state_size(state) -> int:
    """Number of scalars in a state PyTree (the flat state's length)."""
    return int(sum(x.size for x in jax.tree_util.tree_leaves(state)))


@eqx.filter_jit
def _tsit5_floor(n: int, ts, steps: int, h: float):
    """What diffrax's adaptive Tsit5 costs without the model: the same state size `n`,
    saved times `ts` and (at least) `steps` steps, on the trivial `ẏ = −0.3 y` (the
    step-size cap `dtmax` forces the step count). Returns the steps taken."""
    solver = SolverConfig(method="tsit5", rtol=1e-6, atol=1e-8, dt=h, dtmax=h, max_steps=4 * steps + 16)
    return integrate(lambda t, y, a: -0.3 * y, jnp.ones(n, dtype=ts.dtype), ts, solver).num_steps
