"""ODE solvers: diffrax's Tsit5 and Kvaerno5, and a classical fixed-step RK4.

diffrax does not ship the classical 4th-order Runge–Kutta method, so `RK4` is written
here as a Butcher tableau. It has no embedded error estimate: use it with
`ConstantStepSize` (which `SolverConfig(method="rk4", dt=...)` does).
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from diffrax._local_interpolation import AbstractLocalInterpolation
from diffrax._solver.runge_kutta import AbstractERK, ButcherTableau
from jax.flatten_util import ravel_pytree

from .._validate import integer, number

_RK4_TABLEAU = ButcherTableau(
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),
    c=np.array([0.5, 0.5, 1.0]),
)


class _RK4Interpolation(AbstractLocalInterpolation):
    """The classical RK4's 3rd-order continuous extension,
    `y(t0 + θh) = y0 + Σ_j b_j(θ) k_j` with
    `b1 = θ − 3θ²/2 + 2θ³/3`, `b2 = b3 = θ² − 2θ³/3`, `b4 = −θ²/2 + 2θ³/3`
    (k_j are the stage increments h·f_j). It equals the RK4 step at θ = 1."""

    t0: float
    t1: float
    y0: object
    k: object

    @classmethod
    def from_k(cls, *, t0, t1, y0, y1, k):
        del y1
        return cls(t0=t0, t1=t1, y0=y0, k=k)

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is not None:
            return jtu.tree_map(lambda a, b: b - a, self.evaluate(t0), self.evaluate(t1))
        span = self.t1 - self.t0
        # vmapped solves take masked zero-length steps once a member has finished
        th = (t0 - self.t0) / jnp.where(span == 0, 1.0, span)
        th2, th3 = th * th, th * th * th
        b = jnp.stack([th - 1.5 * th2 + 2 * th3 / 3, th2 - 2 * th3 / 3, th2 - 2 * th3 / 3,
                       -0.5 * th2 + 2 * th3 / 3])
        return jtu.tree_map(lambda y0, k: y0 + jnp.tensordot(b.astype(k.dtype), k, axes=1),
                            self.y0, self.k)


class RK4(AbstractERK):
    """Classical 4th-order Runge–Kutta (Kutta 1901), 4 stages, fixed step only."""

    tableau: ClassVar[ButcherTableau] = _RK4_TABLEAU
    interpolation_cls: ClassVar[Callable[..., _RK4Interpolation]] = _RK4Interpolation.from_k

    def order(self, terms):
        del terms
        return 4


METHODS = ("tsit5", "rk4", "kvaerno5", "dopri8")
ADJOINTS = ("recursive", "backsolve", "forward")


class SolverConfig(eqx.Module):
    """How to integrate.

    - `method`: `"tsit5"` (adaptive, explicit 5(4)), `"rk4"` (fixed step `dt`),
      `"kvaerno5"` (adaptive, implicit ESDIRK, for stiff cables), `"dopri8"`.
    - `rtol`, `atol`: PID step-size controller tolerances (adaptive methods).
    - `dt`: fixed step (s) for `"rk4"`; initial step for the others (None: automatic).
    - `max_steps`: step budget; exceeding it is reported as a failure.
    - `adjoint`: gradient method through the solver: `"recursive"` (discretise-then-
      optimise with recursive checkpointing, default), `"backsolve"` (continuous
      adjoint, optimise-then-discretise), `"forward"` (forward-mode autodiff).
    - `adjoint_checkpoints` (`"recursive"` only): how many steps the backward pass
      stores. None: diffrax's default, about √(2·max_steps), the other steps are
      recomputed (binomial checkpointing); an integer ≥ the number of steps taken
      stores every step and recomputes nothing (memory linear in the steps; diffrax
      clips it to the step budget of the solve). In the fixed-step UDE rollouts
      (`ude.losses.rollout`), which know their step count, None means
      `fixed_step_checkpoints(steps)` instead: every step, which measured the cheaper
      on CPU (its docstring; `docs/benchmarks.md`).
    """

    method: str = eqx.field(static=True, default="tsit5")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-10)
    dt: float | None = eqx.field(static=True, default=None)
    max_steps: int = eqx.field(static=True, default=100_000)
    adjoint: str = eqx.field(static=True, default="recursive")
    adjoint_checkpoints: int | None = eqx.field(static=True, default=None)

    def __check_init__(self):
        if self.method not in METHODS:
            raise ValueError(f"SolverConfig.method: expected one of {METHODS}, got {self.method!r}")
        if self.adjoint not in ADJOINTS:
            raise ValueError(f"SolverConfig.adjoint: expected one of {ADJOINTS}, got {self.adjoint!r}")
        number("SolverConfig.rtol", self.rtol, above=0)
        number("SolverConfig.atol", self.atol, above=0)
        if self.method == "rk4" and self.dt is None:
            raise ValueError("SolverConfig.dt: method 'rk4' needs a fixed step dt > 0 s, got None")
        if self.dt is not None:
            number("SolverConfig.dt", self.dt, above=0, unit=" s")
        integer("SolverConfig.max_steps", self.max_steps, 1)
        c = self.adjoint_checkpoints
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | np.integer) or c < 1):
            raise ValueError(f"SolverConfig.adjoint_checkpoints: must be None or an integer >= 1, got {c!r}")

    def solver(self) -> diffrax.AbstractSolver:
        return {
            "tsit5": diffrax.Tsit5,
            "rk4": RK4,
            "kvaerno5": diffrax.Kvaerno5,
            "dopri8": diffrax.Dopri8,
        }[self.method]()

    def controller(self) -> diffrax.AbstractStepSizeController:
        if self.method == "rk4":
            return diffrax.ConstantStepSize()
        return diffrax.PIDController(rtol=self.rtol, atol=self.atol)

    def adjoint_obj(self) -> diffrax.AbstractAdjoint:
        if self.adjoint == "backsolve":
            # fixed step: the backward solve steps by -dt (also when the forward pass used StepTo)
            extra = {"dt0": -self.dt} if self.method == "rk4" else {}
            return diffrax.BacksolveAdjoint(solver=self.solver(), stepsize_controller=self.controller(),
                                            **extra)
        if self.adjoint == "forward":
            return diffrax.ForwardMode()
        return diffrax.RecursiveCheckpointAdjoint(checkpoints=self.adjoint_checkpoints)


class StepGrid(diffrax.StepTo):
    """`diffrax.StepTo` for a step grid built by the caller: steps to exactly `ts`
    (strictly increasing, `ts[0] = t0`, `ts[-1] = t1`), without `StepTo`'s runtime
    checks of those conditions.

    The checks are `equinox.error_if`s, that is host callbacks in the compiled
    program, and JAX's persistent compilation cache does not store a program with
    host callbacks: every solve through `StepTo` recompiles in every new process.
    Use it only where the grid is correct by construction (as in
    `udeslung.ude.losses.rollout`, from recorded sample times that the dataset
    loader has checked are strictly increasing); otherwise use `StepTo`.
    """

    def wrap(self, direction):
        return type(self)(ts=self.ts * direction)

    def init(self, terms, t0, t1, y0, dt0, args, func, error_order):
        del terms, t0, t1, y0, args, func, error_order
        if dt0 is not None:
            raise ValueError("StepGrid: dt0 must be None (the steps are the grid's)")
        return self.ts[1], 2


def fixed_step_checkpoints(num_steps: int) -> int:
    """Checkpoints for the recursive-checkpoint reverse pass of a solve of exactly
    `num_steps` steps: every step, so that the backward pass recomputes none.

    The gradient is the same whatever the number (to round-off: the stored and
    recomputed steps are the same operations). The choice is a measured cost, and it
    has changed with how XLA:CPU runs the loops (jax 0.10.2 / equinox 0.13.8):

    - under XLA's 1 kB small-loop threshold, storing every step of a 20–1000-step RK4
      solve made the backward pass of the paper network's loss 1.4–1.7× slower than
      storing half of them, so half was stored (every step up to 16 steps); after
      `SystemState.posed` the two cost about the same;
    - with the loops over one trajectory compiled as one function (`udeslung._xla`,
      2026-12-20), storing every step is the cheaper: 0.85–0.89× the time of storing
      half for the training loss (2.5 s of data in windows of 25–125 samples under
      `vmap`, RK4 dt 0.01, 10 alternating rounds) and 0.87–0.93× for one 250-step
      window (`udeslung bench`, section 2, which times both side by side)."""
    n = int(num_steps)
    if n < 1:
        raise ValueError(f"fixed_step_checkpoints.num_steps: must be >= 1, got {num_steps!r}")
    return n


def substep_grid(ts, substeps: int):
    """Exactly `substeps` equal steps per interval of the increasing times `ts` (T,)
    s: the step ends, ((T − 1)·substeps + 1,), every `substeps`-th one a time of `ts`."""
    frac = jnp.arange(substeps, dtype=ts.dtype) / substeps
    grid = (ts[:-1, None] + (ts[1:] - ts[:-1])[:, None] * frac[None, :]).reshape(-1)
    return jnp.concatenate([grid, ts[-1:]])


def check_substeps(solver: SolverConfig, substeps) -> None:
    """`substeps` (equal RK4 steps per saved interval) must be an integer >= 1, and
    the method RK4."""
    if solver.method != "rk4":
        raise ValueError(f"substeps: equal steps per saved interval are for method 'rk4', got "
                         f"{solver.method!r} (use substeps=None)")
    integer("substeps", substeps, 1)


def saved_at(solver: SolverConfig, ts, substeps: int | None = None) -> tuple[dict, int | None]:
    """`diffrax.diffeqsolve` keyword arguments (`t0`, `t1`, `dt0`, `saveat`,
    `stepsize_controller`, `max_steps`, `adjoint`) of a solve from `ts[0]` to `ts[-1]`
    that saves at every time of `ts` (T,) s, and `every`: keep every `every`-th saved
    state (None: the solve saves exactly at `ts`).

    - `substeps` None: the solver's own steps (`ConstantStepSize` at `dt`, or the
      adaptive controller), saved at `ts` by interpolation.
    - `substeps` k (RK4 only): exactly k equal steps per interval of `ts`
      (`StepGrid`), the saved times being step ends (no interpolation, and no
      zero-length steps under `vmap`); every step is saved and every k-th kept.
      With the recursive-checkpoint adjoint the reverse pass stores
      `fixed_step_checkpoints(steps)` (unless `solver.adjoint_checkpoints` says
      otherwise). Neither `StepGrid` nor step saving has diffrax's runtime checks of
      the grid and of the saved times (host callbacks), so the compiled program can
      be stored in JAX's persistent compilation cache. Backsolve saves at `ts`.
    """
    t0, t1 = ts[0], ts[-1]
    if substeps is None:
        return dict(t0=t0, t1=t1, dt0=solver.dt, saveat=diffrax.SaveAt(ts=ts),
                    stepsize_controller=solver.controller(), max_steps=solver.max_steps,
                    adjoint=solver.adjoint_obj()), None
    check_substeps(solver, substeps)
    grid = substep_grid(ts, int(substeps))
    steps = grid.shape[0] - 1
    adjoint = solver.adjoint_obj()
    if solver.adjoint == "recursive" and solver.adjoint_checkpoints is None:
        adjoint = diffrax.RecursiveCheckpointAdjoint(checkpoints=fixed_step_checkpoints(steps))
    kw = dict(t0=t0, t1=t1, dt0=None, stepsize_controller=StepGrid(grid), max_steps=steps, adjoint=adjoint)
    if solver.adjoint == "backsolve":
        return {**kw, "saveat": diffrax.SaveAt(ts=ts)}, None
    # keeping every step and picking the saved ones (the same states) spares the
    # per-step save-time search and dense output: forward and reverse passes about
    # 1.6x cheaper
    return {**kw, "saveat": diffrax.SaveAt(t0=True, steps=True)}, int(substeps)


def flat_term(vector_field: Callable, y0, *, jit: bool = True) -> tuple[diffrax.ODETerm, jax.Array, Callable]:
    """The ODE `ẏ = vector_field(t, y, args)` on PyTree states `y` shaped like `y0`,
    as a term on one flat vector: returns `(term, flat y0 (N,), unravel)`, where
    `unravel(flat) -> PyTree` (use `jax.vmap(unravel)` on saved states `(T, N)`).

    The same ODE and, with diffrax's RMS error norm over all entries, the same
    adaptive steps; but every per-step operation of the solver (stage sums, error
    norm, step-size control, dense output) is one array operation instead of one
    per leaf, which on CPU makes a small system's solve about 3× faster
    (`docs/benchmarks.md`). The dynamics stay written on the PyTree.

    With `jit=True` (the default) the term's function is an `eqx.filter_jit`. Inside
    a solve it is then one nested-jit equation, which XLA inlines, so the compiled
    program and its results are the same. But every JAX transformation of the solve
    (JVP, partial evaluation, transpose, `vmap`, and the re-tracing of the loop body
    by diffrax's checkpointed reverse pass) handles that one equation, with its
    transformed jaxprs cached, instead of the vector field's several hundred small
    operations one by one. That makes tracing and lowering the reverse pass of a UDE
    loss 2–2.5× faster (`docs/benchmarks.md`, section 6, where `jit=False` is timed
    beside it)."""
    flat0, unravel = ravel_pytree(y0)

    def flat_vector_field(t, y, args):
        return ravel_pytree(vector_field(t, unravel(y), args))[0]

    f = eqx.filter_jit(flat_vector_field) if jit else flat_vector_field
    return diffrax.ODETerm(f), flat0, unravel


def rk4_step(f: Callable, t, y, h):
    """One classical RK4 step of `ẏ = f(t, y)` from `(t, y)` over `h` (flat arrays, as
    from `flat_term`): the loop body of `simulate_fixed` and of the scan rollouts."""
    k1 = f(t, y)
    k2 = f(t + h / 2, y + (h / 2) * k1)
    k3 = f(t + h / 2, y + (h / 2) * k2)
    k4 = f(t + h, y + h * k3)
    return y + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
