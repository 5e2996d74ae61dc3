"""Tension networks: architecture, physics limits, features, save/load, config."""

import json
import os
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.data.dataset import dataset_from_solution
from udeslung.ude import (
    ModelFileError,
    ModelSpec,
    Normalisation,
    TensionNetwork,
    config_from_dict,
    load_model,
    num_parameters,
    relative_motion,
    save_model,
    split,
)
from udeslung.ude.config import apply_overrides
from udeslung.ude.features import fit_normalisation
from udeslung.ude.models import ELEMENTWISE_MAX_WINDOWS, apply_mlp, with_dense


def _moving_state(p, key):
    """A generic state near hover with random velocities and attitudes (taut cables)."""
    s0, inp, _ = u.hover(p, elastic=True)
    k = jax.random.split(key, 6)
    load = eqx.tree_at(lambda b: (b.vel, b.omega, b.quat), s0.load,
                       (0.3 * jax.random.normal(k[0], (3,)), 0.2 * jax.random.normal(k[1], (3,)),
                        u.rotations.rpy_to_quat(jnp.array([0.05, -0.03, 0.4]))))
    p_att, pdot = u.attachment_points(p, load)
    up = jnp.array([[0.1, 0.0, 1.0], [0.0, 0.1, 1.0], [-0.1, -0.1, 1.0]])
    up = up / jnp.linalg.norm(up, axis=-1, keepdims=True)
    pos = p_att + (p.cable_length[:, None] * 1.0003) * up
    drones = eqx.tree_at(lambda b: (b.pos, b.vel, b.omega), s0.drones,
                         (pos, pdot + 0.05 * jax.random.normal(k[2], (3, 3)),
                          0.1 * jax.random.normal(k[3], (3, 3))))
    state = u.SystemState(drones=drones, load=load)
    thrust = inp.thrust * (1 + 0.1 * jax.random.uniform(k[4], (3,)))
    moment = 0.01 * jax.random.normal(k[5], (3, 3))
    return state, u.external_wrenches(p, state, thrust, moment)


def _norm(spec, fs=0.7):
    return Normalisation.identity(spec.in_size, fs)


def test_paper_network_has_263_parameters(getkey):
    m = TensionNetwork(ModelSpec(), _norm(ModelSpec()), key=getkey())
    assert num_parameters(m) == 263
    assert ModelSpec(kind="massive").in_size == 11 and ModelSpec(kind="massive").out_size == 6


@pytest.mark.parametrize("depth, activation, use_bias", [(0, jnp.tanh, True), (1, jnp.tanh, True),
                                                       (2, jax.nn.softplus, True), (2, jnp.tanh, False)])
def test_apply_mlp_is_the_vmapped_mlp(getkey, depth, activation, use_bias):
    mlp = eqx.nn.MLP(9, 3, 20, depth, activation=activation, use_bias=use_bias, use_final_bias=use_bias,
                     key=getkey())
    x = jax.random.normal(getkey(), (2, 5, 9))
    # the product-and-sum is the matrix product to float64 round-off
    np.testing.assert_allclose(apply_mlp(mlp, x), jax.vmap(jax.vmap(mlp))(x), rtol=1e-13, atol=1e-14)
    scanned = eqx.nn.MLP(9, 3, 20, 3, scan=True, key=getkey())  # applied as it is
    assert eqx.tree_equal(apply_mlp(scanned, x[0]), jax.vmap(scanned)(x[0]))


