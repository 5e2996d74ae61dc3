"""Rotation utilities on SO(3) and unit quaternions.

Conventions (see `docs/theory.md`):

- Quaternions are scalar-first, `q = (w, x, y, z)`, unit norm, and rotate body-frame
  vectors into the world frame: `v_world = R(q) @ v_body`.
- `hat(w) @ v == cross(w, v)`.
- Roll-pitch-yaw are intrinsic Z-Y'-X'' angles: `R = Rz(yaw) @ Ry(pitch) @ Rx(roll)`.
  They are for input, output and plots only; the dynamics never use them.

All functions broadcast over leading batch axes.
"""

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

__all__ = ["hat", "matvec", "quat_branch", "quat_derivative", "quat_mul", "quat_normalize", "quat_to_rot",
           "quat_to_rpy", "rmatvec", "rot_to_quat", "rot_to_quat_branch", "rot_to_rpy", "rpy_to_quat",
           "rpy_to_rot", "vee"]


def matvec(m: Float[Array, "*b 3 3"], v: Float[Array, "*b 3"]) -> Float[Array, "*b 3"]:
    """`m @ v` for (broadcast batches of) 3×3 matrices, as an elementwise product and
    sum: XLA fuses it with its neighbours, where a dot this small is a separate
    kernel call (on CPU most of its cost, and more so in the reverse pass)."""
    m, v = _broadcast_batch(m, v)
    return jnp.sum(m * v[..., None, :], axis=-1)


def rmatvec(m: Float[Array, "*b 3 3"], v: Float[Array, "*b 3"]) -> Float[Array, "*b 3"]:
    """`mᵀ @ v` (as `matvec`); for a rotation, world → body."""
    m, v = _broadcast_batch(m, v)
    return jnp.sum(m * v[..., :, None], axis=-2)


def _broadcast_batch(m, v):
    batch = jnp.broadcast_shapes(m.shape[:-2], v.shape[:-1])
    return jnp.broadcast_to(m, batch + m.shape[-2:]), jnp.broadcast_to(v, batch + v.shape[-1:])


