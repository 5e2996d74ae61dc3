"""Feed-forward through cables with mass (`udeslung.control.chain_flatness`) and flying
with it in the truth simulator (`udeslung.control.flight`, `udeslung fly`).

Checked against what does not share the map's code: the massless flatness map in the
limit of massless beads, the chain's static shape (`static_links`, a Newton solve) at
hover, and the simulator's own right-hand side, whose accelerations on the reference
state must be the reference's derivatives."""

import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables import RigidChainCable
from udeslung.cables.chain import static_links
from udeslung.cli import main
from udeslung.control import ChainFlatnessMap, FlatnessMap, FlyConfig
from udeslung.control.trajectories import Circle, Figure8, Hover, LoadAttitude
from udeslung.dynamics import SlungLoadSystem, forces_and_accelerations
from udeslung.errors import ConfigError
from udeslung.system.inputs import FunctionInputs
from udeslung.ude.features import Normalisation
from udeslung.ude.models import ModelSpec, TensionNetwork

CIRCLE = Circle(radius=2.0, speed=5.0)


def _params(mass):
    p = u.system.presets.seed()
    return eqx.tree_at(lambda q: q.cable_mass, p, jnp.full((p.n,), mass))


def test_massless_beads_give_the_massless_map():
    p = _params(0.0)
    turning = Circle(radius=2.0, speed=5.0, attitude=LoadAttitude(yaw_rate=0.7, tilt=0.1, tilt_freq=2.0))
    chain = ChainFlatnessMap(p, turning, RigidChainCable(beads=2, min_bead_mass=1e-12)).sample(0.4).drones
    flat = FlatnessMap(p, turning).sample(0.4).drones
    np.testing.assert_allclose(chain.pos, flat.pos, atol=1e-9)
    np.testing.assert_allclose(chain.thrust, flat.thrust, rtol=1e-9)
    np.testing.assert_allclose(chain.moment, flat.moment, atol=1e-8)


def test_at_hover_the_chain_hangs_on_its_static_shape_and_the_drones_carry_its_weight():
    p = _params(0.2)
    cable = RigidChainCable(beads=3)
    # squeezed outward (pretension), the cables splay and sag
    s = ChainFlatnessMap(p, Hover(), cable, internal_force="pretension", pretension=3.0).sample(0.0)
    np.testing.assert_allclose((s.on_drone + s.on_load)[:, 2], -0.2 * 9.81, rtol=1e-12)  # the cable's weight
    attach = u.system.kinematics.attachment_points(p, s.load)[0]
    rest = cable.segment_rest(p)
    weight = jnp.broadcast_to((cable.bead_mass(p)[0] * p.g)[:, None], (p.n, 3))
    beads, _, ok = jax.vmap(static_links)(s.drones.pos, attach, rest, weight)
    assert bool(jnp.all(ok))
    np.testing.assert_allclose(s.beads.pos, beads, atol=1e-9)
    thrust = s.drones.thrust[:, None] * s.drones.rot[:, :, 2]  # world
    np.testing.assert_allclose(thrust, p.drone_mass[:, None] * (p.g * np.array([[0, 0, 1.0]])) - s.on_drone,
                               atol=1e-12)


def _accelerations_on_the_reference(p, traj, cable, cm, t):
    """The simulator's accelerations at the reference state, driven by the reference's
    own inputs, against the reference's derivatives (the beads': central differences)."""
    ref = cm.sample(t)
    system = SlungLoadSystem(params=p, cable=cable,
                             inputs=FunctionInputs(lambda t: (ref.drones.thrust, ref.drones.moment)))
    state = cm.state(t)
    _, _, cf, acc = eqx.filter_jit(forces_and_accelerations)(t, state, system)
    h = 1e-4
    bead_acc = (cm.sample(t + h).beads.vel - cm.sample(t - h).beads.vel) / (2 * h)
    load_acc = jax.jacfwd(jax.jacfwd(traj.position))(jnp.asarray(t))
    return acc, cf, ref, load_acc, bead_acc


@pytest.mark.parametrize("traj", [CIRCLE, Figure8()], ids=["circle", "figure8"])
def test_on_the_reference_the_chain_model_moves_as_the_reference_does(traj):
    p, cable = _params(0.225), RigidChainCable(beads=2)
    cm = ChainFlatnessMap(p, traj, cable)
    acc, cf, ref, load_acc, bead_acc = _accelerations_on_the_reference(p, traj, cable, cm, 0.7)
    np.testing.assert_allclose(acc.load_acc, load_acc, atol=1e-8)
    np.testing.assert_allclose(acc.drone_acc, ref.drones.acc, atol=1e-8)
    np.testing.assert_allclose(cf.state_dot.vel, bead_acc, atol=1e-5)  # O(h²) differences
    np.testing.assert_allclose(cf.on_load, ref.on_load, atol=1e-9)
    np.testing.assert_allclose(cf.on_drone, ref.on_drone, atol=1e-9)


