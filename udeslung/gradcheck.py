"""Gradient accuracy: reverse mode, forward mode and finite differences side by side.

A generic engine for any scalar loss `f(θ)` of a PyTree `θ` of float arrays. It
measures, against a reference gradient, every way of obtaining `∇f`:

- automatic differentiation, as `ADMethod`s: reverse mode (`jax.grad`; through
  diffrax with the adjoint the loss was built with: recursive checkpointing or
  backsolve) and forward mode (`jax.jacfwd`; diffrax `ForwardMode`);
- finite differences on the flat parameter vector: `"forward"` (first order,
  `(f(x+h) − f(x))/h`), `"central"` (second order) and `"five_point"` (fourth order,
  `(f(x−2h) − 8f(x−h) + 8f(x+h) − f(x+2h))/12h`), over a sweep of absolute steps h;
- in float64 and float32. The loss must compute in the dtype of the `θ` it receives
  (udeslung enables x64 globally, so a float32 run is requested by casting `θ`
  explicitly; see `cast_floating`).

The reference is float64 reverse mode of a separate `reference_loss` (the same
model at tight solver tolerance), cross-checked against Richardson-extrapolated
central differences of that loss (`richardson_gradient`).

Error measures of a gradient `g` against the reference `r` (flat vectors):
`rel_l2 = ‖g − r‖₂/‖r‖₂`, `cosine = g·r/(‖g‖‖r‖)`, `worst = max_i |g_i − r_i| / ‖r‖_∞`
(the worst component, relative to the largest reference component). Timings are
wall seconds per gradient after compilation (`block_until_ready`, one warm-up,
median and minimum of `repeats`; on a shared machine the minimum is the better
estimate of the intrinsic cost), with the compile time (lower + compile) apart.

Finite-difference steps: `h` is absolute. The step actually taken in component i
is `h_i = fl(x_i + h) − x_i` in the run's dtype (so `x_i + h_i` is representable
and the quotient divides by the step really taken); where `h_i = 0` (h below the
resolution of x_i, e.g. h = 1e-10 in float32) the estimate is NaN and reported as
unresolved.
"""

import collections
import dataclasses
import math
import statistics
import time
from collections.abc import Callable, Sequence

import diffrax
import jax
import jax.numpy as jnp
import numpy as np

from ._threads import map_in_order
from ._validate import integer
from .dynamics import vector_field
from .solve.solvers import SolverConfig, flat_term, rk4_step
from .system.state import SystemState

FD_SCHEMES = ("forward", "central", "five_point")
AD_MODES = ("reverse", "forward")
DTYPES = {"float64": jnp.float64, "float32": jnp.float32}
DEFAULT_STEPS = tuple(float(10.0**-k) for k in range(1, 13))  # 1e-1 … 1e-12


# ---------------------------------------------------------------- PyTree helpers


def cast_floating(tree, dtype):
    """Cast every floating-point array leaf of `tree` to `dtype` (others untouched).

    `eqx.Module`s are rebuilt without running `__init__`, so validated parameter
    objects (e.g. `SystemParams`, which stores float64) can be cast to float32.
    """

    def cast(x):
        if isinstance(x, jax.Array | np.ndarray) and jnp.issubdtype(x.dtype, jnp.floating):
            return jnp.asarray(x, dtype=dtype)
        return x

    return jax.tree_util.tree_map(cast, tree)


class FlatParams:
    """Flatten a PyTree of float arrays to one vector and back, keeping the dtype of
    the vector (unlike `jax.flatten_util.ravel_pytree`, whose inverse casts back to
    the original leaf dtypes and would silently turn a float32 run into float64)."""

    def __init__(self, theta):
        leaves, self.treedef = jax.tree_util.tree_flatten(theta)
        for x in leaves:
            if not jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating):
                raise ValueError(f"theta: every leaf must be a float array, got dtype {jnp.asarray(x).dtype}")
        self.shapes = [jnp.shape(x) for x in leaves]
        self.sizes = [math.prod(s) for s in self.shapes]
        self.size = sum(self.sizes)
        if self.size == 0:
            raise ValueError("theta: has no parameters")
        self.x0 = jnp.concatenate([jnp.ravel(jnp.asarray(x, dtype=jnp.float64)) for x in leaves])

    def unravel(self, x):
        parts = jnp.split(x, np.cumsum(self.sizes)[:-1]) if len(self.sizes) > 1 else [x]
        return jax.tree_util.tree_unflatten(self.treedef,
                                            [p.reshape(s) for p, s in zip(parts, self.shapes, strict=True)])


def flat_loss(loss: Callable, flat: FlatParams) -> Callable:
    """`x (p,) -> loss(unravel(x))`, computing in the dtype of `x`."""

    def f(x):
        y = jnp.asarray(loss(flat.unravel(x)))
        if y.shape != ():
            raise ValueError(f"loss: must return a scalar, got shape {y.shape}")
        if y.dtype != x.dtype:
            raise ValueError(f"loss: returned {y.dtype} for {x.dtype} parameters; it must compute in "
                             "the parameters' dtype (cast its data with cast_floating)")
        return y

    return f


# ---------------------------------------------------------------- error measures


def compare(g, ref) -> dict:
    """Relative L2 error, cosine similarity and worst-component error of `g` against
    `ref` (flat float64 NumPy; NaN components make every measure NaN)."""
    g = np.asarray(g, dtype=np.float64)
    r = np.asarray(ref, dtype=np.float64)
    if not np.all(np.isfinite(g)):
        return {"rel_l2": math.nan, "cosine": math.nan, "worst": math.nan}
    nr, ng = np.linalg.norm(r), np.linalg.norm(g)
    return {
        "rel_l2": float(np.linalg.norm(g - r) / nr),
        "cosine": float(g @ r / (ng * nr)) if ng > 0 else math.nan,
        "worst": float(np.max(np.abs(g - r)) / np.max(np.abs(r))),
    }


# ---------------------------------------------------------------- finite differences


def _steps(x, h):
    """Per-component step actually representable in x's dtype (NumPy, x's dtype)."""
    x = np.asarray(x)
    return (x + np.asarray(h, x.dtype)) - x


def _batched_eval(floss, batch: int, compiled: Callable | None = None, threads: int = 1):
    """`points (m, p) -> f (m,)` (NumPy), vmapped in chunks of `batch` rows (one
    compile per dtype: the last chunk is padded). Points, chunks and values stay on
    the host as NumPy arrays, so no small eager JAX operation is compiled besides.
    `compiled`: the vmapped loss already compiled for chunks of `batch` rows (every
    chunk is then padded to `batch` rows). `threads` > 1: the chunks after the first
    run on that many threads at once (XLA releases the GIL while it runs, so they use
    that many cores; each chunk's values are the same as on one thread)."""
    f = compiled if compiled is not None else jax.jit(jax.vmap(floss))

    def run(points):
        points = np.asarray(points)
        m = points.shape[0]
        size = batch if compiled is not None else min(batch, m)
        chunks = []
        for start in range(0, m, size):
            chunk = points[start:start + size]
            k = chunk.shape[0]
            if k < size:
                chunk = np.concatenate([chunk, np.broadcast_to(chunk[:1], (size - k, chunk.shape[1]))])
            chunks.append(chunk)
        # the first chunk alone compiles `f`, if it is not compiled yet, before any thread starts
        out = map_in_order(lambda c: np.asarray(f(c)), chunks, threads, "udeslung-fd")
        return np.concatenate(list(out))[:m]

    return run


