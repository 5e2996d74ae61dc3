"""Section `peers`: the paper's UDE in the PyTorch tools a user would pick instead.

The forward problem (`problems.paper_problem`: the paper's circle with its trained
tension network) written by hand for PyTorch (`TorchPaperModel`: the same network, the
same weights, float64, the right-hand side of `problems.NumpyPaperModel` batched over a
leading axis) and solved by

- **torchdiffeq** (`odeint`): dopri5 at the same tolerances as udeslung's Tsit5 (rtol
  1e-6, atol 1e-8), and fixed-step `rk4` at dt 0.01 s; gradients by backpropagation
  through the solver and by the adjoint method (`odeint_adjoint`);
- **torchode**: Tsit5 with its integral step-size controller at the same tolerances,
  one step size per member of a batch, gradients through `AutoDiffAdjoint`;

against udeslung's `simulate_batch` (chunks of `BATCH_CHUNK` members; the whole batch
vmapped at once beside it) with Tsit5 and RK4, in
the same process, PyTorch on one intra-op thread (`torch.set_num_threads(1)`; on these
small tensors more threads only add overhead) and XLA:CPU running each solve on one
core. Run the section pinned to one core (`taskset -c 0 python -m benchmarks
--sections peers …`) for one thread each on an otherwise idle machine; the CPUs the
process could use are recorded (`cpus`).

Tasks, each for every batch size B of `BenchConfig.peer_batches` (B initial states,
the load and drones displaced by up to 2 cm, `problems.perturbed_states`):

- `forward_tsit5_b{B}`: the 2.5 s solve, saved every 0.1 s (dopri5 / Tsit5 adaptive);
- `forward_rk4_b{B}`: the same by RK4 at dt 0.01 s;
- `gradient_rk4_b{B}`, `gradient_tsit5_b{B}`: the gradient of the trajectory loss
  `mean_{b,t} |x_L(t) − x_L,rec(t)|²` (load position against the record) with respect
  to the network's 263 parameters.

A row holds each peer's median wall time, udeslung's, and their ratio (peer /
udeslung: above 1, udeslung is ahead). Without PyTorch, torchdiffeq or torchode (the
optional extra `peers`) the section says so and times nothing.
"""

import json
import os
import statistics
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from udeslung.solve import BATCH_CHUNK, SolverConfig, simulate_batch

from ._timing import time_call
from ._torch_model import torch_model_class
from .config import BenchConfig
from .problems import NumpyPaperModel, PaperProblem, perturbed_states

RTOL, ATOL = 1e-6, 1e-8
RK4_DT = 0.01


def torch_peers():
    """`(torch, torchdiffeq, torchode)`, or None where one is not installed."""
    try:
        import torch
        import torchdiffeq
        import torchode
    except ImportError:
        return None
    return torch, torchdiffeq, torchode


def torch_model(pp: PaperProblem):
    """The problem's `TorchPaperModel` (`_torch_model`; None without the peers)."""
    peers = torch_peers()
    if peers is None:
        return None
    return torch_model_class(peers[0])(NumpyPaperModel(pp.system))


def batch_states(pp: PaperProblem, batch: int):
    """`batch` initial states (`problems.perturbed_states`) and the same as a (B, D) array
    in `NumpyPaperModel`'s layout."""
    states = perturbed_states(pp.state0, batch)
    flat = np.stack([NumpyPaperModel.flatten_state(jax.tree_util.tree_map(lambda x, k=k: x[k], states))
                     for k in range(batch)])
    return states, flat


def torch_solvers(torch, torchdiffeq, torchode, model, ts):
    """`{name: solve(y0 (B, D) tensor) -> (B, T, D) tensor}` of the peers' solvers."""
    t = torch.tensor(np.array(ts, dtype=np.float64), device=next(model.buffers()).device)

    def tdq(method, adjoint=False, **kw):
        odeint = torchdiffeq.odeint_adjoint if adjoint else torchdiffeq.odeint
        return lambda y0: odeint(model, y0, t, method=method, **kw).transpose(0, 1)

    def tode(y0):
        term = torchode.ODETerm(model)
        step = torchode.Tsit5(term=term)
        control = torchode.IntegralController(atol=ATOL, rtol=RTOL, term=term)
        solver = torchode.AutoDiffAdjoint(step, control)
        sol = solver.solve(torchode.InitialValueProblem(y0=y0, t_eval=t.expand(y0.shape[0], -1)))
        return sol.ys

    return {
        "torchdiffeq dopri5": tdq("dopri5", rtol=RTOL, atol=ATOL),
        "torchdiffeq dopri5 adjoint": tdq("dopri5", True, rtol=RTOL, atol=ATOL),
        "torchdiffeq rk4": tdq("rk4", options={"step_size": RK4_DT}),
        "torchdiffeq rk4 adjoint": tdq("rk4", True, options={"step_size": RK4_DT}),
        "torchode tsit5": tode,
    }


