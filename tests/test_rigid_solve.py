"""The structured constraint solves of the rigid cables (O(n)) and the link chains (O(n N))
against the assembled constraint systems, solved densely."""

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

import udeslung as u
from udeslung.cables import LumpedCableState, RigidChainCable
from udeslung.cables.rigid import constraint_residual
from udeslung.system.kinematics import Wrenches
from udeslung.system.rotations import quat_normalize


def _random_case(n, seed):
    """Off the constraint manifold, tumbling, unequal masses, a full load inertia."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(3, 3))
    params = u.presets.ring(
        n,
        drone_mass=rng.uniform(0.1, 3.0, n),
        load_mass=rng.uniform(0.05, 5.0),
        load_inertia=a @ a.T + 0.05 * np.eye(3),
    )
    load = u.BodyState(pos=jnp.asarray(rng.normal(size=3)), vel=jnp.asarray(rng.normal(size=3)),
                       quat=quat_normalize(jnp.asarray(rng.normal(size=4))),
                       omega=jnp.asarray(rng.normal(size=3)))
    p, _ = u.attachment_points(params, load)
    up = np.array([0.0, 0.0, 1.0]) + 0.3 * rng.normal(size=(n, 3))
    drones = u.BodyState(pos=p + up * rng.uniform(0.8, 1.2, (n, 1)), vel=jnp.asarray(rng.normal(size=(n, 3))),
                         quat=quat_normalize(jnp.asarray(rng.normal(size=(n, 4)))),
                         omega=jnp.asarray(rng.normal(size=(n, 3))))
    ext = Wrenches(drone_force=jnp.asarray(rng.normal(size=(n, 3)) * 10),
                   drone_moment=jnp.asarray(rng.normal(size=(n, 3))),
                   load_force=jnp.asarray(rng.normal(size=3) * 5),
                   load_moment=jnp.asarray(rng.normal(size=3)))
    return params, u.SystemState(drones=drones, load=load).posed(), ext


@jax.jit
def _both(params, state, ext):
    """(O(n) tensions, dense-solve tensions, residual at zero, residual at the O(n) tensions)."""
    cable = u.RigidCable(alpha=7.0)
    tension = cable(0.0, state, params, ext).tension
    residual = lambda t: constraint_residual(params, state, ext, cable.alpha, t)
    zero = jnp.zeros_like(tension)
    dense = jnp.linalg.solve(jax.jacfwd(residual)(zero), -residual(zero))
    return tension, dense, residual(zero), residual(tension)


@settings(max_examples=16, deadline=None)
@given(n=st.sampled_from([2, 5, 40]), seed=st.integers(0, 2**31))
def test_woodbury_solve_equals_dense_solve(n, seed):
    tension, dense, r0, r = _both(*_random_case(n, seed))
    scale = float(jnp.max(jnp.abs(dense)))  # N
    np.testing.assert_allclose(tension, dense, rtol=0, atol=1e-10 * scale)
    # and it makes the stabilised constraint acceleration (m²/s²) vanish
    assert float(jnp.max(jnp.abs(r))) < 1e-10 * max(1.0, float(jnp.max(jnp.abs(r0))))


@jax.jit
def _both_chain(cable, params, state, ext):
    """(structured link forces, dense-solve link forces, residual at zero, at the structured)."""
    f = cable.solve(state, params, ext).segment
    shape = f.shape
    residual = lambda x: cable.link_residual(state, params, ext, x.reshape(shape)).reshape(-1)
    zero = jnp.zeros(f.size)
    dense = jnp.linalg.solve(jax.jacfwd(residual)(zero), -residual(zero)).reshape(shape)
    return f, dense, residual(zero), residual(f.reshape(-1))


@settings(max_examples=12, deadline=None)
@given(n=st.sampled_from([2, 7]), beads=st.sampled_from([1, 12]), seed=st.integers(0, 2**31))
def test_chain_solve_equals_dense_solve(n, beads, seed):
    params, state, ext = _random_case(n, seed)
    rng = np.random.default_rng(seed + 1)
    cable = RigidChainCable(beads=beads, alpha=7.0, drag_linear=0.3, drag_quadratic=0.1,
                            min_bead_mass=float(rng.uniform(1e-3, 0.05)))
    # beads scattered around the straight chains, moving: off the link constraints
    straight = cable.init_state(params, state.drones, state.load)
    state = u.SystemState(drones=state.drones, load=state.load, cable=LumpedCableState(
        pos=straight.pos + 0.05 * rng.normal(size=straight.pos.shape),
        vel=jnp.asarray(rng.normal(size=straight.vel.shape))))
    f, dense, r0, r = _both_chain(cable, params, state, ext)
    scale = float(jnp.max(jnp.abs(dense)))  # N
    np.testing.assert_allclose(f, dense, rtol=0, atol=1e-9 * scale)
    assert float(jnp.max(jnp.abs(r))) < 1e-9 * max(1.0, float(jnp.max(jnp.abs(r0))))
