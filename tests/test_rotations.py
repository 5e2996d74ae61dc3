import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from udeslung import rotations as r

unit = st.lists(st.floats(-1, 1, allow_nan=False), min_size=4, max_size=4).filter(
    lambda v: np.linalg.norm(v) > 0.1)
angles = st.tuples(st.floats(-3.1, 3.1), st.floats(-1.5, 1.5), st.floats(-3.1, 3.1))


@settings(max_examples=40, deadline=None)
@given(unit)
def test_quaternion_rotation_round_trip(v):
    q = jnp.asarray(v) / np.linalg.norm(v)
    q = q * jnp.sign(q[0] + 1e-300)
    m = r.quat_to_rot(q)
    np.testing.assert_allclose(m.T @ m, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(jnp.linalg.det(m), 1.0, atol=1e-12)
    np.testing.assert_allclose(r.quat_to_rot(r.rot_to_quat(m)), m, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(angles)
def test_rpy_convention_and_round_trip(rpy):
    rpy = jnp.asarray(rpy)
    m = r.rpy_to_rot(rpy)

    def rx(a):
        return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])

    def ry(a):
        return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])

    def rz(a):
        return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])

    np.testing.assert_allclose(m, rz(rpy[2]) @ ry(rpy[1]) @ rx(rpy[0]), atol=1e-12)
    np.testing.assert_allclose(r.rot_to_rpy(m), rpy, atol=1e-9)
    np.testing.assert_allclose(r.quat_to_rpy(r.rpy_to_quat(rpy)), rpy, atol=1e-9)


def test_hat_vee_and_quat_product():
    w = jnp.array([0.3, -1.2, 2.0])
    v = jnp.array([1.0, 0.5, -0.7])
    np.testing.assert_allclose(r.hat(w) @ v, jnp.cross(w, v), atol=1e-14)
    np.testing.assert_allclose(r.vee(r.hat(w)), w, atol=1e-14)
    p = r.rpy_to_quat(jnp.array([0.1, 0.2, 0.3]))
    q = r.rpy_to_quat(jnp.array([-0.4, 0.5, 1.3]))
    np.testing.assert_allclose(r.quat_to_rot(r.quat_mul(p, q)), r.quat_to_rot(p) @ r.quat_to_rot(q),
                               atol=1e-12)


def test_quat_derivative_matches_rotation_kinematics():
    """d/dt R(q(t)) = R Ω̂ for q̇ from quat_derivative (body-frame Ω)."""
    q = r.rpy_to_quat(jnp.array([0.3, -0.2, 1.0]))
    w = jnp.array([0.7, -0.1, 0.4])
    qdot = r.quat_derivative(q, w)
    h = 1e-6
    rdot = (r.quat_to_rot(q + h * qdot) - r.quat_to_rot(q - h * qdot)) / (2 * h)
    np.testing.assert_allclose(rdot, r.quat_to_rot(q) @ r.hat(w), atol=1e-8)


def test_matvec_and_rmatvec_are_matrix_products_with_batch_broadcasting():
    rng = np.random.default_rng(3)
    m, v = rng.normal(size=(3, 3)), rng.normal(size=(5, 3))
    mb = rng.normal(size=(5, 3, 3))
    np.testing.assert_allclose(r.matvec(m, v), v @ m.T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.rmatvec(m, v), v @ m, rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.matvec(mb, v), np.einsum("nij,nj->ni", mb, v), rtol=0, atol=1e-14)
    np.testing.assert_allclose(r.matvec(mb, v[0]), mb @ v[0], rtol=0, atol=1e-14)
