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

import os
import statistics
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from udeslung.solve import BATCH_CHUNK, SolverConfig, simulate_batch

from ._timing import time_call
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


def _torch_model_class(torch):
    class TorchPaperModel(torch.nn.Module):
        """`NumpyPaperModel`'s right-hand side in PyTorch, float64, batched: `forward(t, y)`
        with `y` (B, 13 (n + 1)) in `NumpyPaperModel`'s layout and `t` a scalar or (B,)
        tensor (s); the network's weights and biases are the module's parameters."""

        def __init__(self, ref: NumpyPaperModel):
            super().__init__()
            T = lambda x: torch.tensor(np.array(x, dtype=np.float64))
            self.n = ref.n
            for name in ("m", "J", "JL", "Jinv", "JLinv", "rho", "cd", "mean", "scale", "ts"):
                self.register_buffer(name, T(getattr(ref, name)))
            self.mL, self.grav, self.cL = ref.mL, ref.grav, float(ref.cL)
            self.fs, self.quat_gain = ref.fs, ref.quat_gain
            self.register_buffer("coeffs", torch.stack([T(c) for c in ref.coeffs]))  # (4, T-1, n, 4): d c b a
            self.weights = torch.nn.ParameterList([torch.nn.Parameter(T(W)) for W, _ in ref.layers])
            self.biases = torch.nn.ParameterList([torch.nn.Parameter(T(b)) for _, b in ref.layers])

        @staticmethod
        def rot(q):
            q = q / torch.linalg.norm(q, dim=-1, keepdim=True)
            w, x, y, z = q.unbind(-1)
            rows = [torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                    torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                    torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)]
            return torch.stack(rows, -2)

        def qdot(self, q, w):
            qw, qv = q[..., :1], q[..., 1:]
            dw = -torch.sum(qv * w, -1, keepdim=True)
            dv = qw * w + torch.linalg.cross(qv, w)
            norm = 1 - torch.sum(q * q, -1, keepdim=True)
            return 0.5 * torch.cat([dw, dv], -1) + self.quat_gain * norm * q

        def inputs(self, t, B):
            t = torch.as_tensor(t, dtype=torch.float64).reshape(-1).expand(B)
            t = torch.clamp(t, self.ts[0], self.ts[-1])
            idx = torch.clamp(torch.searchsorted(self.ts, t, side="left") - 1, 0, self.ts.shape[0] - 2)
            fr = (t - self.ts[idx])[:, None, None]
            d, c, b, a = self.coeffs[:, idx]  # each (B, n, 4)
            v = a + fr * (b + fr * (c + fr * d))
            return v[..., 0], v[..., 1:]

        def forward(self, t, y):
            B, n = y.shape[0], self.n
            sizes = [3 * n, 3 * n, 4 * n, 3 * n, 3, 3, 4, 3]
            x, v, q, w, xl, vl, ql, wl = torch.split(y, sizes, dim=-1)
            x, v, q, w = x.reshape(B, n, 3), v.reshape(B, n, 3), q.reshape(B, n, 4), w.reshape(B, n, 3)
            e3 = torch.tensor([0.0, 0.0, 1.0], dtype=y.dtype)
            thrust, moment = self.inputs(t, B)
            R, RL = self.rot(q), self.rot(ql)  # (B, n, 3, 3), (B, 3, 3): body → world
            weight = (self.m * self.grav)[:, None] * e3
            f_ext = thrust[..., None] * R[..., :, 2] - weight - self.cd[:, None] * v
            fL_ext = -self.mL * self.grav * e3 - self.cL * vl
            rho_w = torch.einsum("bij,nj->bni", RL, self.rho)
            wl_w = torch.einsum("bij,bj->bi", RL, wl)
            p = xl[:, None] + rho_w
            pdot = vl[:, None] + torch.linalg.cross(wl_w[:, None].expand_as(rho_w), rho_w)
            aL0 = fL_ext / self.mL
            alL0 = torch.einsum("ij,bj->bi", self.JLinv, -torch.linalg.cross(wl, wl @ self.JL.T))
            rho = self.rho.expand(B, n, 3)
            body = (torch.linalg.cross(alL0[:, None].expand_as(rho), rho)
                    + torch.linalg.cross(wl[:, None].expand_as(rho),
                                         torch.linalg.cross(wl[:, None].expand_as(rho), rho)))
            pdd0 = aL0[:, None] + torch.einsum("bij,bnj->bni", RL, body)
            to_load = lambda a: torch.einsum("bni,bij->bnj", a, RL)  # world → load frame
            rel_acc = f_ext / self.m[:, None] - pdd0
            feats = torch.cat([to_load(x - p), to_load(v - pdot), to_load(rel_acc)], -1)
            h = (feats - self.mean) / self.scale
            for k, (W, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                h = h @ W.T + b
                if k < len(self.weights) - 1:
                    h = torch.tanh(h)
            on_drone = torch.einsum("bij,bnj->bni", RL, self.fs * h)
            on_load = -on_drone
            fL = fL_ext + on_load.sum(1)
            mL = torch.linalg.cross(rho, torch.einsum("bni,bij->bnj", on_load, RL)).sum(1)
            acc = (f_ext + on_drone) / self.m[:, None]
            Jw = torch.einsum("nij,bnj->bni", self.J, w)
            alpha = torch.einsum("nij,bnj->bni", self.Jinv, moment - torch.linalg.cross(w, Jw))
            accL = fL / self.mL
            alphaL = torch.einsum("ij,bj->bi", self.JLinv, mL - torch.linalg.cross(wl, wl @ self.JL.T))
            parts = [v, acc, self.qdot(q, w), alpha]
            return torch.cat([*(a.reshape(B, -1) for a in parts), vl, accL, self.qdot(ql, wl), alphaL], -1)

    return TorchPaperModel


def torch_model(pp: PaperProblem):
    """The problem's `TorchPaperModel` (None without the peers)."""
    peers = torch_peers()
    if peers is None:
        return None
    return _torch_model_class(peers[0])(NumpyPaperModel(pp.system))


def batch_states(pp: PaperProblem, batch: int):
    """`batch` initial states (`problems.perturbed_states`) and the same as a (B, D) array
    in `NumpyPaperModel`'s layout."""
    states = perturbed_states(pp.state0, batch)
    flat = np.stack([NumpyPaperModel.flatten_state(jax.tree_util.tree_map(lambda x, k=k: x[k], states))
                     for k in range(batch)])
    return states, flat


def torch_solvers(torch, torchdiffeq, torchode, model, ts):
    """`{name: solve(y0 (B, D) tensor) -> (B, T, D) tensor}` of the peers' solvers."""
    t = torch.tensor(np.array(ts, dtype=np.float64))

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


def udeslung_tasks(pp: PaperProblem, states, ref, chunk: int | None = BATCH_CHUNK):
    """`{task: fn() -> JAX arrays}` of udeslung's forward solves and gradients for the
    batch `states`, by `simulate_batch` in chunks of `chunk` members (None: the whole
    batch vmapped at once)."""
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
    `udeslung_compile_s`, `peer_first_s`)."""
    peers = torch_peers()
    if peers is None:
        progress("peers: PyTorch, torchdiffeq or torchode not installed (pip install -e '.[peers]'): skipped")
        return {"available": False, "rows": []}
    torch, torchdiffeq, torchode = peers
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    torch.set_num_threads(1)
    model = torch_model(pp)
    ref_np = np.array(pp.problem.target.load.pos)
    ref = jnp.asarray(ref_np)
    ref_t = torch.tensor(ref_np)
    solvers = torch_solvers(torch, torchdiffeq, torchode, model, pp.ts)
    rows = []
    for B in cfg.peer_batches:
        states, flat = batch_states(pp, int(B))
        y0 = torch.tensor(flat)
        ours = udeslung_tasks(pp, states, ref)
        at_once = udeslung_tasks(pp, states, ref, chunk=None)
        for task, names in PEERS_OF.items():
            if task.startswith("gradient") and B > cfg.peer_gradient_max_batch:
                continue
            tm, _ = time_call(ours[task], cfg.repeats)
            tv = tm if B <= BATCH_CHUNK else time_call(at_once[task], cfg.repeats)[0]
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
    return {"available": True, "cpus": cpus, "torch_threads": torch.get_num_threads(),
            "versions": versions, "rtol": RTOL, "atol": ATOL, "rk4_dt": RK4_DT, "rows": rows}
