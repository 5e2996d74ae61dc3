"""The float32 audit: float64 operations left in a program that should be float32 end
to end."""

import collections
from collections.abc import Callable

import jax
import jax.numpy as jnp

from ._common import FlatParams, flat_loss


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