def test_a_learned_bead_force_is_fed_forward_by_the_fixed_point():
    p = _params(0.225)
    spec = ModelSpec(kind="massive", output="structured", physics="chain", beads=1, bead_correction=True,
                     end_correction=False, at_rest="zero", final_init=0.3)
    net = TensionNetwork(spec, Normalisation.identity(spec.in_size, 2.0), key=jax.random.PRNGKey(1))
    force = lambda s: net.bead_forces(p, s)
    plain = ChainFlatnessMap(p, CIRCLE, net.prior)
    learned = ChainFlatnessMap(p, CIRCLE, net.prior, bead_force=force, iterations=4)
    errors = []
    for cm in (plain, learned):
        acc, _, ref, load_acc, _ = _accelerations_on_the_reference(p, CIRCLE, net, cm, 0.7)
        errors.append(float(jnp.max(jnp.abs(acc.drone_acc - ref.drones.acc))))
    magnitude = float(jnp.max(jnp.linalg.norm(force(learned.state(0.7)), axis=-1)))
    assert magnitude > 2e-3  # N
    assert errors[0] > 1e-3 and errors[1] < 1e-4 * errors[0], errors  # m/s²
    assert float(learned.sample(0.7).residual) < 1e-5  # N, against end forces of about 4 N


def test_a_quadratic_drag_is_refused_by_name():
    with pytest.raises(ConfigError, match="drag_quadratic"):
        ChainFlatnessMap(_params(0.2), CIRCLE, RigidChainCable(beads=1, drag_quadratic=0.1))


def test_config_is_validated_and_read_from_toml(tmp_path):
    with pytest.raises(ConfigError, match="fly.controllers"):
        FlyConfig(controllers=("massless", "wizard"))
    with pytest.raises(ConfigError, match="fly.run"):
        FlyConfig(controllers=("learned",))
    with pytest.raises(ConfigError, match="fly.run"):
        FlyConfig(controllers=("massless", "learned-mpc"))
    with pytest.raises(ConfigError, match="fly.cable_mass"):
        FlyConfig(cable_mass=-1.0)
    with pytest.raises(ConfigError, match="fly.truth"):
        FlyConfig(truth="mujoco")
    assert type(FlyConfig(truth="lumped", truth_beads=3).truth_cable()).__name__ == "LumpedCable"
    path = tmp_path / "fly.toml"
    path.write_text('[fly]\ntrajectory = "figure8"\ncontrollers = ["oracle"]\nduration = 1.5\n')
    cfg = FlyConfig.from_toml(str(path))
    assert (cfg.trajectory, cfg.controllers, cfg.duration) == ("figure8", ("oracle",), 1.5)
    path.write_text('[fly]\npreset = "ring"\ndrones = 4\n[fly.mpc]\nhorizon = 0.8\nreplan = 0.2\n')
    cfg = FlyConfig.from_toml(str(path))
    assert cfg.system().n == 4 and (cfg.mpc.horizon, cfg.mpc.replan, cfg.mpc.knots) == (0.8, 0.2, 6)
    with pytest.raises(ConfigError, match="fly.drones"):
        FlyConfig(preset="ring")
    with pytest.raises(ConfigError, match="fly.drones"):
        FlyConfig(drones=4)
    with pytest.raises(ConfigError, match=r"fly.mpc: unknown key\(s\) \['speed'\]"):
        FlyConfig(mpc={"speed": 1.0})
    path.write_text("[fly]\nspeed = 3\n")
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['speed'\]"):
        FlyConfig.from_toml(str(path))


