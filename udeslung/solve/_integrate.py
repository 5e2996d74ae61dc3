"""The integration kernel: every solve of the toolkit goes through `integrate`.

`integrate(vector_field, y0, ts, solver, args)` integrates `ẏ = vector_field(t, y, args)`
on PyTree states from `y0` at `ts[0]` and returns the states at every time of `ts`.
`simulate`, the UDE training and evaluation rollouts, the gradient checks and the
benchmarks all call it; the three ways of stepping are written here once:

- **Saved by interpolation** (`substeps=None`): the solver's own steps (`dt` for RK4,
  the PID controller for the adaptive methods), the states at `ts` from its dense
  output (`diffrax.SaveAt(ts=ts)`).
- **Stepping onto the saved times** (`substeps=k`, RK4): exactly k equal steps per
  interval of `ts` (`StepGrid`), the saved times being step ends. With
  `save_steps=True` one solve keeps every step and every k-th is returned (what
  reverse mode wants: no dense output, no save-time search); otherwise one solve per
  interval keeps only the saved states (what a long forward sweep wants). Neither has
  diffrax's run-time checks of the grid or of the saved times (host callbacks), so
  JAX's persistent compilation cache can store the program.
- **The scan RK4** (`SolverConfig(loop="scan")`, with `substeps`): the same RK4 steps
  on the same grid as two nested `jax.lax.scan`s, without diffrax's machinery (no
  step-size controller, interpolation or failure detection; reverse mode through the
  scan stores every step). A second integrator to check the first against, and the
  baseline that measures what diffrax's loop costs.

The dynamics are written on the PyTree; the solvers step one flat vector
(`flat_term`): the same ODE and, with diffrax's RMS norm over all entries, the same
adaptive steps, but every per-step operation of the solver is one array operation
instead of one per leaf.
"""

from collections.abc import Callable
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, Int, PyTree

from .._validate import integer
from ..errors import ConfigError
from .solvers import SolverConfig


class Integration(NamedTuple):
    """What `integrate` returns (leading batch axes under `vmap`).

    - `ys`: the states at `ts`, a PyTree shaped like `y0` with a leading T axis.
    - `result`: diffrax's result code (`successful` for the scan RK4, which detects
      no failure: a non-finite state shows in `ys`).
    - `num_steps`, `num_accepted_steps`, `num_rejected_steps`: step statistics.
    """

    ys: PyTree
    result: diffrax.RESULTS
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]


class StepGrid(diffrax.StepTo):
    """`diffrax.StepTo` for a step grid built by the caller: steps to exactly `ts`
    (strictly increasing, `ts[0] = t0`, `ts[-1] = t1`), without `StepTo`'s run-time
    checks of those conditions.

    The checks are `equinox.error_if`s, that is host callbacks in the compiled
    program, and JAX's persistent compilation cache does not store a program with
    host callbacks: every solve through `StepTo` would recompile in every new process.
    `integrate` uses it only on grids that are correct by construction
    (`substep_grid` of saved times it has checked, or that the dataset loader has).
    """

    def wrap(self, direction):
        return type(self)(ts=self.ts * direction)

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        del terms, t0, t1, y0, args, func, error_order
        if dt0 is not None:
            raise ConfigError("StepGrid: dt0 must be None (the steps are the grid's)")
        return self.ts[1], 2


def flat_term(vector_field: Callable, y0, *, jit: bool = True) -> tuple[diffrax.ODETerm, jax.Array, Callable]:
    """The ODE `ẏ = vector_field(t, y, args)` on PyTree states `y` shaped like `y0`,
    as a term on one flat vector: returns `(term, flat y0 (N,), unravel)`, where
    `unravel(flat) -> PyTree` (use `jax.vmap(unravel)` on saved states `(T, N)`).

    With `jit=True` (the default) the term's function is an `eqx.filter_jit`. Inside
    a solve it is one nested-jit equation, which XLA inlines, so the compiled program
    and its results are the same; but every JAX transformation of the solve (JVP,
    partial evaluation, transpose, `vmap`, and the re-tracing of the loop body by
    diffrax's checkpointed reverse pass) then handles that one equation, with its
    transformed jaxprs cached, instead of the vector field's several hundred small
    operations one by one: tracing and lowering a reverse pass is much faster."""
    flat0, unravel = ravel_pytree(y0)

    def flat_vector_field(t, y, args):
        return ravel_pytree(vector_field(t, unravel(y), args))[0]

    f = eqx.filter_jit(flat_vector_field) if jit else flat_vector_field
    return diffrax.ODETerm(f), flat0, unravel


