"""Performance benchmarks (issue 8): every figure measured side by side in one process.

Sections (each a function returning a JSON-ready dict; `run_benchmarks` runs them):

- `forward`: the paper's 2.5 s circle (seed preset, load circle of radius 2 m at
  5 m/s, records every 0.1 s) with the paper's tension network (9 → 20 tanh → 3,
  263 parameters, trained directly on the exact tensions so that the trajectory is
  physical) embedded as the cable model. `simulate` with Tsit5 (rtol 1e-6) and RK4
  (dt 1e-3 and the paper's 0.1 s) against the same model written in NumPy and
  integrated by `scipy.integrate.solve_ivp` (RK45, same tolerances), checked to give
  the same trajectory; per-step cost of diffrax's RK4 against a hand-written
  `jax.lax.scan` RK4 of the same vector field; the cost of one vector-field
  evaluation inside a compiled loop (the floor).
- `gradient`: reverse-mode gradient of the trajectory loss against one forward
  evaluation and against central finite differences (2p evaluations, vmapped and
  sequential).
- `training`: `paper_direct` and `paper_ude` through `udeslung.ude.Trainer`, wall
  time with compile included and excluded, and the figures judged against the targets.
- `sweep`: throughput of the closed-loop lumped-cable truth simulator and of the UDE
  against the batch size under `vmap`; the 1024-member cable-mass sweep; sharding
  across devices (a subprocess with `XLA_FLAGS=--xla_force_host_platform_device_count`);
  the wait-for-the-slowest cost of vmapped adaptive solves and its mitigations.
- `scaling`: cost per simulated second against the number of drones and the beads
  per cable, with the fitted exponent.
- `compile`: compile times and recompilation counts (backend compiles counted through
  `jax.monitoring`) for calls that must not recompile.

Timing rule everywhere: one warm-up call (its time minus the median is the compile
time), then the median (and the minimum) of `repeats` calls, each ended by
`jax.block_until_ready`. SciPy is imported lazily: without it the baseline is reported
as missing and the rest runs.
"""

import dataclasses
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from udeslung.dynamics import SlungLoadSystem, vector_field
from udeslung.gradcheck._fd import _batched_eval
from udeslung.solve import SolverConfig, flat_term, integrate, rk4_step, simulate
from udeslung.system.state import SystemState
from udeslung.ude import paper_ude_problem, train_direct
from udeslung.ude.models import with_dense

SECTIONS = ("forward", "gradient", "training", "sweep", "scaling", "compile")


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes and repeat counts of a benchmark run (validated on construction).

    - `repeats`: timed calls per figure (median reported), ≥ 1.
    - `direct_iterations`: direct-training iterations of the forward problem's network.
    - `scipy_repeats`: timed `solve_ivp` runs (each is slow).
    - `fd_sequential`: also time central differences as 2p separate compiled calls.
    - `pullback_loops`: loop length of `pullback_costs` (≥ 1).
    - `train_direct_iterations`, `train_ude_iterations`: training runs (0: skip, −1:
      the experiment config's own count).
    - `sweep_batches`: batch sizes of the throughput tables; `sweep_members`: size of
      the cable-mass sweep (0: skip); `sweep_chunk`: its vmap chunk.
    - `sweep_duration`: s simulated per member in the throughput tables.
    - `shard_devices`: CPU devices of the sharding subprocess (0: skip); `shard_batch`.
    - `straggler_members`, `straggler_duration`: the adaptive wait-for-the-slowest test.
    - `drones`, `beads`: scaling grids; `scaling_duration`: s simulated per point.
    """

    repeats: int = 7
    direct_iterations: int = 300
    scipy_repeats: int = 3
    fd_sequential: bool = True
    pullback_loops: int = 400
    train_direct_iterations: int = -1
    train_ude_iterations: int = -1
    sweep_batches: tuple = (1, 4, 16, 64, 256, 1024, 4096)
    sweep_members: int = 1024
    sweep_chunk: int = 64
    sweep_duration: float = 0.5
    shard_devices: int = 2
    shard_batch: int = 256
    straggler_members: int = 64
    straggler_duration: float = 0.5
    drones: tuple = (2, 4, 8, 16, 32)
    beads: tuple = (0, 1, 2, 4, 8, 16, 32, 64)
    scaling_duration: float = 0.25

    def __post_init__(self):
        for name in ("repeats", "scipy_repeats", "direct_iterations", "pullback_loops"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= 1, got {getattr(self, name)!r}")
        for name in ("train_direct_iterations", "train_ude_iterations"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= -1):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= -1, got {getattr(self, name)!r}")
        for name in ("sweep_members", "shard_devices", "straggler_members"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= 0, got {getattr(self, name)!r}")
        for name in ("sweep_chunk", "shard_batch"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= 1, got {getattr(self, name)!r}")
        for name in ("sweep_duration", "straggler_duration", "scaling_duration"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BenchConfig.{name}: must be > 0 s, got {getattr(self, name)!r}")
        if not self.sweep_batches or any(int(b) < 1 for b in self.sweep_batches):
            raise ValueError(f"BenchConfig.sweep_batches: batch sizes >= 1, got {self.sweep_batches!r}")
        if not self.drones or any(int(n) < 2 for n in self.drones):
            raise ValueError(f"BenchConfig.drones: drone counts >= 2, got {self.drones!r}")
        if not self.beads or any(int(b) < 0 for b in self.beads):
            raise ValueError(f"BenchConfig.beads: bead counts >= 0, got {self.beads!r}")


FULL = BenchConfig()
QUICK = BenchConfig(
    repeats=3,
    scipy_repeats=1,
    fd_sequential=False,
    train_direct_iterations=100,
    train_ude_iterations=60,
    sweep_batches=(1, 8, 64),
    sweep_members=128,
    sweep_chunk=32,
    sweep_duration=1.0,
    shard_batch=64,
    straggler_members=16,
    straggler_duration=0.25,
    drones=(2, 4, 8, 16),
    beads=(0, 1, 4, 16),
    scaling_duration=0.1,
)
TINY = BenchConfig(
    repeats=1,
    direct_iterations=20,
    scipy_repeats=1,
    fd_sequential=False,
    pullback_loops=4,
    train_direct_iterations=3,
    train_ude_iterations=3,
    sweep_batches=(1, 2),
    sweep_members=4,
    sweep_chunk=2,
    sweep_duration=0.05,
    shard_batch=4,
    straggler_members=4,
    straggler_duration=0.05,
    drones=(2, 3),
    beads=(0, 1),
    scaling_duration=0.02,
)
"""Smoke-test sizes (seconds of compute, figures meaningless)."""


# ------------------------------------------------------------------ timing helpers


@dataclasses.dataclass(frozen=True)
class Timing:
    """Wall seconds: `first` (the warm-up call, compile included), `median`, `min` of
    the repeats; `compile = first − median`."""

    first: float
    median: float
    min: float

    @property
    def compile(self) -> float:
        return max(self.first - self.median, 0.0)

    def as_dict(self, unit: str = "s") -> dict:
        k = {"s": 1.0, "ms": 1e3, "us": 1e6}[unit]
        return {f"median_{unit}": self.median * k, f"min_{unit}": self.min * k, "compile_s": self.compile}


def time_call(fn: Callable[[], object], repeats: int) -> tuple[Timing, object]:
    """Time `fn()` (which returns JAX arrays): warm-up call, then `repeats` calls."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return Timing(first, statistics.median(times), min(times)), out


def time_interleaved(fns: list[Callable[[], object]], repeats: int,
                     burst: int = 1) -> tuple[list[Timing], list]:
    """`time_call` for several functions whose costs are compared, round-robin: each
    warmed up once, then `repeats` rounds of `burst` calls of each in a row, so a slow
    spell of the machine lands on all of them rather than on a few. The median and min
    are over all `repeats × burst` calls. With `burst` ≥ 3 the median is a call that
    follows a call of the same function, as in `time_call`: the first call of a burst
    finds the processor's caches filled by the other functions. (With section 5's 23
    solves, one call per round, the 2-drone elastic solve's median was 1.4–2.0× its
    median alone; with 5 calls per round 1.0–1.5×, in two scratch repeats.)"""
    firsts, outs = [], []
    for fn in fns:
        t0 = time.perf_counter()
        outs.append(jax.block_until_ready(fn()))
        firsts.append(time.perf_counter() - t0)
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(max(1, repeats)):
        for i, fn in enumerate(fns):
            for _ in range(max(1, burst)):
                t0 = time.perf_counter()
                jax.block_until_ready(fn())
                times[i].append(time.perf_counter() - t0)
    return [Timing(f, statistics.median(t), min(t)) for f, t in zip(firsts, times, strict=True)], outs


class CompileCounter:
    """Counts XLA backend compiles (via `jax.monitoring`) while active:
    `with CompileCounter() as c: ...; c.count`."""

    _EVENT = "backend_compile"

    def __init__(self):
        self.count = 0
        self._on = False

    def _listener(self, event, duration, **kw):
        if self._on and self._EVENT in event:
            self.count += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self._listener)
        self._on = True
        return self

    def __exit__(self, *exc):
        self._on = False
        jax.monitoring.unregister_event_duration_listener(self._listener)


def machine_info() -> dict:
    """Processor, cores, load average, Python/JAX/diffrax/equinox/NumPy/SciPy versions, devices."""

    try:
        import scipy

        scipy_v = scipy.__version__
    except ImportError:
        scipy_v = None
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None) or _jaxlib_version(),
        "diffrax": diffrax.__version__,
        "equinox": eqx.__version__,
        "numpy": np.__version__,
        "scipy": scipy_v,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }


def _jaxlib_version():
    try:
        import jaxlib

        return jaxlib.__version__
    except ImportError:
        return None


