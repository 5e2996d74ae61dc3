"""`simulate`: integrate the slung-load system and evaluate forces at the saved times."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ..cables._base import CableForces
from ..dynamics import SlungLoadSystem, forces_and_accelerations, vector_field
from ..errors import ConfigError, SolverError
from ..system.kinematics import Accelerations
from ..system.state import SystemState
from ._integrate import check_substeps, integrate
from .solvers import SolverConfig

__all__ = ["BATCH_CHUNK", "Solution", "simulate", "simulate_batch"]


class Solution(eqx.Module):
    """Result of `simulate` (arrays gain leading batch axes under `vmap`).

    - `ts`: (T,) s. `states`: `SystemState` with a leading T axis.
    - `thrust` (T, n) N, `moment` (T, n, 3) N m (drone body frames): the inputs applied.
    - `cable`: `CableForces` at each saved time (world frame).
    - `acc`: `Accelerations` at each saved time.
    - `success`: the solver finished and every saved state is finite.
    - `start_finite`: every number of the initial state is finite. A NaN or inf start
      makes every step fail: an adaptive solve then spends its whole step budget.
    - `slack`: some cable would have had to push (tension below −1e-9 of the system's
      weight) at a saved time; for the rigid model the trajectory past that point is
      not physical.
    - `result`: diffrax's result code; `num_steps`, `num_accepted_steps`,
      `num_rejected_steps`: step statistics.
    """

    ts: Float[Array, " T"]
    states: SystemState
    thrust: Float[Array, "T n"]
    moment: Float[Array, "T n 3"]
    cable: CableForces
    acc: Accelerations
    success: Bool[Array, ""]
    start_finite: Bool[Array, ""]
    slack: Bool[Array, ""]
    result: diffrax.RESULTS
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]

    def raise_if_failed(self) -> "Solution":
        """Raise `SolverError` describing every failed member (works batched): what
        stopped the solve, and what to try."""
        ok = np.asarray(self.success)
        slack = np.asarray(self.slack)
        if np.all(ok) and not np.any(slack):
            return self
        reasons = _result_names(self.result, ok.shape)
        start = np.asarray(self.start_finite)
        msgs, hints = [], []
        for idx in np.ndindex(ok.shape):
            where = f"member {idx}: " if idx else ""
            if not ok[idx]:
                name = reasons[idx]
                msg = ("non-finite state (NaN or inf) in the solution" if name == "successful"
                       else f"solver stopped: {name.replace('_', ' ')}")
                if not start[idx]:
                    msg = "non-finite initial state (NaN or inf in state0)" + (
                        f", so {msg}" if name != "successful" else "")
                else:
                    hints.append(_HINTS.get("non_finite" if name == "successful" else name, _HINTS["other"]))
                msgs.append(where + msg)
            elif slack[idx]:
                msgs.append(where + "a cable went slack (negative constraint tension)")
                hints.append(_HINTS["slack"])
        hint = "; ".join(dict.fromkeys(hints))
        raise SolverError("simulate failed: " + "; ".join(msgs) + (f" ({hint})" if hint else ""))


_HINTS = {
    "max_steps_reached": "the step budget ran out before the last saved time: a stiff or diverging "
                         "system; try method 'kvaerno5' for stiff cables, looser tolerances, or a larger "
                         "SolverConfig.max_steps",
    "non_finite": "the state diverged to NaN or inf; try a smaller step dt or an adaptive method",
    "slack": "a rigid cable cannot go slack: past that time the trajectory is not physical; use ElasticCable "
             "or LumpedCable for cables that slacken",
    "other": "see diffrax's result code; try another method or tighter tolerances",
}


def _result_names(result: diffrax.RESULTS, shape) -> np.ndarray:
    """The name of diffrax's result of every member (an array of `shape`)."""
    names = np.full(shape, "unknown result", dtype=object)
    for name in ("successful", "max_steps_reached", "singular", "breakdown", "divergence",
                 "max_steps_rejected", "internal_error", "event_occurred", "dt_min_reached"):
        item = getattr(diffrax.RESULTS, name, None)
        if item is not None:
            names[np.broadcast_to(np.asarray(result == item), shape)] = name
    return names


def _simulate(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
              solver: SolverConfig = SolverConfig(), substeps: int | None = None) -> Solution:
    """Integrate from `state0` at `ts[0]` and save at every time in `ts` (s, increasing).

    - `solver`: `SolverConfig`; with `method="rk4"` the steps are `dt` and the saved
      states are interpolated at `ts`, unless `substeps` is given.
    - `substeps` (static int, RK4 only): exactly `substeps` equal steps per interval
      of `ts` instead (`dt` unused), one solve per interval keeping only the saved
      states; the compiled program has no host callbacks (diffrax's run-time checks
      of saved times), so JAX's persistent compilation cache can store it. With
      `SolverConfig(method="rk4", loop="scan")` the same steps run as the scan RK4
      without diffrax (`udeslung.solve.integrate`).

    Jittable and vmappable over `system` (parameters, inputs), `state0` and `ts`.
    Failures never raise here: they are flagged in `Solution.success`; call
    `Solution.raise_if_failed()` outside `jit`/`vmap` to raise.
    """
    ts = jnp.asarray(ts, dtype=float)
    out = integrate(vector_field, state0, ts, solver, system, substeps=substeps)
    return _solution(system, ts, state0, out)