def fd_points(x, h, scheme: str):
    """Evaluation points (m, p) and the step vector (p,) of one FD gradient (NumPy,
    in the dtype of `x`)."""
    x = np.asarray(x)
    hv = _steps(x, h)
    e = np.diag(hv)
    xx = np.broadcast_to(x[None, :], e.shape)
    if scheme == "forward":
        return np.concatenate([x[None, :], xx + e]), hv
    if scheme == "central":
        return np.concatenate([xx + e, xx - e]), hv
    if scheme == "five_point":
        return np.concatenate([xx + e, xx - e, xx + 2 * e, xx - 2 * e]), hv
    raise ValueError(f"scheme: expected one of {FD_SCHEMES}, got {scheme!r}")


def fd_combine(f, hv, scheme: str):
    """FD gradient (p,) from the loss values `f` at `fd_points` (NumPy, in their dtype)."""
    f, hv = np.asarray(f), np.asarray(hv)
    p = hv.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        if scheme == "forward":
            g = (f[1:] - f[0]) / hv
        elif scheme == "central":
            g = (f[:p] - f[p:]) / (2 * hv)
        else:
            fp, fm, f2p, f2m = f[:p], f[p:2 * p], f[2 * p:3 * p], f[3 * p:]
            g = (f2m - 8 * fm + 8 * fp - f2p) / (12 * hv)
    return np.where(hv != 0, g, np.nan).astype(np.result_type(f, hv))


def fd_gradient(floss: Callable, x, h: float, scheme: str = "central", *, batch: int = 64, threads: int = 1):
    """Finite-difference gradient of the flat loss `floss` at `x` (dtype of `x`);
    `batch` evaluations per vmapped call, `threads` calls at once (`_batched_eval`)."""
    pts, hv = fd_points(x, h, scheme)
    return fd_combine(_batched_eval(floss, batch, threads=threads)(pts), hv, scheme)


def fd_sweep(floss: Callable, x, steps: Sequence[float], *, batch: int = 64, threads: int = 1) -> dict:
    """All three FD schemes at every step, sharing loss evaluations: per step the
    loss is evaluated at `x`, `x ± h e_i`, `x ± 2h e_i` (4p + 1 points), `batch` per
    vmapped call, `threads` calls at once.

    Returns `{scheme: array (len(steps), p)}` in the dtype of `x`.
    """
    return _sweep(_batched_eval(floss, batch, threads=threads), jax.jit(floss)(x), x, steps)


def _sweep(ev, f0, x, steps):
    out = {s: [] for s in FD_SCHEMES}
    p = x.shape[0]
    for h in steps:
        pts, hv = fd_points(x, h, "five_point")
        f = ev(pts)
        out["five_point"].append(fd_combine(f, hv, "five_point"))
        out["central"].append(fd_combine(f[:2 * p], hv, "central"))
        out["forward"].append(fd_combine(np.concatenate([np.asarray(f0)[None], f[:p]]), hv, "forward"))
    return {s: np.stack(v) for s, v in out.items()}


def richardson_gradient(floss: Callable, x, h0: float = 1e-2, levels: int = 4, *, batch: int = 64,
                        threads: int = 1):
    """Richardson-extrapolated central differences: `D(h0/2^k)`, k < levels, combined
    in a Neville tableau (eliminating h², h⁴, …). Returns `(gradient, error_estimate)`
    where the error estimate is the difference of the last two diagonal entries."""
    if levels < 2:
        raise ValueError(f"levels: must be >= 2, got {levels}")
    return _richardson(_batched_eval(floss, batch, threads=threads), x, h0, levels)


def _richardson(ev, x, h0, levels):
    rows = []
    for k in range(levels):
        pts, hv = fd_points(x, h0 / 2**k, "central")
        d = [np.asarray(fd_combine(ev(pts), hv, "central"), dtype=np.float64)]
        for j in range(1, k + 1):
            d.append(d[j - 1] + (d[j - 1] - rows[k - 1][j - 1]) / (4**j - 1))
        rows.append(d)
    return rows[-1][-1], np.abs(rows[-1][-1] - rows[-2][-1])


# ---------------------------------------------------------------- timing


def time_compiled(fn: Callable, *args, repeats: int = 5):
    """`(compiled, compile_s, (median_s, min_s))`: the compiled `jax.jit(fn)`, its
    lower+compile time and the median and fastest wall time of a call (after one
    warm-up), with `block_until_ready`. On a shared machine the minimum is the better
    estimate of the intrinsic cost; both are reported."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return compiled, compile_s, (statistics.median(times), min(times))


def time_python(fn: Callable, repeats: int = 3) -> tuple[float, float]:
    """`(median_s, min_s)` wall time of `fn()` (compiled inside; one warm-up call),
    with `block_until_ready`."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


# ---------------------------------------------------------------- float32 audit


def _sub_jaxprs(eqn):
    from jax.extend.core import ClosedJaxpr, Jaxpr

    for v in eqn.params.values():
        for q in (v if isinstance(v, tuple | list) else (v,)):
            if isinstance(q, ClosedJaxpr):
                yield q.jaxpr
            elif isinstance(q, Jaxpr):
                yield q


def _equations(jaxpr):
    """Every equation of `jaxpr` and of its sub-jaxprs (loops, conditionals, custom
    derivatives, nested jits), depth first."""
    for eqn in jaxpr.eqns:
        yield eqn
        for sub in _sub_jaxprs(eqn):
            yield from _equations(sub)


def float64_ops(fn: Callable, *args) -> list[str]:
    """Primitives in the jaxpr of `fn(*args)` (sub-jaxprs of loops, conditionals and
    custom derivatives included) whose output is a float64 array that is not weakly
    typed, i.e. real float64 arithmetic. Empty for a computation that is float32 end
    to end. Conversions of float64 constants (e.g. a module-level `jnp.array`) to
    float32 appear as `convert_element_type` only if their output is float64."""
    out = []
    for eqn in _equations(jax.make_jaxpr(fn)(*args).jaxpr):
        for v in eqn.outvars:
            aval = getattr(v, "aval", None)
            if getattr(aval, "dtype", None) == jnp.float64 and not getattr(aval, "weak_type", False):
                out.append(eqn.primitive.name)
    return out


