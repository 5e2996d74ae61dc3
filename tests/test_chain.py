"""RigidChainCable (beads on inextensible links) and the pre-tensioned truth starts:
hover equilibrium, energy and momentum balance, the stiff-spring limit."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables import LumpedCable, LumpedCableState, RigidChainCable
from udeslung.dynamics import SlungLoadSystem, kinetic_energy, vector_field
from udeslung.scenarios import hanging_chains, hover_tensions, pretensioned_start
from udeslung.system.inputs import ConstantInputs


def test_validation():
    with pytest.raises(ValueError, match="RigidChainCable.beads"):
        RigidChainCable(beads=0)
    with pytest.raises(ValueError, match="RigidChainCable.alpha"):
        RigidChainCable(alpha=0.0)
    with pytest.raises(ValueError, match="RigidChainCable.min_bead_mass"):
        RigidChainCable(min_bead_mass=-1.0)


def _vertical_hover(p, beads):
    """`hanging_chains` (built without the chain's solve) with its model and the
    massless hover tensions."""
    state, inputs = hanging_chains(p, beads)
    return RigidChainCable(beads=beads), state, inputs, hover_tensions(p)


@pytest.mark.parametrize("beads", [1, 3])
def test_hover_with_heavy_chains_is_an_exact_equilibrium(beads):
    p = u.presets.seed(cable_mass=0.2)
    cab, state, inputs, t_load = _vertical_hover(p, beads)
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs)
    _, _, cf, _ = u.forces_and_accelerations(0.0, state, system)
    m_b = 0.2 / beads
    want = t_load[:, None] + (beads - np.arange(beads + 1))[None, :] * m_b * 9.81  # link j from the drone
    sol = cab.solve(state, p, u.external_wrenches(p, state, inputs.thrust, inputs.moment))
    np.testing.assert_allclose(np.asarray(sol.segment), want, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(cf.on_load[:, 2]), t_load, rtol=1e-12)
    np.testing.assert_allclose(np.asarray(cf.tension), want[:, 0], rtol=1e-12)
    for leaf in jax.tree_util.tree_leaves(vector_field(0.0, state, system)):
        assert float(jnp.max(jnp.abs(leaf))) < 1e-10


def _swinging(p, beads, key, speed=1.0):
    """The vertical hover with random body velocities and random sideways bead
    velocities (scaled by `speed`), all consistent with the links (φ = φ̇ = 0)."""
    cab, state, _, _ = _vertical_hover(p, beads)
    k = jax.random.split(key, 4)
    load = eqx.tree_at(lambda b: (b.vel, b.omega), state.load,
                       (0.4 * speed * jax.random.normal(k[0], (3,)),
                        0.2 * speed * jax.random.normal(k[1], (3,))))
    _, pdot = u.attachment_points(p, load)
    # vertical links: every node of chain i must share the attachment point's vertical speed
    dv = 0.4 * speed * jax.random.normal(k[2], (p.n, 3)) * jnp.array([[1.0, 1.0, 0.0]])
    drones = eqx.tree_at(lambda d: d.vel, state.drones, pdot + dv)
    side = 0.6 * speed * jax.random.normal(k[3], (p.n, beads, 3)) * jnp.array([[[1.0, 1.0, 0.0]]])
    beads_v = jnp.broadcast_to(pdot[:, None, :] * jnp.array([[[0.0, 0.0, 1.0]]]), side.shape) + side
    cable = LumpedCableState(pos=state.cable.pos, vel=beads_v)
    return cab, u.SystemState(drones=drones, load=load, cable=cable)


def _link_residual(cab, p, s):
    x = jnp.concatenate([s.drones.pos[:, None], s.cable.pos, u.attachment_points(p, s.load)[0][:, None]], 1)
    return jnp.linalg.norm(x[:, 1:] - x[:, :-1], axis=-1) - cab.segment_rest(p)


def test_energy_is_conserved_and_links_keep_their_length_in_free_flight():
    # No thrust, no drag: the links do no work, so kinetic + gravity energy of bodies
    # and beads is constant while the chains swing and pull.
    p = u.presets.seed(cable_mass=0.15)
    cab, state = _swinging(p, 2, jax.random.PRNGKey(3))
    assert float(jnp.max(jnp.abs(_link_residual(cab, p, state)))) < 1e-14
    inputs = ConstantInputs(thrust=jnp.zeros(3), moment=jnp.zeros((3, 3)))
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs, quat_gain=0.0)
    sol = u.simulate(system, state, jnp.linspace(0.0, 1.0, 21), u.SolverConfig(rtol=1e-11, atol=1e-13))
    assert bool(sol.success)

    e = np.asarray(jax.vmap(lambda s: u.total_energy(p, cab, s))(sol.states))
    scale = float(cab.kinetic_energy(p, state) + kinetic_energy(p, state))
    assert np.max(np.abs(e - e[0])) < 1e-8 * scale
    drift = np.asarray(jax.vmap(lambda s: _link_residual(cab, p, s))(sol.states))
    assert np.max(np.abs(drift)) < 1e-9
    # the links really worked: the bead kinetic energy changed by much more than the tolerance
    ke_b = np.asarray(jax.vmap(lambda s: cab.kinetic_energy(p, s))(sol.states))
    assert np.ptp(ke_b) > 1e-2 * scale


def test_internal_forces_cancel_in_the_momentum_balance():
    # Σ m a over drones, load and beads is the sum of the external forces only.
    p = u.presets.seed(cable_mass=0.1)
    cab, state = _swinging(p, 3, jax.random.PRNGKey(4))
    thrust = jnp.array([6.0, 7.0, 8.0])
    inputs = ConstantInputs(thrust=thrust, moment=jnp.zeros((3, 3)))
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs)
    d = vector_field(0.0, state, system)
    _, m_i = cab.bead_mass(p)
    ma = (jnp.sum(p.drone_mass[:, None] * d.drones.vel, 0) + p.load_mass * d.load.vel
          + jnp.sum(m_i[:, None, None] * d.cable.vel, (0, 1)))
    ext = u.external_wrenches(p, state, thrust, inputs.moment)
    weight = -9.81 * jnp.sum(p.cable_mass) * jnp.array([0.0, 0.0, 1.0])
    want = jnp.sum(ext.drone_force, 0) + ext.load_force + weight
    np.testing.assert_allclose(np.asarray(ma), np.asarray(want), rtol=1e-12, atol=1e-12)
    assert float(jnp.max(jnp.abs(cab.solve(state, p, ext).segment))) > 0.5


def test_pretensioned_spring_chain_starts_with_the_link_forces():
    # The lumped (spring) truth started by pretensioned_start carries, at t = 0, the
    # forces the links would carry, instead of starting slack with the load falling.
    p = u.presets.seed(cable_mass=0.2)
    link, hover, inputs, t_load = _vertical_hover(p, 2)
    spring = LumpedCable(beads=2)
    ext = u.external_wrenches(p, hover, inputs.thrust, inputs.moment)
    start = pretensioned_start(p, spring, hover, ext)
    f = spring.chain(p, start).segment
    np.testing.assert_allclose(np.asarray(f), np.asarray(link.solve(hover, p, ext).segment), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(spring.chain(p, start).on_b[:, 2]), t_load, rtol=1e-12)
    assert float(jnp.max(jnp.abs(spring.chain(p, hover).segment))) == 0.0  # the unstretched start
    # it is the spring chain's exact hover: nothing moves
    d = vector_field(0.0, start, SlungLoadSystem(params=p, cable=spring, inputs=inputs))
    for leaf in jax.tree_util.tree_leaves(d):
        assert float(jnp.max(jnp.abs(leaf))) < 1e-9


@pytest.mark.slow
def test_stiff_spring_chains_converge_to_the_links():
    # Limit case: a taut spring chain (LumpedCable) started pre-tensioned follows the
    # link chain ever closer as its stiffness grows (error ∝ 1/EA; measured 2.7e-5 m
    # at EA = 2e3 N, 2.6e-6 m at 2e4 N). (Slack is where they must differ: links push.)
    key = jax.random.PRNGKey(5)
    errs = []
    for ea in (2e3, 2e4):
        p = u.presets.seed(cable_mass=0.1, cable_ea=ea, cable_damping=2.0)
        link, state = _swinging(p, 1, key, speed=0.2)
        thrust = jnp.asarray(np.asarray(p.drone_mass) * 9.81 + hover_tensions(p) + 0.1 * 9.81)
        inputs = ConstantInputs(thrust=thrust, moment=jnp.zeros((3, 3)))
        spring = LumpedCable(beads=1)
        ext = u.external_wrenches(p, state, thrust, inputs.moment)
        s_spring = pretensioned_start(p, spring, state, ext)
        ts = jnp.linspace(0.0, 0.4, 9)
        cfg = u.SolverConfig(rtol=1e-9, atol=1e-11, max_steps=400_000)
        a = u.simulate(SlungLoadSystem(params=p, cable=link, inputs=inputs), state, ts, cfg)
        b = u.simulate(SlungLoadSystem(params=p, cable=spring, inputs=inputs), s_spring, ts, cfg)
        assert bool(a.success) and bool(b.success)
        assert float(jnp.min(a.cable.tension)) > 1.0  # taut throughout
        errs.append(float(jnp.max(jnp.abs(a.states.load.pos - b.states.load.pos))))
    assert errs[1] < 0.2 * errs[0], errs
    assert errs[1] < 1e-5, errs


def test_prestretched_elastic_start_is_the_elastic_hover():
    # Independent: `hover(elastic=True)` stretches each cable by T l / EA in closed form;
    # prestretched_start must reach the same state from the unstretched hover.
    from udeslung.scenarios import prestretched_start

    p = u.presets.seed()
    rigid, inputs, t = u.hover(p)
    want, _, _ = u.hover(p, elastic=True)
    got = prestretched_start(p, rigid, u.external_wrenches(p, rigid, inputs.thrust, inputs.moment))
    np.testing.assert_allclose(np.asarray(got.drones.pos), np.asarray(want.drones.pos), rtol=0, atol=1e-14)
    cf = u.ElasticCable()(0.0, got, p, None)
    np.testing.assert_allclose(np.asarray(cf.tension), t, rtol=1e-10)
