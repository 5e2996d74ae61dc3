"""Drone inputs: collective thrust f_i (N, along the drone's body z axis) and body
moment M_i (N m, drone body frame), as functions of time (and, for controllers in
the loop, of the state)."""

import abc
import reprlib
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError
from .params import _concrete

__all__ = ["AbstractInputs", "ConstantInputs", "FunctionInputs", "SampledInputs", "cubic_evaluate",
           "hermite_coefficients", "not_a_knot_slopes", "spline_coefficients"]


def _fail(cls: str, field: str, msg: str) -> None:
    raise ConfigError(" ".join(f"{cls}.{field}: {msg}".split()))  # one line (array reprs)


def _float_array(cls: str, name: str, x, what: str, keep_dtype: bool = False):
    """`x` as a float array (with `keep_dtype`, a floating `x` keeps its precision,
    e.g. float32), or a `ValueError` naming `cls.name` if it is not numbers."""
    try:
        a = jnp.asarray(x)
        if keep_dtype and jnp.issubdtype(a.dtype, jnp.floating):
            return a
        return jnp.asarray(x, dtype=float)
    except (TypeError, ValueError):
        _fail(cls, name, f"expected {what}, got {reprlib.repr(x)}")


def _check_finite(cls: str, name: str, x, what: str = "value") -> None:
    """Every entry of `x` finite (skipped while traced)."""
    v = _concrete(x)
    if v is not None and not np.all(np.isfinite(v)):
        bad = np.argwhere(~np.isfinite(v))
        first = tuple(int(i) for i in bad[0]) if v.ndim else ()
        _fail(cls, name, f"must be finite, got {len(bad)} non-finite {what}(s) (first at index {first}: "
                         f"{v[first]})")


class AbstractInputs(eqx.Module):
    """`__call__(t, state, params) -> (thrust (n,), moment (n, 3))`."""

    @abc.abstractmethod
    def __call__(self, t, state, params):
        raise NotImplementedError


class ConstantInputs(AbstractInputs):
    """Inputs constant in time: `thrust` (n,) N and body `moment` (n, 3) N m, finite
    (any sign; n is checked against the system when it runs)."""

    thrust: Float[Array, " n"]
    moment: Float[Array, "n 3"]

    def __init__(self, thrust, moment):
        c = "ConstantInputs"
        thrust = _float_array(c, "thrust", thrust, "an array (n,) of thrusts in N", keep_dtype=True)
        moment = _float_array(c, "moment", moment, "an array (n, 3) of moments in N m", keep_dtype=True)
        if thrust.ndim != 1:
            _fail(c, "thrust", f"expected shape (n,), got {thrust.shape}")
        if moment.shape != (*thrust.shape, 3):
            _fail(c, "moment", f"expected shape (n, 3) = {(*thrust.shape, 3)} (n = {thrust.shape[0]} "
                               f"drones from thrust), got {moment.shape}")
        _check_finite(c, "thrust", thrust)
        _check_finite(c, "moment", moment)
        self.thrust = thrust
        self.moment = moment

    def __call__(self, t, state, params):
        return self.thrust, self.moment


class FunctionInputs(AbstractInputs):
    """Wraps a pure callable `fn(t) -> (thrust (n,), moment (n, 3))`."""

    fn: Callable

    def __call__(self, t, state, params):
        return self.fn(t)