def hat(w: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """Skew-symmetric matrix with `hat(w) @ v == cross(w, v)`."""
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    o = jnp.zeros_like(x)
    return jnp.stack(
        [
            jnp.stack([o, -z, y], axis=-1),
            jnp.stack([z, o, -x], axis=-1),
            jnp.stack([-y, x, o], axis=-1),
        ],
        axis=-2,
    )


def vee(m: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3"]:
    """Inverse of `hat` (takes the skew part of `m`)."""
    return 0.5 * jnp.stack(
        [m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]],
        axis=-1,
    )


def quat_mul(p: Float[Array, "*b 4"], q: Float[Array, "*b 4"]) -> Float[Array, "*b 4"]:
    """Hamilton product `p ⊗ q` (scalar-first)."""
    pw, pv = p[..., :1], p[..., 1:]
    qw, qv = q[..., :1], q[..., 1:]
    w = pw * qw - jnp.sum(pv * qv, axis=-1, keepdims=True)
    v = pw * qv + qw * pv + jnp.cross(pv, qv)
    return jnp.concatenate([w, v], axis=-1)


def quat_normalize(q: Float[Array, "*b 4"]) -> Float[Array, "*b 4"]:
    return q / jnp.linalg.norm(q, axis=-1, keepdims=True)


def quat_to_rot(q: Float[Array, "*b 4"]) -> Float[Array, "*b 3 3"]:
    """Rotation matrix (body→world) of a quaternion. `q` is normalised first."""
    q = quat_normalize(q)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack(
        [
            jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def rot_to_quat(r: Float[Array, "*b 3 3"]) -> Float[Array, "*b 4"]:
    """Unit quaternion (w ≥ 0) of a rotation matrix.

    Uses the branch-free form of the four Shepperd candidates, picking the best
    conditioned one, so it is accurate for every rotation (including 180°).
    """
    return rot_to_quat_branch(r, quat_branch(r))


def quat_branch(r: Float[Array, "*b 3 3"]):
    """`(branch, sign)`: the best-conditioned Shepperd candidate of `r` as a one-hot
    (*b, 4) and the sign (*b, 1) that makes its w ≥ 0. Constant near a rotation, so
    `rot_to_quat_branch(r, quat_branch(r0))` is smooth in r near r0 (Taylor-mode
    autodiff has no rule for the choice itself)."""
    cands, diag = _shepperd(r)
    onehot = jax.nn.one_hot(jnp.argmax(diag, axis=-1), 4, dtype=r.dtype)
    q = jnp.einsum("...c,...cq->...q", onehot, cands)
    return onehot, jnp.where(q[..., :1] < 0, -1.0, 1.0)


def rot_to_quat_branch(r: Float[Array, "*b 3 3"], branch) -> Float[Array, "*b 4"]:
    """The unit quaternion of `r` from the Shepperd candidate and sign `branch`
    (`quat_branch`): a smooth function of r."""
    onehot, sign = branch
    cands, _ = _shepperd(r)
    return quat_normalize(jnp.einsum("...c,...cq->...q", onehot, cands)) * sign


def _shepperd(r):
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    tr = m00 + m11 + m22
    cands = jnp.stack(
        [
            jnp.stack([1 + tr, r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                       r[..., 1, 0] - r[..., 0, 1]], -1),
            jnp.stack([r[..., 2, 1] - r[..., 1, 2], 1 + m00 - m11 - m22,
                       r[..., 0, 1] + r[..., 1, 0], r[..., 0, 2] + r[..., 2, 0]], -1),
            jnp.stack([r[..., 0, 2] - r[..., 2, 0], r[..., 0, 1] + r[..., 1, 0],
                       1 - m00 + m11 - m22, r[..., 1, 2] + r[..., 2, 1]], -1),
            jnp.stack([r[..., 1, 0] - r[..., 0, 1], r[..., 0, 2] + r[..., 2, 0],
                       r[..., 1, 2] + r[..., 2, 1], 1 - m00 - m11 + m22], -1),
        ],
        axis=-2,
    )
    diag = jnp.stack([1 + tr, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)
    return cands, diag


def quat_derivative(q: Float[Array, "*b 4"], omega_body: Float[Array, "*b 3"],
                    gain: float = 1.0) -> Float[Array, "*b 4"]:
    """`q̇ = ½ q ⊗ (0, Ω) + gain·(1 − |q|²)·q`.

    `omega_body` is the body-frame angular velocity (rad/s). The second term is
    zero on the unit sphere and makes it attracting, so the integrated quaternion
    stays unit to solver tolerance over arbitrarily long runs (gain in 1/s).
    """
    pure = jnp.concatenate([jnp.zeros_like(omega_body[..., :1]), omega_body], axis=-1)
    norm_err = 1.0 - jnp.sum(q * q, axis=-1, keepdims=True)
    return 0.5 * quat_mul(q, pure) + gain * norm_err * q


def rpy_to_rot(rpy: Float[Array, "*b 3"]) -> Float[Array, "*b 3 3"]:
    """`R = Rz(yaw) Ry(pitch) Rx(roll)` from `(roll, pitch, yaw)` in radians."""
    cr, sr = jnp.cos(rpy[..., 0]), jnp.sin(rpy[..., 0])
    cp, sp = jnp.cos(rpy[..., 1]), jnp.sin(rpy[..., 1])
    cy, sy = jnp.cos(rpy[..., 2]), jnp.sin(rpy[..., 2])
    return jnp.stack(
        [
            jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], -1),
            jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], -1),
            jnp.stack([-sp, cp * sr, cp * cr], -1),
        ],
        axis=-2,
    )


def rot_to_rpy(r: Float[Array, "*b 3 3"]) -> Float[Array, "*b 3"]:
    """Inverse of `rpy_to_rot`; pitch in [−π/2, π/2]."""
    roll = jnp.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = -jnp.arcsin(jnp.clip(r[..., 2, 0], -1.0, 1.0))
    yaw = jnp.arctan2(r[..., 1, 0], r[..., 0, 0])
    return jnp.stack([roll, pitch, yaw], -1)


def rpy_to_quat(rpy: Float[Array, "*b 3"]) -> Float[Array, "*b 4"]:
    return rot_to_quat(rpy_to_rot(rpy))


def quat_to_rpy(q: Float[Array, "*b 4"]) -> Float[Array, "*b 3"]:
    return rot_to_rpy(quat_to_rot(q))
