"""`simulate`: integrate the slung-load system and evaluate forces at the saved times."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .._validate import integer
from ..cables._base import CableForces
from ..dynamics import SlungLoadSystem, evaluate, vector_field
from ..system.kinematics import Accelerations
from ..system.state import SystemState
from .solvers import SolverConfig, StepGrid, check_substeps, flat_term, rk4_step, saved_at, substep_grid


class SolverError(RuntimeError):
    """A solve failed: the step budget ran out, the state became non-finite, or a
    rigid cable went slack (`Solution.raise_if_failed`)."""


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
        """Raise `SolverError` describing every failed member (works batched)."""
        ok = np.asarray(self.success)
        slack = np.asarray(self.slack)
        if np.all(ok) and not np.any(slack):
            return self
        codes = np.asarray(self.result._value)
        start = np.asarray(self.start_finite)
        msgs = []
        for idx in np.ndindex(ok.shape):
            where = f"member {idx}: " if idx else ""
            if not ok[idx]:
                msg = _result_message(int(codes[idx]))
                if not start[idx]:
                    ended = int(codes[idx]) != int(diffrax.RESULTS.successful._value)
                    msg = "non-finite initial state (NaN or inf in state0)" + (f", so {msg}" if ended else "")
                msgs.append(where + msg)
            elif slack[idx]:
                msgs.append(where + "a cable went slack (negative constraint tension)")
        raise SolverError("simulate failed: " + "; ".join(msgs))


def _result_message(code: int) -> str:
    for name in ("successful", "max_steps_reached", "singular", "breakdown", "divergence",
                 "max_steps_rejected", "internal_error", "event_occurred", "dt_min_reached"):
        r = getattr(diffrax.RESULTS, name, None)
        if r is not None and int(r._value) == code:
            if name == "successful":
                return "non-finite state (NaN or inf) in the solution"
            return f"solver stopped: {name.replace('_', ' ')}"
    return f"solver stopped with diffrax result code {code}"


def _simulate(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
              solver: SolverConfig = SolverConfig(), substeps: int | None = None) -> Solution:
    """Integrate from `state0` at `ts[0]` and save at every time in `ts` (s, increasing).

    - `solver`: `SolverConfig`; with `method="rk4"` the steps are `dt` and the saved
      states are interpolated at `ts`, unless `substeps` is given.
    - `substeps` (static int, RK4 only): exactly `substeps` equal steps per interval
      of `ts` instead (`dt` unused), as one solve per interval (`jax.lax.scan`) that
      saves its end. The compiled program then has no host callbacks (diffrax's
      run-time checks of saved times), so JAX's persistent compilation cache can
      store it, and it keeps only the saved states.

    Jittable and vmappable over `system` (parameters, inputs), `state0` and `ts`.
    Failures never raise here: they are flagged in `Solution.success`; call
    `Solution.raise_if_failed()` outside `jit`/`vmap` to raise.
    """
    ts = jnp.asarray(ts, dtype=float)
    term, y0, unravel = flat_term(vector_field, state0)
    if substeps is not None:
        ys, result, steps = _step_onto(term, y0, system, ts, solver, substeps)
        return _solution(system, ts, y0, jax.vmap(unravel)(ys), result, steps, steps, jnp.asarray(0))
    kw, _ = saved_at(solver, ts)
    sol = diffrax.diffeqsolve(term, solver.solver(), y0=y0, args=system, throw=False, **kw)
    return _solution(system, ts, y0, jax.vmap(unravel)(sol.ys), sol.result, sol.stats["num_steps"],
                     sol.stats["num_accepted_steps"], sol.stats["num_rejected_steps"])


def _step_onto(term, y0, args, ts, solver: SolverConfig, substeps: int):
    """`substeps` equal RK4 steps over each interval of `ts` (`StepGrid`, one diffrax
    solve per interval, saving its end): `(ys (T, N), result, num_steps)`, the result
    being the first interval's failure, if any."""
    check_substeps(solver, substeps)
    k = int(substeps)

    def interval(carry, pair):
        y, res, steps = carry
        sol = diffrax.diffeqsolve(term, solver.solver(), t0=pair[0], t1=pair[1], dt0=None, y0=y, args=args,
                                  saveat=diffrax.SaveAt(t1=True),
                                  stepsize_controller=StepGrid(substep_grid(pair, k)),
                                  max_steps=k, adjoint=solver.adjoint_obj(), throw=False)
        res = diffrax.RESULTS.where(res == diffrax.RESULTS.successful, sol.result, res)
        y1 = sol.ys[-1]
        return (y1, res, steps + sol.stats["num_steps"]), y1

    pairs = jnp.stack([ts[:-1], ts[1:]], axis=-1)
    (_, result, steps), ys = jax.lax.scan(interval, (y0, diffrax.RESULTS.successful, jnp.asarray(0)), pairs)
    return jnp.concatenate([y0[None], ys]), result, steps


