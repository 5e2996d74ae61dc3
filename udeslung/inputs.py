"""Drone inputs: collective thrust f_i (N, along the drone's body z axis) and body
moment M_i (N m, drone body frame), as functions of time (and, for controllers in
the loop, of the state)."""

import abc
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class AbstractInputs(eqx.Module):
    """`__call__(t, state, params) -> (thrust (n,), moment (n, 3))`."""

    @abc.abstractmethod
    def __call__(self, t, state, params):
        raise NotImplementedError


class ConstantInputs(AbstractInputs):
    thrust: Float[Array, " n"]
    moment: Float[Array, "n 3"]

    def __call__(self, t, state, params):
        return self.thrust, self.moment


class FunctionInputs(AbstractInputs):
    """Wraps a pure callable `fn(t) -> (thrust (n,), moment (n, 3))`."""

    fn: Callable

    def __call__(self, t, state, params):
        return self.fn(t)


class SampledInputs(AbstractInputs):
    """Inputs sampled at times `ts` (T,), interpolated between samples.

    `kind="cubic"` (default): C¹ cubic Hermite interpolation (diffrax
    `backward_hermite_coefficients`); `"linear"`: piecewise linear. Outside
    [ts[0], ts[-1]] the end values are held (diffrax clips `t`).
    """

    interp: diffrax.AbstractPath

    def __init__(self, ts, thrust, moment, kind: str = "cubic"):
        ts = jnp.asarray(ts, dtype=float)
        values = jnp.concatenate(
            [jnp.asarray(thrust, float)[..., None], jnp.asarray(moment, float)], axis=-1
        )  # (T, n, 4)
        if kind == "cubic":
            coeffs = diffrax.backward_hermite_coefficients(ts, values)
            self.interp = diffrax.CubicInterpolation(ts, coeffs)
        elif kind == "linear":
            self.interp = diffrax.LinearInterpolation(ts, values)
        else:
            raise ValueError(f"SampledInputs.kind: expected 'cubic' or 'linear', got {kind!r}")

    def __call__(self, t, state, params):
        t = jnp.clip(t, self.interp.t0, self.interp.t1)
        v = self.interp.evaluate(t)
        return v[..., 0], v[..., 1:]
