"""The MuJoCo engine (`udeslung.engines`): an independent physics engine for the same
system, against udeslung's statics and its link-chain cable model, and its records in
the dataset format (`docs/engines.md`)."""

import sys

import numpy as np
import pytest

import udeslung as u
from udeslung.control.trajectories import Circle, Hover, HoverThenCircle
from udeslung.data.dataset import Dataset, DatasetError, load_dataset, make_meta, save_dataset
from udeslung.engines import agreement, build_scene, mujoco_record, udeslung_counterpart
from udeslung.errors import ConfigError, SolverError
from udeslung.scenarios import hanging_chains, hover_tensions
from udeslung.system.rotations import quat_to_rot
from udeslung.ude.data import has_controller

CABLE_MASS = 0.2  # kg per cable: nearly the load's mass (0.225 kg)
LINKS = 15
DURATION = 4.0  # s: 2 s from rest into the circle, then 2 s on it
TRAJ = dict(radius=1.5, speed=2.0, ramp=2.0)
E3 = np.array([0.0, 0.0, 1.0])


def _params():
    return u.presets.seed(cable_mass=CABLE_MASS)


@pytest.fixture(scope="module")
def hover_record():
    return mujoco_record(_params(), Hover(), duration=0.5, links=LINKS, sample_dt=0.05)


@pytest.fixture(scope="module")
def circle_record():
    return mujoco_record(_params(), HoverThenCircle(**TRAJ), duration=DURATION, links=LINKS)


def test_static_hover_end_forces_balance_the_cable_weight_and_match_the_hanging_chains(hover_record):
    ds, p = hover_record, _params()
    g = float(p.g)
    weight = CABLE_MASS * g
    # every sample: each cable's two end forces sum to minus its weight
    total = ds.tension_drone + ds.tension_load + weight * E3
    assert np.max(np.linalg.norm(total, axis=-1)) < 5e-3 * weight
    # the load's force and moment balance: the cables hold its weight, level
    net = np.sum(ds.tension_load, axis=1) - float(p.load_mass) * g * E3
    assert np.max(np.linalg.norm(net, axis=-1)) < 5e-3 * float(p.load_mass) * g
    moment = np.sum(np.cross(np.asarray(p.attach)[None], ds.tension_load), axis=1)
    assert np.max(np.linalg.norm(moment, axis=-1)) < 5e-3 * float(p.load_mass) * g * 0.5
    # udeslung's exact static equilibrium of heavy chains: the load end carries the
    # massless hover tension T_i, the drone end T_i + m_c g (vertical)
    _, inputs = hanging_chains(p, 3)
    t = hover_tensions(p)
    np.testing.assert_allclose(-ds.tension_drone[-1] @ E3, t + weight, rtol=1e-2)
    np.testing.assert_allclose(ds.tension_load[-1] @ E3, t, rtol=1e-2)
    np.testing.assert_allclose(ds.thrust[-1], np.asarray(inputs.thrust), rtol=1e-2)
    # it is an equilibrium: nothing moves, the loops stay closed
    assert np.max(np.abs(ds.load_pos - ds.load_pos[0])) < 1e-6
    assert np.max(np.abs(ds.drone_pos - ds.drone_pos[0])) < 1e-6
    assert ds.meta["settings"]["loop_gap_max"] < 1e-3


def test_second_engine_agreement_with_the_link_chain(circle_record):
    ds, p = circle_record, _params()
    traj = HoverThenCircle(**TRAJ)
    errors = {}
    for beads in (4, 15):
        sol = udeslung_counterpart(p, traj, u.RigidChainCable(beads=beads), duration=DURATION)
        errors[beads] = agreement(ds, sol)
    fine = errors[15]
    assert fine["drone_force"] < 0.02 and fine["load_force"] < 0.02
    assert fine["load_pos"] < 0.01 and fine["drone_pos"] < 0.01
    # the bead chain converges towards the engine's link chain as it is refined
    for key in ("drone_force", "load_force", "load_pos"):
        assert errors[15][key] < 0.7 * errors[4][key]
    # the manoeuvre loads the cables dynamically, not as a disguised hover: they swing
    # out, and their momentum changes at a good fraction of their weight
    f = ds.tension_load
    assert np.max(np.linalg.norm(f[..., :2], axis=-1) / np.linalg.norm(f, axis=-1)) > 0.3
    rate = ds.tension_drone + ds.tension_load + CABLE_MASS * float(p.g) * E3
    assert np.max(np.linalg.norm(rate, axis=-1)) > 0.2 * CABLE_MASS * float(p.g)