def fit_exponent(xs, ys) -> float:
    """Least-squares slope of log y against log x (the scaling exponent)."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    return float(np.polyfit(lx, ly, 1)[0])


# ------------------------------------------------------------------ the forward problem


@dataclasses.dataclass(frozen=True)
class PaperProblem:
    """The paper's circle with its tension network, trained directly (`gradcheck`'s
    `paper_ude_problem` + `train_direct`). `problem` is the `gradcheck.UDEProblem`;
    `system` the `SlungLoadSystem` at the trained parameters."""

    problem: object
    system: SlungLoadSystem
    direct_loss: float

    @property
    def ts(self):
        return jnp.asarray(self.problem.ts)

    @property
    def state0(self):
        return self.problem.state0


def elementwise_layers(system: SlungLoadSystem) -> SlungLoadSystem:
    """`system` with its tension network's layers elementwise (`TensionNetwork.dense`):
    how the toolkit evaluates one trajectory at a time."""
    return dataclasses.replace(system, cable=with_dense(system.cable, "elementwise"))


def paper_problem(horizon: float = 2.5, direct_iterations: int = 300) -> PaperProblem:

    prob = paper_ude_problem(horizon=horizon)
    prob, dl = train_direct(prob, direct_iterations)
    return PaperProblem(problem=prob, system=prob.make_system(prob.theta), direct_loss=dl)


def scan_rk4(system: SlungLoadSystem, state0: SystemState, t0, dt: float, intervals: int, per: int):
    """Classical RK4 by the kernel's scan RK4 (`SolverConfig(loop="scan")`), without
    `simulate`'s force evaluation at the saved times: `intervals` saves of `per`
    steps of `dt` s each. Returns the states at `t0 + k·per·dt`, k = 1 … intervals."""
    ts = t0 + dt * per * jnp.arange(intervals + 1, dtype=float)
    out = integrate(vector_field, state0, ts, SolverConfig(method="rk4", dt=dt, loop="scan"), system,
                    substeps=per)
    return jax.tree_util.tree_map(lambda x: x[1:], out.ys)


_scan_rk4 = eqx.filter_jit(scan_rk4)


def _feed_loop(fn, theta, y, ts):
    """`fn(theta, t, y)` evaluated once per time of `ts` in a `lax.scan`, each result
    feeding the next state (`y + 1e-6 fn`), at new times so that the input
    interpolation is not constant-folded: the per-call cost inside a compiled loop."""
    return jax.lax.scan(lambda c, t: (c + 1e-6 * fn(theta, t, c), None), y, ts)[0]


@eqx.filter_jit
def _vf_loop(system, y, k: int):
    """`k` vector-field evaluations in a compiled loop (`_feed_loop`) on the flat
    state, as the solves integrate it (`flat_term`)."""
    term, y0, _ = flat_term(vector_field, y)
    return _feed_loop(lambda _, t, x: term.vector_field(t, x, system), None, y0,
                      2.5e-3 * jnp.arange(k, dtype=y0.dtype))


class NumpyPaperModel:
    """The forward problem's right-hand side in plain NumPy (vectorised over the n
    drones), as a Python user would write it for `scipy.integrate.solve_ivp`.

    State vector (13 (n + 1),): drones' pos, vel, quat, omega (each (n, k) row-major),
    then the load's pos, vel, quat, omega. Frames as in `udeslung.system.state`.
    """

    def __init__(self, system: SlungLoadSystem):
        p = system.params
        self.n = p.n
        g = lambda x: np.asarray(x, dtype=np.float64)
        self.m, self.J, self.mL, self.JL = (
            g(p.drone_mass),
            g(p.drone_inertia),
            float(p.load_mass),
            g(p.load_inertia),
        )
        self.Jinv, self.JLinv = np.linalg.inv(self.J), np.linalg.inv(self.JL)
        self.rho, self.grav = g(p.attach), float(p.g)
        self.cd, self.cL = g(p.drone_drag), float(p.load_drag)
        self.quat_gain = float(system.quat_gain)
        net = system.cable
        if net.spec.output != "vector" or net.spec.massive or not net.spec.use_accel:
            raise ValueError("NumpyPaperModel: only the paper's network (massless, vector output, 9 inputs)")
        self.layers = [(g(lay.weight), g(lay.bias)) for lay in net.mlp.layers]
        self.mean, self.scale, self.fs = g(net.norm.mean), g(net.norm.scale), float(net.norm.force_scale)
        interp = getattr(system.inputs, "interp", system.inputs)  # SampledInputs or ude WindowInputs
        self.ts = g(interp.ts)
        self.coeffs = [g(c) for c in interp.coeffs]  # d, c, b, a as diffrax stores them

    def unflatten(self, y):
        n = self.n
        i = 0

        def take(*shape):
            nonlocal i
            k = int(np.prod(shape))
            out = y[i : i + k].reshape(shape)
            i += k
            return out

        d = [take(n, 3), take(n, 3), take(n, 4), take(n, 3)]
        ld = [take(3), take(3), take(4), take(3)]
        return d, ld

    @staticmethod
    def flatten_state(state: SystemState) -> np.ndarray:
        parts = [
            state.drones.pos,
            state.drones.vel,
            state.drones.quat,
            state.drones.omega,
            state.load.pos,
            state.load.vel,
            state.load.quat,
            state.load.omega,
        ]
        return np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in parts])

    @staticmethod
    def rot(q):
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        return np.stack(
            [
                np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
            ],
            -2,
        )

    def qdot(self, q, w):
        qw, qv = q[..., :1], q[..., 1:]
        dw = -np.sum(qv * w, axis=-1, keepdims=True)
        dv = qw * w + np.cross(qv, w)
        return (
            0.5 * np.concatenate([dw, dv], -1) + self.quat_gain * (1 - np.sum(q * q, -1, keepdims=True)) * q
        )

    def inputs(self, t):
        t = min(max(t, self.ts[0]), self.ts[-1])
        idx = min(max(int(np.searchsorted(self.ts, t, side="left")) - 1, 0), self.ts.size - 2)
        fr = t - self.ts[idx]
        d, c, b, a = (x[idx] for x in self.coeffs)
        v = a + fr * (b + fr * (c + fr * d))
        return v[:, 0], v[:, 1:]

    def __call__(self, t, y):
        (x, v, q, w), (xl, vl, ql, wl) = self.unflatten(y)
        e3 = np.array([0.0, 0.0, 1.0])
        thrust, moment = self.inputs(t)
        R, RL = self.rot(q), self.rot(ql)
        f_ext = thrust[:, None] * R[:, :, 2] - self.m[:, None] * self.grav * e3 - self.cd[:, None] * v
        fL_ext = -self.mL * self.grav * e3 - self.cL * vl
        # features: relative position, velocity, cable-free relative acceleration (load frame)
        rho_w = self.rho @ RL.T
        wl_w = RL @ wl
        p, pdot = xl + rho_w, vl + np.cross(wl_w, rho_w)
        aL0 = fL_ext / self.mL
        alL0 = self.JLinv @ (-np.cross(wl, self.JL @ wl))
        pdd0 = aL0 + (np.cross(alL0, self.rho) + np.cross(wl, np.cross(wl, self.rho))) @ RL.T
        feats = np.concatenate(
            [(x - p) @ RL, (v - pdot) @ RL, (f_ext / self.m[:, None] - pdd0) @ RL], axis=-1
        )
        h = (feats - self.mean) / self.scale
        for k, (W, b) in enumerate(self.layers):
            h = h @ W.T + b
            if k < len(self.layers) - 1:
                h = np.tanh(h)
        on_drone = (self.fs * h) @ RL.T
        on_load = -on_drone
        fL = fL_ext + on_load.sum(0)
        mL = np.cross(self.rho, on_load @ RL).sum(0)
        acc = (f_ext + on_drone) / self.m[:, None]
        alpha = np.einsum("nij,nj->ni", self.Jinv, moment - np.cross(w, np.einsum("nij,nj->ni", self.J, w)))
        accL = fL / self.mL
        alphaL = self.JLinv @ (mL - np.cross(wl, self.JL @ wl))
        return np.concatenate(
            [
                v.ravel(),
                acc.ravel(),
                self.qdot(q, w).ravel(),
                alpha.ravel(),
                vl,
                accL,
                self.qdot(ql, wl),
                alphaL,
            ]
        )


def _scipy():
    try:
        from scipy.integrate import solve_ivp

        return solve_ivp
    except ImportError:
        return None


def bench_forward(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """Section 1 (see the module docstring)."""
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

    # SciPy baseline
    solve_ivp = _scipy()
    if solve_ivp is None:
        out["scipy"] = {"missing": "scipy is not installed (pip install 'udeslung[test]'): no baseline"}
    else:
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
        dev_jax = float(np.max(np.abs(load_sp - np.asarray(sols["tsit5 rtol=1e-6"].states.load.pos))))
        t_rhs = [time.perf_counter(), None]
        for _ in range(200):
            model(0.37, y0)
        t_rhs[1] = time.perf_counter()
        out["scipy"] = {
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

    # per-step overhead: diffrax RK4 against a lax.scan RK4 of the same vector field
    dt, intervals = 1e-3, int(ts.shape[0]) - 1
    per = int(round(float(ts[1] - ts[0]) / dt))
    tm_scan, ys = time_call(lambda: _scan_rk4(system, s0, ts[0], dt, intervals, per), cfg.repeats)
    d_rk4 = sols["rk4 dt=1e-3"]
    scan_dev = float(jnp.max(jnp.abs(ys.load.pos - d_rk4.states.load.pos[1:])))
    n_steps = intervals * per
    tm_vf, _ = time_call(lambda: _vf_loop(system, s0, 1000), cfg.repeats)
    diffrax_step = out["cases"][1]["median_ms"] / 1e3 / n_steps
    out["per_step"] = {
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


# ------------------------------------------------------------------ gradient


def pullback_costs(prob, loops: int = 400, repeats: int = 5) -> dict:
    """What one reverse step costs against one forward step, for the problem's
    network and system on the flat state (`gradcheck.UDEProblem`): µs per vector-field
    evaluation, per evaluation plus its VJP (the pull-back of a state cotangent to
    the state and the network's arrays, as the reverse pass does), per RK4 step
    (dt 0.01 s) and per RK4 step plus its VJP; each in a compiled loop of `loops`
    iterations feeding the next, at times 2.5 ms apart (`_feed_loop`). One
    trajectory, so the network's layers are elementwise, as the losses of section 2
    compute them (`LossStatic.dense = "auto"`)."""
    term, y0, _ = flat_term(vector_field, prob.state0)
    th = prob.theta
    ts = 2.5e-3 * jnp.arange(loops, dtype=y0.dtype)

    def f(theta, t, y):
        return term.vector_field(t, y, elementwise_layers(prob.make_system(theta)))

    def step(theta, t, y):
        return rk4_step(lambda tt, yy: f(theta, tt, yy), t, y, 0.01)

    def forward(fn):
        return lambda theta, y: _feed_loop(fn, theta, y, ts)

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
    """Section 2: reverse mode against one forward evaluation and central differences,
    for the UDE training loss (`udeslung.ude.losses.trajectory_loss`: per-channel
    scaled errors of the drone and load positions and velocities at the saved times,
    the whole record as one window) of the forward problem's network. Solvers:
    Tsit5 (rtol 1e-6) and RK4 (dt 0.01, the training solver) through diffrax, and the
    same RK4 steps as a `lax.scan` rollout (`gradcheck.scan_trajectory_loss`, reverse
    mode storing every step). RK4 through diffrax stores `fixed_step_checkpoints`
    (every step), as training does; its row also times the same gradient storing half
    the steps, the toolkit's choice before 2026-12-20 (`other_checkpoints`)."""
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


# ------------------------------------------------------------------ training


def paper_training_data(sample_dt: float = 0.01, duration: float = 2.5):
    """The paper's circle as an exact flatness `Dataset` (seed preset), sampled every
    `sample_dt` s."""
    from udeslung.control.flatness import generate_dataset
    from udeslung.control.trajectories import Circle
    from udeslung.system.presets import seed

    ts = np.arange(0.0, duration + 0.5 * sample_dt, sample_dt)
    return generate_dataset(seed(), Circle(radius=2.0, speed=5.0), ts)


def _iteration_times(stamps: list[tuple[float, str]], t_start: float):
    """Per-iteration wall times from progress timestamps (`progress_every=1`) and the
    indices of iterations that began a newly compiled step (first of a stage)."""
    durs, firsts, prev, new_stage = [], [], t_start, True
    for t, msg in stamps:
        if msg.startswith("UDE stage"):
            new_stage = True
            continue
        if msg.startswith("iteration "):
            if new_stage:
                firsts.append(len(durs))
                new_stage = False
            durs.append(t - prev)
            prev = t
    return np.asarray(durs), firsts


_EXPERIMENTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments")
_FALLBACK = {
    "paper_direct": {
        "seed": 0,
        "model": {"width": 20, "depth": 1},
        "training": {"mode": "direct", "iterations": 200},
        "optimizer": {"name": "lbfgs"},
        "solver": {"method": "rk4", "dt": 0.01},
    },
    "paper_ude": {
        "seed": 0,
        "model": {"width": 20, "depth": 1},
        "training": {
            "mode": "ude",
            "iterations": 200,
            "horizons": [0.1, 0.5, "full"],
            "stride": 0.5,
            "patience": 15,
            "min_stage_iterations": 30,
            "max_stage_iterations": 60,
        },
        "optimizer": {"name": "lbfgs"},
        "solver": {"method": "rk4", "dt": 0.01, "adjoint": "recursive"},
    },
}


def experiment_config(name: str, iterations: int | None = None) -> tuple[dict, str]:
    """The training config of experiment `name` as a dict: `experiments/<name>.toml`
    of the source tree when present (its `data` replaced by the in-memory record),
    else the built-in copy; `iterations` overrides `training.iterations`."""
    import tomllib

    path = os.path.join(_EXPERIMENTS, f"{name}.toml")
    if os.path.exists(path):
        with open(path, "rb") as f:
            d, where = tomllib.load(f), os.path.relpath(path)
    else:
        d, where = json.loads(json.dumps(_FALLBACK[name])), "built-in copy"
    d["data"] = {"train": ["paper_circle (in memory)"]}
    d.setdefault("training", {})
    d["training"] = dict(d["training"], checkpoint_every=10**6)
    if iterations is not None:
        d["training"]["iterations"] = int(iterations)
    return d, where


def bench_training(cfg: BenchConfig, progress=print) -> dict:
    """Section 3: `paper_direct` (direct training, tension labels) and `paper_ude`
    (trajectories only) on the paper's circle (exact flatness data every 0.02 s, as
    `experiments/ude_data.py` writes it) through `udeslung.ude.Trainer`, then judged by
    `evaluate_model` over the whole 2.5 s record. Compile excluded: the first
    iteration of each newly compiled step is replaced by the median iteration of its
    stage. Iterations: the experiment's own count unless `cfg` sets one."""
    from udeslung.ude import Trainer, config_from_dict, evaluate_model

    ds = paper_training_data(sample_dt=0.02)
    out: dict = {"data": {"samples": int(ds.t.shape[0]), "sample_dt_s": 0.02, "duration_s": 2.5}, "runs": []}
    runs = []
    if cfg.train_direct_iterations:
        runs.append(("paper_direct", cfg.train_direct_iterations, {"tension_drone_rel_rmse": 0.01}))
    if cfg.train_ude_iterations:
        runs.append(
            (
                "paper_ude",
                cfg.train_ude_iterations,
                {"load_position_rmse_m": 0.01, "drone_position_rmse_m": 0.01, "tension_drone_rel_rmse": 0.03},
            )
        )
    for name, iters, targets in runs:
        d, where = experiment_config(name, None if iters < 0 else iters)
        tc = config_from_dict(d)
        stamps: list = []
        t_start = time.perf_counter()
        tr = Trainer(
            tc, [ds], progress=lambda m, st=stamps: st.append((time.perf_counter(), m)), progress_every=1
        )
        res = tr.run()
        wall = time.perf_counter() - t_start
        durs, firsts = _iteration_times(stamps, t_start)
        excl = float(np.sum(durs))
        stage_bounds = firsts + [len(durs)]
        for a, b in zip(stage_bounds[:-1], stage_bounds[1:], strict=True):
            rest = durs[a + 1 : b]
            if rest.size:
                excl += float(np.median(rest)) - float(durs[a])
        metrics = evaluate_model(res.model, [ds], tc.solver)
        got = {k: metrics.get(k) for k in targets}
        met = all(v is not None and v < targets[k] for k, v in got.items())
        out["runs"].append(
            {
                "name": name,
                "config": where,
                "mode": tc.training.mode,
                "optimizer": tc.optimizer.name,
                "iterations": res.iterations,
                "wall_incl_compile_s": wall,
                "wall_excl_compile_s": excl,
                "compile_and_setup_s": wall - excl,
                "median_iteration_ms": 1e3 * float(np.median(durs)) if durs.size else None,
                "final_loss": res.final_loss,
                "metrics": got,
                "targets": targets,
                "targets_met": met,
            }
        )
        progress(
            f"training: {name}: {res.iterations} iterations, {wall:.1f} s with compile, "
            f"{excl:.1f} s without; {got}; targets {'met' if met else 'NOT met'}"
        )
    return out


# ------------------------------------------------------------------ batch sweeps


def _lumped_setup(duration: float, beads: int = 2, dt: float = 1e-3):
    """The sweep's closed-loop pieces for the paper circle: `(params, ref, cable,
    state0, solver)` with RK4 at `dt` and the explicit-stability bead floor."""
    from udeslung.control.trajectories import Circle
    from udeslung.studies.sweep import closed_loop_setup, explicit_bead_mass_floor
    from udeslung.system.presets import seed

    params = seed()
    solver = SolverConfig(method="rk4", dt=dt)
    floor = explicit_bead_mass_floor(params, beads, dt)
    _, ref, cable, state0 = closed_loop_setup(
        params, Circle(radius=2.0, speed=5.0), beads=beads, duration=duration, min_bead_mass=floor
    )
    return params, ref, cable, state0, solver


def _saved(duration: float, save_dt: float = 0.01):
    return jnp.asarray(np.arange(0.0, duration + 0.5 * save_dt, save_dt))


def _throughput_row(batch: int, tm: Timing, duration: float) -> dict:
    return {
        "batch": batch,
        **tm.as_dict("s"),
        "trajectories_per_s": batch / tm.median,
        "simulated_s_per_wall_s": batch * duration / tm.median,
    }


def _perturbed_states(state0: SystemState, batch: int, scale: float = 0.02, seed: int = 0) -> SystemState:
    """`batch` copies of `state0` with the load displaced by up to `scale` m (the same
    displacement applied to the drones, so cables keep their length)."""
    d = jnp.asarray(np.random.default_rng(seed).uniform(-scale, scale, (batch, 3)))
    drones = eqx.tree_at(
        lambda b: b.pos,
        jtu.tree_map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), state0.drones),
        state0.drones.pos[None] + d[:, None, :],
    )
    load = eqx.tree_at(
        lambda b: b.pos,
        jtu.tree_map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), state0.load),
        state0.load.pos[None] + d,
    )
    return SystemState(drones=drones, load=load, cable=None)


