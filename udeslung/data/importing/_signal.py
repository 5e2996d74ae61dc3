"""Resampling and differentiation of sampled records (NumPy, float64).

All functions take a time axis first: `t` (T,) seconds, strictly increasing, and
values `x` (T, ...) with any trailing shape.

- `resample_linear`: piecewise-linear interpolation.
- `resample_cubic`: C² cubic spline with not-a-knot end conditions (exact for cubic
  polynomials; the same spline as `scipy.interpolate.CubicSpline(bc_type="not-a-knot")`).
- `slerp`: spherical linear interpolation of unit quaternions (constant angular rate
  between samples: the geodesic on SO(3)); q and −q are treated as the same rotation.
- `smooth_derivative`: local-polynomial least-squares derivative (Savitzky–Golay on a
  uniform grid, generalised to non-uniform timestamps).
- `omega_from_quats`: body-frame angular velocity from a sampled attitude.

None of them extrapolates: query times must lie in `[t[0], t[-1]]`.
"""

import numpy as np

from ...errors import ConfigError, DataError
from ...system.inputs import not_a_knot_slopes
from ...system.rotations import quat_mul

_TIME_SLACK = 1e-9  # s; query times this far outside the samples count as inside


def _check_queries(t: np.ndarray, tq: np.ndarray) -> np.ndarray:
    span = max(t[-1] - t[0], 1.0)
    if tq.size and (tq.min() < t[0] - _TIME_SLACK * span or tq.max() > t[-1] + _TIME_SLACK * span):
        raise DataError(
            f"cannot extrapolate: query times [{tq.min():.9g}, {tq.max():.9g}] s lie outside the "
            f"samples [{t[0]:.9g}, {t[-1]:.9g}] s"
        )
    return np.clip(tq, t[0], t[-1])


def _segments(t: np.ndarray, tq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Segment index k (t[k] ≤ tq ≤ t[k+1]) and fraction u ∈ [0, 1] of each query."""
    k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.shape[0] - 2)
    u = (tq - t[k]) / (t[k + 1] - t[k])
    return k, u


def resample_linear(t: np.ndarray, x: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Piecewise-linear interpolation of `x` (T, ...) sampled at `t` onto `tq` (Q,)."""
    tq = _check_queries(t, tq)
    k, u = _segments(t, tq)
    u = u.reshape(u.shape + (1,) * (x.ndim - 1))
    return (1.0 - u) * x[k] + u * x[k + 1]


def resample_cubic(t: np.ndarray, x: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """Not-a-knot cubic-spline interpolation of `x` (T, ...) at `t` (T ≥ 4) onto `tq`."""
    if t.shape[0] < 4:
        raise DataError(f"cubic interpolation needs at least 4 samples, got {t.shape[0]}")
    tq = _check_queries(t, tq)
    y = x.reshape(t.shape[0], -1)
    s = not_a_knot_slopes(t, y)
    k, u = _segments(t, tq)
    h = (t[k + 1] - t[k])[:, None]
    u = u[:, None]
    h00 = (1 + 2 * u) * (1 - u) ** 2
    h10 = u * (1 - u) ** 2
    h01 = u * u * (3 - 2 * u)
    h11 = u * u * (u - 1)
    out = h00 * y[k] + h10 * h * s[k] + h01 * y[k + 1] + h11 * h * s[k + 1]
    return out.reshape((tq.shape[0],) + x.shape[1:])


def quat_continuous(q: np.ndarray) -> np.ndarray:
    """Flip signs along the time axis of `q` (T, ..., 4) so that consecutive samples
    lie in the same hemisphere (q·q_next ≥ 0); same rotations."""
    dots = np.sum(q[1:] * q[:-1], axis=-1)
    flips = np.concatenate([np.ones_like(dots[:1]), np.where(dots < 0, -1.0, 1.0)], axis=0)
    return q * np.cumprod(flips, axis=0)[..., None]


def slerp(t: np.ndarray, q: np.ndarray, tq: np.ndarray) -> np.ndarray:
    """SLERP of unit quaternions `q` (T, ..., 4) sampled at `t` onto `tq` (Q,).

    Between samples the rotation turns about a fixed axis at a constant rate (the
    shorter way round). The result is unit-norm.
    """
    tq = _check_queries(t, tq)
    q = quat_continuous(q)
    k, u = _segments(t, tq)
    u = u.reshape(u.shape + (1,) * (q.ndim - 1))
    q0, q1 = q[k], q[k + 1]
    cos = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(cos)
    sin = np.sin(theta)
    small = sin < 1e-9
    safe = np.where(small, 1.0, sin)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def smooth_derivative(t: np.ndarray, x: np.ndarray, window: int = 11, order: int = 3) -> np.ndarray:
    """Smoothed time derivative of `x` (T, ...) sampled at `t` (T,), same shape, units/s.

    At each sample i a polynomial of degree `order` is fitted by least squares to the
    `window` samples centred on i (shifted inward at the ends, so the window always
    holds `window` samples) and differentiated at t_i. On a uniform grid this is the
    Savitzky–Golay derivative filter (`scipy.signal.savgol_filter(deriv=1,
    mode="interp")`); it is exact for polynomials of degree ≤ `order`.
    """
    T = t.shape[0]
    if window % 2 != 1 or window < 3:
        raise ConfigError(f"window must be odd and >= 3, got {window}")
    if not 1 <= order < window:
        raise DataError(f"order must be in [1, window - 1] = [1, {window - 1}], got {order}")
    if T < window:
        raise DataError(f"the derivative needs at least window = {window} samples, got {T}")
    half = window // 2
    start = np.clip(np.arange(T) - half, 0, T - window)
    idx = start[:, None] + np.arange(window)
    scale = half * (t[-1] - t[0]) / (T - 1)
    s = (t[idx] - t[:, None]) / scale
    vander = s[..., None] ** np.arange(order + 1)
    weights = np.linalg.pinv(vander)[:, 1, :] / scale
    y = x.reshape(T, -1)
    return np.einsum("tw,twm->tm", weights, y[idx]).reshape(x.shape)


def omega_from_quats(t: np.ndarray, q: np.ndarray, window: int = 11, order: int = 3) -> np.ndarray:
    """Body-frame angular velocity Ω (T, ..., 3) rad/s of unit quaternions `q` (T, ..., 4)
    (body→world) from `Ω = 2 vec(q̄ ⊗ q̇)`, with q̇ from `smooth_derivative` of the
    hemisphere-continuous quaternion components."""
    q = quat_continuous(q)
    qdot = smooth_derivative(t, q, window, order)
    conj = q * np.array([1.0, -1.0, -1.0, -1.0])
    return 2.0 * np.asarray(quat_mul(conj, qdot))[..., 1:]
