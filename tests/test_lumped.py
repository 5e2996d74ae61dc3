"""LumpedCable: hover with heavy cables, energy balance, massless limit, slack."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables import LumpedCable, LumpedCableState, RigidCable
from udeslung.cables.lumped import chain_forces
from udeslung.dynamics import SlungLoadSystem, kinetic_energy, vector_field
from udeslung.scenarios import lumped_hover
from udeslung.system.inputs import ConstantInputs, FunctionInputs


def test_validation():
    with pytest.raises(ValueError, match="LumpedCable.beads"):
        LumpedCable(beads=0)
    with pytest.raises(ValueError, match="LumpedCable.drag_linear"):
        LumpedCable(drag_linear=-1.0)
    with pytest.raises(ValueError, match="LumpedCable.min_bead_mass"):
        LumpedCable(min_bead_mass=0.0)


def test_segments_push_never_and_sum_to_length():
    p = u.presets.seed()
    cab = LumpedCable(beads=3)
    np.testing.assert_allclose(np.sum(np.asarray(cab.segment_rest(p)), axis=1), 1.0, rtol=1e-14)
    a, b, z = jnp.zeros((1, 3)), jnp.array([[0.0, 0.0, -0.5]]), jnp.zeros((1, 3))
    beads = LumpedCableState(pos=jnp.array([[[0.0, 0.0, -0.1], [0.0, 0.0, -0.2], [0.0, 0.0, -0.3]]]),
                             vel=jnp.zeros((1, 3, 3)))
    rest = jnp.full((1, 4), 0.25)
    f = chain_forces(a, z, beads, b, z, rest, jnp.full((1, 4), 100.0), jnp.full((1, 4), 1.0))
    assert np.all(np.asarray(f.segment) == 0.0)  # compressed chain: slack, no push
    assert np.all(np.asarray(f.on_a) == 0.0) and np.all(np.asarray(f.on_b) == 0.0)


@pytest.mark.parametrize("preset", ["seed", "x500"])
def test_hover_with_heavy_cables_is_an_exact_equilibrium(preset):
    p = u.get_preset(preset)
    p = u.get_preset(preset, cable_mass=float(p.load_mass))  # each cable as heavy as the load
    cab = LumpedCable(beads=3)
    state, inputs, t_load, t_drone = lumped_hover(p, cab)
    # each drone carries its share of the load plus its whole cable's weight
    np.testing.assert_allclose(t_drone, t_load + np.asarray(p.cable_mass) * 9.81, rtol=1e-14)
    np.testing.assert_allclose(np.sum(t_load), float(p.load_mass) * 9.81, rtol=1e-12)
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs)
    thrust, _, cf, acc = u.forces_and_accelerations(0.0, state, system)
    np.testing.assert_allclose(np.asarray(cf.on_drone[:, 2]), -t_drone, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(cf.on_load[:, 2]), t_load, rtol=1e-9)
    d = vector_field(0.0, state, system)
    for leaf in jax.tree_util.tree_leaves(d):
        assert float(jnp.max(jnp.abs(leaf))) < 1e-8
    sol = u.simulate(system, state, jnp.linspace(0.0, 0.5, 6), u.SolverConfig(rtol=1e-9, atol=1e-12))
    assert bool(sol.success)
    np.testing.assert_allclose(np.asarray(sol.states.load.pos[-1]), 0.0, atol=1e-7)


def test_energy_is_conserved_without_damping_and_drag():
    # Free flight (no thrust) of the whole system with stretched, swinging heavy cables:
    # kinetic + gravity + elastic energy of bodies and beads is constant.
    p = u.presets.seed(cable_mass=0.1, cable_damping=0.0, cable_ea=500.0)
    cab = LumpedCable(beads=3)
    state, _, _, _ = lumped_hover(p, cab)
    key = jax.random.PRNGKey(1)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    drones = eqx.tree_at(lambda d: (d.vel, d.omega), state.drones,
                         (0.5 * jax.random.normal(k1, (3, 3)), 0.3 * jax.random.normal(k2, (3, 3))))
    load = eqx.tree_at(lambda b: (b.vel, b.omega), state.load,
                       (0.5 * jax.random.normal(k3, (3,)), 0.3 * jax.random.normal(k4, (3,))))
    beads = LumpedCableState(pos=state.cable.pos, vel=0.5 * jax.random.normal(key, (3, 3, 3)))
    state = u.SystemState(drones=drones, load=load, cable=beads)
    inputs = ConstantInputs(thrust=jnp.zeros(3), moment=jnp.zeros((3, 3)))
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs, quat_gain=0.0)
    ts = jnp.linspace(0.0, 1.0, 21)
    sol = u.simulate(system, state, ts, u.SolverConfig(rtol=1e-11, atol=1e-13, max_steps=200_000))
    assert bool(sol.success)

    e = np.asarray(jax.vmap(lambda s: u.total_energy(p, cab, s))(sol.states))
    scale = float(cab.kinetic_energy(p, state) + kinetic_energy(p, state))
    assert np.max(np.abs(e - e[0])) < 1e-7 * scale
    # the cables did work: elastic energy changed by much more than the tolerance
    pe = np.asarray(jax.vmap(lambda s: cab.potential_energy(p, s) - 0.0)(sol.states))
    assert np.ptp(pe) > 1e-3 * scale


@pytest.mark.slow
def test_massless_limit_matches_rigid_cable_within_1pct():
    # Light beads (1e-4 kg per cable) and stiff segments (EA = 1e5 N): the lumped
    # cable's end forces follow the rigid constraint forces on the same smooth
    # manoeuvre, from the same hover (both start in equilibrium).
    p_rigid = u.presets.seed()
    p = u.presets.seed(cable_mass=1e-4, cable_ea=1e5, cable_damping=2.0)
    cab = LumpedCable(beads=1, min_bead_mass=1e-4)
    s_l, _, _, t_drone = lumped_hover(p, cab)
    s_r, _, t_r = u.hover(p_rigid)
    base = jnp.asarray(np.asarray(p.drone_mass) * 9.81 + t_drone)

    def fn(t):
        ramp = 0.5 - 0.5 * jnp.cos(jnp.pi * jnp.clip(t / 0.3, 0.0, 1.0))
        thrust = base * (1.0 + jnp.array([0.15, -0.05, 0.08]) * ramp)
        moment = jnp.array([[0.3, 0.0, 0.0], [0.0, -0.3, 0.0], [0.2, 0.2, 0.0]]) * ramp
        return thrust, moment

    ts = jnp.linspace(0.0, 0.6, 31)
    inputs = FunctionInputs(fn)
    sol_l = u.simulate(SlungLoadSystem(params=p, cable=cab, inputs=inputs), s_l, ts,
                       u.SolverConfig(rtol=1e-7, atol=1e-9, max_steps=500_000))
    sol_r = u.simulate(SlungLoadSystem(params=p_rigid, cable=RigidCable(), inputs=inputs), s_r, ts,
                       u.SolverConfig(rtol=1e-9, atol=1e-11))
    assert bool(sol_l.success) and bool(sol_r.success)
    t_l = np.linalg.norm(np.asarray(sol_l.cable.on_drone), axis=-1)
    t_rig = np.asarray(sol_r.cable.tension)
    rel = np.max(np.abs(t_l - t_rig)) / np.max(np.abs(t_rig))
    assert rel < 1e-2, rel
    # the manoeuvre is not trivial: tensions changed by tens of percent
    assert np.ptp(t_rig) > 0.2 * np.max(t_rig)
    np.testing.assert_allclose(np.asarray(sol_l.states.load.pos), np.asarray(sol_r.states.load.pos),
                               atol=1e-3)