def _time_torch(fn, repeats: int) -> tuple[float, float, object]:
    """(first call s, median of `repeats` s, first result)."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return first, statistics.median(times), out


def _load_loss_torch(torch, ys, ref):
    """`mean_{b,t} |x_L − x_L,rec|²`: `ys` (B, T, D), the load position at columns 13n … 13n+2."""
    return torch.mean(torch.sum((ys[..., -13:-10] - ref) ** 2, -1))


def udeslung_tasks(pp: PaperProblem, states, ref, chunk: int | str | None = "auto"):
    """`{task: fn() -> JAX arrays}` of udeslung's forward solves and gradients for the
    batch `states`, by `simulate_batch` with `chunk` (its default "auto": chunks of
    `BATCH_CHUNK` on a CPU, the whole batch on a GPU; None: the whole batch vmapped at
    once)."""
    prob = pp.problem
    ts = pp.ts
    tsit5 = SolverConfig(rtol=RTOL, atol=ATOL)
    rk4 = SolverConfig(method="rk4", dt=RK4_DT)

    @eqx.filter_jit
    def forward(system, states, solver):
        sol = simulate_batch(system, states, ts, solver, chunk=chunk)
        return sol.states.load.pos, sol.success

    @eqx.filter_jit
    def grad(theta, states, solver):
        def loss(theta):
            sol = simulate_batch(prob.make_system(theta), states, ts, solver, chunk=chunk)
            return jnp.mean(jnp.sum((sol.states.load.pos - ref[None]) ** 2, -1))

        return jax.value_and_grad(loss)(theta)

    return {
        "forward_tsit5": lambda: forward(pp.system, states, tsit5),
        "forward_rk4": lambda: forward(pp.system, states, rk4),
        "gradient_tsit5": lambda: grad(prob.theta, states, tsit5),
        "gradient_rk4": lambda: grad(prob.theta, states, rk4),
    }


PEERS_OF = {
    "forward_tsit5": ("torchdiffeq dopri5", "torchode tsit5"),
    "forward_rk4": ("torchdiffeq rk4",),
    "gradient_tsit5": ("torchdiffeq dopri5", "torchdiffeq dopri5 adjoint", "torchode tsit5"),
    "gradient_rk4": ("torchdiffeq rk4", "torchdiffeq rk4 adjoint"),
}
"""The peers' solvers timed on each task (`torch_solvers` names)."""


