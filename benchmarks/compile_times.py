"""Section `compile`: compile times, and the calls that must not recompile.

Compile times (fresh functions, lower + compile) of `simulate`, of a reverse gradient
(tracing and lowering apart from XLA's compile), of the UDE train step and of a small
gradient check; two in-process A/Bs of what acts on them (the vector field as a nested
jit against a plain function, `nested_jit_compile`; XLA:CPU's kernel emitters,
`emitter_ab`); and backend-compile counts (`CompileCounter`) for repeated calls that
must not recompile (new parameter values, new initial state, new saved-time values)
against those that must (new shapes, a new static solver setting).
"""

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from udeslung.dynamics import vector_field
from udeslung.solve import SolverConfig, integrate, simulate
from udeslung.ude import paper_ude_problem

from ._timing import CompileCounter, time_call
from .config import BenchConfig
from .problems import PaperProblem, paper_training_data


def bench_compile(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """The section's JSON-ready dict: compile and wall times in seconds (keys ending in
    `_s`; the train step's run time in ms), `nested_jit`, `cpu_emitters` (None off CPU),
    and `recompilation`: one row per repeated `simulate` call with its backend-compile
    count."""
    from udeslung import gradcheck as gc
    from udeslung.solve.simulate import _simulate

    out: dict = {}
    system, s0, ts = pp.system, pp.state0, pp.ts
    solver = SolverConfig(rtol=1e-6, atol=1e-8)

    for name, sv in (("simulate tsit5", solver), ("simulate rk4", SolverConfig(method="rk4", dt=1e-3))):
        f = eqx.filter_jit(lambda s, y, t, sv=sv: _simulate(s, y, t, sv))
        t0 = time.perf_counter()
        f.lower(system, s0, ts).compile()
        out[name + " compile_s"] = time.perf_counter() - t0
    flat = gc.FlatParams(pp.problem.theta)
    floss = gc.flat_loss(pp.problem.loss(SolverConfig(method="rk4", dt=0.01)), flat)
    t0 = time.perf_counter()
    lowered = jax.jit(jax.grad(floss)).lower(flat.x0)
    t1 = time.perf_counter()
    lowered.compile()
    t2 = time.perf_counter()
    out["reverse gradient (rk4 dt=0.01, 2.5 s) compile_s"] = t2 - t0
    out["reverse gradient: trace + lower_s"] = t1 - t0
    out["reverse gradient: XLA compile_s"] = t2 - t1
    out["nested_jit"] = nested_jit_compile(pp)
    out["cpu_emitters"] = emitter_ab(lowered, flat.x0, repeats=max(3, cfg.repeats))

    out.update(train_step_compile())

    small = paper_ude_problem(horizon=0.3)
    loss = small.loss(SolverConfig(method="rk4", dt=0.01))
    t0 = time.perf_counter()
    res = gc.check_gradients(
        small.theta,
        methods=[gc.ADMethod("reverse", loss)],
        fd_loss=loss,
        reference_loss=loss,
        steps=(1e-5,),
        dtypes=("float64",),
        richardson_levels=3,
        repeats=1,
    )
    out["gradcheck (0.3 s problem, 1 method, 1 FD step) wall_s"] = time.perf_counter() - t0
    out["gradcheck reference gradient compile_s"] = res["reference"].get("compile_s")

    # recompilation
    theta2 = jtu.tree_map(lambda x: x * 1.01, pp.problem.theta)
    sys2 = pp.problem.make_system(theta2)
    s0b = eqx.tree_at(lambda s: s.load.pos, s0, s0.load.pos + 0.01)
    jax.block_until_ready(simulate(system, s0, ts, solver))
    checks = []
    # every argument is built before counting: eager array arithmetic compiles too
    ts_scaled, ts_short = jax.block_until_ready((ts * 0.9, ts[:-1]))
    systems = [
        pp.problem.make_system(jtu.tree_map(lambda x, k=k: x * (1 + 1e-3 * k), pp.problem.theta))
        for k in range(10)
    ]
    jax.block_until_ready(systems)
    for what, fn in (
        ("new network parameters", lambda: simulate(sys2, s0, ts, solver)),
        ("new initial state", lambda: simulate(system, s0b, ts, solver)),
        ("new saved-time values (same count)", lambda: simulate(system, s0, ts_scaled, solver)),
        (
            "10 calls in a Python loop, new parameters each",
            lambda: [simulate(sy, s0, ts, solver) for sy in systems],
        ),
        ("new number of saved times (new shape)", lambda: simulate(system, s0, ts_short, solver)),
        (
            "new rtol (static solver setting)",
            lambda: simulate(system, s0, ts, SolverConfig(rtol=2e-6, atol=1e-8)),
        ),
    ):
        with CompileCounter() as c:
            jax.block_until_ready(fn())
        checks.append({"call": what, "backend_compiles": c.count})
    out["recompilation"] = checks
    progress("compile: " + ", ".join(f"{k} {v:.1f}" for k, v in out.items() if isinstance(v, float)))
    return out


def nested_jit_compile(pp: PaperProblem, horizon: float = 1.0, dt: float = 0.01) -> dict:
    """Trace + lower and XLA-compile times of one reverse pass, with the vector field
    as a nested jit (`flat_term`'s default) and as a plain function (`jit=False`),
    in this process, the nested jit first (so it pays any first-use costs); the
    gradients must agree bit for bit. The loss: the paper network's RK4 solve over
    `horizon` s from the circle's first state, mean squared load-position error (m²)
    against the trained network's trajectory at every step, every step stored for the
    reverse pass."""
    from udeslung.gradcheck import FlatParams

    prob = pp.problem
    n = int(round(horizon / dt))
    ref = simulate(pp.system, pp.state0, jnp.linspace(0.0, horizon, n + 1),
                   SolverConfig(method="rk4", dt=dt)).states.load.pos
    flat = FlatParams(prob.theta)
    out = {"horizon_s": horizon, "steps": n}
    grads = {}
    for jit in (True, False):

        def loss(x, jit=jit):
            out = integrate(vector_field, pp.state0, jnp.linspace(0.0, horizon, n + 1),
                            SolverConfig(method="rk4", dt=dt), prob.make_system(flat.unravel(x)),
                            substeps=1, save_steps=True, nested_jit=jit)
            return jnp.mean((out.ys.load.pos - ref) ** 2)

        t0 = time.perf_counter()
        lowered = jax.jit(jax.grad(loss)).lower(flat.x0)
        t1 = time.perf_counter()
        fn = lowered.compile()
        t2 = time.perf_counter()
        grads[jit] = np.asarray(fn(flat.x0))
        key = "nested_jit" if jit else "plain"
        out[key] = {"trace_lower_s": t1 - t0, "compile_s": t2 - t1}
    out["trace_lower_ratio"] = out["plain"]["trace_lower_s"] / out["nested_jit"]["trace_lower_s"]
    out["gradients_bit_identical"] = bool(np.array_equal(grads[False], grads[True]))
    return out


def emitter_ab(lowered, x, repeats: int) -> dict | None:
    """XLA:CPU's MLIR fusion emitters (XLA's default) against its elemental emitter
    (what `udeslung.configure()` selects on jaxlib 0.10, `udeslung._setup`) for one lowered
    program, in this process: XLA compile time of each (the fusion emitters first, so
    they pay any first-use costs), run time round-robin (median of `repeats` after a
    warm-up), and the largest difference of the results. None off CPU or where this
    XLA has no such option."""
    if jax.default_backend() != "cpu":
        return None
    out, fns = {}, {}
    for key, fusion in (("fusion_emitters", True), ("elemental", False)):
        t0 = time.perf_counter()
        try:
            fns[key] = lowered.compile(compiler_options={"xla_cpu_use_fusion_emitters": fusion})
        except jax.errors.JaxRuntimeError as e:
            if "No such compile option" not in str(e):
                raise
            return None
        out[key] = {"compile_s": time.perf_counter() - t0}
    results = {k: jax.block_until_ready(f(x)) for k, f in fns.items()}
    times: dict = {k: [] for k in fns}
    for _ in range(repeats):
        for k, f in fns.items():
            t0 = time.perf_counter()
            jax.block_until_ready(f(x))
            times[k].append(time.perf_counter() - t0)
    for k in fns:
        out[k]["run_ms"] = 1e3 * float(np.median(times[k]))
    out["compile_ratio"] = out["elemental"]["compile_s"] / out["fusion_emitters"]["compile_s"]
    out["run_ratio"] = out["elemental"]["run_ms"] / out["fusion_emitters"]["run_ms"]
    out["max_abs_diff"] = float(np.max(np.abs(np.asarray(results["elemental"])
                                              - np.asarray(results["fusion_emitters"]))))
    return out


def train_step_compile() -> dict:
    """Compile time (s) and run time (ms) of one UDE train step as `Trainer` compiles it
    (`udeslung.ude.training._ude_step`, Adam): the paper's network on 0.2 s windows of
    the paper's circle (0.5 s of flatness data every 0.01 s), RK4 dt 0.01 s."""
    import optax

    from udeslung.ude import LossStatic, fit_channel_scales, make_samples, make_windows
    from udeslung.ude.features import Normalisation
    from udeslung.ude.losses import substeps_for
    from udeslung.ude.models import ModelSpec, TensionNetwork, split
    from udeslung.ude.training import _ude_step, force_scale

    ds = paper_training_data(duration=0.5)
    samples = make_samples([ds])

    model = TensionNetwork(
        ModelSpec(), Normalisation.identity(9, force_scale([ds])), key=jax.random.PRNGKey(0)
    )
    params, static_model = split(model)
    solver = SolverConfig(method="rk4", dt=0.01)
    static = LossStatic(
        model=static_model,
        solver=solver,
        scales=fit_channel_scales(samples.state),
        substeps=substeps_for(solver, 0.01),
    )
    w = make_windows([ds], 20, 10)
    opt = optax.adam(1e-2)
    st = opt.init(params)
    args = (params, st, static, w, jnp.ones(w.size), opt)
    t0 = time.perf_counter()
    jax.block_until_ready(_ude_step(*args))
    first = time.perf_counter() - t0
    tm, _ = time_call(lambda: _ude_step(*args), 3)
    return {
        "train step (UDE, 0.2 s windows) compile_s": first - tm.median,
        "train step (UDE, 0.2 s windows) ms": 1e3 * tm.median,
    }
