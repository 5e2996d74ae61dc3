"""Geometric SE(3) controller: exact feed-forward on the reference, validated gains,
hover recovery with heavy cables, bounded closed-loop circle and figure-8."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables import LumpedCable
from udeslung.control.geometric import (
    ConstantReference,
    ControllerGains,
    GeometricController,
    hover_reference,
)
from udeslung.dynamics import SlungLoadSystem
from udeslung.scenarios import lumped_hover
from udeslung.system.rotations import quat_to_rot, rot_to_quat


def _random_reference(key, n=3):
    k = jax.random.split(key, 8)
    q = jax.random.normal(k[0], (n, 4))
    rot = quat_to_rot(q / jnp.linalg.norm(q, axis=-1, keepdims=True))
    rnd = lambda kk, s=(n, 3): jax.random.normal(kk, s)
    return ConstantReference(pos=rnd(k[1]), vel=rnd(k[2]), acc=rnd(k[3]), jerk=rnd(k[4]), rot=rot,
                             omega=rnd(k[5]), alpha=rnd(k[6]), thrust=5.0 + jax.random.uniform(k[7], (n,)),
                             moment=jnp.zeros((n, 3)))


@pytest.mark.parametrize("feedforward", [False, True])
def test_on_the_reference_the_law_returns_the_feedforward(getkey, feedforward):
    p = u.presets.x500(cable_mass=0.3)
    ref = _random_reference(getkey())
    # the flatness moment of this reference: M = J Ω̇ + Ω × J Ω
    jw = jnp.einsum("nij,nj->ni", p.drone_inertia, ref.omega)
    m_ff = jnp.einsum("nij,nj->ni", p.drone_inertia, ref.alpha) + jnp.cross(ref.omega, jw)
    ref = eqx.tree_at(lambda r: r.moment, ref, m_ff)
    drones = u.BodyState(pos=ref.pos, vel=ref.vel, quat=rot_to_quat(ref.rot), omega=ref.omega)
    state = u.SystemState(drones=drones, load=u.BodyState.at_rest(jnp.zeros(3)))
    ctrl = GeometricController(ref, ControllerGains.default(p), cable_weight_feedforward=feedforward)
    thrust, moment = ctrl(0.0, state, p)
    extra = (0.3 * 9.81 * ref.rot[:, 2, 2]) if feedforward else 0.0  # m_c g e₃ · R e₃
    np.testing.assert_allclose(np.asarray(thrust), np.asarray(ref.thrust + extra), rtol=1e-12)
    if not feedforward:
        np.testing.assert_allclose(np.asarray(moment), np.asarray(m_ff), rtol=1e-9, atol=1e-12)


def test_attitude_error_drives_the_moment_the_right_way():
    # Drone rolled by +0.1 rad about body x, reference level: the moment must roll it back.
    p = u.presets.x500(cable_mass=0.0)
    ref = hover_reference(p)
    rot = jnp.broadcast_to(u.rotations.rpy_to_rot(jnp.array([0.1, 0.0, 0.0])), (3, 3, 3))
    drones = u.BodyState(pos=ref.pos, vel=ref.vel, quat=rot_to_quat(rot), omega=jnp.zeros((3, 3)))
    state = u.SystemState(drones=drones, load=u.BodyState.at_rest(jnp.zeros(3)))
    _, moment = GeometricController(ref, ControllerGains.default(p))(0.0, state, p)
    assert np.all(np.asarray(moment[:, 0]) < 0)


def test_gains_validation():
    with pytest.raises(ValueError, match="ControllerGains.kx"):
        ControllerGains(kx=[1.0, -1.0, 1.0], kv=1.0, kr=1.0, komega=1.0)
    with pytest.raises(ValueError, match="ControllerGains.kr"):
        ControllerGains(kx=1.0, kv=1.0, kr=np.ones((3, 2)), komega=1.0, n=3)
    with pytest.raises(ValueError, match="position_bandwidth"):
        ControllerGains.default(u.presets.seed(), position_bandwidth=0.0)
    g = ControllerGains.default(u.presets.seed())
    assert g.kx.shape == (3,) and g.kr.shape == (3, 3)


@pytest.mark.parametrize("preset", ["seed", "x500"])
def test_hover_recovery_with_heavy_cables(preset):
    # Cables as heavy as the load, drones displaced 0.2 m: the closed loop returns to
    # the exact static hover (drones at the reference; each carries T_i + m_c g).
    p0 = u.get_preset(preset)
    p = u.get_preset(preset, cable_mass=float(p0.load_mass))
    cab = LumpedCable(beads=2, drag_linear=1.0)  # air drag damps the cables' own swing
    s_eq, _, t_load, t_drone = lumped_hover(p, cab)
    ref = hover_reference(p)
    s0 = eqx.tree_at(lambda s: s.drones.pos, s_eq, s_eq.drones.pos + jnp.array([[0.2, 0.0, 0.1]]))
    system = SlungLoadSystem(params=p, cable=cab, inputs=GeometricController(ref, ControllerGains.default(p)))
    ts = jnp.linspace(0.0, 12.0, 7)
    sol = u.simulate(system, s0, ts, u.SolverConfig(rtol=1e-7, atol=1e-9, max_steps=400_000))
    assert bool(sol.success)
    np.testing.assert_allclose(np.asarray(sol.states.drones.pos[-1]), np.asarray(ref.pos), atol=5e-3)
    f_d = np.asarray(sol.cable.on_drone[-1])
    np.testing.assert_allclose(-f_d[:, 2], t_drone, rtol=2e-3)
    np.testing.assert_allclose(np.asarray(sol.cable.on_load[-1, :, 2]), t_load, rtol=2e-3)
    np.testing.assert_allclose(np.asarray(sol.thrust[-1]), np.asarray(p.drone_mass) * 9.81 + t_drone,
                               rtol=2e-3)


@pytest.mark.slow
def test_closed_loop_circle_and_figure8_bounded_10s():
    from udeslung.control.trajectories import Circle, Figure8
    from udeslung.studies.sweep import cable_mass_sweep

    for preset in ("seed", "x500"):
        p = u.get_preset(preset)
        ml = float(p.load_mass)
        for traj in (Circle(radius=2.0, speed=5.0), Figure8(amplitude=2.0, period=5.0)):
            r = cable_mass_sweep(p, traj, [0.0, ml], duration=10.0, save_dt=0.1, batch=2)
            assert np.all(r.success), (preset, traj)
            for row in r.summary():
                # bounded: errors stay well below the trajectory's size (2 m)
                assert row["drone_tracking_max"] < 0.5 and row["load_tracking_max"] < 2.5, (preset, row)
            # and levelling off: the last 2.5 s grow by < 25 % over the 2.5 s before them
            # (x500 with 1.66 kg cables: the load settles ≈ 2.3 m behind the massless
            # reference by t = 30 s, measured)
            e = np.linalg.norm(r.load_pos - r.ref_load_pos[None], axis=-1)
            assert np.all(e[:, -25:].max(axis=1) <= 1.25 * e[:, 50:75].max(axis=1) + 0.05), (preset, traj)


def test_sample_reference_of_a_flatness_map_shares_its_second_stage(caplog):
    """`sample_reference` of a `FlatnessMap` runs the two stages of `flatness.sample`
    (which test_flatness checks against vmapping `drone_reference`): a second
    trajectory compiles only its load derivatives, not the stage every trajectory shares."""
    import logging

    from udeslung.control.flatness import FlatnessMap, sample
    from udeslung.control.geometric import sample_reference
    from udeslung.control.trajectories import Circle, Lissajous

    p = u.presets.seed()
    ts = jnp.linspace(0.0, 1.0, 600)  # bucket 1024: a size no other test samples at
    circle, other = (FlatnessMap(p, traj, "min-norm")
                     for traj in (Circle(radius=2.0, speed=5.0), Lissajous()))
    assert eqx.tree_equal(sample_reference(circle, ts), sample(circle, ts).drones)
    caplog.set_level(logging.WARNING, logger="jax")
    jax.config.update("jax_log_compiles", True)
    try:
        ref = sample_reference(other, ts)
    finally:
        jax.config.update("jax_log_compiles", False)
    compiled = [m.getMessage() for m in caplog.records if m.getMessage().startswith("Compiling jit(")]
    assert any("_load_series" in m for m in compiled), compiled
    assert not any("_from_series" in m for m in compiled), compiled
    assert ref.pos.shape == (600, 3, 3) and bool(jnp.all(jnp.isfinite(ref.pos)))
