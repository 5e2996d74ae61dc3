"""The flatness map: equations of motion on generated data, the paper's numbers,
properties over trajectory parameters, and replay through the rigid-cable model."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from udeslung import SlungLoadSystem, forces_and_accelerations, presets
from udeslung.cables import RigidCable
from udeslung.control.flatness import (
    DroneReference,
    FlatnessMap,
    generate_dataset,
    internal_force_pattern,
    sample,
)
from udeslung.control.trajectories import Circle, Figure8, Hover, Lissajous, LoadAttitude
from udeslung.scenarios import hover_tensions
from udeslung.solve.simulate import simulate
from udeslung.solve.solvers import SolverConfig
from udeslung.system.inputs import ConstantInputs
from udeslung.system.params import wrench_map
from udeslung.system.state import BodyState, SystemState

E3 = np.array([0.0, 0.0, 1.0])
TS = np.linspace(0.0, 2.0, 9)


def _params(n):
    # seed for n = 3 (asymmetric attachments); rings for n = 4, 6, with drag and an
    # anisotropic drone inertia so that every term of the equations is exercised
    if n == 3:
        return presets.seed()
    return presets.ring(n, drone_drag=0.05, load_drag=0.02,
                        drone_inertia=np.array([[0.01, 0.001, 0.0], [0.001, 0.012, 0.0], [0.0, 0.0, 0.02]]))


TRAJECTORIES = {
    "hover": Hover(pos=(0.5, -0.2, 1.0)),
    "circle": Circle(radius=1.5, speed=2.0, height=1.0, phase=0.3),
    "figure8": Figure8(amplitude=1.5, period=6.0),
    "rotating": Lissajous(amplitude=(0.5, 0.3, 0.1), omega=(0.8, 1.1, 1.7),
                          attitude=LoadAttitude(yaw=0.2, yaw_rate=0.4, tilt=0.05, tilt_freq=1.3)),
}


def _rel(err, scale):
    return float(np.max(np.abs(err)) / scale)


@pytest.mark.parametrize("n", [3, 4, 6])
@pytest.mark.parametrize("name", list(TRAJECTORIES))
def test_equations_of_motion_hold(name, n):
    """3a–3d and the drones' rotational equation, in residual form, from the
    FlatSample alone (independent of the forward model)."""
    p = _params(n)
    s = sample(FlatnessMap(p, TRAJECTORIES[name]), TS)
    d = s.drones
    m, ml = np.asarray(p.drone_mass), float(p.load_mass)
    g = float(p.g)
    rot, rl = np.asarray(d.rot), np.asarray(jax.vmap(lambda q: BodyState(
        pos=jnp.zeros(3), vel=jnp.zeros(3), quat=q, omega=jnp.zeros(3)).rot)(s.load.quat))
    thrust_f = np.asarray(d.thrust)[..., None] * rot[..., :, 2]
    # drone translation: m a = f R e3 − m g e3 − c v + F_cable (world)
    res = (m[:, None] * np.asarray(d.acc) - thrust_f + m[:, None] * g * E3
           + np.asarray(p.drone_drag)[:, None] * np.asarray(d.vel) - np.asarray(s.on_drone))
    assert _rel(res, np.max(m) * g) < 1e-9
    # drone rotation: J Ω̇ + Ω × JΩ = M (body)
    j = np.asarray(p.drone_inertia)
    w, wd = np.asarray(d.omega), np.asarray(d.alpha)
    res = (np.einsum("nij,tnj->tni", j, wd) + np.cross(w, np.einsum("nij,tnj->tni", j, w))
           - np.asarray(d.moment))
    assert _rel(res, max(np.max(np.abs(np.asarray(d.moment))), 1e-3)) < 1e-9
    # load translation: m_L a_L = −m_L g e3 − c_L v_L + Σ F_L,i (world)
    res = (ml * np.asarray(s.load_acc) + ml * g * E3 + float(p.load_drag) * np.asarray(s.load.vel)
           - np.sum(np.asarray(s.on_load), axis=1))
    assert _rel(res, ml * g) < 1e-9
    # load rotation: J_L Ω̇_L + Ω_L × J_L Ω_L = Σ ρ_i × R_Lᵀ F_L,i (load body)
    jl = np.asarray(p.load_inertia)
    wl, wdl = np.asarray(s.load.omega), np.asarray(s.load_alpha)
    f_body = np.einsum("tji,tnj->tni", rl, np.asarray(s.on_load))
    res = (wdl @ jl.T + np.cross(wl, wl @ jl.T)
           - np.sum(np.cross(np.asarray(p.attach)[None], f_body), axis=1))
    assert _rel(res, ml * g * np.max(np.abs(np.asarray(p.attach)))) < 1e-9
    # cables exactly their length, and taut (force on the drone points at the load)
    attach_w = np.asarray(s.load.pos)[:, None] + np.einsum("tij,nj->tni", rl, np.asarray(p.attach))
    d_vec = np.asarray(d.pos) - attach_w
    assert np.max(np.abs(np.linalg.norm(d_vec, axis=-1) - np.asarray(p.cable_length))) < 1e-12
    cosang = (-np.sum(d_vec * np.asarray(s.on_drone), -1)
              / (np.linalg.norm(d_vec, axis=-1) * np.asarray(s.tension)))
    assert np.min(cosang) > 1 - 1e-12
    # attitudes are rotations
    eye = np.eye(3)
    assert np.max(np.abs(np.einsum("tnji,tnjk->tnik", rot, rot) - eye)) < 1e-13
    assert np.max(np.abs(np.linalg.det(rot) - 1)) < 1e-13


@pytest.mark.parametrize("n", [3, 6])
@pytest.mark.parametrize("name", ["circle", "rotating"])
def test_rigid_forward_model_agrees(name, n):
    """RigidCable's constraint solve at the flatness state and inputs reproduces the
    flatness accelerations and tensions (an independent linear solve)."""
    p = _params(n)
    s = sample(FlatnessMap(p, TRAJECTORIES[name]), TS)
    d = s.drones
    state = SystemState(drones=BodyState(pos=d.pos, vel=d.vel, quat=jax.vmap(_quat)(d.rot), omega=d.omega),
                        load=s.load)

    @eqx.filter_jit
    @jax.vmap
    def forward(state, thrust, moment):
        system = SlungLoadSystem(params=p, cable=RigidCable(alpha=10.0),
                                 inputs=ConstantInputs(thrust=thrust, moment=moment))
        return forces_and_accelerations(0.0, state, system)

    _, _, cf, acc = forward(state, d.thrust, d.moment)
    g = float(p.g)
    assert _rel(np.asarray(acc.drone_acc - d.acc), g) < 1e-9
    assert _rel(np.asarray(acc.load_acc - s.load_acc), g) < 1e-9
    scale = lambda x: max(1.0, float(jnp.max(jnp.abs(x))))
    assert _rel(np.asarray(acc.drone_alpha - d.alpha), scale(d.alpha)) < 1e-9
    assert _rel(np.asarray(acc.load_alpha - s.load_alpha), scale(s.load_alpha)) < 1e-9
    assert _rel(np.asarray(cf.tension - s.tension), float(jnp.max(s.tension))) < 1e-9


def _quat(r):
    from udeslung.system.rotations import rot_to_quat

    return rot_to_quat(r)


def test_hover_is_the_static_equilibrium():
    p = presets.seed()
    s = sample(FlatnessMap(p, Hover(pos=(0.0, 0.0, 2.0))), TS)
    t_ref = hover_tensions(p)
    np.testing.assert_allclose(np.asarray(s.tension), np.broadcast_to(t_ref, (TS.size, 3)), rtol=1e-12)
    drone_ref = np.array([0.0, 0.0, 2.0]) + np.asarray(p.attach) + E3
    np.testing.assert_allclose(np.asarray(s.drones.pos), np.broadcast_to(drone_ref, (TS.size, 3, 3)),
                               atol=1e-12)
    np.testing.assert_allclose(np.asarray(s.drones.thrust),
                               np.broadcast_to(0.5 * 9.81 + t_ref, (TS.size, 3)), rtol=1e-12)
    for x in (s.drones.vel, s.drones.acc, s.drones.jerk, s.snap, s.drones.omega, s.drones.moment):
        assert float(jnp.max(jnp.abs(x))) < 1e-12


def test_paper_preset_numbers():
    """seed preset, circle r = 2 m at 5 m/s (seed-notes.md / physics.md)."""
    p = presets.seed()
    ts = np.arange(26) * 0.1
    s = sample(FlatnessMap(p, Circle(radius=2.0, speed=5.0)), ts)
    tension = np.asarray(s.tension)
    assert 1.18 <= tension.min() and tension.max() <= 1.20
    above = np.asarray(s.drones.pos[..., 2]) - np.asarray(s.load.pos[:, None, 2])
    assert abs(above.mean() - 0.62) < 0.01 and np.ptp(above) < 0.01
    tilt = np.degrees(np.arccos(np.asarray(s.drones.rot[..., 2, 2])))
    assert abs(tilt.mean() - 40.0) < 0.5 and np.ptp(tilt) < 0.5
    thrust = np.asarray(s.drones.thrust)
    assert abs(thrust.mean() - 7.36) < 0.02 and np.ptp(thrust) < 0.1
    cable = np.degrees(np.arccos(np.asarray(s.on_load[..., 2] / s.tension)))
    assert abs(cable.mean() - 52.0) < 0.5


@eqx.filter_jit
def _wrenches(fm, ts):
    return jax.vmap(lambda t: fm.load_wrench(t))(ts)


@settings(max_examples=12, deadline=None)
@given(
    radius=st.floats(0.5, 3.0), speed=st.floats(0.2, 4.0), phase=st.floats(-3.0, 3.0),
    yaw_rate=st.floats(-0.5, 0.5), tilt=st.floats(0.0, 0.1), pretension=st.floats(0.0, 3.0),
    t=st.floats(0.0, 5.0),
)
def test_properties(radius, speed, phase, yaw_rate, tilt, pretension, t):
    """Tensions reproduce the wrench, internal forces do no net work on the load,
    attitudes are orthonormal, cables have exactly their length."""
    p = presets.ring(3, load_mass=0.3)
    traj = Circle(radius=radius, speed=speed, phase=phase,
                  attitude=LoadAttitude(yaw_rate=yaw_rate, tilt=tilt, tilt_freq=0.7))
    fm = FlatnessMap(p, traj, "pretension", pretension=pretension)
    s = sample(fm, np.array([t, t + 0.25]))
    rl = np.asarray(jax.vmap(lambda q: BodyState(pos=jnp.zeros(3), vel=jnp.zeros(3), quat=q,
                                                 omega=jnp.zeros(3)).rot)(s.load.quat))
    mu = np.einsum("tji,tnj->tni", rl, np.asarray(s.on_load))  # load frame
    w = np.asarray(_wrenches(fm, jnp.array([t, t + 0.25])))
    pm = np.asarray(wrench_map(p.attach))
    np.testing.assert_allclose(np.einsum("ij,tj->ti", pm, mu.reshape(2, -1)), w,
                               atol=1e-10 * np.max(np.abs(w)))
    internal = pretension * np.asarray(internal_force_pattern(p.attach))
    np.testing.assert_allclose(pm @ internal.reshape(-1), 0.0, atol=1e-12)
    # power of the internal forces on the load's attachment points (world): zero
    v_attach = (np.asarray(s.load.vel)[:, None]
                + np.cross(np.einsum("tij,tj->ti", rl, np.asarray(s.load.omega))[:, None],
                           np.einsum("tij,nj->tni", rl, np.asarray(p.attach))))
    power = np.sum(np.einsum("tij,nj->tni", rl, internal) * v_attach, axis=(-1, -2))
    assert np.max(np.abs(power)) < 1e-12 * max(1.0, pretension * speed)
    rot = np.asarray(s.drones.rot)
    assert np.max(np.abs(np.einsum("tnji,tnjk->tnik", rot, rot) - np.eye(3))) < 1e-13
    attach_w = np.asarray(s.load.pos)[:, None] + np.einsum("tij,nj->tni", rl, np.asarray(p.attach))
    length = np.linalg.norm(np.asarray(s.drones.pos) - attach_w, axis=-1)
    assert np.max(np.abs(length - 1.0)) < 1e-13


def test_drone_reference_jit_vmap_and_shapes():
    p = presets.ring(4)
    fm = FlatnessMap(p, Figure8(amplitude=1.0, period=5.0), drone_yaw=jnp.array([0.0, 0.5, 1.0, -0.5]))
    ref = eqx.filter_jit(jax.vmap(lambda t: fm.drone_reference(t)))(jnp.array([0.1, 0.7, 1.3]))
    assert isinstance(ref, DroneReference)
    shapes = {k: getattr(ref, k).shape for k in ("pos", "vel", "acc", "jerk", "rot", "omega", "alpha",
                                                  "thrust", "moment")}
    assert shapes == {"pos": (3, 4, 3), "vel": (3, 4, 3), "acc": (3, 4, 3), "jerk": (3, 4, 3),
                      "rot": (3, 4, 3, 3), "omega": (3, 4, 3), "alpha": (3, 4, 3), "thrust": (3, 4),
                      "moment": (3, 4, 3)}
    # the chosen yaw: body x axis has heading yaw (projected on the horizontal plane)
    heading = np.arctan2(np.asarray(ref.rot[..., 1, 0]), np.asarray(ref.rot[..., 0, 0]))
    np.testing.assert_allclose(heading, np.broadcast_to([0.0, 0.5, 1.0, -0.5], (3, 4)), atol=0.05)
    s = sample(fm, jnp.array([0.1, 0.7, 1.3]))
    np.testing.assert_allclose(np.asarray(ref.moment), np.asarray(s.drones.moment), rtol=1e-12, atol=1e-14)


def test_min_tension_policy_and_slack_error():
    p = presets.seed()
    ts = np.linspace(0.0, 2.5, 11)
    ds = generate_dataset(p, Circle(radius=2.0, speed=5.0), ts, internal_force="min-tension", min_tension=1.5)
    assert ds.extras["tension"].min() >= 1.5 - 1e-9
    assert ds.meta["settings"]["pretension"] > 0
    # vertical acceleration beyond g at the top of the bounce: the cables go slack
    bounce = Lissajous(amplitude=(0.0, 0.0, 0.5), omega=(0.0, 0.0, 6.0))
    with pytest.raises(ValueError, match=r"cable \d would go slack (at|between) t = "):
        generate_dataset(p, bounce, ts)
    with pytest.raises(ValueError, match="FlatnessMap.internal_force"):
        FlatnessMap(p, bounce, "squeeze")
    with pytest.raises(ValueError, match="n >= 3"):
        FlatnessMap(presets.ring(2), bounce)
    with pytest.raises(ValueError, match="FlatnessMap.pretension"):
        FlatnessMap(p, bounce, "pretension", pretension=-1.0)


@pytest.fixture(scope="module")
def circle_map():
    return FlatnessMap(presets.seed(), Circle(radius=2.0, speed=5.0))


@pytest.mark.slow
def test_replay_exact_inputs_through_rigid_model(circle_map):
    """Exact flatness inputs, as functions of time, through RigidCable from the first
    state: load and drone positions within 1e-6 m after 0.5 s (measured ≈ 1e-13)."""
    fm = circle_map
    ts = jnp.linspace(0.0, 0.5, 6)
    system = SlungLoadSystem(params=fm.params, cable=RigidCable(), inputs=fm.inputs())
    sol = simulate(system, eqx.filter_jit(fm.state)(0.0), ts, SolverConfig(rtol=1e-10, atol=1e-12))
    sol.raise_if_failed()
    ref = sample(fm, ts)
    assert float(jnp.max(jnp.abs(sol.states.load.pos - ref.load.pos))) < 1e-6
    assert float(jnp.max(jnp.abs(sol.states.drones.pos - ref.drones.pos))) < 1e-6
    assert float(jnp.max(jnp.abs(sol.cable.tension - ref.tension))) < 1e-6