def rk4_step(f: Callable, t, y, h):
    """One classical RK4 step of `ẏ = f(t, y)` from `(t, y)` over `h` (flat arrays):
    the loop body of the scan RK4."""
    k1 = f(t, y)
    k2 = f(t + h / 2, y + (h / 2) * k1)
    k3 = f(t + h / 2, y + (h / 2) * k2)
    k4 = f(t + h, y + h * k3)
    return y + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)


def substep_grid(ts, substeps: int):
    """Exactly `substeps` equal steps per interval of the increasing times `ts` (T,)
    s: the step ends, ((T − 1)·substeps + 1,), every `substeps`-th one a time of `ts`."""
    frac = jnp.arange(substeps, dtype=ts.dtype) / substeps
    grid = (ts[:-1, None] + (ts[1:] - ts[:-1])[:, None] * frac[None, :]).reshape(-1)
    return jnp.concatenate([grid, ts[-1:]])


def check_substeps(solver: SolverConfig, substeps) -> int | None:
    """`substeps` (equal RK4 steps per saved interval) as an int: None, or an integer
    >= 1 with the method RK4; the scan RK4 needs one."""
    if substeps is None:
        if solver.loop == "scan":
            raise ConfigError("substeps: the scan RK4 (loop='scan') steps exactly `substeps` equal "
                              "steps per saved interval; got None")
        return None
    if solver.method != "rk4":
        raise ConfigError(f"substeps: equal steps per saved interval are for method 'rk4', got "
                          f"{solver.method!r} (use substeps=None)")
    return integer("substeps", substeps, 1)


def _solve(term, solver: SolverConfig, y0, args, **kw):
    """The one `diffrax.diffeqsolve` call: `solver`'s method, failures as values."""
    return diffrax.diffeqsolve(term, solver.solver(), y0=y0, args=args, throw=False, **kw)


def _adjoint_every_step(solver: SolverConfig, steps: int) -> diffrax.AbstractAdjoint:
    """The adjoint of a solve of exactly `steps` steps: recursive checkpointing stores
    every step unless `solver.adjoint_checkpoints` says otherwise (the backward pass
    then recomputes none: on CPU the cheaper choice for the fixed-step rollouts)."""
    if solver.adjoint == "recursive" and solver.adjoint_checkpoints is None:
        return diffrax.RecursiveCheckpointAdjoint(checkpoints=steps)
    return solver.adjoint_obj()


def _interpolated(term, y0, args, ts, solver: SolverConfig):
    dt0 = None if solver.dt is None else jnp.asarray(solver.dt, ts.dtype)
    sol = _solve(term, solver, y0, args, t0=ts[0], t1=ts[-1], dt0=dt0, saveat=diffrax.SaveAt(ts=ts),
                 stepsize_controller=solver.controller(), max_steps=solver.max_steps,
                 adjoint=solver.adjoint_obj())
    s = sol.stats
    return sol.ys, sol.result, s["num_steps"], s["num_accepted_steps"], s["num_rejected_steps"]


def _every_step(term, y0, args, ts, solver: SolverConfig, k: int):
    """One solve over the whole grid keeping every step (backsolve: saving at `ts`)."""
    grid = substep_grid(ts, k)
    steps = grid.shape[0] - 1
    kw = dict(t0=ts[0], t1=ts[-1], dt0=None, stepsize_controller=StepGrid(grid), max_steps=steps,
              adjoint=_adjoint_every_step(solver, steps))
    if solver.adjoint == "backsolve":
        sol = _solve(term, solver, y0, args, saveat=diffrax.SaveAt(ts=ts), **kw)
        ys = sol.ys
    else:
        sol = _solve(term, solver, y0, args, saveat=diffrax.SaveAt(t0=True, steps=True), **kw)
        ys = sol.ys[::k]
    n = sol.stats["num_steps"]
    return ys, sol.result, n, n, jnp.zeros_like(n)