def test_elementwise_layers_are_the_same_network_without_matrix_products(getkey):
    p = u.presets.seed()
    state, ext = _moving_state(p, getkey())
    net = TensionNetwork(ModelSpec(), _norm(ModelSpec()), key=getkey())
    elementwise = with_dense(net, "elementwise")
    assert net.dense == "dot" and elementwise.dense == "elementwise"
    assert eqx.tree_equal(elementwise.mlp, net.mlp) and eqx.tree_equal(elementwise.norm, net.norm)
    np.testing.assert_allclose(elementwise(0.0, state, p, ext).on_drone, net(0.0, state, p, ext).on_drone,
                               rtol=1e-13, atol=1e-13)
    inputs = u.hover(p, elastic=True)[1]

    def primitives(model):
        system = u.SlungLoadSystem(params=p, cable=model, inputs=inputs)

        def walk(jaxpr):
            for e in jaxpr.eqns:
                yield e.primitive.name
                for v in e.params.values():
                    inner = getattr(v, "jaxpr", None)
                    if inner is not None:
                        yield from walk(getattr(inner, "jaxpr", inner))

        return set(walk(jax.make_jaxpr(lambda s: u.vector_field(0.0, s, system))(state).jaxpr))

    assert "dot_general" in primitives(net)
    names = primitives(elementwise)
    assert "dot_general" not in names and "tanh" in names
    # "auto": elementwise for a few trajectories at once, matrix products for many
    assert with_dense(net, "auto", windows=ELEMENTWISE_MAX_WINDOWS).dense == "elementwise"
    assert with_dense(net, "auto", windows=ELEMENTWISE_MAX_WINDOWS + 1) is net
    with pytest.raises(ValueError, match="dense"):
        with_dense(net, "fast")
    with pytest.raises(ValueError, match="model.dense"):
        TensionNetwork(ModelSpec(), _norm(ModelSpec()), key=getkey(), dense="auto")
    from udeslung.ude.losses import LossStatic

    with pytest.raises(ValueError, match="LossStatic.dense"):
        LossStatic(model=net, solver=u.SolverConfig(), scales=None, dense="fast")


@pytest.mark.parametrize("output,physics", [("vector", "none"), ("structured", "none"),
                                            ("structured", "elastic"), ("structured", "rigid")])
def test_massless_forces_are_equal_and_opposite(getkey, output, physics):
    p = u.presets.seed()
    spec = ModelSpec(output=output, physics=physics)
    m = TensionNetwork(spec, _norm(spec), key=getkey())
    state, ext = _moving_state(p, getkey())
    cf = m(0.0, state, p, ext)
    assert cf.on_drone.shape == (3, 3)
    np.testing.assert_array_equal(np.asarray(cf.on_load), -np.asarray(cf.on_drone))


def test_massive_ends_differ(getkey):
    p = u.presets.seed()
    spec = ModelSpec(kind="massive", output="structured", physics="elastic")
    m = TensionNetwork(spec, _norm(spec), key=getkey())
    state, ext = _moving_state(p, getkey())
    cf = m(0.0, state, p, ext)
    assert float(jnp.max(jnp.abs(cf.on_load + cf.on_drone))) > 1e-3


def _zero_net(m):
    params, static = split(m)
    return eqx.combine(jax.tree_util.tree_map(jnp.zeros_like, params), static)


def test_zero_correction_hybrids_equal_the_physics_models(getkey):
    """Limit case: with the learned correction at zero the hybrids are exactly the
    known physics (rigid constraint tension; spring–damper law within the 1e-40 N
    softplus smoothing on taut cables, and ε·ln 2 on a slack one)."""
    p = u.presets.seed()
    state, ext = _moving_state(p, getkey())
    for physics, ref in (("rigid", u.RigidCable()), ("elastic", u.ElasticCable())):
        spec = ModelSpec(output="structured", physics=physics)
        m = _zero_net(TensionNetwork(spec, _norm(spec), key=getkey()))
        got, want = m(0.0, state, p, ext), ref(0.0, state, p, ext)
        assert float(jnp.min(want.tension)) > 0.1
        np.testing.assert_allclose(np.asarray(got.on_drone), np.asarray(want.on_drone), rtol=1e-12,
                                   atol=1e-12)
        np.testing.assert_allclose(np.asarray(got.tension), np.asarray(want.tension), rtol=1e-12)
    # cable 0 slack (drone 10 cm inside its cable length, at rest relative to the load):
    # the spring–damper law gives 0, the smoothed hybrid ε·ln 2 with ε = 1 % of the force scale
    p_att, pdot = u.attachment_points(p, state.load)
    d = state.drones.pos[0] - p_att[0]
    slack = eqx.tree_at(lambda s: (s.drones.pos, s.drones.vel), state,
                        (state.drones.pos.at[0].set(p_att[0] + 0.9 * d),
                         state.drones.vel.at[0].set(pdot[0])))
    assert float(u.ElasticCable()(0.0, slack, p, ext).tension[0]) == 0.0
    eps = 0.01 * float(m.norm.force_scale)
    assert float(m(0.0, slack, p, ext).tension[0]) == pytest.approx(eps * np.log(2), rel=1e-12)