def float32_audit(theta, loss: Callable, *, reverse: bool = True) -> dict:
    """Float64 operations left in the float32 loss and (`reverse`) its reverse-mode
    gradient at `θ` cast to float32 (`float64_ops`): `{"loss": {primitive: count},
    "reverse": …}`; empty when the float32 path computes in float32 end to end.
    Tracing a reverse pass through the solver takes seconds: `reverse=False` audits
    the loss alone (what float32 finite differences evaluate)."""
    flat = FlatParams(theta)
    f = flat_loss(loss, flat)
    x = flat.x0.astype(jnp.float32)
    count = lambda ops: dict(sorted(collections.Counter(ops).items()))
    out = {"loss": count(float64_ops(f, x))}
    if reverse:
        out["reverse"] = count(float64_ops(jax.grad(f), x))
    return out


# ---------------------------------------------------------------- trajectory losses


def state_error(pred: SystemState, target: SystemState):
    """Mean squared error over saved times and every drone and load state entry
    (positions m, velocities m/s, quaternions, body rates rad/s), unweighted."""
    leaves = lambda s: [s.drones.pos, s.drones.vel, s.drones.quat, s.drones.omega,
                        s.load.pos, s.load.vel, s.load.quat, s.load.omega]
    sq = [jnp.sum((a - b) ** 2) for a, b in zip(leaves(pred), leaves(target), strict=True)]
    count = sum(a.size for a in leaves(target))
    return sum(sq) / count


def trajectory_loss(make_system: Callable, state0: SystemState, ts, target: SystemState,
                    solver: SolverConfig = SolverConfig()) -> Callable:
    """A trajectory loss `θ -> state_error(solve(make_system(θ)), target)` for any
    model (the paper network's UDE loss is `UDEProblem.loss`, the training loss).

    - `make_system(θ) -> SlungLoadSystem`: the model as a function of the parameters.
    - `state0`: initial `SystemState` at `ts[0]`; `ts` (T,) s; `target`: `SystemState`
      with a leading T axis (the data).
    - `solver`: method, tolerances and adjoint (`"forward"` for forward mode; for
      `"recursive"`, `solver.adjoint_checkpoints` steps are stored).

    The loss computes in the dtype of θ's leaves: system, initial state, times and
    target are cast to it. A failed solve (step budget exhausted) gives NaN.
    """
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 1 or ts.shape[0] < 2 or not np.all(np.diff(ts) > 0):
        raise ValueError(f"ts: expected increasing times (T,), T >= 2, got shape {ts.shape}")

    def loss(theta):
        dtype = jax.tree_util.tree_leaves(theta)[0].dtype
        system = cast_floating(make_system(theta), dtype)
        y0 = cast_floating(state0, dtype)
        tsd = jnp.asarray(ts, dtype=dtype)
        term, flat0, unravel = flat_term(vector_field, y0)
        sol = diffrax.diffeqsolve(
            term, solver.solver(), t0=tsd[0], t1=tsd[-1],
            dt0=None if solver.dt is None else jnp.asarray(solver.dt, dtype), y0=flat0, args=system,
            saveat=diffrax.SaveAt(ts=tsd), stepsize_controller=solver.controller(),
            max_steps=solver.max_steps, adjoint=solver.adjoint_obj(), throw=False)
        err = state_error(jax.vmap(unravel)(sol.ys), cast_floating(target, dtype))
        return jnp.where(sol.result == diffrax.RESULTS.successful, err, jnp.nan)

    return loss


def scan_trajectory_loss(params, static, batch):
    """`udeslung.ude.losses.trajectory_loss(params, static, batch)` for
    `static.solver.method == "rk4"`, with the rollout written as two nested
    `jax.lax.scan`s instead of `diffrax.diffeqsolve`: the same steps (the `StepGrid` grid
    of `ude.losses.rollout`, `static.substeps` per sample interval), the same vector
    field and error terms, no solver machinery (reverse mode stores every step).
    Equal to the training loss to round-off; used to measure what diffrax's loop
    costs in the reverse pass. No failure flag (a diverging rollout gives NaN/inf)."""
    import equinox as eqx

    from .dynamics import SlungLoadSystem
    from .ude.losses import window_errors
    from .ude.models import with_dense

    if static.solver.method != "rk4":
        raise ValueError(f"solver.method: the scan rollout is fixed-step RK4 only, got "
                         f"{static.solver.method!r}")
    model = with_dense(eqx.combine(params, static.model), static.dense, windows=batch.ts.shape[0])
    m = static.substeps

    def one(ts, target, inputs, p):
        system = SlungLoadSystem(params=p, cable=model, inputs=inputs)
        term, y0, unravel = flat_term(vector_field, jax.tree_util.tree_map(lambda x: x[0], target))
        f = lambda t, y: term.vector_field(t, y, system)
        frac = jnp.arange(m, dtype=ts.dtype) / m

        def interval(y, pair):
            t0, t1 = pair
            grid = t0 + (t1 - t0) * frac
            ends = jnp.concatenate([grid[1:], t1[None]])

            def step(y, tt):
                return rk4_step(f, tt[0], y, tt[1] - tt[0]), None

            y, _ = jax.lax.scan(step, y, (grid, ends))
            return y, y

        _, ys = jax.lax.scan(interval, y0, (ts[:-1], ts[1:]))
        pred = jax.vmap(unravel)(jnp.concatenate([y0[None], ys]))
        errs = window_errors(pred, target, static.scales)
        return jnp.mean(jnp.stack(list(errs.values())))

    return jnp.mean(jax.vmap(one)(batch.ts, batch.target, batch.inputs, batch.params))


ROLLOUTS = ("diffrax", "scan")


def ude_loss(static, batch, rollout: str = "diffrax") -> Callable:
    """`θ -> udeslung.ude.losses.trajectory_loss(θ, static, batch)`, the UDE training
    loss itself (`rollout="diffrax"`), or `scan_trajectory_loss` (`"scan"`),
    computing in the dtype of θ: `static` (`LossStatic`: network skeleton and input
    normalisation, channel scales) and `batch` (`Windows`: times, recorded states,
    inputs, system parameters) are cast to it with `cast_floating`.

    The function has an attribute `for_vmap`: the same loss with the network's layers
    as matrix products (`LossStatic.dense = "dot"`), which `check_gradients` vmaps
    over points θ for finite differences."""
    from .ude.losses import trajectory_loss as training_loss

    if rollout not in ROLLOUTS:
        raise ValueError(f"rollout: expected one of {ROLLOUTS}, got {rollout!r}")
    fn = training_loss if rollout == "diffrax" else scan_trajectory_loss

    def make(static):
        def loss(theta):
            dtype = jax.tree_util.tree_leaves(theta)[0].dtype
            st, b = cast_floating((static, batch), dtype)
            return fn(theta, st, b)
        return loss

    loss = make(static)
    # vmapped over many points θ (finite differences) the network's matrix products pay
    loss.for_vmap = make(dataclasses.replace(static, dense="dot"))
    return loss