def bench_peers(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """The section's JSON-ready dict (see the module docstring): `available`, `cpus`,
    `torch_threads`,
    `versions`, `rows` (one per task, batch and peer: `task` e.g. `forward_tsit5_b64`,
    `batch`, `peer`, `peer_s`, `udeslung_s` (`simulate_batch`, chunks of `BATCH_CHUNK`),
    `udeslung_vmap_s` (the whole batch vmapped at once), `ratio` (peer / udeslung),
    `udeslung_compile_s`, `peer_first_s`); `udeslung_alone`: udeslung's gradients at the
    batches above `peer_gradient_max_batch`, where no peer is timed."""
    peers = torch_peers()
    if peers is None:
        progress("peers: PyTorch, torchdiffeq or torchode not installed (pip install -e '.[peers]'): skipped")
        return {"available": False, "rows": []}
    torch, torchdiffeq, torchode = peers
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    torch.set_num_threads(1)
    device = "cuda" if torch.cuda.is_available() else "cpu"  # beside JAX's own GPU, where it has one
    model = torch_model(pp).to(device)
    ref_np = np.array(pp.problem.target.load.pos)
    ref = jnp.asarray(ref_np)
    ref_t = torch.tensor(ref_np, device=device)
    solvers = torch_solvers(torch, torchdiffeq, torchode, model, pp.ts)
    rows, alone = [], []
    for B in cfg.peer_batches:
        states, flat = batch_states(pp, int(B))
        y0 = torch.tensor(flat, device=device)
        ours = udeslung_tasks(pp, states, ref)
        at_once = udeslung_tasks(pp, states, ref, chunk=None)
        for task, names in PEERS_OF.items():
            tm, _ = time_call(ours[task], cfg.repeats)
            if task.startswith("gradient") and B > cfg.peer_gradient_max_batch:  # udeslung alone
                alone.append({"task": f"{task}_b{B}", "batch": int(B), "udeslung_s": tm.median,
                              "udeslung_compile_s": tm.compile})
                progress(f"peers: {task}_b{B}: udeslung {tm.median:.3g} s (no peer at this batch)")
                continue
            chunked = jax.default_backend() == "cpu" and B > BATCH_CHUNK
            tv = time_call(at_once[task], cfg.repeats)[0] if chunked else tm
            for name in names:
                solve = solvers[name]
                if task.startswith("forward"):
                    def fn(solve=solve, y0=y0):
                        with torch.no_grad():
                            return solve(y0)
                else:
                    def fn(solve=solve, y0=y0):
                        model.zero_grad()
                        loss = _load_loss_torch(torch, solve(y0), ref_t)
                        loss.backward()
                        return loss
                first, med, _ = _time_torch(fn, cfg.peer_repeats)
                row = {"task": f"{task}_b{B}", "batch": int(B), "peer": name, "peer_s": med,
                       "peer_first_s": first, "udeslung_s": tm.median, "udeslung_compile_s": tm.compile,
                       "udeslung_vmap_s": tv.median, "ratio": med / tm.median}
                rows.append(row)
                progress(f"peers: {row['task']}: {name} {med:.3g} s, udeslung {tm.median:.3g} s "
                         f"({row['ratio']:.3g}x)")
    versions = {"torch": torch.__version__, "torchdiffeq": getattr(torchdiffeq, "__version__", "?"),
                "torchode": getattr(torchode, "__version__", "?")}
    out = {"available": True, "cpus": cpus, "torch_threads": torch.get_num_threads(), "torch_device": device,
           "jax_backend": jax.default_backend(),
           "versions": versions, "rtol": RTOL, "atol": ATOL, "rk4_dt": RK4_DT, "rows": rows,
           "udeslung_alone": alone}
    out["floor"] = floor(pp, batch=min(1024, max(int(b) for b in cfg.peer_batches)), repeats=cfg.repeats)
    if cfg.peer_cold_start:
        out["cold_start"] = cold_start(pp, progress)
    return out


_UDESLUNG_FIRST_GRADIENT = """
import time
t0 = time.perf_counter()
import jax, jax.numpy as jnp
import udeslung as u
u.configure()
from udeslung.ude import paper_ude_problem
prob = paper_ude_problem(horizon=2.5)
kw = {{"dt": {dt}}} if {method!r} == "rk4" else {{"rtol": {rtol}, "atol": {atol}}}
solver = u.SolverConfig(method={method!r}, **kw)
ref = jnp.asarray(prob.target.load.pos)
loss = lambda th: jnp.mean(jnp.sum((u.simulate(prob.make_system(th), prob.state0, prob.ts, solver)
                                    .states.load.pos - ref) ** 2, -1))
jax.block_until_ready(jax.jit(jax.grad(loss))(prob.theta))
print(time.perf_counter() - t0)
"""

_TORCH_FIRST_GRADIENT = """
import time
t0 = time.perf_counter()
import numpy as np, torch, torchdiffeq
torch.set_num_threads(1)
from benchmarks._torch_model import ModelArrays, torch_model_class
a = np.load({path!r})
model = torch_model_class(torch)(ModelArrays(a))
t, ref = torch.tensor(a["t_eval"]), torch.tensor(a["ref"])
kw = {{"options": {{"step_size": {dt}}}}} if {method!r} == "rk4" else {{"rtol": {rtol}, "atol": {atol}}}
ys = torchdiffeq.odeint(model, torch.tensor(a["y0"])[None], t, method={method!r}, **kw).transpose(0, 1)
torch.mean(torch.sum((ys[..., -13:-10] - ref) ** 2, -1)).backward()
print(time.perf_counter() - t0)
"""


def floor(pp: PaperProblem, batch: int = 1024, repeats: int = 20) -> dict:
    """What bounds a batched solve: XLA's cost analysis of the vector field vmapped over
    `batch` members (floating-point operations and bytes accessed per member and
    evaluation), its measured time per member and evaluation, and this machine's rate on
    a dense float64 matrix product (1024³, compiled by XLA on this process's threads)."""
    from udeslung.dynamics import vector_field

    states = perturbed_states(pp.state0, batch)
    rhs = jax.jit(jax.vmap(lambda s: vector_field(0.37, s, pp.system))).lower(states).compile()
    cost = rhs.cost_analysis()
    cost = cost[0] if isinstance(cost, list) else cost
    tm, _ = time_call(lambda: rhs(states), repeats)
    a = jnp.ones((1024, 1024))
    mm = jax.jit(lambda a: a @ a).lower(a).compile()
    tmm, _ = time_call(lambda: mm(a), 5)
    flops, nbytes = float(cost["flops"]) / batch, float(cost["bytes accessed"]) / batch
    per_eval = tm.median / batch
    return {"batch": batch, "rhs_flops": flops, "rhs_bytes": nbytes, "rhs_s_per_member": per_eval,
            "rhs_gflops": flops / per_eval / 1e9, "rhs_gbytes_per_s": nbytes / per_eval / 1e9,
            "dense_gflops": 2 * 1024**3 / tmm.median / 1e9}


def _wall(code: str, env: dict) -> float:
    """The seconds a fresh `python -c code` reports (its last stdout line), run from the
    repository root; `RuntimeError` with its stderr if it fails."""
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code], cwd=root, env=env, capture_output=True, text=True,
                         timeout=1800)
    if out.returncode != 0:
        raise RuntimeError(f"cold start failed: {out.stderr[-2000:]}")
    return float(out.stdout.strip().splitlines()[-1])


