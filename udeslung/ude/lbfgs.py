"""L-BFGS with its line search on the host.

The direction is optax's `scale_by_lbfgs` (two-loop recursion over the last 10
pairs). The step length comes from a weak-Wolfe line search (bisection and doubling,
Lewis & Overton 2013) that runs in Python. Each trial point is one call of the
compiled loss-and-gradient function that the Adam path also uses.

`optax.lbfgs` runs its zoom line search inside the jitted update instead. That puts
extra traced copies of the loss and its reverse pass into one program. For a UDE
loss through diffrax, that program takes several times as long to trace and compile
(`docs/benchmarks.md`, section 3), and every curriculum stage compiles it again.

The accepted point always satisfies the Armijo condition
`f(x + t d) ≤ f(x) + c1 t ∇f·d`. It normally also satisfies the curvature condition
`∇f(x + t d)·d ≥ c2 ∇f·d`, which keeps `yᵀs > 0`, so the L-BFGS memory stays positive
definite. If the search has to accept a point without that condition, the memory is
cleared. A trial point whose loss is non-finite, or whose solve failed, counts as too
long a step.
"""

import dataclasses
import math
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

from ..errors import ConfigError

__all__ = ["Evaluation", "LineSearchSettings", "StepInfo", "lbfgs_optimizer", "lbfgs_step", "strong_state"]


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """The loss at one point: `value` (host float), `grads` (PyTree like the
    parameters), `aux` (whatever the evaluator returns besides), `finite` (value and
    gradient finite and the solves succeeded)."""

    value: float
    grads: Any
    aux: Any
    finite: bool


@dataclasses.dataclass(frozen=True)
class LineSearchSettings:
    """Weak-Wolfe constants `0 < c1 < c2 < 1` and the most loss evaluations per
    iteration."""

    c1: float = 1e-4
    c2: float = 0.9
    max_evaluations: int = 20

    def __post_init__(self):
        if not 0 < self.c1 < self.c2 < 1:
            raise ConfigError(f"LineSearchSettings.c1, c2: need 0 < c1 < c2 < 1, got {self.c1}, {self.c2}")
        if int(self.max_evaluations) < 1:
            raise ConfigError(f"LineSearchSettings.max_evaluations: must be >= 1, got {self.max_evaluations}")


@dataclasses.dataclass(frozen=True)
class StepInfo:
    """What one iteration did: `step` (accepted step length, 0 if none), `evaluations`
    (loss-and-gradient calls), `wolfe` (the curvature condition held), `reset`
    (the memory was cleared)."""

    step: float
    evaluations: int
    wolfe: bool
    reset: bool


def lbfgs_optimizer(memory_size: int = 10) -> optax.GradientTransformation:
    """The direction transformation: `update(g, state, x)` returns `P g` (descend
    along `−P g`) and stores the pair `(x − x_prev, g − g_prev)`."""
    return optax.scale_by_lbfgs(memory_size=memory_size)


def strong_state(state):
    """`state` with every array leaf strongly typed (see `training.init_opt_state`)."""
    return jax.tree.map(lambda x: jax.lax.convert_element_type(x, jnp.result_type(x))
                        if eqx.is_array(x) else x, state)


@eqx.filter_jit
def _direction(grads, state, params, opt):
    d, state = opt.update(grads, state, params)
    return d, state, -optax.tree.vdot(grads, d)


@eqx.filter_jit
def _along(params, d, t):
    """`params − t d`; `t` a 0-d array, so one compile serves every step length."""
    return jax.tree.map(lambda x, v: x - t * v, params, d)


@eqx.filter_jit
def _slope(grads, d):
    return -optax.tree.vdot(grads, d)


def lbfgs_step(evaluate: Callable[[Any], Evaluation], params, current: Evaluation, state,
               opt: optax.GradientTransformation,
               settings: LineSearchSettings = LineSearchSettings()):
    """One L-BFGS iteration from `params`, where the loss is `current`.

    `evaluate(params) -> Evaluation` is the loss and its gradient. Returns
    `(params, Evaluation at the new params, optimiser state, StepInfo)`. If no trial
    point lowers the loss (the search is at round-off), the parameters stay put and
    the memory is cleared.
    """
    d, new_state, slope = _direction(current.grads, state, params, opt)
    slope = float(slope)
    reset = False
    if not (math.isfinite(slope) and slope < 0):  # not a descent direction: restart from −g
        new_state = strong_state(opt.init(params))
        d, new_state, slope = _direction(current.grads, new_state, params, opt)
        slope, reset = float(slope), True
    f0, c1, c2 = current.value, settings.c1, settings.c2
    lo, hi, t = 0.0, math.inf, 1.0
    armijo = None
    for k in range(1, int(settings.max_evaluations) + 1):
        trial = _along(params, d, jnp.asarray(t))
        e = evaluate(trial)
        if not e.finite or not e.value <= f0 + c1 * t * slope:
            hi = t
        else:
            armijo = (t, trial, e, k)
            if float(_slope(e.grads, d)) < c2 * slope:
                lo = t
            else:
                return trial, e, new_state, StepInfo(step=t, evaluations=k, wolfe=True, reset=reset)
        t = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo
    fresh = strong_state(opt.init(params))
    if armijo is not None:
        t, trial, e, _ = armijo
        return trial, e, fresh, StepInfo(step=t, evaluations=int(settings.max_evaluations),
                                         wolfe=False, reset=True)
    return params, current, fresh, StepInfo(step=0.0, evaluations=int(settings.max_evaluations),
                                            wolfe=False, reset=True)