def test_rigid_hybrid_keeps_the_constraint_with_a_correction(getkey):
    """The learned correction enters the rigid solve as a known force, so the cable
    length constraint's second derivative (with Baumgarte terms) still vanishes."""
    p = u.presets.seed()
    spec = ModelSpec(output="structured", physics="rigid", final_init=1.0)
    m = TensionNetwork(spec, _norm(spec), key=getkey())
    state, _ = _moving_state(p, getkey())
    system = u.SlungLoadSystem(params=p, cable=m, inputs=u.ConstantInputs(
        thrust=jnp.full(3, 7.0), moment=jnp.zeros((3, 3))))
    _, _, cf, acc = u.forces_and_accelerations(0.0, state, system)
    p_att, pdot = u.attachment_points(p, state.load)
    from udeslung.system.kinematics import attachment_acceleration

    pdd = attachment_acceleration(p, state.load, acc.load_acc, acc.load_alpha)
    d, dd = state.drones.pos - p_att, state.drones.vel - pdot
    phi = 0.5 * (jnp.sum(d * d, -1) - p.cable_length**2)
    res = (jnp.sum(d * (acc.drone_acc - pdd), -1) + jnp.sum(dd * dd, -1)
           + 2 * spec.rigid_alpha * jnp.sum(d * dd, -1) + spec.rigid_alpha**2 * phi)
    assert float(jnp.max(jnp.abs(res))) < 1e-10
    assert float(jnp.max(jnp.abs(cf.on_drone - cf.tension[:, None] * (-d / jnp.linalg.norm(
        d, axis=-1, keepdims=True))))) > 1e-3  # the correction is really there


def test_free_relative_acceleration_is_independent_of_the_cables(getkey):
    """Non-circular input: the cable-free relative acceleration equals the body
    accelerations computed with zero cable force (Newton–Euler), rotated to the load
    frame."""
    p = u.presets.seed()
    state, ext = _moving_state(p, getkey())
    r, v, a = relative_motion(p, state, ext)
    acc = u.system.kinematics.body_accelerations(p, state.drones, state.load, ext)
    from udeslung.system.kinematics import attachment_acceleration

    pdd = attachment_acceleration(p, state.load, acc.load_acc, acc.load_alpha)
    rot = state.load.rot
    np.testing.assert_allclose(np.asarray(a), np.asarray((acc.drone_acc - pdd) @ rot), rtol=1e-12,
                               atol=1e-12)
    p_att, _ = u.attachment_points(p, state.load)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(r), axis=-1),
                               np.linalg.norm(np.asarray(state.drones.pos - p_att), axis=-1), rtol=1e-14)


def test_normalisation_floors_constant_components():
    x = np.random.default_rng(0).normal(size=(100, 9))
    x[:, 2] = 0.8  # constant vertical relative position
    n = fit_normalisation(x, 1.0, True, False)
    assert float(n.scale[2]) >= 0.1 * np.sqrt(np.mean(np.sum(x[:, :3] ** 2, -1)) / 3) - 1e-12
    np.testing.assert_allclose(np.asarray(n.mean), x.mean(0))