def test_fly_writes_its_folder_and_the_cable_models_order_the_controllers(tmp_path, capsys):
    out = tmp_path / "fly"
    argv = ["fly", "--duration", "1", "--truth-beads", "3", "--beads", "1", "--cable-mass", "0.2",
            "--controllers", "massless,physics,oracle", "--format", "png", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["oracle"]["load_position_rmse_m"] < 1e-6  # the truth's own model: exact feed-forward
    assert m["physics"]["load_position_rmse_m"] < 0.1 * m["massless"]["load_position_rmse_m"]
    assert m["massless"]["load_position_rmse_m"] > 0.05
    for name in ("massless", "physics", "oracle"):
        assert (out / f"{name}.npz").is_file()
        assert m[name]["thrust_min_n"] > 0
    assert json.loads((out / "config.json").read_text())["fly"]["truth_beads"] == 3
    again = tmp_path / "again"
    assert main(argv[:-3] + ["--out", str(again), "--quiet"]) == 0
    assert (again / "metrics.json").read_bytes() == (out / "metrics.json").read_bytes()  # a rerun is the run
    first = (out / "tracking_error.png").read_bytes()
    (out / "tracking_error.png").unlink()
    assert main(["plot", str(out), "--format", "png", "--quiet"]) == 0  # redrawn from the folder
    assert (out / "tracking_error.png").read_bytes() == first


def test_fly_refuses_a_learned_model_with_end_corrections(tmp_path, capsys):
    spec = ModelSpec(kind="massive", output="structured", physics="chain", beads=1, final_init=1.0)
    net = TensionNetwork(spec, Normalisation.identity(spec.in_size, 2.0), key=jax.random.PRNGKey(0))
    u.ude.save_model(str(tmp_path / "model"), net, n=3)
    code = main(["fly", "--controllers", "learned", "--run", str(tmp_path / "model"), "--duration", "0.1",
                 "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "model.end_correction = false" in err[0], err
    before = (tmp_path / "model.json").read_bytes()
    code = main(["fly", "--controllers", "massless", "--run", str(tmp_path / "model"), "--duration", "0.1",
                 "--out", str(tmp_path)])  # the model's own folder
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "never writes over its inputs" in err[0], err
    other = tmp_path / "other_run"
    other.mkdir()
    (other / "model.eqx").write_bytes(b"weights")
    code = main(["fly", "--controllers", "massless", "--duration", "0.1", "--out", str(other)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "training run folder" in err[0], err
    assert (tmp_path / "model.json").read_bytes() == before and not (other / "config.json").exists()


def test_offset_reference_interpolates_the_offsets_and_their_slope():
    from udeslung.control.flatness import DroneReference
    from udeslung.control.mpc import MPCSettings, OffsetReference, shift

    z = jnp.zeros((3, 3))
    base = DroneReference(pos=z, vel=z, acc=z, jerk=z, rot=jnp.broadcast_to(jnp.eye(3), (3, 3, 3)), omega=z,
                          alpha=z, thrust=jnp.ones(3), moment=z)
    offsets = jnp.arange(3 * 3 * 3, dtype=float).reshape(3, 3, 3)  # knots at 1.0, 1.5, 2.0 s
    ref = OffsetReference(base, jnp.asarray(1.0), 0.5, offsets)
    r = ref.drone_reference(jnp.asarray(1.25))
    np.testing.assert_allclose(r.pos, 0.5 * (offsets[0] + offsets[1]))
    np.testing.assert_allclose(r.vel, (offsets[1] - offsets[0]) / 0.5)
    late = ref.drone_reference(jnp.asarray(3.0))
    np.testing.assert_allclose(late.pos, offsets[-1])
    np.testing.assert_allclose(late.vel, 0.0)
    moved = shift(np.asarray(offsets), MPCSettings(horizon=1.0, replan=0.5, knots=3))
    np.testing.assert_allclose(moved, np.asarray(offsets)[[1, 2, 2]])


def test_the_receding_horizon_controller_flies_stably_and_reports_its_cost(tmp_path):
    from udeslung.control.flight import flight_metrics, fly
    from udeslung.control.mpc import MPCSettings

    p, truth = _params(0.2), RigidChainCable(beads=2)
    mpc = MPCSettings(horizon=0.2, replan=0.1, knots=3, iterations=2)
    plain = flight_metrics(fly("physics", p, CIRCLE, truth=truth, duration=0.6, beads=1))
    # 0.65 s: the last replanning interval is cut short by the end of the flight
    m = flight_metrics(fly("physics-mpc", p, CIRCLE, truth=truth, duration=0.65, beads=1, mpc=mpc))
    assert m["load_position_rmse_m"] < 2 * plain["load_position_rmse_m"] + 1e-3, (m, plain)
    assert m["thrust_min_n"] > 0.5 * plain["thrust_min_n"]
    assert 0 < m["replan_ms_median"] <= m["replan_ms_max"]
    with pytest.raises(ConfigError, match="replan"):
        fly("physics-mpc", p, CIRCLE, truth=truth, duration=0.3, beads=1,
            mpc=MPCSettings(horizon=0.2, replan=0.015, knots=3))


def test_spring_beads_start_stretched_by_their_forces_and_the_oracle_tracks_them():
    from udeslung.cables import LumpedCable
    from udeslung.control.flight import flight_metrics, fly, oracle_chain, stretched_start

    p, truth = _params(0.2), LumpedCable(beads=2)
    chain = oracle_chain(truth)
    cm = ChainFlatnessMap(p, CIRCLE, chain)
    s = cm.sample(0.0)
    state = stretched_start(p, truth, cm.state(0.0), s.segment)
    attach = u.system.kinematics.attachment_points(p, state.load)[0]
    nodes = jnp.concatenate([state.drones.pos[:, None], state.cable.pos, attach[:, None]], axis=1)
    length = jnp.linalg.norm(nodes[:, 1:] - nodes[:, :-1], axis=-1)
    k, _ = truth.segment_stiffness(p)
    np.testing.assert_allclose(length, truth.segment_rest(p) + s.segment / k, rtol=1e-12)
    oracle = flight_metrics(fly("oracle", p, CIRCLE, truth=truth, duration=0.3))
    massless = flight_metrics(fly("massless", p, CIRCLE, truth=truth, duration=0.3))
    assert oracle["load_position_max_m"] < 0.01 * massless["load_position_max_m"], (oracle, massless)


def test_thrust_limits_round_trip_and_are_refused_where_not_positive(tmp_path):
    from udeslung.system.params import SystemParams

    p = u.system.presets.seed()
    assert np.all(np.asarray(p.thrust_max) == 15.0)
    assert SystemParams.from_dict(p.to_dict()).thrust_max.tolist() == [15.0] * 3
    free = u.system.presets.seed(thrust_max=float("inf"))
    assert "thrust_max" not in free.to_dict()  # JSON has no infinity: absent means none
    assert np.all(np.isinf(SystemParams.from_dict(free.to_dict()).thrust_max))
    mixed = u.system.presets.seed(thrust_max=[15.0, float("inf"), 12.0])
    d = json.loads(json.dumps(mixed.to_dict(), allow_nan=False))
    assert d["thrust_max"] == [15.0, None, 12.0]
    assert SystemParams.from_dict(d).thrust_max.tolist() == [15.0, float("inf"), 12.0]
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(ConfigError, match=r"^SystemParams.thrust_max: must be > 0 N"):
            u.system.presets.seed(thrust_max=bad)


def test_the_controller_saturates_at_the_thrust_limit_and_the_flight_reports_it():
    from udeslung.control.flight import flight_metrics, fly

    truth = RigidChainCable(beads=2)
    ok = flight_metrics(fly("physics", _params(0.2), CIRCLE, truth=truth, duration=0.3, beads=1))
    assert ok["thrust_saturated_fraction"] == 0.0 and ok["thrust_limit_n"] == 15.0
    assert ok["thrust_max_n"] < 15.0
    # the circle needs about 10.5 N per drone: a 10 N limit holds every drone at it
    tight = eqx.tree_at(lambda q: q.thrust_max, _params(0.2), jnp.full((3,), 10.0))
    m = flight_metrics(fly("physics", tight, CIRCLE, truth=truth, duration=0.3, beads=1))
    assert m["thrust_max_n"] == 10.0 and m["thrust_saturated_fraction"] > 0.5, m


def test_the_plan_is_charged_for_thrust_within_its_headroom_of_the_limit():
    from udeslung.control.geometric import ControllerGains, SampledReference
    from udeslung.control.mpc import MPCSettings, Planner

    settings = MPCSettings(horizon=0.1, replan=0.05, knots=2, iterations=1, thrust_headroom=0.1)

    def over(limit):
        p = eqx.tree_at(lambda q: q.thrust_max, _params(0.2), jnp.full((3,), limit))
        ref = ChainFlatnessMap(p, CIRCLE, RigidChainCable(beads=1))
        table = SampledReference.tabulate(ref, 0.0, 0.2, 0.01)
        planner = Planner(params=p, model=ref.cable, table=table, gains=ControllerGains.default(p),
                          trajectory=CIRCLE, settings=settings, cable_weight_feedforward=False)
        return planner.residuals(jnp.zeros((2, 3, 3)), (ref.state(0.0), jnp.asarray(0.0), jnp.zeros(3)))[2]

    assert float(jnp.max(over(15.0))) == 0.0  # 10.5 N is below 0.9 · 15 N
    assert float(jnp.min(over(11.0))) > 0.0  # and above 0.9 · 11 N