def _solution(system, ts, state0, out) -> Solution:
    """Forces and flags at the saved states `out.ys` of an `Integration` from `state0`."""
    states, result = out.ys, out.result
    thrust, moment, cf, acc = jax.vmap(forces_and_accelerations, in_axes=(0, 0, None))(ts, states, system)
    finite = _finite(states)
    # Round-off tolerance: 1e-9 of the system's weight (or of its mass, with g = 0).
    scale = system.params.total_mass * jnp.maximum(system.params.g, 1.0)
    return Solution(
        ts=ts, states=states, thrust=thrust, moment=moment, cable=cf, acc=acc,
        success=(result == diffrax.RESULTS.successful) & finite, start_finite=_finite(state0),
        slack=jnp.any(cf.tension < -1e-9 * scale), result=result,
        num_steps=out.num_steps, num_accepted_steps=out.num_accepted_steps,
        num_rejected_steps=out.num_rejected_steps,
    )


def _finite(tree) -> Bool[Array, ""]:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(tree)]))


_simulate_jit = eqx.filter_jit(_simulate)


def _check_times(ts) -> None:
    """Concrete `ts` (T,) must be at least 2 finite, strictly increasing times (under
    `jit`/`vmap`, tracers, nothing is checked here). A few µs on the host: the state is
    not checked (a leaf-by-leaf host check costs more than a short solve); a
    non-finite state shows as `Solution.success` False."""
    if isinstance(ts, jax.core.Tracer):
        return
    t = np.asarray(ts, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ConfigError("simulate.ts: must be a 1-D array of at least 2 finite times (s), got shape "
                          f"{t.shape}" + ("" if np.all(np.isfinite(t)) else " with non-finite values"))
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0])
        raise ConfigError(f"simulate.ts: must be strictly increasing, got ts[{i}] = {t[i]:g} s and "
                          f"ts[{i + 1}] = {t[i + 1]:g} s")


def simulate(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
             solver: SolverConfig = SolverConfig(), substeps: int | None = None) -> Solution:
    substeps = check_substeps(solver, substeps)
    _check_times(ts)
    return _simulate_jit(system, state0, ts, solver, substeps)


simulate.__doc__ = _simulate.__doc__ + """
    Concrete `ts` are checked first (`ConfigError` naming the field): at least 2
    finite, strictly increasing times; and `substeps` (an integer >= 1, RK4 only).
    """


BATCH_CHUNK = 64
"""Members `simulate_batch` solves at once on a CPU (`chunk="auto"`). A vmapped solve's
working set grows with the batch; past some dozens of members of the slung-load system
it leaves the CPU's caches and every step slows down, so a large batch is solved in
chunks of this size (the measured effect: `docs/benchmarks.md`, the peers section). On
a GPU the whole batch is one vmapped solve: its parallelism is the batch."""


def _simulate_batch(system, states0, ts, solver, substeps, chunk):
    one = lambda s: _simulate(system, s, ts, solver, substeps)
    if chunk == "auto":
        chunk = BATCH_CHUNK if jax.default_backend() == "cpu" else None
    batch = jax.tree_util.tree_leaves(states0)[0].shape[0]
    if chunk is None or chunk >= batch:
        return jax.vmap(one)(states0)
    return jax.lax.map(one, states0, batch_size=chunk)


_simulate_batch_jit = eqx.filter_jit(_simulate_batch)


def simulate_batch(system: SlungLoadSystem, states0: SystemState, ts: Float[Array, " T"],
                   solver: SolverConfig = SolverConfig(), substeps: int | None = None, *,
                   chunk: int | str | None = "auto") -> Solution:
    """`simulate` from B initial states at once: `states0` is a `SystemState` whose every
    leaf has a leading batch axis of B members (e.g. `jax.tree_util.tree_map` of
    `jnp.stack` over B states); so has every leaf of the returned `Solution`
    (`Solution.success` (B,), `states.load.pos` (B, T, 3) m, …). `system`, `ts`,
    `solver` and `substeps` are shared, as in `simulate`.

    The members are solved `chunk` at a time (vmapped within a chunk, one chunk after
    another by `jax.lax.map`; None: all at once; `"auto"`, the default: `BATCH_CHUNK` on
    a CPU, which keeps the working set of a large batch in its caches, and all at once
    on a GPU or TPU). Each member's numbers are the ones `simulate` gives it (to
    rounding: the compiled programs differ); an adaptive chunk steps until its slowest
    member is done. Jittable and differentiable (the adjoint of `solver`)."""
    substeps = check_substeps(solver, substeps)
    _check_times(ts)
    whole = isinstance(chunk, int) and not isinstance(chunk, bool) and chunk >= 1
    if not (whole or chunk is None or chunk == "auto"):
        raise ConfigError(f"simulate_batch.chunk: expected an integer >= 1, 'auto' or None, got {chunk!r}")
    return _simulate_batch_jit(system, states0, ts, solver, substeps, chunk)