def test_record_geometry_and_round_trip(circle_record, tmp_path):
    ds, p = circle_record, _params()
    T, n = ds.t.shape[0], p.n
    assert ds.meta["generator"] == "mujoco"
    assert ds.cable_pos.shape == ds.cable_vel.shape == (T, n, LINKS - 1, 3)
    assert ds.meta["settings"]["links"] == LINKS and ds.meta["settings"]["loop_gap_max"] < 1e-3
    # the interior nodes are the joints of equal rigid links: drone, nodes, attachment point
    rot = np.asarray(quat_to_rot(ds.load_quat))  # (T, 3, 3) load body -> world
    attach = ds.load_pos[:, None] + np.einsum("tij,nj->tni", rot, np.asarray(p.attach))
    chain = np.concatenate([ds.drone_pos[:, :, None], ds.cable_pos, attach[:, :, None]], axis=2)
    seg = np.linalg.norm(np.diff(chain, axis=2), axis=-1)
    np.testing.assert_allclose(seg[..., :-1], 1.0 / LINKS, atol=1e-9)
    np.testing.assert_allclose(seg[..., -1], 1.0 / LINKS, atol=1e-3)  # the loop: a stiff constraint
    # velocities are the derivatives of the positions (central differences, 10 ms)
    dt = ds.t[1] - ds.t[0]
    fd = (ds.cable_pos[2:] - ds.cable_pos[:-2]) / (2 * dt)
    assert np.max(np.abs(fd - ds.cable_vel[1:-1])) < 0.02 * np.max(np.abs(ds.cable_vel))
    # the measured end forces in motion: each cable's momentum P = Σ m_link (v_top + v_bottom)/2
    # changes at dP/dt = −F_drone − F_load − m_c g e₃ (central differences of the recorded velocities)
    w = np.einsum("tij,tj->ti", rot, ds.load_omega)
    attach_vel = ds.load_vel[:, None] + np.cross(w[:, None], attach - ds.load_pos[:, None])
    nodes = np.concatenate([ds.drone_vel[:, :, None], ds.cable_vel, attach_vel[:, :, None]], axis=2)
    momentum = CABLE_MASS / LINKS * np.sum(0.5 * (nodes[:, :, 1:] + nodes[:, :, :-1]), axis=2)
    rate = -(ds.tension_drone + ds.tension_load + CABLE_MASS * float(p.g) * E3)
    dp = (momentum[2:] - momentum[:-2]) / (2 * dt)
    rms = lambda x: np.sqrt(np.mean(np.sum(x**2, axis=-1)))
    assert rms(dp - rate[1:-1]) < 0.01 * rms(rate)
    path = tmp_path / "mujoco.npz"
    save_dataset(path, ds)
    back = load_dataset(path)
    for name in ("t", "drone_pos", "drone_quat", "load_omega", "thrust", "moment", "tension_drone",
                 "tension_load", "cable_pos", "cable_vel"):
        np.testing.assert_array_equal(getattr(back, name), getattr(ds, name))
    assert back.meta == ds.meta and set(back.extras) == set(ds.extras)
    assert has_controller(back) and back.has_cable_shape
    sliced = back.slice(0, 10, 2)
    assert sliced.cable_pos.shape == (5, n, LINKS - 1, 3)


def test_a_moving_start_closes_the_loops_and_moves_the_chains_with_their_ends():
    # the circle at full speed from t = 0: tilted drones, a moving and turning cable line
    p = _params()
    ds = mujoco_record(p, Circle(radius=1.5, speed=3.0), duration=0.02, links=5, sample_dt=0.01)
    assert ds.meta["settings"]["loop_gap_max"] < 1e-3
    rot = np.asarray(quat_to_rot(ds.load_quat[0]))
    w = rot @ ds.load_omega[0]
    rho = np.asarray(p.attach) @ rot.T
    attach, attach_vel = ds.load_pos[0] + rho, ds.load_vel[0] + np.cross(w, rho)
    s = (np.arange(1, 5) / 5)[None, :, None]
    line = ds.drone_pos[0][:, None] + s * (attach - ds.drone_pos[0])[:, None]
    line_vel = ds.drone_vel[0][:, None] + s * (attach_vel - ds.drone_vel[0])[:, None]
    np.testing.assert_allclose(ds.cable_pos[0], line, atol=1e-9)
    np.testing.assert_allclose(ds.cable_vel[0], line_vel, atol=1e-9)
    assert np.max(np.abs(ds.drone_quat[0, :, 0])) < 0.999  # the drones really are tilted


def test_an_unstable_simulation_raises_a_solver_error(monkeypatch, tmp_path):
    # a 50 ms step is far beyond the chains' swing modes (semi-implicit Euler needs ω dt < 2):
    # MuJoCo resets such a simulation and warns; the record must not pass it off as data
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warnings to MUJOCO_LOG.TXT here
    with pytest.raises(SolverError, match="unstable") as e:
        mujoco_record(_params(), HoverThenCircle(**TRAJ), duration=2.0, timestep=0.05, sample_dt=0.05)
    assert "\n" not in str(e.value)


def test_one_link_has_no_interior_nodes():
    ds = mujoco_record(_params(), Hover(), duration=0.02, links=1, sample_dt=0.01)
    assert ds.cable_pos is None and ds.cable_vel is None and not ds.has_cable_shape
    np.testing.assert_allclose(ds.tension_drone + ds.tension_load, np.broadcast_to(-CABLE_MASS * 9.81 * E3,
                                                                                     ds.tension_drone.shape),
                               atol=5e-3 * CABLE_MASS * 9.81)