def test_save_load_round_trip_is_exact(tmp_path, getkey):
    p = u.presets.seed()
    spec = ModelSpec(kind="massive", output="structured", physics="elastic", width=7, depth=2)
    norm = Normalisation(mean=jax.random.normal(getkey(), (11,)), scale=jnp.linspace(0.5, 2.0, 11),
                         force_scale=jnp.asarray(0.9))
    m = TensionNetwork(spec, norm, key=getkey())
    path = save_model(tmp_path / "m", m, n=3)
    m2, header = load_model(path)
    assert header["n"] == 3 and m2.spec == spec
    for a, b in zip(jax.tree_util.tree_leaves(m), jax.tree_util.tree_leaves(m2), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    state, ext = _moving_state(p, getkey())
    np.testing.assert_array_equal(np.asarray(m(0.0, state, p, ext).on_drone),
                                  np.asarray(m2(0.0, state, p, ext).on_drone))


def test_load_rejects_other_version_corruption_and_nan(tmp_path, getkey):
    m = TensionNetwork(ModelSpec(), _norm(ModelSpec()), key=getkey())
    path = save_model(tmp_path / "m", m, n=3)
    header = json.loads(Path(path).read_text())
    with open(path, "w") as f:
        json.dump({**header, "version": 99}, f)
    with pytest.raises(ModelFileError, match="format version 99"):
        load_model(path)
    with open(path, "w") as f:
        json.dump(header, f)
    w = tmp_path / "m.eqx"
    raw = bytearray(w.read_bytes())
    raw[-3] ^= 0xFF
    w.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match="checksum mismatch"):
        load_model(path)
    bad = eqx.tree_at(lambda mm: mm.mlp.layers[0].bias, m, jnp.full(20, jnp.nan))
    p2 = save_model(tmp_path / "nan", bad, n=3)
    with pytest.raises(ModelFileError, match="NaN"):
        load_model(p2)
    with pytest.raises(ModelFileError, match="not found"):
        load_model(tmp_path / "missing")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(ModelFileError, match="not valid JSON"):
        load_model(tmp_path / "junk.json")


def test_config_validation_and_overrides(tmp_path):
    base = {"data": {"train": ["a.npz"]}}
    cfg = config_from_dict(base, base_dir=str(tmp_path))
    assert cfg.train == (os.path.join(str(tmp_path), "a.npz"),)
    assert cfg.solver.method == "rk4"
    with pytest.raises(ValueError, match="unknown key"):
        config_from_dict({**base, "trainig": {}})
    with pytest.raises(ValueError, match=r"training: unknown key\(s\) \['iters'\]"):
        config_from_dict({**base, "training": {"iters": 3}})
    with pytest.raises(ValueError, match="training.mode"):
        config_from_dict({**base, "training": {"mode": "magic"}})
    with pytest.raises(ValueError, match="model.output: physics="):
        config_from_dict({**base, "model": {"physics": "rigid"}})  # needs structured output
    with pytest.raises(ValueError, match="optimizer.learning_rate"):
        config_from_dict({**base, "optimizer": {"learning_rate": -1.0}})
    with pytest.raises(ValueError, match="config solver.dt: must be a finite number > 0 s"):
        config_from_dict({**base, "solver": {"method": "rk4", "dt": -0.1}})
    d = apply_overrides(base, ["training.iterations=7", "model.physics=elastic", "model.output=structured"])
    cfg = config_from_dict(d)
    assert cfg.training.iterations == 7 and cfg.model.physics == "elastic"
    assert config_from_dict(cfg.to_dict()) == cfg


def test_data_windows_match_the_record(getkey):
    p = u.presets.seed()
    s0, inp, _ = u.hover(p, elastic=True)
    ts = jnp.linspace(0.0, 0.2, 11)
    sol = u.simulate(u.SlungLoadSystem(params=p, cable=u.ElasticCable(), inputs=inp), s0, ts)
    ds = dataset_from_solution(sol, p, "test")
    from udeslung.ude import make_windows

    w = make_windows([ds], 4, 2)
    assert w.size == 4 and w.ts.shape == (4, 5)
    np.testing.assert_array_equal(np.asarray(w.target.drones.pos[1]), ds.drone_pos[2:7])
    th, _ = jax.tree_util.tree_map(lambda x: x[1], w.inputs)(ts[3], None, p)
    np.testing.assert_allclose(np.asarray(th), ds.thrust[3], rtol=1e-12)