# ---------------------------------------------------------------- the paper network's UDE loss


@dataclasses.dataclass(frozen=True)
class UDEProblem:
    """The UDE training loss of one record, for the gradient check.

    - `theta`: trainable arrays of the tension network (`udeslung.ude.split`);
      `model`: the rest of the network (skeleton, input normalisation).
    - `windows`: the record as one `udeslung.ude.Windows` window (every sample);
      `scales`: the loss's `ChannelScales`; `sample_dt`: s between samples.
    - `make_system(θ) -> SlungLoadSystem` with the network as cable model and the
      window's inputs; `state0`, `ts` (T,) s, `target` (T, …): start state, sample
      times and recorded states (for users that integrate the model themselves).
    - `direct_loss(θ)`: the direct tension loss on the record's labels (for
      `train_direct`).
    - `info`: JSON-ready description (preset, trajectory, parameters, loss).
    """

    theta: object
    model: object
    windows: object
    scales: object
    sample_dt: float
    make_system: Callable
    state0: SystemState
    ts: np.ndarray
    target: SystemState
    direct_loss: Callable
    info: dict

    def loss_static(self, solver: SolverConfig):
        """The `udeslung.ude.LossStatic` of the training loss with `solver`."""
        from .ude.losses import LossStatic, substeps_for

        return LossStatic(model=self.model, solver=solver, scales=self.scales,
                          substeps=substeps_for(solver, self.sample_dt))

    def loss(self, solver: SolverConfig, rollout: str = "diffrax") -> Callable:
        """`θ -> udeslung.ude.losses.trajectory_loss(θ, static, windows)` (see `ude_loss`)."""
        return ude_loss(self.loss_static(solver), self.windows, rollout)

    def num_steps(self, solver: SolverConfig) -> int | None:
        """Steps of one rollout for a fixed-step solver (None for adaptive ones)."""
        if solver.method != "rk4":
            return None
        return self.loss_static(solver).substeps * (int(np.shape(self.ts)[0]) - 1)

    def at(self, theta) -> "UDEProblem":
        return dataclasses.replace(self, theta=theta)


def paper_ude_problem(*, preset: str = "seed", radius: float = 2.0, speed: float = 5.0,
                      horizon: float = 1.0, sample_dt: float = 0.1, width: int = 20, depth: int = 1,
                      seed: int = 0, record=None) -> UDEProblem:
    """The paper's UDE: its tension network (massless, free 3-vector output, 9 inputs
    → `depth` × `width` tanh → 3; 263 parameters by default) as the cable model of
    the `preset` system, and its load circle (`radius` m, `speed` m/s, exact
    flatness data) sampled every `sample_dt` s over `horizon` s as one training
    window (recorded thrusts and moments replayed as the training loss does). The
    network is at random initialisation (PRNG `seed`), inputs normalised on the
    record, force unit the record's RMS tension. The loss is the UDE training loss
    (`udeslung.ude.losses.trajectory_loss`, channel scales fitted on the record).

    `record`: a `Dataset` to take the samples from instead (its system, its
    trajectory, every `sample_dt` s from its first sample over `horizon` s; its
    sample interval must divide `sample_dt`), e.g. `paper_circle.npz` of
    `experiments/ude_data.py`, the same exact flatness samples without computing
    them again; `preset`, `radius` and `speed` are then not used."""
    import equinox as eqx

    from .control.flatness import generate_dataset
    from .control.trajectories import Circle
    from .data.dataset import initial_state
    from .dynamics import SlungLoadSystem, external_wrenches
    from .system.presets import get_preset
    from .ude import ModelSpec, TensionNetwork, cable_features, fit_channel_scales, make_windows, split
    from .ude.data import record_states
    from .ude.features import fit_normalisation

    if not (horizon > 0 and sample_dt > 0 and horizon >= sample_dt):
        raise ValueError(f"horizon/sample_dt: need horizon >= sample_dt > 0 s, got {horizon}, {sample_dt}")
    if record is None:
        params = get_preset(preset)
        ts = np.arange(0.0, horizon + 0.5 * sample_dt, sample_dt)
        ds = generate_dataset(params, Circle(radius=radius, speed=speed), ts)
        about = {"preset": preset, "trajectory": {"type": "Circle", "radius": radius, "speed": speed}}
    else:
        ds = _record_samples(record, horizon, sample_dt)
        params = ds.system_params()
        ts = np.asarray(ds.t)
        about = {"record": record.source, "record_settings": record.meta.get("settings")}
    target = record_states(ds)
    windows = make_windows([ds], None)
    scales = fit_channel_scales(target)
    spec = ModelSpec(width=width, depth=depth)

    def feats(state, thrust, moment):
        ext = external_wrenches(params, state, thrust, moment)
        return cable_features(params, state, ext, use_accel=True, cable_inputs=False)

    x = jax.jit(jax.vmap(feats))(target, jnp.asarray(ds.thrust), jnp.asarray(ds.moment))
    x = x.reshape(-1, spec.in_size)
    rms_t = float(np.sqrt(np.mean(np.sum(ds.tension_drone**2, axis=-1))))
    norm = fit_normalisation(np.asarray(x), rms_t, use_accel=True, cable_inputs=False)
    network = TensionNetwork(spec, norm, key=jax.random.PRNGKey(seed))
    theta, model = split(network)
    inputs0 = jax.tree_util.tree_map(lambda a: a[0], windows.inputs)

    def make_system(th):
        return SlungLoadSystem(params=params, cable=eqx.combine(th, model), inputs=inputs0)

    n_params = int(sum(a.size for a in jax.tree_util.tree_leaves(theta)))
    info = {**about, "horizon_s": horizon, "sample_dt_s": sample_dt, "samples": int(ts.shape[0]),
            "network": {"inputs": spec.in_size, "width": width, "depth": depth, "outputs": spec.out_size,
                        "activation": spec.activation, "parameters": n_params},
            "loss": {"function": "udeslung.ude.losses.trajectory_loss", "windows": 1,
                     "channels": scales.names()},
            "init_seed": seed, "force_scale_N": rms_t}
    tension = jnp.asarray(ds.tension_drone)

    def direct_loss(th):
        cable = eqx.combine(th, model)

        def one(t, state, thrust, moment):
            return cable(t, state, params, external_wrenches(params, state, thrust, moment)).on_drone

        pred = jax.vmap(one)(jnp.asarray(ds.t), target, jnp.asarray(ds.thrust), jnp.asarray(ds.moment))
        return jnp.mean(jnp.sum((pred - tension) ** 2, -1)) / rms_t**2

    return UDEProblem(theta=theta, model=model, windows=windows, scales=scales, sample_dt=float(sample_dt),
                      make_system=make_system, state0=initial_state(ds), ts=ts, target=target,
                      direct_loss=direct_loss, info=info)