@pytest.mark.parametrize("kwargs, field", [
    (dict(links=0), "links"), (dict(links=2.5), "links"), (dict(links=True), "links"),
    (dict(duration=0.0), "duration"), (dict(duration=-1.0), "duration"),
    (dict(duration=float("nan")), "duration"), (dict(sample_dt=0.0103), "sample_dt"),
    (dict(sample_dt=2.0), "sample_dt"), (dict(timestep=0.0), "timestep"),
    (dict(integrator="leapfrog"), "integrator"),
])
def test_bad_inputs_give_one_line_config_errors(kwargs, field):
    kw = dict(duration=1.0) | kwargs
    with pytest.raises(ConfigError) as e:
        mujoco_record(_params(), Hover(), **kw)
    assert "\n" not in str(e.value) and field in str(e.value)


def test_massless_cables_and_bad_scenes_are_refused():
    with pytest.raises(ConfigError, match="cable_mass"):
        mujoco_record(u.presets.seed(cable_mass=0.0), Hover(), duration=1.0)
    with pytest.raises(ConfigError, match="links"):
        build_scene(_params(), 0)
    with pytest.raises(ConfigError, match="trajectory"):
        mujoco_record(_params(), "circle", duration=1.0)


def test_missing_mujoco_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco", None)  # as if mujoco were not installed
    with pytest.raises(ConfigError) as e:
        mujoco_record(_params(), Hover(), duration=1.0)
    assert "pip install 'udeslung[mujoco]'" in str(e.value) and "\n" not in str(e.value)


def test_build_scene_is_a_model_of_the_system():
    import mujoco

    p = _params()
    model = mujoco.MjModel.from_xml_string(build_scene(p, 4))
    assert model.nbody == 1 + 1 + p.n * (1 + 4) and model.neq == p.n
    total = float(p.load_mass) + float(np.sum(p.drone_mass)) + float(np.sum(p.cable_mass))
    np.testing.assert_allclose(np.sum(model.body_mass), total, rtol=1e-12)
    assert model.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT


def _cable_dataset(**cable):
    T, n = 3, 3
    z = np.zeros((T, n, 3))
    q = np.zeros((T, n, 4))
    q[..., 0] = 1.0
    ql = np.zeros((T, 4))
    ql[:, 0] = 1.0
    return Dataset(t=np.arange(T) * 0.1, drone_pos=z, drone_vel=z, drone_quat=q, drone_omega=z,
                   load_pos=np.zeros((T, 3)), load_vel=np.zeros((T, 3)), load_quat=ql,
                   load_omega=np.zeros((T, 3)), thrust=np.zeros((T, n)), moment=z, tension_drone=None,
                   tension_load=None, meta=make_meta(_params(), "test"), **cable)


@pytest.mark.parametrize("cable, match", [
    (dict(cable_pos=np.zeros((3, 3, 2, 3))), "'cable_pos' and 'cable_vel' must be given together"),
    (dict(cable_vel=np.zeros((3, 3, 2, 3))), "'cable_pos' and 'cable_vel' must be given together"),
    (dict(cable_pos=np.zeros((3, 3, 0, 3)), cable_vel=np.zeros((3, 3, 0, 3))), "K >= 1"),
    (dict(cable_pos=np.zeros((3, 2, 2, 3)), cable_vel=np.zeros((3, 2, 2, 3))), "array 'cable_pos' has shape"),
    (dict(cable_pos=np.zeros((4, 3, 2, 3)), cable_vel=np.zeros((4, 3, 2, 3))), "array 'cable_pos' has shape"),
    (dict(cable_pos=np.zeros((3, 3, 2, 2)), cable_vel=np.zeros((3, 3, 2, 2))), "array 'cable_pos' has shape"),
    (dict(cable_pos=np.zeros((3, 3, 2, 3)), cable_vel=np.zeros((3, 3, 5, 3))), "array 'cable_vel' has shape"),
    (dict(cable_pos=np.zeros((3, 3, 2, 3)), cable_vel=np.zeros((3, 3, 2, 3), dtype=int)), "floating-point"),
    (dict(cable_pos=np.full((3, 3, 2, 3), np.nan), cable_vel=np.zeros((3, 3, 2, 3))), "non-finite"),
])
def test_cable_shape_arrays_are_validated(cable, match):
    with pytest.raises(DatasetError, match=match) as e:
        _cable_dataset(**cable)
    assert "\n" not in str(e.value)


def test_cable_shape_round_trips_and_is_optional(tmp_path):
    rng = np.random.default_rng(0)
    pos, vel = rng.normal(size=(3, 3, 2, 3)), rng.normal(size=(3, 3, 2, 3))
    ds = _cable_dataset(cable_pos=pos, cable_vel=vel)
    save_dataset(tmp_path / "a.npz", ds)
    back = load_dataset(tmp_path / "a.npz")
    np.testing.assert_array_equal(back.cable_pos, pos)
    np.testing.assert_array_equal(back.cable_vel, vel)
    assert "cable_pos" not in back.extras
    save_dataset(tmp_path / "b.npz", _cable_dataset())
    none = load_dataset(tmp_path / "b.npz")
    assert none.cable_pos is None and none.cable_vel is None