def cold_start(pp: PaperProblem, progress=print) -> dict:
    """The clock a user waits: a fresh process from `import` to the first finished
    gradient of the trajectory loss of one 2.5 s solve, udeslung (the paper's UDE, JAX's
    persistent compilation cache empty, then warm from the first run) against
    torchdiffeq (`odeint`, backpropagation), for RK4 at dt 0.01 s and the adaptive
    solvers; and `udeslung train experiments/paper_ude.toml` to its end (its targets
    met or not, its own `metrics.json`), with its cache empty and warm. Each a
    subprocess on this process's CPUs. Returns `{rows: [...], train: {...}}`."""
    import subprocess
    import sys
    import tempfile

    from ._torch_model import model_arrays

    rows = []
    with tempfile.TemporaryDirectory(prefix="udeslung-cold-") as tmp:
        arrays = model_arrays(NumpyPaperModel(pp.system))
        _, flat = batch_states(pp, 1)
        arrays.update(y0=flat[0], t_eval=np.array(pp.ts), ref=np.array(pp.problem.target.load.pos))
        path = os.path.join(tmp, "model.npz")
        np.savez(path, **arrays)
        base = {**os.environ, "JAX_PLATFORMS": "cpu"}
        for method, peer_method in (("rk4", "rk4"), ("tsit5", "dopri5")):
            kw = {"dt": RK4_DT, "rtol": RTOL, "atol": ATOL}
            cache = os.path.join(tmp, f"cache-{method}")
            env = {**base, "JAX_COMPILATION_CACHE_DIR": cache,
                   "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0",
                   "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
            cold = _wall(_UDESLUNG_FIRST_GRADIENT.format(method=method, **kw), env)
            warm = _wall(_UDESLUNG_FIRST_GRADIENT.format(method=method, **kw), env)
            peer = _wall(_TORCH_FIRST_GRADIENT.format(path=path, method=peer_method, **kw), base)
            rows.append({"solver": method, "peer": f"torchdiffeq {peer_method}", "udeslung_cold_s": cold,
                         "udeslung_warm_cache_s": warm, "peer_s": peer, "ratio_cold": peer / cold,
                         "ratio_warm": peer / warm})
            progress(f"peers: cold start, {method}: udeslung {cold:.3g} s (warm cache {warm:.3g} s), "
                     f"torchdiffeq {peer_method} {peer:.3g} s")
        train = {}
        root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
        env = {**base, "UDESLUNG_CACHE": os.path.join(tmp, "cli-cache")}
        data = os.path.join(tmp, "ude_data")
        r = subprocess.run([sys.executable, "-m", "udeslung", "--quiet", "records", "--out", data, "--only",
                            "paper_circle"], cwd=root, env=env, capture_output=True, text=True, timeout=600)
        if r.returncode != 0:
            raise RuntimeError(f"udeslung records failed: {r.stderr[-2000:]}")
        for which in ("empty_cache_s", "warm_cache_s"):
            out = os.path.join(tmp, f"run-{which}")
            t0 = time.perf_counter()
            argv = [sys.executable, "-m", "udeslung", "--quiet", "train", "experiments/paper_ude.toml",
                    "--set", f'data.train=["{data}/paper_circle.npz"]', "--out", out]
            r = subprocess.run(argv, cwd=root, env=env, capture_output=True, text=True, timeout=3600)
            train[which] = time.perf_counter() - t0
            if r.returncode != 0:
                raise RuntimeError(f"udeslung train failed: {r.stderr[-2000:]}")
            with open(os.path.join(out, "metrics.json")) as f:
                m = json.load(f)
            train[which.replace("_s", "_figures")] = {k: m.get(k) for k in (
                "load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
                "tension_load_rel_rmse", "iterations", "wall_s")}
        progress(f"peers: udeslung train experiments/paper_ude.toml: {train['empty_cache_s']:.3g} s with an "
                 f"empty cache, {train['warm_cache_s']:.3g} s warm")
    return {"rows": rows, "train_paper_ude": train}
