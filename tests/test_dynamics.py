"""Physics checks of the vector field, each against something independent of it."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.solve.simulate import _simulate

TIGHT = u.SolverConfig(method="tsit5", rtol=1e-12, atol=1e-12)
E3 = np.array([0.0, 0.0, 1.0])


def _system(params, cable, inputs):
    return u.SlungLoadSystem(params=params, cable=cable, inputs=inputs)


@pytest.mark.parametrize("n", [2, 3, 4, 6])
@pytest.mark.parametrize("cable", ["rigid", "elastic"])
def test_hover_equilibrium_stays_put(n, cable):
    params = u.presets.ring(n, cable_damping=0.0 if cable == "elastic" else 5.0)
    elastic = cable == "elastic"
    state, inputs, tension = u.hover(params, elastic=elastic)
    model = u.ElasticCable() if elastic else u.RigidCable()
    ts = jnp.linspace(0.0, 5.0, 11)
    sol = u.simulate(_system(params, model, inputs), state, ts, u.SolverConfig(rtol=1e-10, atol=1e-12))
    sol.raise_if_failed()
    drift = max(
        float(jnp.max(jnp.abs(sol.states.drones.pos - state.drones.pos[None]))),
        float(jnp.max(jnp.abs(sol.states.load.pos - state.load.pos[None]))),
    )
    assert drift < 1e-9, drift
    # elastic: stiffness 2000 N/m turns the ~1e-11 m position drift into ~2e-8 N
    np.testing.assert_allclose(sol.cable.tension, np.broadcast_to(tension, (11, n)), rtol=1e-7)
    np.testing.assert_allclose(np.sum(tension), float(params.load_mass * params.g), rtol=1e-12)


def test_hover_asymmetric_seed_attachments():
    """Seed attachments are not centred on the CoM: tensions differ but moments balance."""
    params = u.presets.seed()
    state, inputs, tension = u.hover(params)
    assert np.ptp(tension) > 1e-3
    sol = u.simulate(_system(params, u.RigidCable(), inputs), state, jnp.linspace(0, 5, 6))
    sol.raise_if_failed()
    assert float(jnp.max(jnp.abs(sol.states.load.quat - state.load.quat[None]))) < 1e-9


@pytest.mark.parametrize("cable", [u.RigidCable(), u.ElasticCable()])
def test_free_fall(cable):
    """Zero thrust from rest with cables at their length: every body falls at −g, no tension."""
    params = u.presets.ring(3)
    state, _, _ = u.hover(params)
    inputs = u.ConstantInputs(thrust=jnp.zeros(3), moment=jnp.zeros((3, 3)))
    ts = jnp.linspace(0.0, 1.0, 5)
    sol = u.simulate(_system(params, cable, inputs), state, ts, TIGHT)
    sol.raise_if_failed()
    np.testing.assert_allclose(sol.acc.drone_acc, np.broadcast_to(-9.81 * E3, (5, 3, 3)), atol=1e-9)
    np.testing.assert_allclose(sol.acc.load_acc, np.broadcast_to(-9.81 * E3, (5, 3)), atol=1e-9)
    np.testing.assert_allclose(sol.cable.tension, 0.0, atol=1e-9)
    expected = np.asarray(state.load.pos) - 0.5 * 9.81 * np.asarray(ts)[:, None] ** 2 * E3
    np.testing.assert_allclose(sol.states.load.pos, expected, atol=1e-9)


def spinning_state(params, w=3.0, seed=0):
    """Load spinning about z at w rad/s, drones radially outward on taut cables, plus a
    random perturbation that keeps every constraint (d·ḋ = 0) satisfied."""
    rng = np.random.default_rng(seed)
    rho = np.asarray(params.attach)
    radial = rho / np.linalg.norm(rho, axis=-1, keepdims=True)
    lengths = np.asarray(params.cable_length)
    load = u.BodyState(pos=jnp.zeros(3), vel=jnp.asarray(0.1 * rng.normal(size=3)),
                       quat=jnp.array([1.0, 0, 0, 0]),
                       omega=jnp.asarray(np.array([0.05, -0.03, w])))
    p, pdot = u.attachment_points(params, load)
    d = lengths[:, None] * radial  # attachment → drone, world (identity attitude)
    omega_w = np.array([0.0, 0.0, w]) + 0.2 * rng.normal(size=(params.n, 3))
    vel = np.asarray(pdot) + np.cross(omega_w, d)
    drones = u.BodyState(pos=jnp.asarray(np.asarray(p) + d), vel=jnp.asarray(vel),
                         quat=jnp.broadcast_to(jnp.array([1.0, 0, 0, 0]), (params.n, 4)),
                         omega=jnp.asarray(rng.normal(size=(params.n, 3))))
    return u.SystemState(drones=drones, load=load)


@pytest.mark.parametrize("model", ["rigid", "elastic"])
def test_conservation_without_gravity_and_thrust(model):
    params = u.presets.ring(3, g=0.0, cable_damping=0.0, cable_ea=5.0e3)
    state = spinning_state(params)
    cable = u.RigidCable() if model == "rigid" else u.ElasticCable()
    if model == "elastic":  # stretch the cables to about their steady centripetal tension
        r = jnp.linalg.norm(state.drones.pos[:, :2], axis=-1)
        stretch = params.drone_mass * 9.0 * r * params.cable_length / params.cable_ea
        radial = state.drones.pos * jnp.array([[1.0, 1.0, 0.0]]) / r[:, None]
        state = eqx.tree_at(lambda s: s.drones.pos, state, state.drones.pos + stretch[:, None] * radial)
    zero = u.ConstantInputs(thrust=jnp.zeros(3), moment=jnp.zeros((3, 3)))
    system = _system(params, cable, zero)
    ts = jnp.linspace(0.0, 5.0, 51)
    sol = u.simulate(system, state, ts, TIGHT)
    sol.raise_if_failed()
    assert float(jnp.min(sol.cable.tension)) > 0.0  # stays taut: a meaningful test

    def energy(s):  # gravity is off here; the rigid cables store nothing (the protocol's zero)
        return u.kinetic_energy(params, s) + cable.potential_energy(params, s)

    states = [jax.tree_util.tree_map(lambda x, i=i: x[i], sol.states) for i in range(len(ts))]
    e = np.array([energy(s) for s in states])
    lin, ang = zip(*[u.momenta(params, s) for s in states], strict=True)
    lin, ang = np.array(lin), np.array(ang)
    assert np.max(np.abs(e / e[0] - 1)) < 1e-8
    assert np.max(np.abs(lin - lin[0])) < 1e-9 * (1 + np.abs(lin[0]).max())
    assert np.max(np.abs(ang - ang[0])) < 1e-9 * np.abs(ang[0]).max()


def swinging(params):
    state, inputs, _ = u.hover(params)
    state = eqx.tree_at(lambda s: s.load.vel, state, jnp.array([0.6, -0.3, 0.0]))
    return state, inputs


def test_rigid_cable_length_and_tension_formula():
    params = u.presets.seed()
    state, inputs = swinging(params)
    system = _system(params, u.RigidCable(), inputs)
    ts = jnp.linspace(0.0, 5.0, 101)
    sol = u.simulate(system, state, ts, TIGHT)
    sol.raise_if_failed()
    p, _ = jax.vmap(u.attachment_points, in_axes=(None, 0))(params, sol.states.load)
    lengths = jnp.linalg.norm(sol.states.drones.pos - p, axis=-1)
    assert float(jnp.max(jnp.abs(lengths - 1.0))) < 1e-8
    assert float(jnp.ptp(sol.cable.tension)) > 0.05  # the tensions really vary

    rot = sol.states.drones.rot
    thrust_force = sol.thrust[..., None] * rot[..., :, 2]
    formula = jax.vmap(u.rigid_tension_formula, in_axes=(None, 0, 0, 0, 0))(
        params, sol.states, thrust_force, sol.acc.load_acc, sol.acc.load_alpha)
    np.testing.assert_allclose(formula, sol.cable.tension, rtol=1e-7, atol=1e-9)


def test_rigid_reports_slack():
    """Pulling the drones down faster than gravity would need a pushing cable: flagged."""
    params = u.presets.ring(3)
    state, _, _ = u.hover(params)
    inputs = u.ConstantInputs(thrust=jnp.full(3, -5.0), moment=jnp.zeros((3, 3)))
    sol = u.simulate(_system(params, u.RigidCable(), inputs), state, jnp.linspace(0, 0.2, 3))
    assert bool(sol.slack)
    with pytest.raises(RuntimeError, match="slack"):
        sol.raise_if_failed()


def test_quaternions_stay_unit_over_long_run():
    params = u.presets.ring(3)
    state, inputs, _ = u.hover(params)
    state = eqx.tree_at(lambda s: s.drones.omega, state, jnp.array([[3.0, -2.0, 5.0]] * 3))
    moment = jnp.array([[0.01, 0.0, -0.02]] * 3)
    inputs = u.ConstantInputs(thrust=inputs.thrust, moment=moment)
    ts = jnp.linspace(0.0, 20.0, 201)
    # Drones tumble, so cables would go slack with rigid cables; elastic cables are fine.
    sol = u.simulate(_system(params, u.ElasticCable(), inputs), state, ts,
                     u.SolverConfig(rtol=1e-8, atol=1e-10))
    assert bool(sol.success)
    q = sol.states.drones.quat
    assert float(jnp.max(jnp.abs(jnp.linalg.norm(q, axis=-1) - 1))) < 1e-9
    r = sol.states.drones.rot
    err = jnp.einsum("tnji,tnjk->tnik", r, r) - jnp.eye(3)[None, None]
    assert float(jnp.max(jnp.abs(err))) < 1e-9


@pytest.mark.parametrize("cable", ["rigid", "elastic"])
def test_one_evaluation_computes_each_rotation_once(monkeypatch, cable):
    import udeslung.system.state as state_module

    params = u.presets.seed()
    state, inputs, _ = u.hover(params, elastic=cable == "elastic")
    state = eqx.tree_at(lambda s: s.load.quat, state, u.rotations.rpy_to_quat(jnp.array([0.1, -0.2, 0.3])))
    system = _system(params, u.ElasticCable() if cable == "elastic" else u.RigidCable(), inputs)
    reference = u.vector_field(0.0, state, system)
    calls = []
    real = state_module.quat_to_rot

    def counted(q):
        calls.append(q.shape)
        return real(q)

    monkeypatch.setattr(state_module, "quat_to_rot", counted)
    jax.make_jaxpr(u.vector_field)(0.0, state, system)
    assert sorted(calls) == [(3, 4), (4,)]  # the drones' (stacked) and the load's, once each
    out = u.vector_field(0.0, state, system)
    # the derivative is an unposed state shaped like the state, and the same numbers
    assert out.load.rotation is None and out.drones.rotation is None
    assert eqx.tree_equal(out, reference)


def test_vmap_equals_loop_and_compiles_once():
    params = u.presets.ring(3)
    state0, inputs, _ = u.hover(params)
    ts = jnp.linspace(0.0, 1.0, 11)
    kicks = jnp.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [-0.3, 0.1, 0.0], [0.05, 0.05, 0.0]])
    masses = jnp.array([0.4, 0.5, 0.6, 0.7])

    def build(kick, mass):
        p = eqx.tree_at(lambda p: p.load_mass, params, mass)
        s = eqx.tree_at(lambda s: s.load.vel, state0, kick)
        return _system(p, u.RigidCable(), inputs), s

    counted = eqx.filter_jit(eqx.debug.assert_max_traces(_simulate, max_traces=1))
    batched = jax.vmap(lambda k, m: u.simulate(*build(k, m), ts))(kicks, masses)
    for i in range(4):
        single = counted(*build(kicks[i], masses[i]), ts)
        assert bool(single.success)
        np.testing.assert_allclose(batched.states.load.pos[i], single.states.load.pos, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batched.cable.tension[i], single.cable.tension, rtol=1e-12)


def test_vmap_flags_failed_member_without_raising():
    params = u.presets.ring(3)
    state0, inputs, _ = u.hover(params, elastic=True)
    ts = jnp.linspace(0.0, 1.0, 3)

    def run(thrust_scale):
        inp = u.ConstantInputs(thrust=inputs.thrust * thrust_scale, moment=inputs.moment)
        return u.simulate(_system(params, u.ElasticCable(), inp), state0, ts,
                          u.SolverConfig(max_steps=200))

    sol = jax.vmap(run)(jnp.array([1.0, 1e6]))
    assert bool(sol.success[0]) and not bool(sol.success[1])
    with pytest.raises(RuntimeError, match=r"member \(1,\).*max steps"):
        sol.raise_if_failed()


@pytest.mark.parametrize("ts, words", [
    ([0.0, 0.2, 0.1, 0.3], "must be strictly increasing, got ts[1] = 0.2 s and ts[2] = 0.1 s"),
    ([0.3, 0.2, 0.1], "must be strictly increasing, got ts[0] = 0.3 s"),
    ([0.0], "at least 2 finite times (s), got shape (1,)"),
    ([0.0, np.nan], "with non-finite values"),
])
def test_simulate_checks_its_saved_times(ts, words):
    params = u.presets.seed()
    state0, inputs, _ = u.hover(params)
    system = _system(params, u.RigidCable(), inputs)
    scan = u.SolverConfig(method="rk4", dt=0.01, loop="scan")
    for solver, substeps in ((u.SolverConfig(), None), (scan, 2)):
        with pytest.raises(ValueError) as e:
            u.simulate(system, state0, jnp.asarray(ts), solver, substeps)
        assert str(e.value).startswith("simulate.ts: ") and words in str(e.value)
    with pytest.raises(ValueError, match=r"substeps: must be an integer >= 1, got 2.5"):
        u.simulate(system, state0, jnp.linspace(0.0, 0.1, 3), scan, substeps=2.5)
    with pytest.raises(u.SolverError, match="max steps"):  # the failure type the CLI reports on one line
        u.simulate(system, state0, jnp.linspace(0.0, 1.0, 3), u.SolverConfig(max_steps=2)).raise_if_failed()


def test_nonfinite_initial_state_is_named_in_the_failure():
    params = u.presets.seed()
    state0, inputs, _ = u.hover(params)
    system = _system(params, u.RigidCable(), inputs)
    ts = jnp.linspace(0.0, 0.5, 3)
    bad = eqx.tree_at(lambda s: s.load.vel, state0, jnp.array([np.nan, 0.0, 0.0]))
    solver = u.SolverConfig(max_steps=50)
    sol = jax.vmap(lambda s: u.simulate(system, s, ts, solver))(
        jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), state0, bad))
    assert np.asarray(sol.start_finite).tolist() == [True, False]
    assert bool(sol.success[0]) and not bool(sol.success[1])
    with pytest.raises(u.SolverError, match=r"member \(1,\): non-finite initial state \(NaN or inf in "
                                            r"state0\), so solver stopped: max steps reached$"):
        sol.raise_if_failed()
    fixed = u.simulate(system, bad, ts, u.SolverConfig(method="rk4", dt=0.25, loop="scan"), substeps=2)
    assert not bool(fixed.start_finite) and not bool(fixed.success)
    with pytest.raises(u.SolverError, match=r"failed: non-finite initial state \(NaN or inf in state0\)$"):
        fixed.raise_if_failed()