@eqx.filter_jit
def _ude_batch(system, states, ts, solver):
    return jax.vmap(simulate, in_axes=(None, 0, None, None))(system, states, ts, solver)


def bench_sweep(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """Section 4 (see the module docstring)."""
    from udeslung.studies.sweep import fixed_substeps, run_members

    out: dict = {}
    dur = cfg.sweep_duration
    params, ref, cable, state0, solver = _lumped_setup(dur)
    ts = _saved(dur)
    sub = fixed_substeps(float(ts[1] - ts[0]), solver)  # as cable_mass_sweep steps
    rows = []
    for b in cfg.sweep_batches:
        masses = jnp.linspace(0.0, 0.2, int(b))
        reps = max(1, cfg.repeats if b <= 64 else cfg.repeats // 3 if b < 1024 else 1)
        tm, sol = time_call(
            lambda masses=masses: run_members(masses, params, ref, cable, state0, ts, solver, None, sub), reps
        )
        rows.append(
            {**_throughput_row(int(b), tm, dur), "all_succeeded": bool(np.all(np.asarray(sol.success)))}
        )
        progress(f"sweep: lumped batch {b}: {tm.median:.3f} s, {b / tm.median:.1f} trajectories/s")
    out["lumped"] = {
        "model": "LumpedCable(beads=2) + geometric controller, paper circle, RK4 dt=1 ms",
        "duration_s": dur,
        "rows": rows,
    }

    if cfg.sweep_members:
        out["cable_mass_sweep"] = bench_cable_mass_sweep(cfg, params, progress)

    # the UDE under vmap: perturbed initial states of the forward problem
    ude_rows = []
    usolver = SolverConfig(rtol=1e-6, atol=1e-8)
    for b in cfg.sweep_batches:
        states = _perturbed_states(pp.state0, int(b))
        reps = max(1, cfg.repeats if b <= 64 else cfg.repeats // 3 if b < 1024 else 1)
        tm, sol = time_call(lambda states=states: _ude_batch(pp.system, states, pp.ts, usolver), reps)
        steps = np.asarray(sol.num_steps)
        ude_rows.append(
            {
                **_throughput_row(int(b), tm, float(pp.ts[-1])),
                "steps_mean": float(steps.mean()),
                "steps_max": int(steps.max()),
            }
        )
        progress(f"sweep: UDE batch {b}: {tm.median:.4f} s, {b / tm.median:.1f} trajectories/s")
    out["ude"] = {
        "model": "paper network, Tsit5 rtol 1e-6, 2.5 s, initial load offsets up to 2 cm",
        "rows": ude_rows,
    }
    out["stragglers"] = bench_stragglers(cfg, progress)
    if cfg.shard_devices >= 2:
        out["sharding"] = bench_sharding(cfg, progress)
    return out


def bench_cable_mass_sweep(cfg: BenchConfig, params, progress=print, duration: float = 2.5) -> dict:
    """The cable-mass sweep of section 4: `cfg.sweep_members` masses 0–0.2 kg on the
    paper circle, `duration` s each, in chunks of `cfg.sweep_chunk`, on the threads
    `udeslung sweep --threads auto` uses (compile included: the target figure); then,
    compiled, one thread against those threads in this process, where there are at
    least 3 chunks (with 2 the second has none to run beside)."""
    from udeslung._threads import usable_cpus
    from udeslung.control.trajectories import Circle
    from udeslung.studies.sweep import cable_mass_sweep

    masses = np.linspace(0.0, 0.2, cfg.sweep_members)
    threads = usable_cpus(4)  # what `udeslung sweep --threads auto` uses
    run = lambda k: cable_mass_sweep(
        params, Circle(radius=2.0, speed=5.0), masses, duration=duration, batch=cfg.sweep_chunk, threads=k
    )
    t0 = time.perf_counter()
    res = run(threads)
    wall = time.perf_counter() - t0
    row = {
        "members": cfg.sweep_members,
        "chunk": cfg.sweep_chunk,
        "duration_s": duration,
        "threads": threads,
        "wall_s": wall,
        "solve_wall_s": res.wall_s,
        "succeeded": int(np.sum(res.success)),
    }
    progress(
        f"sweep: cable_mass_sweep of {cfg.sweep_members} members on {threads} threads: {wall:.1f} s "
        f"({int(np.sum(res.success))} succeeded)"
    )
    if threads > 1 and -(-cfg.sweep_members // cfg.sweep_chunk) >= 3:
        # compiled now: one thread against `threads`, alternating, in this process
        # (with 2 chunks the second one has no other to run beside)
        walls, rounds = {1: [], threads: []}, 2 if cfg.sweep_members <= 256 else 1
        for _ in range(rounds):
            for k in walls:
                walls[k].append(run(k).wall_s)
        one, many = min(walls[1]), min(walls[threads])
        row["threads_ab"] = {
            "runs_each": rounds, "one_thread_s": one, "threads_s": many,
            "speedup": one / many,
        }
        progress(f"sweep: compiled, best of {rounds}: one thread {one:.1f} s, "
                 f"{threads} threads {many:.1f} s ({one / many:.2f}x)")
    return row


def _threads_ab(c: dict) -> str:
    """The sentence on the sweep's one-thread / several-threads A/B, if it ran."""
    ab = c.get("threads_ab")
    if not ab:
        return ""
    runs = "one run each" if ab["runs_each"] == 1 else f"best of {ab['runs_each']} alternating runs each"
    return (f" Compiled, in the same process ({runs}): "
            f"one thread {_f(ab['one_thread_s'])} s, {c['threads']} threads {_f(ab['threads_s'])} s, "
            f"{ab['speedup']:.2f}× faster.")


def bench_stragglers(cfg: BenchConfig, progress=print) -> dict:
    """The wait-for-the-slowest cost of vmapped adaptive solves: lumped cables of mass
    0.002 … 0.2 kg (lighter = stiffer = more steps) with Tsit5, a batch of
    `straggler_members` members in random order and in 4 chunks, shuffled against
    sorted by mass (grouping similar members); against fixed-step RK4."""
    from udeslung.studies.sweep import run_members

    dur = cfg.straggler_duration
    params, ref, cable, state0, _ = _lumped_setup(dur, dt=1e-3)
    cable = eqx.tree_at(lambda c: c.min_bead_mass, cable, jnp.asarray(1e-4))
    ts = _saved(dur)
    adaptive = SolverConfig(rtol=1e-6, atol=1e-8, max_steps=200_000)
    b = cfg.straggler_members
    masses = np.geomspace(0.002, 0.2, b)
    shuffled = np.random.default_rng(0).permutation(masses)
    run = lambda m, s=adaptive: run_members(jnp.asarray(m), params, ref, cable, state0, ts, s)
    reps = max(1, cfg.repeats // 2)
    tm_all, sol = time_call(lambda: run(shuffled), reps)
    steps = np.asarray(sol.num_steps)
    chunks = 4 if b % 4 == 0 and b >= 4 else 1
    c = b // chunks
    tm_shuf, _ = time_call(lambda: [run(shuffled[i * c : (i + 1) * c]) for i in range(chunks)], reps)
    tm_sort, _ = time_call(lambda: [run(masses[i * c : (i + 1) * c]) for i in range(chunks)], reps)
    useful = lambda st: float(np.sum(st) / (st.size * np.max(st)))
    sorted_steps = np.asarray([steps[np.argsort(shuffled)][i * c : (i + 1) * c] for i in range(chunks)])
    shuf_steps = np.asarray([steps[i * c : (i + 1) * c] for i in range(chunks)])
    fixed = SolverConfig(method="rk4", dt=2e-4)
    tm_fixed, fsol = time_call(lambda: run(shuffled, fixed), reps)
    out = {
        "members": b,
        "chunks": chunks,
        "duration_s": dur,
        "masses_kg": [0.002, 0.2],
        "steps_min": int(steps.min()),
        "steps_max": int(steps.max()),
        "steps_mean": float(steps.mean()),
        "useful_fraction_one_batch": useful(steps),
        "useful_fraction_shuffled_chunks": float(np.mean([useful(s) for s in shuf_steps])),
        "useful_fraction_sorted_chunks": float(np.mean([useful(s) for s in sorted_steps])),
        "one_batch_s": tm_all.median,
        "shuffled_chunks_s": tm_shuf.median,
        "sorted_chunks_s": tm_sort.median,
        "speedup_sorted_over_shuffled": tm_shuf.median / tm_sort.median,
        "fixed_rk4_dt": 2e-4,
        "fixed_rk4_s": tm_fixed.median,
        "fixed_rk4_all_succeeded": bool(np.all(np.asarray(fsol.success))),
        "adaptive_all_succeeded": bool(np.all(np.asarray(sol.success))),
    }
    progress(
        f"sweep: stragglers: steps {out['steps_min']}..{out['steps_max']}, useful fraction "
        f"{out['useful_fraction_one_batch']:.2f}; shuffled chunks {tm_shuf.median:.2f} s, "
        f"sorted {tm_sort.median:.2f} s, fixed RK4 {tm_fixed.median:.2f} s"
    )
    return out


def sharding_child(devices: int, batch: int, duration: float, repeats: int) -> dict:
    """Run in a process started with `XLA_FLAGS=--xla_force_host_platform_device_count=
    devices`: the lumped sweep's `run_members` on one device, then with the batch axis
    sharded over all devices (`jax.sharding.NamedSharding`); the same code runs on
    GPUs and multi-host meshes."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    from udeslung.studies.sweep import run_members

    devs = jax.devices()
    params, ref, cable, state0, solver = _lumped_setup(duration)
    ts = _saved(duration)
    masses = np.linspace(0.0, 0.2, batch)
    one = jax.device_put(jnp.asarray(masses), devs[0])
    tm1, _ = time_call(lambda: run_members(one, params, ref, cable, state0, ts, solver), repeats)
    mesh = jax.sharding.Mesh(np.asarray(devs), ("batch",))
    sharded = jax.device_put(jnp.asarray(masses), NamedSharding(mesh, P("batch")))
    tmn, sol = time_call(lambda: run_members(sharded, params, ref, cable, state0, ts, solver), repeats)
    return {
        "devices": len(devs),
        "batch": batch,
        "duration_s": duration,
        "one_device_s": tm1.median,
        "sharded_s": tmn.median,
        "speedup": tm1.median / tmn.median,
        "output_sharding": str(sol.success.sharding),
        "trajectories_per_s_sharded": batch / tmn.median,
    }


def bench_sharding(cfg: BenchConfig, progress=print) -> dict:
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={cfg.shard_devices}"
    )
    env["JAX_PLATFORMS"] = env.get("JAX_PLATFORMS", "cpu")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    code = (
        "import json; from benchmarks import suite as b; "
        f"print('RESULT' + json.dumps(b.sharding_child({cfg.shard_devices}, {cfg.shard_batch}, "
        f"{cfg.sweep_duration}, {max(1, cfg.repeats // 2)})))"
    )
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=3600)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT")]
    if p.returncode != 0 or not lines:
        return {"error": (p.stderr.strip().splitlines() or ["no output"])[-1]}
    out = json.loads(lines[-1][len("RESULT") :])
    progress(f"sweep: sharded over {out['devices']} CPU devices: {out['speedup']:.2f}x one device")
    return out


# ------------------------------------------------------------------ scaling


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
    """Section 5: RK4 (dt 1 ms) cost per simulated second at hover against the number
    of drones (`ring(n)` with elastic, rigid and UDE cables) and the beads per cable
    (seed preset, `LumpedCable`; 0 beads = `ElasticCable`). Exponents are the
    log-log least-squares slopes over the points with n ≥ 4 (or N ≥ 4 beads), where
    per-call overheads no longer dominate. All points are compiled first, each inside a
    compiled program (`_scaling_points`), then timed round-robin: `cfg.repeats` rounds of
    5 calls each (`time_interleaved`), so the machine's slow spells do not bend the
    fitted slopes."""
    from udeslung.cables import ElasticCable, RigidCable
    from udeslung.cables.lumped import LumpedCable
    from udeslung.scenarios import hover, lumped_hover
    from udeslung.studies.sweep import explicit_bead_mass_floor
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
            cable = LumpedCable(beads=nb, min_bead_mass=explicit_bead_mass_floor(params, nb, 1e-3))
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


# ------------------------------------------------------------------ compile times


def bench_compile(cfg: BenchConfig, pp: PaperProblem, progress=print) -> dict:
    """Section 6: compile times (fresh functions, lower + compile) of `simulate`, the
    UDE train step and a gradient check; and backend-compile counts for repeated calls
    that must not recompile (new parameter values, new initial state, new saved-time
    values) against those that must (new shapes, a new static solver setting)."""
    from udeslung import gradcheck as gc

    out: dict = {}
    system, s0, ts = pp.system, pp.state0, pp.ts
    solver = SolverConfig(rtol=1e-6, atol=1e-8)
    from udeslung.solve.simulate import _simulate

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
    out["nested_jit"] = _nested_jit_compile(pp)
    out["cpu_emitters"] = _emitter_ab(lowered, flat.x0, repeats=max(3, cfg.repeats))

    # a UDE train step, as Trainer compiles it
    import optax

    from udeslung.ude.training import _ude_step

    out.update(_train_step_compile(optax, _ude_step))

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


def _nested_jit_compile(pp: PaperProblem, horizon: float = 1.0, dt: float = 0.01) -> dict:
    """Trace + lower and XLA-compile times of one reverse pass, with the vector field
    as a nested jit (`flat_term`'s default) and as a plain function (`jit=False`),
    in this process, the nested jit first (so it pays any first-use costs); the
    gradients must agree bit for bit. The loss: the paper network's RK4 solve over
    `horizon` s from the circle's first state, mean squared load-position error (m²)
    against the trained network's trajectory at every step, `fixed_step_checkpoints`
    stored."""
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


def _emitter_ab(lowered, x, repeats: int) -> dict | None:
    """XLA:CPU's MLIR fusion emitters (XLA's default) against its elemental emitter
    (what importing udeslung selects on jaxlib 0.10, `udeslung._xla`) for one lowered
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


def _train_step_compile(optax, step) -> dict:
    from udeslung.ude import LossStatic, fit_channel_scales, make_samples, make_windows
    from udeslung.ude.losses import substeps_for
    from udeslung.ude.models import ModelSpec, TensionNetwork, split
    from udeslung.ude.training import force_scale

    ds = paper_training_data(duration=0.5)
    samples = make_samples([ds])
    from udeslung.ude.features import Normalisation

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
    jax.block_until_ready(step(*args))
    first = time.perf_counter() - t0
    tm, _ = time_call(lambda: step(*args), 3)
    return {
        "train step (UDE, 0.2 s windows) compile_s": first - tm.median,
        "train step (UDE, 0.2 s windows) ms": 1e3 * tm.median,
    }


# ------------------------------------------------------------------ the whole run


def run_benchmarks(
    cfg: BenchConfig = FULL, sections=SECTIONS, progress: Callable[[str], None] = print
) -> dict:
    """Run `sections` (subset of `SECTIONS`) with sizes `cfg`; a JSON-ready dict with
    `machine` (recorded before and after: the load average matters on a shared
    machine), `config` and one entry per section (its wall time in `section_wall_s`)."""
    bad = [s for s in sections if s not in SECTIONS]
    if bad:
        raise ValueError(f"sections: expected a subset of {SECTIONS}, got {bad}")
    out: dict = {"machine": machine_info(), "config": dataclasses.asdict(cfg), "section_wall_s": {}}
    pp = None
    if any(s in sections for s in ("forward", "gradient", "sweep", "compile")):
        t0 = time.perf_counter()
        progress(f"setup: the paper's tension network, {cfg.direct_iterations} direct-training iterations")
        pp = paper_problem(direct_iterations=cfg.direct_iterations)
        out["section_wall_s"]["setup"] = time.perf_counter() - t0
    fns = {
        "forward": lambda: bench_forward(cfg, pp, progress),
        "gradient": lambda: bench_gradient(cfg, pp, progress),
        "training": lambda: bench_training(cfg, progress),
        "sweep": lambda: bench_sweep(cfg, pp, progress),
        "scaling": lambda: bench_scaling(cfg, progress),
        "compile": lambda: bench_compile(cfg, pp, progress),
    }
    for s in SECTIONS:
        if s in sections:
            t0 = time.perf_counter()
            out[s] = fns[s]()
            out["section_wall_s"][s] = time.perf_counter() - t0
    out["machine_after"] = {
        "load_average": list(os.getloadavg()),
        "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    return _jsonable(out)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


NOTES = """
- **Shared machine.** The figures above were taken on a 2-core machine shared with other jobs (see the
  load average at the top); absolute times are inflated and noisy, ratios measured in the same
  process are the reliable part. Rerun `udeslung bench` on an idle machine for absolute figures.
- **Forward solve, what bounds it.** The 2.5 s Tsit5 solve takes about 65 steps of 6 stages, so
  about 400 vector-field evaluations, each a few hundred operations on 3-vectors. XLA:CPU runs a
  loop in one of two ways. A loop whose body moves less than `xla_cpu_small_while_loop_byte_threshold`
  bytes per iteration becomes one compiled function. A larger one runs its body as a sequence of
  kernels, each launched by XLA's runtime. XLA's threshold is 1 kB, and diffrax's loops carry
  more than that (the stages, the saved states), so a solve used to be some 30,000 launches at
  50–170 ns each, most of its time (the last section counts and costs them). Importing udeslung
  raises the threshold to 1 MB on jaxlib 0.10 (`udeslung._xla`; `UDESLUNG_XLA_DEFAULTS=off` keeps
  XLA's), so a solve of one trajectory, its loss and its reverse pass compile as one function
  each. The figures in this file are with it. `python -m benchmarks.loops` times both settings in
  alternating child processes (an XLA backend option cannot differ within one process): the last
  section's *Small loops as one kernel*. The cost is in batches under `vmap`. There the step
  loop is over the threshold, and only diffrax's inner loops that write the saved states and
  times are under it (the compiled programs show which). As one function each they made one
  batched call slower in the A/B. Their loop state holds the whole batch's saved states, but
  the compiled program shows no copy of it, so the cause is not established. Earlier changes
  cut the work per step under XLA's setting: one flat state vector instead of a PyTree of 8
  leaves (`udeslung.flat_term`, about 3× faster), the network's layers as elementwise sums
  for single trajectories (`TensionNetwork.dense`, 1.24×), and one rotation matrix per body per evaluation
  (`SystemState.posed`). Unrolling the Runge–Kutta stages did not help (*Stages written out*),
  nor did the other XLA options tried (*XLA options*). The *Solver floor* line times diffrax's own
  machinery on a trivial vector field with the same steps. On the flat state, diffrax's
  fixed-step RK4 costs about what the hand-written `lax.scan` does per step (`simulate_fixed`), so
  `simulate_fixed` is a diffrax-free path with the same trajectory, not a speed-up.
- **Reverse mode, what bounds it.** The *What one reverse step costs* line in section 2 measures
  it. Under XLA's 1 kB loop threshold the vector field's VJP (its evaluation included) cost 4–6×
  one evaluation inside a compiled loop, and an RK4 step's VJP 5–7× the step: the transposed step
  has about three times as many kernels as the forward one, and each was launched. With the loops
  as one function each (*Forward solve* above) those ratios are about 2× and 1.6×, and what is
  left of the reverse pass over the forward one is the checkpointing: diffrax's
  recursive-checkpoint adjoint stores states in the forward pass and recomputes the steps between
  them backwards. Fixed-step rollouts and `gradcheck` store `fixed_step_checkpoints(steps)`.
  Until 2026-12-20 that was half the steps (every step up to 16): under XLA's threshold,
  storing every step was 1.4–1.7× *slower* for 20–1000-step solves (why was not established),
  and later about the same. With the loops as one function, storing every step is the cheaper,
  so it is now every step: 0.85–0.89× the time of storing half for the training loss (windows
  of 25–125 samples under `vmap`) and 0.87–0.93× for one 250-step window, bitwise the same
  gradients (scratch A/Bs of 10–15 alternating rounds). Section 2's *Checkpoints* line times the
  two side by side, but as separate medians of a few calls, not alternated: it measured every
  step at 0.87× half in the full run of 2026-12-20 and at 1.11× in the gradient rerun 40
  minutes later, a spread wider than the difference. Fewer checkpoints cost more: 16 and 8 gave
  6.5× and 7.3× one loss, against 4.47× for every step, in the same rounds. A `lax.scan` rollout
  (every step stored, or every step recomputed with `jax.checkpoint`) is no better, and compiles
  far slower as one function (section 2's last column). Tsit5's forward pass carries more
  per-step machinery (error norm, step control, dense output) that its reverse pass does not
  repeat, so its ratio is lower. Its step count is not known in advance, so it keeps diffrax's
  default checkpoints.
  Two changes to the right-hand side made both passes about 10–15 % cheaper (medians of an
  in-process A/B of the training loss and its gradient): the inputs' cubic spline is evaluated
  without `jnp.searchsorted`'s while-loop (`udeslung.system.inputs.cubic_evaluate`), and the 3 × 3
  products are elementwise sums (`udeslung.system.rotations.matvec`) rather than tiny dots.
- **SciPy ratio.** The NumPy right-hand side costs a few hundred µs per call (Python and NumPy
  dispatch on 3 × 3 arrays). The ratio is therefore roughly (SciPy calls × NumPy call cost) /
  (JAX steps × JAX step cost).
- **Gradients.** Central finite differences through the *adaptive* solver at rtol 1e-6 are
  poor (the step-size controller makes the loss non-smooth at that level: relative error
  about 4e-3). Through fixed-step RK4 they agree with reverse mode to 1e-8, but they cost
  2p = 526 solves.
- **Training.** `paper_ude` is dominated by compilation. Every curriculum stage has a new window
  length, hence a new shape and one compile of its program. Building one reverse pass splits
  into JAX's tracing and lowering (most of it the reverse pass of diffrax's checkpointed loop)
  and XLA's compile (section 6: 4.4 s and 7.4 s for the 2.5 s RK4 loss). The vector field enters
  every solve as a nested jit (`udeslung.flat_term`): XLA inlines it, so the program and its
  results are unchanged, but each JAX transformation of the solve handles one equation, with its
  transformed jaxprs cached, instead of the vector field's several hundred. That made tracing
  and lowering 2.5× faster (section 6's in-process A/B) and `paper_ude` in the quick study
  train in 36 s instead of 57 s on the same VM. Of the XLA options tried, one cuts the compile
  time: XLA:CPU's elemental kernel emitter instead of its MLIR fusion emitters
  (`--xla_cpu_use_fusion_emitters=false`), which importing udeslung selects on jaxlib 0.10
  (`udeslung._xla`; `UDESLUNG_XLA_DEFAULTS=off` keeps XLA's default). Compiled both ways in one
  process, the XLA compile of a reverse pass, a Tsit5 solve and the lumped truth simulator took
  0.56–0.84× as long, and the programs ran as fast (loss, gradient, RK4 and Tsit5 solves within
  ±3 % in the later round-robin slots) or faster (the lumped simulator vmapped over 8 and 64
  members 0.93× and 0.82×); section 6 repeats that A/B for the reverse pass. Fresh-cache quick
  studies took 169 and 178 s with it against 221 s twice without, alternating (summary wall
  times, [`results.md`](results.md)). No other
  option changed the compile time: `jax_optimization_level` O0/O1,
  `jax_exec_time_optimization_effort=-1`, `--xla_llvm_disable_expensive_passes`,
  `--xla_cpu_use_thunk_runtime=false`; `--xla_backend_optimization_level=0` made the gradient
  2× slower to run and compiled only 12 % faster. Two further changes keep this down. L-BFGS's
  line search runs on the host, so a stage compiles only the loss and its gradient (optax's
  in-graph zoom search made each stage's program 3× as costly to build). And the stages'
  programs compile ahead on worker threads. The iterations themselves are a small fraction of
  the time. `udeslung train` enables JAX's
  persistent compilation cache (`$UDESLUNG_CACHE`), so a rerun of the same configuration skips
  compiling (since the rollouts step with `udeslung.StepGrid`: diffrax's `StepTo` checks its
  grid with a host callback, and JAX does not store programs with host callbacks;
  [`ude.md`](ude.md)).
- **Sweeps.** Throughput under `vmap` rises with the batch up to a few hundred members and then
  falls (working set out of cache); chunks of 64–256 are the sweet spot, which is how
  `cable_mass_sweep` runs. A vmapped adaptive solve steps every member until the slowest is done:
  with cable masses over two decades only about a fifth of the steps are useful in one batch;
  grouping members of similar stiffness into chunks recovers most of it, a fixed-step solver avoids
  it by construction (and with the explicit-stability bead floor it is the sweep's default).
  XLA:CPU runs one vmapped chunk on about one core, so `cable_mass_sweep(..., threads=k)` (and
  `udeslung sweep --threads`, default the CPUs, at most 4) solves the chunks after the first
  `k` at a time on threads, with the same numbers; the cable-mass sweep above times both.
- **Sharding.** With 2 forced host devices on 2 cores the gain is bounded by the cores (and a
  single XLA CPU device already uses some intra-op threads); the same code shards over GPUs.
- **On a GPU.** `bash benchmarks/device_check.sh OUT` runs the sweep and training sections on
  JAX's default backend with the same code (the checkout on `PYTHONPATH`, nothing installed),
  each section's JSON written as it ends, and tabulates their speed-up over the CPU run merged in
  `docs/data/bench.json`, figure by figure at equal sizes (`benchmarks/speedup.py`).
- **Scaling.** Costs per simulated second at these sizes include the per-call and per-step solver
  overheads, which do not grow with n, so the fitted exponents are lower bounds of the asymptotic
  ones. Every model's work per evaluation is O(n): the inextensible models solve their constraint
  systems through the matrices' structure, the bodies' masses plus a rank-6 term through the load
  (`RigidCable`: one 6 × 6 solve, `docs/theory.md`; `RigidChainCable`: a tridiagonal block per
  chain as well, `docs/cables.md`). Until 2026-12-20 both assembled the matrix by `jacfwd` and
  solved it by LAPACK LU; the rigid model's cost then jumped between 16 and 24 drones (exponent
  1.30). In one process, round-robin, inside compiled programs (`python -m
  benchmarks.constraint_solves --out docs/data/constraint_solves.json`, RK4 dt 1 ms over 0.25 s),
  the dense solve took 5.0 / 4.6 / 3.7 / 3.3× the structured one for 2 / 4 / 8 / 16 rigid cables
  and 12.3× / 15.3× at 24 / 32 (exponents 1.26 against 0.67), and 6.4 / 8.0 / 9.1 / 10.5 / 15.9×
  for link chains of 1 / 2 / 4 / 8 / 16 beads (seed preset), with the same forces to 1e-14 N.
  Without a LAPACK call the step loops are compiled as one function each. Since 2026-12-20 this
  section times its points inside a compiled program (no per-call dispatch of a whole
  `Solution`, which is the same at every size and flattened the slopes) and round-robin, 5 calls
  in a row per point and round (`time_interleaved`), so that a slow spell of the VM lands on all
  the points. Its exponents rose with that (elastic 0.48 → 0.62, rigid 0.51 → 0.67 on the same
  code, 17:52 and 18:29 that day).
- **Recompilation.** `simulate` is compiled once per shape and per static solver setting; new
  parameter values, initial states and saved-time values reuse it (the table counts backend
  compiles with `jax.monitoring`). Sweeps pad their last chunk and training compiles one step per
  curriculum stage for the same reason.
"""


# ------------------------------------------------------------------ markdown


def _f(v, spec=".3g"):
    return "—" if v is None else format(v, spec)


def _targets(res: dict) -> list[str]:
    """Issue 8's targets against the measured values."""
    rows = []
    yes = lambda ok: "met" if ok else "**missed**"
    fw = res.get("forward")
    if fw:
        t = fw["cases"][0]["median_ms"]
        ip = fw.get("in_program")
        inner = "" if ip is None else (f" per `simulate` call; {ip['median_ms']:.2f} ms inside a "
                                       "compiled program")
        rows.append(("Forward 2.5 s UDE solve (Tsit5) after compile", "≤ 1 ms", f"{t:.2f} ms{inner}",
                     yes(t <= 1)))
        sp = fw.get("scipy", {})
        if "ratio_scipy_over_jax_tsit5" in sp:
            r = sp["ratio_scipy_over_jax_tsit5"]
            rows.append(("… faster than SciPy RK45 in the same run", "≥ 50×", f"{r:.0f}×", yes(r >= 50)))
    for c in res.get("gradient", {}).get("cases", []):
        r = c["ratio_reverse_over_forward"]
        if "lax.scan" in c["solver"]:  # gradcheck's second implementation, not what trains
            rows.append(("… the same RK4 loss as a hand-written `lax.scan` (gradcheck's second "
                         "implementation, not the training path)", "no target", f"{r:.2f}×", "reference"))
            continue
        rows.append(
            (f"Reverse-mode gradient / forward solve ({c['solver']})", "≤ 5×", f"{r:.2f}×", yes(r <= 5))
        )
    for r in res.get("training", {}).get("runs", []):
        if r["name"] == "paper_ude":
            w = r["wall_incl_compile_s"]
            rows.append(
                (
                    "`paper_ude` to target, wall incl. compile",
                    "≤ 60 s",
                    f"{w:.0f} s ({r['wall_excl_compile_s']:.0f} s excl.; figures "
                    f"{'met' if r['targets_met'] else 'not all met'})",
                    yes(w <= 60 and r["targets_met"]),
                )
            )
    c = res.get("sweep", {}).get("cable_mass_sweep")
    if c and c["members"] >= 1024:
        rows.append(
            (
                f"Sweep of {c['members']} cable masses, 2.5 s each",
                "≤ 60 s",
                f"{c['wall_s']:.1f} s",
                yes(c["wall_s"] <= 60),
            )
        )
    ex = res.get("scaling", {}).get("drone_exponents")
    if ex:
        rows.append(
            (
                "Scaling in the number of drones",
                "near-linear",
                ", ".join(f"{k} n^{v:.2f}" for k, v in ex.items()),
                yes(all(v <= 1.3 for v in ex.values())),
            )
        )
    if not rows:
        return []
    out = ["## Targets (issue 8)", "", "| target | wanted | measured | |", "|---|---|---|---|"]
    out += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return out + ["", "What bounds the misses is discussed under each section and in *Notes*. The last "
                  "section measures what the solves' loops cost: XLA's small-loop threshold both ways, "
                  "kernel launches counted and costed, the stage loop unrolled, XLA options.", ""]


# measured by `benchmarks/kernels.py` and `benchmarks/stage_loop.py`, outside the suite
BOUNDS = os.path.join(os.path.dirname(os.path.abspath(__file__)), "bounds.md")


def markdown(res: dict, command: str = "udeslung bench --out bench.json", notes: str = NOTES) -> str:
    """The results as the markdown of `docs/benchmarks.md`."""
    m = res["machine"]
    la = m["load_average"]
    L = [
        "# Benchmarks",
        "",
        f"Produced by `{command}` (the suite is `benchmarks/suite.py`) on {m['date']}. "
        "Every figure is the median of repeated calls after a "
        "warm-up call, each ended by `jax.block_until_ready`; compile time (warm-up minus median) is "
        "reported apart. Comparisons ran in the same process.",
        "",
        f"- Machine: {m['cpu']}, {m['cores']} cores, backend `{m['backend']}` ({', '.join(m['devices'])}), "
        f"{m['platform']}",
        f"- Versions: Python {m['python']}, JAX {m['jax']}, jaxlib {m['jaxlib']}, diffrax {m['diffrax']}, "
        f"equinox {m['equinox']}, NumPy {m['numpy']}, SciPy {m['scipy']}; float64",
        f"- Load average at the start: {la[0]:.2f} / {la[1]:.2f} / {la[2]:.2f} (1/5/15 min); at the end: "
        + " / ".join(f"{x:.2f}" for x in res.get("machine_after", {}).get("load_average", [])),
    ]
    # sections replaced by a later run (merged by hand): {"sections", "command", "date", "why", "raw"}
    for r in res.get("section_reruns", []):
        L.append(f"- **{', '.join(r['sections'])}** from a later run, `{r['command']}` at {r['date']}, "
                 f"{r['why']} (raw JSON `{r['raw']}`).")
    L.append("")
    L += _targets(res)
    if "forward" in res:
        fw = res["forward"]
        pr = fw["problem"]
        L += [
            "## 1. Forward solve: the paper's 2.5 s circle with its tension network",
            "",
            f"Seed preset, circle radius {pr['trajectory']['radius']} m at {pr['trajectory']['speed']} m/s, "
            f"{pr['network']['parameters']}-parameter network ({pr['network']['inputs']} → "
            f"{pr['network']['width']} tanh → {pr['network']['outputs']}) trained directly (loss "
            f"{pr['direct_loss']:.2e}), recorded inputs replayed (cubic), {pr['saved_times']} saved times.",
            "",
            "| solver | median (ms) | min (ms) | compile (s) | steps | µs/step | max load-position "
            "error vs rtol 1e-11 (m) |",
            "|---|---|---|---|---|---|---|",
        ]
        for c in fw["cases"]:
            L.append(
                f"| {c['solver']} | {_f(c['median_ms'])} | {_f(c['min_ms'])} | {_f(c['compile_s'])} | "
                f"{c['steps']} | {_f(c['us_per_step'])} | {_f(c['load_pos_error_vs_tight_m'], '.2e')} |"
            )
        sp = fw.get("scipy", {})
        L.append("")
        if "missing" in sp:
            L.append(f"SciPy baseline: {sp['missing']}.")
        elif sp:
            L += [
                f"**SciPy baseline** (the same model in NumPy, `solve_ivp` RK45, rtol {sp['rtol']:g}, atol "
                f"{sp['atol']:g}): {_f(sp['median_s'])} s, {sp['nfev']} right-hand-side calls of "
                f"{_f(sp['rhs_us'])} µs each. **Ratio SciPy / JAX Tsit5: "
                f"{sp['ratio_scipy_over_jax_tsit5']:.0f}×.** "
                f"Same model: right-hand sides agree to {sp['rhs_rel_error_vs_jax']:.1e} (relative), "
                f"trajectories to {sp['load_pos_diff_vs_jax_tsit5_m']:.1e} m (load position, both "
                "at rtol 1e-6; "
                f"SciPy vs rtol 1e-11: {sp['load_pos_diff_vs_tight_m']:.1e} m)."
            ]
        ly = fw.get("layers")
        if ly:
            L += [
                "",
                f"**Network layers.** The solves above compute the network's layers elementwise "
                f"(`TensionNetwork.dense = \"elementwise\"`, for one trajectory at a time). With matrix "
                f"products, the default (best under `vmap` over many trajectories), the {ly['solver']} solve "
                f"takes {_f(ly['dot_ms'])} ms in the same run, {ly['ratio_dot_over_elementwise']:.2f}× "
                f"(trajectories agree to {ly['load_pos_diff_m']:.1e} m).",
            ]
        ps = fw["per_step"]
        L += [
            "",
            f"**Per-step cost** (RK4, dt = {ps['dt']:g} s, {ps['steps']} steps): diffrax "
            f"{_f(ps['diffrax_rk4_us_per_step'])} µs/step, hand-written `lax.scan` RK4 of the same vector "
            f"field {_f(ps['scan_us_per_step'])} µs/step (ratio {ps['ratio_diffrax_over_scan']:.2f}×; "
            f"trajectories agree to {ps['scan_vs_diffrax_load_pos_diff_m']:.1e} m). One vector-field "
            f"evaluation inside a compiled loop: {_f(ps['vector_field_us'])} µs "
            f"(4 per RK4 step: {_f(ps['rk4_floor_us_per_step'])} µs). "
            f"`udeslung.simulate_fixed(system, state0, ts, substeps)` is that scan as a toolkit path "
            f"(same `Solution`, same trajectory): {_f(ps['simulate_fixed_us_per_step'])} µs/step. What acted "
            "on the solver overhead: the flat state vector (`udeslung.flat_term`) and the loops compiled "
            "as one function each (`udeslung._xla`); see *Notes*.",
            "",
        ]
        ip = fw.get("in_program")
        if ip:
            L += [
                f"**Inside a compiled program.** The {ip['solver']} solve, jitted with `simulate` inside "
                f"and returning only the load's positions, takes {_f(ip['median_ms'])} ms against "
                f"{_f(ip['simulate_call_ms'])} ms per `simulate` call. The difference is the call's "
                f"dispatch: {ip['arrays_in']} arrays in (the system's parameters, network and inputs, the "
                f"state, the times) and {ip['arrays_out']} out (the `Solution`).",
                "",
            ]
        fl = fw.get("solver_floor")
        if fl:
            L += [
                f"**Solver floor**: diffrax's own Tsit5 machinery for "
                f"{fl['steps']} steps — the same state size, saved times and step-size controller, on the "
                f"trivial `ẏ = −0.3 y` (a step cap forces the step count) — takes {_f(fl['median_ms'])} ms "
                f"({_f(fl['us_per_step'])} µs/step), {100 * fl['fraction_of_tsit5_solve']:.0f} % of the "
                "UDE solve above, before any model is evaluated.",
                "",
            ]
    if "gradient" in res:
        gr = res["gradient"]
        L += [
            "## 2. Gradient of the trajectory loss",
            "",
            f"{gr['parameters']} parameters; loss = the UDE training loss (per-channel scaled position "
            "and velocity errors at the saved times, the 2.5 s record as one window). "
            "Central differences at h = 1e-6 (2p evaluations), vmapped in chunks; sequential = 2p calls of "
            "the compiled loss.",
            "",
            "| solver | forward (ms) | reverse (ms) | reverse / forward | FD vmapped (ms) | FD "
            "sequential (ms) "
            "| FD / reverse | FD vs reverse (rel. L2) | compile reverse (s) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for c in gr["cases"]:
            seq = c.get("fd_central_sequential_ms")
            L.append(
                f"| {c['solver']} | {_f(c['forward']['median_ms'])} | {_f(c['reverse']['median_ms'])} | "
                f"{c['ratio_reverse_over_forward']:.2f} | {_f(c['fd_central_vmapped']['median_ms'])} | "
                f"{_f(seq)} | "
                f"{_f(c.get('ratio_fd_sequential_over_reverse', c['ratio_fd_vmapped_over_reverse']))}"
                f" | {_f(c['fd_vs_reverse']['rel_l2'], '.1e')} | {_f(c['reverse']['compile_s'])} |"
            )
        L.append("")
        for c in gr["cases"]:
            ev = c.get("other_checkpoints")
            if ev:
                L += [
                    f"**Checkpoints** ({c['solver']}): the reverse pass above stores "
                    f"{ev['checkpoints_default']} of the {ev['steps']} steps "
                    "(`fixed_step_checkpoints`, as training does). Storing "
                    f"{ev['checkpoints']} instead, the others recomputed backwards: "
                    f"{_f(ev['reverse']['median_ms'])} ms, "
                    f"{ev['ratio_reverse_over_forward']:.2f}× the forward evaluation, "
                    f"{ev['ratio_over_default_reverse']:.2f}× the reverse pass above "
                    f"(same gradient to {_f(ev['vs_default_gradient']['rel_l2'], '.1e')}).",
                    "",
                ]
        pb = gr.get("pullback")
        if pb:
            L += [
                f"**What one reverse step costs** (`pullback_costs`: compiled loops of {pb['loops']}, the "
                "network and system above on the flat state): a vector-field evaluation "
                f"{_f(pb['vector_field_us'])} µs, evaluation plus its VJP {_f(pb['vector_field_vjp_us'])} µs "
                f"({pb['vector_field_vjp_over_eval']:.1f}×); an RK4 step {_f(pb['rk4_step_us'])} µs, "
                f"step plus its VJP {_f(pb['rk4_step_vjp_us'])} µs ({pb['rk4_step_vjp_over_eval']:.1f}×).",
                "",
            ]
    if "training" in res:
        tr = res["training"]
        L += [
            "## 3. Training",
            "",
            f"The paper's circle, exact flatness data every {tr['data']['sample_dt_s']} s over "
            f"{tr['data']['duration_s']} s, `udeslung.ude.Trainer` with the experiment configs "
            f"({', '.join(sorted({r['config'] for r in tr['runs']}))}), judged over the whole record by "
            "`evaluate_model`. Compile excluded: the first iteration of each newly compiled step replaced "
            "by its stage's median iteration.",
            "",
            "| run | iterations | wall incl. compile (s) | excl. compile (s) | compile + setup (s) | "
            "median iteration (ms) | figures | targets met |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in tr["runs"]:
            r = dict(r, name=f"{r['name']} ({r['optimizer']})")
            figs = ", ".join(f"{k} {_f(v)} (target < {r['targets'][k]:g})" for k, v in r["metrics"].items())
            L.append(
                f"| {r['name']} | {r['iterations']} | {_f(r['wall_incl_compile_s'])} | "
                f"{_f(r['wall_excl_compile_s'])} | {_f(r['compile_and_setup_s'])} | "
                f"{_f(r['median_iteration_ms'])} | {figs} | {'yes' if r['targets_met'] else 'no'} |"
            )
        L.append("")
    if "sweep" in res:
        sw = res["sweep"]
        L += ["## 4. Batch sweeps under `vmap`", ""]
        for key, title in (("lumped", "Lumped-cable truth simulator"), ("ude", "UDE")):
            if key not in sw:
                continue
            L += [
                f"**{title}** ({sw[key]['model']}):",
                "",
                "| batch | wall (s) | compile (s) | trajectories/s | simulated s / wall s |",
                "|---|---|---|---|---|",
            ]
            for r in sw[key]["rows"]:
                L.append(
                    f"| {r['batch']} | {_f(r['median_s'])} | {_f(r['compile_s'])} | "
                    f"{_f(r['trajectories_per_s'])} | {_f(r['simulated_s_per_wall_s'])} |"
                )
            L.append("")
        if "cable_mass_sweep" in sw:
            c = sw["cable_mass_sweep"]
            L += [
                f"**Cable-mass sweep** (`cable_mass_sweep`, {c['members']} masses 0–0.2 kg, "
                f"{c['duration_s']} s each, chunks of {c['chunk']}, {c.get('threads', 1)} at a time): "
                f"{_f(c['wall_s'])} s wall including compile ({_f(c['solve_wall_s'])} s in the solves), "
                f"{c['succeeded']}/{c['members']} succeeded." + _threads_ab(c),
                "",
            ]
        if "stragglers" in sw:
            s = sw["stragglers"]
            L += [
                f"**Wait for the slowest** (Tsit5, {s['members']} lumped-cable members, cable mass "
                f"{s['masses_kg'][0]}–{s['masses_kg'][1]} kg, {s['duration_s']} s): steps per member "
                f"{s['steps_min']}–{s['steps_max']} (mean {s['steps_mean']:.0f}). A vmapped adaptive solve "
                "steps every member until the slowest is done, so only "
                f"{s['useful_fraction_one_batch']:.0%} of "
                f"the batch's steps are useful in one batch ({s['useful_fraction_shuffled_chunks']:.0%} in "
                f"{s['chunks']} shuffled chunks, {s['useful_fraction_sorted_chunks']:.0%} in "
                "chunks grouped by "
                f"mass). Wall: one batch {_f(s['one_batch_s'])} s, shuffled chunks "
                f"{_f(s['shuffled_chunks_s'])} s, "
                f"grouped chunks {_f(s['sorted_chunks_s'])} s ({s['speedup_sorted_over_shuffled']:.2f}×); "
                f"fixed-step RK4 at {s['fixed_rk4_dt']:g} s (no stragglers by construction): "
                f"{_f(s['fixed_rk4_s'])} s.",
                "",
            ]
        if "sharding" in sw:
            s = sw["sharding"]
            if "error" in s:
                L += [f"Sharding: failed ({s['error']}).", ""]
            else:
                L += [
                    "**Sharding** (`jax.sharding.NamedSharding` over the batch axis, "
                    f"{s['devices']} CPU devices "
                    f"via `XLA_FLAGS=--xla_force_host_platform_device_count`, batch {s['batch']}, "
                    f"{s['duration_s']} s): one device {_f(s['one_device_s'])} s, sharded "
                    f"{_f(s['sharded_s'])} s, "
                    f"speed-up {s['speedup']:.2f}×.",
                    "",
                ]
    if "scaling" in res:
        sc = res["scaling"]
        L += [
            "## 5. Scaling",
            "",
            f"Hover, RK4 dt = 1 ms over {sc['duration_s']} s; cost = wall s per simulated s"
            + (f", timed inside a compiled program, all points round-robin ({sc['rounds']} rounds of "
               f"{sc.get('burst', 1)} calls)." if "rounds" in sc else "."),
            "",
            "| drones n | elastic | rigid | UDE |",
            "|---|---|---|---|",
        ]
        for r in sc["drones"]:
            L.append(
                f"| {r['n']} | "
                + " | ".join(f"{_f(r[k]['cost_per_simulated_s'])}" for k in ("elastic", "rigid", "ude"))
                + " |"
            )
        ex = sc.get("drone_exponents", {})
        L += [
            "",
            "Fitted exponent (cost ∝ n^k, n ≥ 4): " + ", ".join(f"{k} {v:.2f}" for k, v in ex.items()),
            "",
            "| beads per cable | cost (s per simulated s) | µs/step |",
            "|---|---|---|",
        ]
        for r in sc["beads"]:
            L.append(f"| {r['beads']} | {_f(r['cost_per_simulated_s'])} | {_f(r['us_per_step'])} |")
        L += ["", f"Fitted exponent in the beads (N ≥ 4): {_f(sc.get('bead_exponent'), '.2f')}", ""]
    if "compile" in res:
        cp = res["compile"]
        L += ["## 6. Compile times and recompilation", "", "| what | seconds |", "|---|---|"]
        for k, v in cp.items():
            if k not in ("recompilation", "nested_jit", "cpu_emitters") and v is not None:
                L.append(f"| {k} | {_f(v)} |")
        nj = cp.get("nested_jit")
        if nj:
            L += [
                "",
                f"The vector field as a nested jit (`flat_term`'s default) against a plain function "
                f"(`jit=False`), one reverse pass of a {_f(nj['horizon_s'])} s RK4 solve "
                f"({nj['steps']} steps), in this process (the nested jit first, so it pays any "
                "first-use costs):",
                "",
                "| vector field | trace + lower (s) | XLA compile (s) |",
                "|---|---|---|",
                f"| plain function | {_f(nj['plain']['trace_lower_s'])} | {_f(nj['plain']['compile_s'])} |",
                f"| nested jit | {_f(nj['nested_jit']['trace_lower_s'])} "
                f"| {_f(nj['nested_jit']['compile_s'])} |",
                "",
                f"Trace + lower, plain / nested jit: {_f(nj['trace_lower_ratio'])}×; gradients "
                f"bit-identical: {'yes' if nj['gradients_bit_identical'] else '**no**'}.",
            ]
        em = cp.get("cpu_emitters")
        if em:
            L += [
                "",
                "XLA:CPU's kernel emitters for that reverse gradient (2.5 s), one lowered program "
                "compiled both ways in this process (the fusion emitters first): XLA's default, "
                "the MLIR fusion emitters, against the elemental emitter that importing udeslung "
                "selects on jaxlib 0.10 (`udeslung._xla`):",
                "",
                "| emitter | XLA compile (s) | run (ms, median) |",
                "|---|---|---|",
                f"| fusion emitters (XLA default) | {_f(em['fusion_emitters']['compile_s'])} "
                f"| {_f(em['fusion_emitters']['run_ms'])} |",
                f"| elemental (udeslung's setting) | {_f(em['elemental']['compile_s'])} "
                f"| {_f(em['elemental']['run_ms'])} |",
                "",
                f"Elemental / fusion emitters: compile {_f(em['compile_ratio'], '.2f')}×, run "
                f"{_f(em['run_ratio'], '.2f')}×; largest gradient difference {_f(em['max_abs_diff'])}.",
            ]
        L += [
            "",
            "Backend compiles during repeated `simulate` calls (counted with `jax.monitoring`):",
            "",
            "| call | compiles |",
            "|---|---|",
        ]
        for r in cp["recompilation"]:
            L.append(f"| {r['call']} | {r['backend_compiles']} |")
        L.append("")
    if notes:
        L += ["## Notes", "", notes.strip(), ""]
        if os.path.exists(BOUNDS):
            with open(BOUNDS) as f:
                L += [f.read().strip(), ""]
    return "\n".join(L) + "\n"
