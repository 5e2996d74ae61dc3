"""The cable protocol (`AbstractCableModel`): every model answers the same questions
the same way — forces, its own state, its energies `(params, state)` — and composes
with learned corrections through `corrected`."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables._base import Correction
from udeslung.cables.rigid import constraint_residual

MODELS = {
    "rigid": u.RigidCable(),
    "elastic": u.ElasticCable(),
    "lumped": u.LumpedCable(beads=3),
    "chain": u.RigidChainCable(beads=2),
}


def _state(params, cable):
    """A taut, moving, tilted configuration: elastic drones pushed 1 mm outwards."""
    state, inputs, _ = u.hover(params, elastic=True)
    rng = np.random.default_rng(3)
    drones = u.BodyState(pos=state.drones.pos + jnp.asarray(rng.normal(scale=0.02, size=(params.n, 3))),
                         vel=jnp.asarray(rng.normal(scale=0.3, size=(params.n, 3))), quat=state.drones.quat,
                         omega=jnp.asarray(rng.normal(scale=0.2, size=(params.n, 3))))
    load = u.BodyState(pos=state.load.pos, vel=jnp.array([0.2, -0.1, 0.05]),
                       quat=u.rotations.rpy_to_quat(jnp.array([0.05, -0.03, 0.4])),
                       omega=jnp.array([0.1, 0.0, -0.2]))
    s = u.SystemState(drones=drones, load=load)
    return u.SystemState(drones=drones, load=load, cable=cable.init_state(params, s.drones, s.load)), inputs


@pytest.mark.parametrize("name", sorted(MODELS))
def test_every_model_answers_the_protocol(name):
    p = u.presets.seed(cable_mass=0.05)
    cable = MODELS[name]
    state, inputs = _state(p, cable)
    ext = u.external_wrenches(p, state, inputs.thrust, inputs.moment)
    cf = cable(0.0, state, p, ext)
    assert cf.on_drone.shape == cf.on_load.shape == (p.n, 3) and cf.tension.shape == (p.n,)
    assert (cf.state_dot is None) is (state.cable is None)
    for energy in (cable.kinetic_energy, cable.potential_energy):
        e = energy(p, state)  # one argument order for every model
        assert jnp.shape(e) == () and bool(jnp.isfinite(e))
    if name == "rigid":  # massless and inextensible: nothing stored
        assert float(cable.kinetic_energy(p, state)) == float(cable.potential_energy(p, state)) == 0.0
    if name in ("lumped", "chain"):  # the beads' kinetic energy is theirs
        assert float(cable.kinetic_energy(p, state)) > 0.0
    # the whole system's energy is the bodies' plus the cable's
    total = u.total_energy(p, cable, state)
    bodies = u.kinetic_energy(p, state) + u.gravity_energy(p, state)
    np.testing.assert_allclose(float(total - bodies),
                               float(cable.kinetic_energy(p, state) + cable.potential_energy(p, state)),
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", sorted(MODELS))
def test_a_zero_correction_is_the_model_itself(name):
    p = u.presets.seed(cable_mass=0.05)
    cable = MODELS[name]
    state, inputs = _state(p, cable)
    ext = u.external_wrenches(p, state, inputs.thrust, inputs.moment)
    cf = cable(0.0, state, p, ext)
    zero = Correction(on_drone=jnp.zeros((p.n, 3)), on_load=jnp.zeros((p.n, 3)), tension=jnp.zeros(p.n),
                      smoothing=jnp.asarray(1e-9))
    got = cable.corrected(0.0, state, p, ext, zero)
    # the elastic law's soft clamp keeps ε·ln 2 where a cable is slack (one is, here)
    atol = 1e-12 * float(jnp.max(jnp.abs(cf.on_drone))) + (1e-9 if name == "elastic" else 0.0)
    for a, b in ((got.on_drone, cf.on_drone), (got.on_load, cf.on_load), (got.tension, cf.tension)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=atol)


def test_a_rigid_prior_keeps_its_cables_length_under_a_correction():
    """Learned end forces act as known forces while the constraint is solved: the
    corrected tensions still make the stabilised constraint acceleration vanish."""
    p = u.presets.seed()
    cable = u.RigidCable(alpha=7.0)
    state, inputs = _state(p, cable)
    ext = u.external_wrenches(p, state, inputs.thrust, inputs.moment)
    rng = np.random.default_rng(0)
    c_d = jnp.asarray(rng.normal(scale=0.5, size=(p.n, 3)))
    corr = Correction(on_drone=c_d, on_load=-c_d, tension=jnp.zeros(p.n), smoothing=jnp.asarray(1e-9))
    cf = cable.corrected(0.0, state, p, ext, corr)
    ext_c = u.system.kinematics.add_cable_forces(p, state.load, ext, c_d, -c_d)
    residual = constraint_residual(p, state, ext_c, 7.0, cf.tension)
    assert float(jnp.max(jnp.abs(residual))) < 1e-10 * float(jnp.max(jnp.abs(cf.tension)))
    np.testing.assert_allclose(np.asarray(cf.on_drone - c_d), np.asarray(-(cf.on_load + c_d)), atol=1e-12)


@pytest.mark.parametrize("physics, prior", [("none", type(None)), ("rigid", u.RigidCable),
                                            ("elastic", u.ElasticCable), ("chain", u.RigidChainCable)])
def test_a_hybrid_holds_its_prior(physics, prior):
    kind = "massive" if physics == "chain" else "massless"
    spec = u.ude.ModelSpec(kind=kind, output="structured", physics=physics, beads=2, width=4)
    norm = u.ude.Normalisation.identity(spec.in_size, force_scale=2.0)
    net = u.ude.TensionNetwork(spec, norm, key=jax.random.PRNGKey(0))
    assert isinstance(net.prior, prior)
    assert net.prior == spec.prior()
    # its own state and what it stores are its prior's
    p = u.presets.seed(cable_mass=0.05)
    state, inputs = _state(p, MODELS["chain"] if physics == "chain" else MODELS["rigid"])
    assert (net.init_state(p, state.drones, state.load) is None) is (physics != "chain")
    ref = net.prior if net.prior is not None else u.RigidCable()
    for energy in ("kinetic_energy", "potential_energy"):
        assert float(getattr(net, energy)(p, state)) == float(getattr(ref, energy)(p, state))