def _solution(system, ts, y0, states, result, steps, accepted, rejected) -> Solution:
    """Forces and flags at the saved states (shared by both integrators); `y0` the
    flat initial state."""
    thrust, moment, cf, acc = jax.vmap(evaluate, in_axes=(0, 0, None))(ts, states, system)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(states)]))
    # Round-off tolerance: 1e-9 of the system's weight (or of its mass, with g = 0).
    scale = system.params.total_mass * jnp.maximum(system.params.g, 1.0)
    return Solution(
        ts=ts, states=states, thrust=thrust, moment=moment, cable=cf, acc=acc,
        success=(result == diffrax.RESULTS.successful) & finite, start_finite=jnp.all(jnp.isfinite(y0)),
        slack=jnp.any(cf.tension < -1e-9 * scale), result=result,
        num_steps=steps, num_accepted_steps=accepted, num_rejected_steps=rejected,
    )


_simulate_jit = eqx.filter_jit(_simulate)


def _check_times(name: str, ts) -> None:
    """Concrete `ts` (T,) must be at least 2 finite, strictly increasing times (under
    `jit`/`vmap`, tracers, nothing is checked here). A few µs on the host: the state is
    not checked (a leaf-by-leaf host check costs more than a short solve); a
    non-finite state shows as `Solution.success` False."""
    if isinstance(ts, jax.core.Tracer):
        return
    t = np.asarray(ts, dtype=float)
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)):
        raise ValueError(f"{name}.ts: must be a 1-D array of at least 2 finite times (s), got shape "
                         f"{t.shape}" + ("" if np.all(np.isfinite(t)) else " with non-finite values"))
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{name}.ts: must be strictly increasing, got ts[{i}] = {t[i]:g} s and "
                         f"ts[{i + 1}] = {t[i + 1]:g} s")


def simulate(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
             solver: SolverConfig = SolverConfig(), substeps: int | None = None) -> Solution:
    _check_times("simulate", ts)
    return _simulate_jit(system, state0, ts, solver, substeps)


simulate.__doc__ = _simulate.__doc__ + """
    Concrete `ts` are checked first (`ValueError` naming the field): at least 2
    finite, strictly increasing times.
    """


def _simulate_fixed(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
                    substeps: int = 1) -> Solution:
    """Classical RK4 with `substeps` equal steps per interval between saved times `ts`
    (s, increasing), as two nested `jax.lax.scan`s without diffrax, on the flat state
    vector of `flat_term`.

    The same trajectory as `simulate` with `SolverConfig(method="rk4", dt=Δt/substeps)`
    on a uniform grid `ts` (spacing Δt), with no step-size controller, interpolation
    or stage-loop machinery. On CPU it costs about as much per step as diffrax's RK4
    on the same flat state (`docs/benchmarks.md`).
    Jittable, vmappable and reverse-differentiable (scan stores every step). `result`
    is always `successful`; `success` flags non-finite states.
    """
    ts = jnp.asarray(ts, dtype=float)
    m = int(substeps)  # checked by `simulate_fixed`

    term, y0, unravel = flat_term(vector_field, state0)
    f = lambda t, y: term.vector_field(t, y, system)

    def interval(y, t_pair):
        t0, t1 = t_pair[0], t_pair[1]
        h = (t1 - t0) / m

        def step(y, i):
            return rk4_step(f, t0 + i * h, y, h), None

        y, _ = jax.lax.scan(step, y, jnp.arange(m, dtype=ts.dtype))
        return y, y

    pairs = jnp.stack([ts[:-1], ts[1:]], axis=-1)
    _, ys = jax.lax.scan(interval, y0, pairs)
    states = jax.vmap(unravel)(jnp.concatenate([y0[None], ys]))
    steps = jnp.asarray(m * (ts.shape[0] - 1))
    return _solution(system, ts, y0, states, diffrax.RESULTS.successful, steps, steps, jnp.asarray(0))


_simulate_fixed_jit = eqx.filter_jit(_simulate_fixed)


def simulate_fixed(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
                   substeps: int = 1) -> Solution:
    substeps = integer("simulate_fixed.substeps", substeps, 1)
    _check_times("simulate_fixed", ts)
    return _simulate_fixed_jit(system, state0, ts, substeps)


simulate_fixed.__doc__ = _simulate_fixed.__doc__ + """
    Concrete `ts` are checked first, as in `simulate`.
    """