def not_a_knot_slopes(t: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Knot slopes (T, m) of the not-a-knot cubic spline through `y` (T, m), T ≥ 4
    (the tridiagonal slope system of `scipy.interpolate.CubicSpline`)."""
    T = t.shape[0]
    dx = np.diff(t)
    slope = np.diff(y, axis=0) / dx[:, None]
    lower = np.zeros(T)
    diag = np.zeros(T)
    upper = np.zeros(T)
    rhs = np.zeros_like(y)
    diag[1:-1] = 2.0 * (dx[:-1] + dx[1:])
    upper[1:-1] = dx[:-1]
    lower[1:-1] = dx[1:]
    rhs[1:-1] = 3.0 * (dx[1:, None] * slope[:-1] + dx[:-1, None] * slope[1:])
    d0 = t[2] - t[0]
    diag[0], upper[0] = dx[1], d0
    rhs[0] = ((dx[0] + 2.0 * d0) * dx[1] * slope[0] + dx[0] ** 2 * slope[1]) / d0
    d1 = t[-1] - t[-3]
    diag[-1], lower[-1] = dx[-2], d1
    rhs[-1] = (dx[-1] ** 2 * slope[-2] + (2.0 * d1 + dx[-1]) * dx[-2] * slope[-1]) / d1
    s = jax.lax.linalg.tridiagonal_solve(jnp.asarray(lower), jnp.asarray(diag), jnp.asarray(upper),
                                         jnp.asarray(rhs))
    return np.asarray(s)


def spline_coefficients(ts, ys):
    """Not-a-knot cubic-spline coefficients of samples `ys` (T, …) at times `ts` (T,)
    (T ≥ 4), in diffrax's `CubicInterpolation` convention `(d, c, b, a)`, each
    (T − 1, …): on [t_k, t_k+1], `y(t) = a + b τ + c τ² + d τ³` with τ = t − t_k.

    C², interpolation error O(h⁴) for smooth signals (the C¹ backward Hermite
    interpolant of `diffrax.backward_hermite_coefficients` takes its slopes from
    backward differences, O(h²) — which, replayed open loop through an unstable
    system, is what limits how long a sampled record can be reproduced). Host-side
    NumPy (slopes by the tridiagonal solve of `scipy.interpolate.CubicSpline`).
    """
    t = np.asarray(ts, dtype=float)
    y = np.asarray(ys, dtype=float)
    if t.ndim != 1 or t.shape[0] < 4 or y.shape[0] != t.shape[0]:
        raise ConfigError(f"spline_coefficients: need T >= 4 times and samples with a leading T axis, "
                         f"got ts {t.shape}, ys {y.shape}")
    flat = y.reshape(t.shape[0], -1)
    slopes = not_a_knot_slopes(t, flat)
    h = np.diff(t)[:, None]
    y0, y1, s0, s1 = flat[:-1], flat[1:], slopes[:-1], slopes[1:]
    secant = (y1 - y0) / h
    c = (3.0 * secant - 2.0 * s0 - s1) / h
    d = (s0 + s1 - 2.0 * secant) / h**2
    shape = (t.shape[0] - 1,) + y.shape[1:]
    return tuple(x.reshape(shape) for x in (d, c, s0, y0))


def hermite_coefficients(ts, ys):
    """C¹ backward-Hermite coefficients of samples `ys` (any PyTree of (T, …) leaves)
    at times `ts` (T,) (T ≥ 2, increasing, every sample finite), in the convention
    `(d, c, b, a)` of `spline_coefficients`, as NumPy arrays on the host.

    The interpolant of `diffrax.backward_hermite_coefficients`, with the same
    arithmetic: the slope at knot k is the backward difference
    `(y_k − y_{k−1}) / (t_k − t_{k−1})` (the forward difference at k = 0), and on
    [t_k, t_k+1] the cubic matches y_k, that slope, and y_k+1. diffrax also handles
    NaN (missing) samples, with scans over the grid that take seconds to compile
    for a reference of a dozen fields; here nothing is compiled.
    """
    t = np.asarray(ts, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or not np.all(np.diff(t) > 0):
        raise ConfigError(f"hermite_coefficients.ts: expected T >= 2 increasing times, got shape {t.shape}")

    def leaf(y):
        y = np.asarray(y, dtype=float)
        if y.shape[:1] != t.shape or not np.all(np.isfinite(y)):
            raise ConfigError(f"hermite_coefficients.ys: expected finite samples with a leading axis of "
                             f"{t.shape[0]}, got shape {y.shape}")
        h = np.diff(t).reshape((-1,) + (1,) * (y.ndim - 1))
        secant = (y[1:] - y[:-1]) / h
        slope = np.concatenate([secant[:1], secant[:-1]])
        dd = secant - slope
        return -dd / h**2, 2 * dd / h, slope, y[:-1]

    leaves, treedef = jax.tree_util.tree_flatten(ys)
    parts = [leaf(y) for y in leaves]
    return tuple(jax.tree_util.tree_unflatten(treedef, [p[k] for p in parts]) for k in range(4))


def cubic_evaluate(ts, coeffs, t):
    """The piecewise cubic `(d, c, b, a)` on knots `ts` (T,) at time `t` (s; clipped
    to [ts[0], ts[-1]]): `a + b τ + c τ² + d τ³` on the interval holding `t`, τ = t −
    t_k; `coeffs` leaves (T − 1, …), any PyTree (as `spline_coefficients` or diffrax's
    `backward_hermite_coefficients` give).

    The same interval choice and arithmetic as `diffrax.CubicInterpolation.evaluate`
    (left-continuous), without its `jnp.searchsorted` while-loop: inside a right-hand
    side that loop was most of a vector-field evaluation's cost (13 µs against 3–5 µs
    for the paper's UDE in a compiled loop on a 2-core CPU). Short grids compare `t`
    with every knot; long ones unroll the binary search.
    """
    n = ts.shape[0]
    t = jnp.clip(t, ts[0], ts[-1])
    method = "compare_all" if n <= 64 else "scan_unrolled"
    index = jnp.clip(jnp.searchsorted(ts, t, side="left", method=method) - 1, 0, n - 2)
    tau = t - ts[index]
    d, c, b, a = coeffs
    with jax.numpy_dtype_promotion("standard"):
        return jax.tree_util.tree_map(
            lambda a, b, c, d: a[index] + tau * (b[index] + tau * (c[index] + tau * d[index])), a, b, c, d)


class SampledInputs(AbstractInputs):
    """Inputs sampled at times `ts` (T,), interpolated between samples.

    `kind="cubic"` (default): C¹ cubic Hermite interpolation (`hermite_coefficients`
    on the host; diffrax's `backward_hermite_coefficients` for traced samples);
    `"linear"`: piecewise linear. Outside
    [ts[0], ts[-1]] the end values are held (diffrax clips `t`).

    `ts` (T,) s, T ≥ 2, strictly increasing; `thrust` (T, n) N; `moment` (T, n, 3)
    N m (body frame); all finite (values are checked unless traced, shapes always).
    """

    interp: diffrax.AbstractPath

    def __init__(self, ts, thrust, moment, kind: str = "cubic"):
        c = "SampledInputs"
        if not (isinstance(kind, str) and kind in ("cubic", "linear")):
            _fail(c, "kind", f"expected 'cubic' or 'linear', got {kind!r}")
        ts = _float_array(c, "ts", ts, "an array (T,) of times in s")
        thrust = _float_array(c, "thrust", thrust, "an array (T, n) of thrusts in N")
        moment = _float_array(c, "moment", moment, "an array (T, n, 3) of moments in N m")
        if ts.ndim != 1 or ts.shape[0] < 2:
            _fail(c, "ts", f"expected shape (T,) with T >= 2 times, got {ts.shape}")
        k = ts.shape[0]
        if thrust.ndim != 2 or thrust.shape[0] != k or thrust.shape[1] < 1:
            _fail(c, "thrust", f"expected shape (T, n) with T = {k} (from ts), got {thrust.shape}")
        n = thrust.shape[1]
        if moment.shape != (k, n, 3):
            _fail(c, "moment", f"expected shape (T, n, 3) = {(k, n, 3)} (T from ts, n = {n} drones "
                               f"from thrust), got {moment.shape}")
        _check_finite(c, "ts", ts, "time")
        v = _concrete(ts)
        if v is not None and not np.all(np.diff(v) > 0):
            i = int(np.argmin(np.diff(v) > 0))
            _fail(c, "ts", f"must be strictly increasing, got ts[{i}] = {v[i]} then ts[{i + 1}] = {v[i + 1]}")
        _check_finite(c, "thrust", thrust, "sample")
        _check_finite(c, "moment", moment, "sample")
        values = jnp.concatenate([thrust[..., None], moment], axis=-1)  # (T, n, 4)
        if kind == "cubic":
            if isinstance(values, jax.core.Tracer) or isinstance(ts, jax.core.Tracer):
                coeffs = diffrax.backward_hermite_coefficients(ts, values)
            else:
                coeffs = tuple(jnp.asarray(x) for x in hermite_coefficients(ts, values))
            self.interp = diffrax.CubicInterpolation(ts, coeffs)
        else:
            self.interp = diffrax.LinearInterpolation(ts, values)

    def __call__(self, t, state, params):
        if isinstance(self.interp, diffrax.CubicInterpolation):
            v = cubic_evaluate(self.interp.ts, self.interp.coeffs, t)
        else:
            v = self.interp.evaluate(jnp.clip(t, self.interp.t0, self.interp.t1))
        return v[..., 0], v[..., 1:]