def _record_samples(record, horizon: float, sample_dt: float):
    """`record` every `sample_dt` s from its first sample over `horizon` s."""
    t = np.asarray(record.t, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    every = int(round(sample_dt / dt)) if np.isfinite(dt) and dt > 0 else 0
    if every < 1 or abs(every * dt - sample_dt) > 1e-9 * max(1.0, sample_dt):
        raise ValueError(f"record {record.source!r}: its sample interval {dt:g} s does not divide "
                         f"sample_dt = {sample_dt:g} s")
    samples = int(round(horizon / sample_dt))
    if samples * every >= t.size or t[samples * every] - t[0] < horizon - 1e-9:
        raise ValueError(f"record {record.source!r}: spans {t[-1] - t[0]:g} s, shorter than "
                         f"horizon = {horizon:g} s")
    return record.slice(0, samples * every + 1, every)


def train_direct(problem: UDEProblem, iterations: int = 500, learning_rate: float = 1e-2) -> tuple:
    """Train the problem's network directly on the record's tension labels (the
    paper's section IV-B: Adam, MSE of the force on each drone over the label RMS²).
    Returns `(trained UDEProblem, final direct loss)`."""
    import optax

    loss = problem.direct_loss
    opt = optax.adam(learning_rate)

    @jax.jit
    def step(th, st):
        val, g = jax.value_and_grad(loss)(th)
        upd, st = opt.update(g, st, th)
        return optax.apply_updates(th, upd), st, val

    th, st = problem.theta, opt.init(problem.theta)
    for _ in range(int(iterations)):
        th, st, _ = step(th, st)
    return problem.at(th), float(jax.jit(loss)(th))


# ---------------------------------------------------------------- reverse-pass cost of each adjoint


def adjoint_options(solver: SolverConfig, num_steps: int | None) -> dict:
    """The ways of obtaining the reverse-mode gradient of a loss solved with `solver`,
    as `{name: (SolverConfig, rollout, mode)}` (mode `"value"` for the loss itself):

    - `loss`: one forward evaluation (the baseline);
    - `checkpoint-default`: recursive checkpointing with diffrax's default number of
      checkpoints (≈ √(2·max_steps); the other steps are recomputed backwards);
    - `checkpoint-every-step`: every step stored (`adjoint_checkpoints`: the
      solver's own if set, else `num_steps` for a fixed-step solver, else the step
      budget `max_steps`);
    - `checkpoint-half` (known `num_steps` only): half the steps stored (rounded up; the
      others recomputed), the toolkit's choice for fixed-step solves until 2026-12-20
      (`fixed_step_checkpoints` now stores every step);
    - `backsolve`: the continuous adjoint (optimise-then-discretise);
    - fixed step only: `scan` (the same RK4 steps as nested `lax.scan`s, plain
      `jax.grad`) and `loss-scan` (its forward evaluation).
    """
    base = {f.name: getattr(solver, f.name) for f in dataclasses.fields(solver)}
    sv = lambda **k: SolverConfig(**{**base, **k})
    every = solver.adjoint_checkpoints or (num_steps if num_steps is not None else solver.max_steps)
    out = {
        "loss": (solver, "diffrax", "value"),
        "checkpoint-default": (sv(adjoint="recursive", adjoint_checkpoints=None), "diffrax", "reverse"),
        "checkpoint-every-step": (sv(adjoint="recursive", adjoint_checkpoints=int(every)), "diffrax",
                                  "reverse"),
        "backsolve": (sv(adjoint="backsolve", adjoint_checkpoints=None), "diffrax", "reverse"),
    }
    if num_steps is not None:
        half = (int(num_steps) + 1) // 2
        out["checkpoint-half"] = (sv(adjoint="recursive", adjoint_checkpoints=half), "diffrax", "reverse")
    if solver.method == "rk4":
        out["loss-scan"] = (solver, "scan", "value")
        out["scan"] = (solver, "scan", "reverse")
    return out


def time_gradients(theta, losses: dict, *, baseline: str = "loss", repeats: int = 9,
                   dtype: str = "float64", cache: dict | None = None, compile_workers: int = 1,
                   progress: Callable[[str], None] | None = None) -> dict:
    """Wall time of several loss evaluations and gradients at `θ`, in one process.

    `losses`: `{name: (loss, mode)}` with mode `"value"` (the loss), `"reverse"`
    (`jax.grad`) or `"forward"` (`jax.jacfwd`). Everything is compiled first (compile
    time reported apart, `cache` as in `check_gradients`), warmed up once, then timed
    **round-robin**: each of `repeats` rounds calls every function once
    (`block_until_ready`), so a load change on a shared machine hits all of them
    alike. Per name: `median_s`, `min_s`, `compile_s`, and against `baseline`:
    `ratio` (median over rounds of the same-round ratio), `ratio_min` (ratio of the
    minima) and `ratio_median` (ratio of the medians); and the process CPU time
    (`time.process_time`, all threads of this process: on a machine shared with other
    jobs it counts only this process's work, so it is the load-insensitive cost)
    `cpu_median_s`, `cpu_min_s` and `ratio_cpu` (median of same-round CPU ratios).
    `compile_workers`: programs compiled at a time (`compile_programs`).
    """
    say = progress or (lambda msg: None)
    if baseline not in losses:
        raise ValueError(f"baseline: {baseline!r} is not one of the losses {sorted(losses)}")
    if dtype not in DTYPES:
        raise ValueError(f"dtype: expected one of {tuple(DTYPES)}, got {dtype!r}")
    flat = FlatParams(theta)
    x = flat.x0.astype(DTYPES[dtype])
    cache = {} if cache is None else cache
    fns, rows = {}, {}
    for name, (_, mode) in losses.items():
        if mode not in ("value", *AD_MODES):
            raise ValueError(f"losses[{name!r}]: mode must be 'value', 'reverse' or 'forward', got {mode!r}")
    kinds = {name: "loss" if mode == "value" else mode for name, (_, mode) in losses.items()}
    compile_programs(cache, flat, [(kinds[name], loss, dtype) for name, (loss, _) in losses.items()],
                     workers=compile_workers, progress=say)
    for name, (loss, mode) in losses.items():
        build, _ = _program(kinds[name], loss, flat, dtype)
        fns[name], c = _compile_cached(cache, kinds[name], loss, flat, dtype, x, build)
        jax.block_until_ready(fns[name](x))
        rows[name] = {"mode": mode, "compile_s": c}
    times = {name: [] for name in fns}
    cpu = {name: [] for name in fns}
    say(f"timing {len(fns)} functions round-robin, {repeats} rounds")
    for _ in range(max(1, int(repeats))):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(fn(x))
            times[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    base, cbase = times[baseline], cpu[baseline]
    paired = lambda a, b: statistics.median([u / v for u, v in zip(a, b, strict=True)])
    for name, ts in times.items():
        rows[name].update(median_s=statistics.median(ts), min_s=min(ts),
                          ratio=paired(ts, base), ratio_min=min(ts) / min(base),
                          ratio_median=statistics.median(ts) / statistics.median(base),
                          cpu_median_s=statistics.median(cpu[name]), cpu_min_s=min(cpu[name]),
                          ratio_cpu=paired(cpu[name], cbase) if min(cbase) > 0 else None)
    return _jsonable({"dtype": dtype, "repeats": int(repeats), "baseline": baseline, "n_params": flat.size,
                      "functions": rows})


def _cache_key(kind, loss, flat: FlatParams, dname: str) -> tuple:
    return (kind, id(loss), dname, flat.treedef, tuple(flat.shapes))


def _compile_cached(cache, kind, loss, flat, dname, x, build):
    """`(compiled, compile_s)` of `build()` at `x`, compiled once per (function, dtype)
    across calls sharing `cache`; the compile time reported is the first one."""
    key = _cache_key(kind, loss, flat, dname)
    if key not in cache:
        t0 = time.perf_counter()
        fn = jax.jit(build()).lower(x).compile()
        cache[key] = (fn, time.perf_counter() - t0, loss)  # the loss is kept alive: its id stays unique
    return cache[key][0], cache[key][1]


def _program(kind, loss, flat: FlatParams, dname: str):
    """`(build, example argument)` of one program of a check: `kind` is `"loss"`,
    an AD mode (`"reverse"`, `"forward"`) or `("vmap", rows)` (the loss vmapped over
    chunks of `rows` points, for finite differences)."""
    x = flat.x0.astype(DTYPES[dname])
    if kind == "loss":
        return (lambda: flat_loss(loss, flat)), x
    if kind in AD_MODES:
        return (lambda: _ad_grad(flat_loss(loss, flat), kind)), x
    # a loss may carry the same function written for evaluation under vmap (`ude_loss`)
    batched = getattr(loss, "for_vmap", loss)
    return (lambda: jax.vmap(flat_loss(batched, flat))), jnp.zeros((kind[1], flat.size), x.dtype)


def compile_programs(cache: dict, flat: FlatParams, programs, *, workers: int = 1,
                     progress: Callable[[str], None] | None = None) -> None:
    """Compile every `(kind, loss, dtype)` of `programs` (see `_program`) not yet in
    `cache`, `workers` at a time on threads, before anything is timed.

    XLA releases the GIL while it compiles, so on a multi-core CPU one program
    compiles while the next is traced (tracing itself holds the GIL). Each program's
    `compile_s` is its own trace + lower + compile wall time, which is longer than
    alone when programs overlap; `workers=1` compiles them one after another."""
    todo, seen = [], set()
    for kind, loss, dname in programs:
        key = _cache_key(kind, loss, flat, dname)
        if key not in cache and key not in seen:
            seen.add(key)
            todo.append((kind, loss, dname))
    if not todo:
        return
    if progress is not None:
        progress(f"compiling {len(todo)} programs" + (f", {workers} at a time" if workers > 1 else ""))

    def one(item):
        kind, loss, dname = item
        build, x = _program(kind, loss, flat, dname)
        _compile_cached(cache, kind, loss, flat, dname, x, build)

    if workers <= 1 or len(todo) == 1:
        for item in todo:
            one(item)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=int(workers)) as pool:
        for fut in [pool.submit(one, item) for item in todo]:
            fut.result()


# ---------------------------------------------------------------- the check


@dataclasses.dataclass(frozen=True)
class ADMethod:
    """One automatic-differentiation method: `loss(θ)` differentiated with `mode`
    (`"reverse"`: `jax.grad`, `"forward"`: `jax.jacfwd`). For a diffrax loss, build
    `loss` with the matching adjoint (`SolverConfig(adjoint=...)`; forward mode needs
    `adjoint="forward"`). `dtypes`: the dtypes to measure it in (None: all of the
    check's)."""

    name: str
    loss: Callable
    mode: str = "reverse"
    dtypes: tuple | None = None

    def __post_init__(self):
        if self.mode not in AD_MODES:
            raise ValueError(f"ADMethod.mode: expected one of {AD_MODES}, got {self.mode!r}")
        if self.dtypes is not None and any(d not in DTYPES for d in self.dtypes):
            raise ValueError(f"ADMethod.dtypes: expected None or a subset of {tuple(DTYPES)}, "
                             f"got {self.dtypes!r}")
        if not self.name:
            raise ValueError("ADMethod.name: must be non-empty")

    def measured_in(self, dtype: str) -> bool:
        return self.dtypes is None or dtype in self.dtypes


def _ad_grad(floss, mode):
    return jax.grad(floss) if mode == "reverse" else jax.jacfwd(floss)


def check_gradients(
    theta,
    *,
    methods: Sequence[ADMethod],
    fd_loss: Callable | None,
    reference_loss: Callable,
    steps: Sequence[float] = DEFAULT_STEPS,
    dtypes: Sequence[str] = ("float64", "float32"),
    richardson_h0: float | Sequence[float] = (1e-2, 1e-3, 1e-4),
    richardson_levels: int = 4,
    repeats: int = 5,
    fd_repeats: int = 1,
    batch: int = 64,
    time_sequential_fd: bool = True,
    progress: Callable[[str], None] | None = None,
    cache: dict | None = None,
    compile_workers: int = 1,
    fd_threads: int = 1,
) -> dict:
    """Measure every gradient method of a scalar loss at `θ` against the reference.

    **Arguments:**

    - `theta`: PyTree of float arrays, the point (p parameters in all).
    - `methods`: AD methods to measure (each in every dtype of `dtypes`).
    - `fd_loss`: the loss for finite differences (None: no FD); usually the same
      model and solver settings as the methods.
    - `reference_loss`: the loss whose float64 reverse-mode gradient is the
      reference (same model at tight solver tolerance; may be one of the methods'
      losses, then it is compiled once).
    - `steps`: FD steps h (absolute). `dtypes`: subset of `"float64"`, `"float32"`.
    - `richardson_h0`, `richardson_levels`: the Richardson cross-check; with several
      starting steps h0 the one with the smallest own error estimate (the difference
      of the tableau's last two diagonal entries, which does not use the reference)
      is kept, since too large an h0 is outside the asymptotic range of a loss with
      strong high-order curvature and too small an h0 is dominated by round-off.
    - `repeats`: timing repeats for AD gradients and the loss; `fd_repeats` for FD
      gradients. `batch`: vmap chunk for FD evaluations (rows per call).
    - `time_sequential_fd`: also time a float64 central-difference gradient as 2p
      separate calls of the compiled loss (how a finite-difference package runs).
    - `cache`: a dict kept across calls at several points θ of the same structure
      (same loss objects) so that each function is compiled once; the compile time
      reported is the first one.
    - `compile_workers`: every program of the check (reference, AD methods, losses,
      vmapped finite-difference losses) is compiled first, this many at a time
      (`compile_programs`), then everything is measured.
    - `fd_threads`: vmapped finite-difference calls run this many at a time
      (threads) in the Richardson cross-check and the step sweep, which are not
      timed; the timed FD gradients (their rows' `time_s`) run one call at a time.

    Returns a JSON-ready dict (NaN as None): `n_params`, `reference`, `methods` (one
    row per method and dtype; FD rows at their best step), `fd_sweep` (every step),
    `timing` (loss evaluation, sequential FD, `round_robin`: the float64 loss and AD
    gradients timed by `time_gradients`, and `ratios` / `ratios_min`: AD gradient
    over one loss evaluation from that round-robin timing (median of same-round
    ratios / ratio of minima), FD over the fastest reverse-mode gradient (its
    round-robin median / minimum where the round robin ran, else its own timing)).
    """
    say = progress or (lambda msg: None)
    for d in dtypes:
        if d not in DTYPES:
            raise ValueError(f"dtypes: expected a subset of {tuple(DTYPES)}, got {d!r}")
    steps = [float(h) for h in steps]
    if not steps or any(not h > 0 for h in steps):
        raise ValueError(f"steps: need at least one step, all > 0, got {steps}")
    h0s = [float(h) for h in (richardson_h0 if isinstance(richardson_h0, Sequence) else [richardson_h0])]
    if not h0s or any(not h > 0 for h in h0s) or richardson_levels < 2:
        raise ValueError(f"richardson_h0/levels: need steps h0 > 0 and levels >= 2, got {richardson_h0}, "
                         f"{richardson_levels}")
    fd_threads = integer("fd_threads", fd_threads, 1)
    flat = FlatParams(theta)
    p = flat.size
    xs = {d: flat.x0.astype(DTYPES[d]) for d in ("float64", *dtypes)}
    chunk = max(1, min(int(batch), p + 1))
    cache = {} if cache is None else cache
    results: dict = {}

    def program(kind, loss, dname):
        """Compiled once per (function, dtype) across calls sharing `cache`."""
        build, x = _program(kind, loss, flat, dname)
        return _compile_cached(cache, kind, loss, flat, dname, x, build)

    def compiled(kind, loss, dname):
        fn, c = program(kind, loss, dname)
        return fn, c, time_python(lambda: fn(xs[dname]), repeats=repeats)

    def ad(loss, mode, dname):
        key = (id(loss), mode, dname)
        if key not in results:
            fn, c, t = compiled(mode, loss, dname)
            results[key] = (np.asarray(fn(xs[dname])), c, t)
        return results[key]

    def evaluator(loss, dname, threads=1):
        return _batched_eval(None, chunk, program(("vmap", chunk), loss, dname)[0], threads=threads)

    plan = [("reverse", reference_loss, "float64"), ("loss", reference_loss, "float64"),
            (("vmap", chunk), reference_loss, "float64")]
    for dname in dtypes:
        plan += [(m.mode, m.loss, dname) for m in methods if m.measured_in(dname)]
        if fd_loss is not None:
            plan += [("loss", fd_loss, dname), (("vmap", chunk), fd_loss, dname)]
    compile_programs(cache, flat, plan, workers=compile_workers, progress=say)

    say(f"reference: float64 reverse mode of the reference loss ({p} parameters)")
    ref, ref_c, ref_t = ad(reference_loss, "reverse", "float64")
    ref = ref.astype(np.float64)
    if not np.all(np.isfinite(ref)) or not np.any(ref != 0):
        raise ValueError("reference gradient is not finite or is zero: cannot measure relative errors")
    say(f"reference: Richardson central differences (h0 = {h0s}, {richardson_levels} levels)")
    tried = []
    for h0 in h0s:
        g_r, e_r = _richardson(evaluator(reference_loss, "float64", fd_threads), xs["float64"], h0,
                               richardson_levels)
        est = float(np.linalg.norm(e_r) / np.linalg.norm(g_r)) if np.all(np.isfinite(g_r)) else math.inf
        tried.append((est, h0, g_r))
    rich_est, rich_h0, rich = min(tried, key=lambda z: z[0])
    reference = {
        "method": "reverse mode, float64, reference loss",
        "loss": float(program("loss", reference_loss, "float64")[0](xs["float64"])),
        "norm": float(np.linalg.norm(ref)),
        "gradient": ref.tolist(),
        "compile_s": ref_c, "time_s": ref_t[0], "time_min_s": ref_t[1],
        "richardson": {"h0": rich_h0, "levels": richardson_levels, "error_estimate_rel": rich_est,
                       "tried": [{"h0": h, "error_estimate_rel": e, **compare(g, ref)} for e, h, g in tried],
                       **compare(rich, ref)},
    }

    rows = []
    timing = {}
    loss_fns = {}
    for dname in dtypes:
        for m in methods:
            if not m.measured_in(dname):
                continue
            say(f"{m.name}: {m.mode} mode, {dname}")
            g, c, t = ad(m.loss, m.mode, dname)
            rows.append({"name": m.name, "kind": m.mode, "dtype": dname, "step": None, "scheme": None,
                         "time_s": t[0], "time_min_s": t[1], "compile_s": c, **compare(g, ref)})
        if fd_loss is not None:
            fn, c, t = compiled("loss", fd_loss, dname)
            loss_fns[dname] = fn
            timing[f"loss_{dname}_s"], timing[f"loss_{dname}_min_s"] = t
            timing[f"loss_{dname}_compile_s"] = c
            timing[f"loss_value_{dname}"] = float(fn(xs[dname]))

    sweep = {}
    if fd_loss is not None:
        for dname in dtypes:
            say(f"finite differences, {dname}: {len(steps)} steps × {4 * p} evaluations")
            x = xs[dname]
            ev = evaluator(fd_loss, dname)
            fd = _sweep(evaluator(fd_loss, dname, fd_threads), loss_fns[dname](x), x, steps)
            sweep[dname] = {}
            for scheme in FD_SCHEMES:
                errs = [compare(g, ref) for g in fd[scheme]]
                rel = [e["rel_l2"] for e in errs]
                finite = [i for i, r in enumerate(rel) if math.isfinite(r)]
                best = min(finite, key=lambda i: rel[i]) if finite else None
                sweep[dname][scheme] = {
                    "steps": steps, "rel_l2": rel, "cosine": [e["cosine"] for e in errs],
                    "worst": [e["worst"] for e in errs],
                    "best_step": steps[best] if best is not None else None,
                    "best_rel_l2": rel[best] if best is not None else None,
                }
                if best is None:
                    continue
                pts, hv = fd_points(x, steps[best], scheme)
                fd_t = time_python(lambda pts=pts, hv=hv, ev=ev, scheme=scheme:
                                   fd_combine(ev(pts), hv, scheme), repeats=fd_repeats)
                rows.append({"name": f"fd-{scheme}", "kind": "finite-difference", "dtype": dname,
                             "step": steps[best], "scheme": scheme, "time_s": fd_t[0], "time_min_s": fd_t[1],
                             "compile_s": None, **errs[best]})
        if time_sequential_fd:
            f = loss_fns.get("float64") or program("loss", fd_loss, "float64")[0]
            h = sweep.get("float64", {}).get("central", {}).get("best_step") or 1e-6
            pts, hv = fd_points(xs["float64"], h, "central")
            pts_list = list(pts)
            say(f"central differences as {len(pts_list)} sequential loss calls")
            seq = time_python(lambda: fd_combine(jnp.stack([f(q) for q in pts_list]), hv, "central"),
                              repeats=fd_repeats)
            timing["fd_central_sequential_float64_s"], timing["fd_central_sequential_float64_min_s"] = seq

    f64 = [r for r in rows if r["dtype"] == "float64"]
    rr = None
    if fd_loss is not None and "float64" in dtypes and any(r["kind"] in AD_MODES for r in f64):
        say(f"timing the loss and the float64 AD gradients round-robin ({repeats} rounds)")
        rr = time_gradients(theta, {"loss": (fd_loss, "value"),
                                    **{m.name: (m.loss, m.mode) for m in methods
                                       if m.measured_in("float64")}},
                            repeats=repeats, cache=cache)
        timing["round_robin"] = rr
    for stat, suffix in (("ratios", "s"), ("ratios_min", "min_s")):
        ratios = {}
        key = f"time_{suffix}"
        for r in f64:
            if r["kind"] in AD_MODES and rr is not None:
                ratios[f"{r['name']}_over_loss"] = rr["functions"][r["name"]]["ratio" if suffix == "s"
                                                                             else "ratio_min"]
        # reverse-mode time: the round-robin timing where it ran (warmed up, every round
        # beside the loss; the row's own timing follows its compile directly)
        rev = [rr["functions"][r["name"]]["median_s" if suffix == "s" else "min_s"]
               if rr is not None and r["name"] in rr["functions"] else r[key]
               for r in f64 if r["kind"] == "reverse"]
        if rev:
            cen = [r[key] for r in f64 if r["name"] == "fd-central"]
            if cen:
                ratios["fd_central_batched_over_reverse"] = cen[0] / min(rev)
            seq = timing.get(f"fd_central_sequential_float64_{suffix}")
            if seq:
                ratios["fd_central_sequential_over_reverse"] = seq / min(rev)
        timing[stat] = ratios
    return _jsonable({"n_params": p, "reference": reference, "methods": rows, "fd_sweep": sweep,
                      "timing": timing})


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


# ---------------------------------------------------------------- markdown


def _fmt(v, spec=".2e"):
    return "—" if v is None else format(v, spec)


def markdown_table(report: dict, title: str | None = None) -> str:
    """The report of one `check_gradients` call as Markdown."""
    ref = report["reference"]
    rich = ref["richardson"]
    lines = []
    if title:
        lines += [f"### {title}", ""]
    lines += [
        f"{report['n_params']} parameters; reference: {ref['method']} (loss {ref['loss']:.6e}, "
        f"‖∇‖ = {ref['norm']:.3e}). Richardson central differences (h0 = {rich['h0']:g}, "
        f"{rich['levels']} levels) agree to {_fmt(rich['rel_l2'])} relative "
        f"(cosine {_fmt(rich['cosine'], '.12f')}; own error estimate {_fmt(rich['error_estimate_rel'])}).",
        "",
        "| method | dtype | FD step | rel. L2 error | cosine | worst component | time / gradient, median "
        "(min) (s) | compile (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in report["methods"]:
        lines.append(f"| {r['name']} | {r['dtype']} | {_fmt(r['step'], '.0e')} | {_fmt(r['rel_l2'])} "
                     f"| {_fmt(r['cosine'], '.10f')} | {_fmt(r['worst'])} | {_fmt(r['time_s'], '.3e')} "
                     f"({_fmt(r.get('time_min_s'), '.3e')}) "
                     f"| {_fmt(r['compile_s'], '.2f')} |")
    t = report["timing"]
    if "loss_float64_s" in t:
        lines += ["", f"One loss evaluation (float64): {t['loss_float64_s']:.3e} s median, "
                  f"{t['loss_float64_min_s']:.3e} s min."]
    if "fd_central_sequential_float64_s" in t:
        lines.append(f"Central differences as {2 * report['n_params']} sequential loss calls (float64): "
                     f"{t['fd_central_sequential_float64_s']:.3e} s median, "
                     f"{t['fd_central_sequential_float64_min_s']:.3e} s min.")
    if t.get("ratios"):
        lines += ["", "| time ratio | median of same-round ratios (AD) / of medians (FD) | from minima |",
                  "|---|---|---|"]
        lines += [f"| {k} | {v:.3g} | {_fmt(t.get('ratios_min', {}).get(k), '.3g')} |"
                  for k, v in t["ratios"].items()]
    if report["fd_sweep"]:
        lines += ["", "Finite differences, relative L2 error against the reference, by step:", ""]
        steps = next(iter(next(iter(report["fd_sweep"].values())).values()))["steps"]
        lines.append("| dtype | scheme | " + " | ".join(f"{h:.0e}" for h in steps) + " |")
        lines.append("|---|---|" + "---|" * len(steps))
        for dname, by in report["fd_sweep"].items():
            for scheme, s in by.items():
                cells = [("**" + _fmt(v, ".1e") + "**") if (v is not None and v == s["best_rel_l2"])
                         else _fmt(v, ".1e") for v in s["rel_l2"]]
                lines.append(f"| {dname} | {scheme} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def adjoint_timing_table(timing: dict) -> str:
    """A `time_gradients` result as Markdown."""
    lines = [f"Reverse-pass cost of each way through the solver ({timing['dtype']}, {timing['repeats']} "
             f"round-robin rounds; ratios against `{timing['baseline']}`):", "",
             "| function | wall median (ms) | wall min (ms) | / loss, same-round median | / loss, minima | "
             "CPU median (ms) | / loss, CPU time | compile (s) |", "|---|---|---|---|---|---|---|---|"]
    for name, r in timing["functions"].items():
        lines.append(f"| {name} | {1e3 * r['median_s']:.2f} | {1e3 * r['min_s']:.2f} | {r['ratio']:.2f} "
                     f"| {r['ratio_min']:.2f} | {1e3 * r['cpu_median_s']:.2f} "
                     f"| {_fmt(r.get('ratio_cpu'), '.2f')} | {_fmt(r['compile_s'], '.1f')} |")
    return "\n".join(lines) + "\n"