def _by_interval(term, y0, args, ts, solver: SolverConfig, k: int):
    """One solve of k steps per interval of `ts` (`lax.scan` over the intervals), each
    saving its end: only the saved states are kept. The result is the first failing
    interval's."""

    def interval(carry, pair):
        y, res, steps = carry
        sol = _solve(term, solver, y, args, t0=pair[0], t1=pair[1], dt0=None,
                     saveat=diffrax.SaveAt(t1=True), stepsize_controller=StepGrid(substep_grid(pair, k)),
                     max_steps=k, adjoint=solver.adjoint_obj())
        res = diffrax.RESULTS.where(res == diffrax.RESULTS.successful, sol.result, res)
        y1 = sol.ys[-1]
        return (y1, res, steps + sol.stats["num_steps"]), y1

    pairs = jnp.stack([ts[:-1], ts[1:]], axis=-1)
    (_, result, steps), ys = jax.lax.scan(interval, (y0, diffrax.RESULTS.successful, jnp.asarray(0)),
                                          pairs)
    return jnp.concatenate([y0[None], ys]), result, steps, steps, jnp.zeros_like(steps)


def _scan_rk4(term, y0, args, ts, k: int):
    """The RK4 steps of `substep_grid(ts, k)` as two nested `lax.scan`s."""
    f = lambda t, y: term.vector_field(t, y, args)
    frac = jnp.arange(k, dtype=ts.dtype) / k

    def interval(y, pair):
        t0, t1 = pair[0], pair[1]
        starts = t0 + (t1 - t0) * frac
        ends = jnp.concatenate([starts[1:], t1[None]])

        def step(y, tt):
            return rk4_step(f, tt[0], y, tt[1] - tt[0]), None

        y, _ = jax.lax.scan(step, y, (starts, ends))
        return y, y

    _, ys = jax.lax.scan(interval, y0, jnp.stack([ts[:-1], ts[1:]], axis=-1))
    steps = jnp.asarray(k * (ts.shape[0] - 1))
    return jnp.concatenate([y0[None], ys]), diffrax.RESULTS.successful, steps, steps, jnp.asarray(0)


def integrate(vector_field: Callable, y0: PyTree, ts: Float[Array, " T"], solver: SolverConfig, args=None, *,
              substeps: int | None = None, save_steps: bool = False, nested_jit: bool = True) -> Integration:
    """Integrate `ẏ = vector_field(t, y, args)` from `y0` at `ts[0]`, returning the
    states at every time of `ts` (T,) s (increasing; not checked here, see
    `simulate`).

    **Arguments:**

    - `vector_field(t, y, args) -> ẏ` on PyTrees shaped like `y0`.
    - `solver`: `SolverConfig` (method, tolerances or step, adjoint, loop).
    - `args`: the vector field's parameters (e.g. a `SlungLoadSystem`).
    - `substeps` (static int, RK4 only): exactly that many equal steps per interval
      of `ts` instead of the solver's own steps (`dt` unused); required by the scan
      RK4 (`solver.loop == "scan"`).
    - `save_steps` (with `substeps`, diffrax loop): one solve keeping every step
      (for reverse mode) instead of one solve per interval (for long forward runs);
      the same steps and states either way.
    - `nested_jit`: the vector field as one nested-jit equation (`flat_term`); the
      compiled program and its results are the same either way.

    The solve computes in the dtype of `y0` (times and the initial step are cast to
    it). Jittable, vmappable and differentiable (the adjoint of `solver`). Failures
    never raise: they are in `result` (and as non-finite states)."""
    k = check_substeps(solver, substeps)
    ts = jnp.asarray(ts)
    term, flat0, unravel = flat_term(vector_field, y0, jit=nested_jit)
    ts = ts.astype(flat0.dtype)
    if solver.loop == "scan":
        out = _scan_rk4(term, flat0, args, ts, k)
    elif k is None:
        out = _interpolated(term, flat0, args, ts, solver)
    elif save_steps:
        out = _every_step(term, flat0, args, ts, solver, k)
    else:
        out = _by_interval(term, flat0, args, ts, solver, k)
    ys, result, steps, accepted, rejected = out
    return Integration(ys=jax.vmap(unravel)(ys), result=result, num_steps=steps,
                       num_accepted_steps=accepted, num_rejected_steps=rejected)
