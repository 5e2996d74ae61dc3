import jax.numpy as jnp
import numpy as np

import udeslung as u
from udeslung.system.kinematics import attachment_acceleration, solve_spd3


def test_solve_spd3_matches_lapack():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(7, 3, 3))
    j = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(3)[None]
    v = rng.normal(size=(7, 3))
    np.testing.assert_allclose(solve_spd3(jnp.asarray(j), jnp.asarray(v)),
                               np.linalg.solve(j, v[..., None])[..., 0], rtol=1e-10, atol=1e-12)


def test_attachment_kinematics_are_time_derivatives():
    """p(t) for a load in uniform rotation: velocity and acceleration from the formulas
    equal central differences of the positions (an independent check of frames)."""
    params = u.presets.seed()
    w = jnp.array([0.4, -0.2, 1.1])  # body frame, constant

    def load_at(t):
        q = jnp.concatenate([jnp.cos(0.5 * jnp.linalg.norm(w) * t)[None],
                             jnp.sin(0.5 * jnp.linalg.norm(w) * t) * w / jnp.linalg.norm(w)])
        return u.BodyState(pos=jnp.array([1.0, 2.0, 3.0]) + t * jnp.array([0.5, 0.0, -0.2]),
                           vel=jnp.array([0.5, 0.0, -0.2]), quat=q, omega=w)

    t, h = 0.7, 1e-5
    p = lambda t: u.attachment_points(params, load_at(t))[0]
    _, pdot = u.attachment_points(params, load_at(t))
    np.testing.assert_allclose(pdot, (p(t + h) - p(t - h)) / (2 * h), atol=1e-8)
    pdd = attachment_acceleration(params, load_at(t), jnp.zeros(3), jnp.zeros(3))
    np.testing.assert_allclose(pdd, (p(t + h) - 2 * p(t) + p(t - h)) / h**2, atol=1e-4)
