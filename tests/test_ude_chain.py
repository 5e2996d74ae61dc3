"""The `physics="chain"` hybrid: a tension network on a cable model with its own state
(beads on rigid links). Limit case against `RigidChainCable`, validation, rollout
evaluation on a spring-bead truth record, gradients against finite differences,
save/load."""

import dataclasses
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _checks import assert_matches_central_differences

import udeslung as u
from udeslung.cables import RigidChainCable
from udeslung.solve.solvers import SolverConfig
from udeslung.studies.sweep import closed_loop_dataset
from udeslung.ude import (
    ModelSpec,
    Normalisation,
    TensionNetwork,
    config_from_dict,
    load_model,
    save_model,
    split,
    zero_correction,
)
from udeslung.ude.data import make_samples, make_windows
from udeslung.ude.evaluation import evaluate_model, record_forces, trajectory_errors
from udeslung.ude.losses import LossStatic, fit_channel_scales, trajectory_loss

SPEC = ModelSpec(kind="massive", output="structured", physics="chain", beads=2, width=6)


def _net(spec, key, zero=False):
    m = TensionNetwork(spec, Normalisation.identity(spec.in_size, 1.5), key=key)
    return zero_correction(m) if zero else m


@pytest.fixture(scope="module")
def record():
    """A 0.6 s closed-loop spring-bead (LumpedCable, 2 beads) record with 0.1 kg cables."""
    from udeslung.control.trajectories import Circle

    return closed_loop_dataset(u.presets.seed(), Circle(radius=1.5, speed=3.0), np.arange(0.0, 0.61, 0.02),
                               cable_mass=0.1)


def _state(p, m, key):
    drones = u.BodyState.at_rest(jnp.asarray(p.attach) + jnp.array([[0.1, 0.0, 0.99], [0.0, 0.1, 0.99],
                                                                     [-0.1, 0.05, 0.99]]))
    load = eqx.tree_at(lambda b: b.vel, u.BodyState.at_rest(jnp.zeros(3)), jnp.array([0.2, -0.1, 0.05]))
    cable = m.init_state(p, drones, load)
    cable = eqx.tree_at(lambda c: c.vel, cable, cable.vel + 0.1 * jax.random.normal(key, cable.vel.shape))
    return u.SystemState(drones=drones, load=load, cable=cable)


def test_zero_correction_chain_hybrid_is_the_link_chain(getkey):
    p = u.presets.seed(cable_mass=0.1)
    m = _net(SPEC, getkey(), zero=True)
    assert m.spec.stateful and not ModelSpec(kind="massive", output="structured", physics="rigid").stateful
    state = _state(p, m, getkey())
    ext = u.external_wrenches(p, state, jnp.full(3, 7.0), jnp.zeros((3, 3)))
    got, want = m(0.0, state, p, ext), RigidChainCable(beads=2)(0.0, state, p, ext)
    assert eqx.tree_equal(got, want, rtol=1e-13, atol=1e-13)
    assert got.state_dot is not None and float(jnp.max(jnp.abs(got.on_drone + got.on_load))) > 0.5
    # with a correction the chain is still solved exactly: on_drone − c_d is the link force
    m1 = _net(dataclass_replace(SPEC, final_init=1.0), getkey())
    assert float(jnp.max(jnp.abs(m1(0.0, state, p, ext).on_drone - got.on_drone))) > 1e-4


def test_chain_spec_and_config_validation():
    with pytest.raises(ValueError, match="model.kind: physics='chain'"):
        ModelSpec(output="structured", physics="chain")
    with pytest.raises(ValueError, match="model.beads"):
        ModelSpec(kind="massive", output="structured", physics="chain", beads=0)
    with pytest.raises(ValueError, match="model.min_bead_mass"):
        ModelSpec(kind="massive", output="structured", physics="chain", min_bead_mass=0.0)
    base = {"data": {"train": ["a.npz"]},
            "model": {"kind": "massive", "output": "structured", "physics": "chain"}}
    assert config_from_dict(base).model.stateful
    for mode in ("direct", "direct+ude"):  # the beads start on their static shape: labels can be fitted
        assert config_from_dict({**base, "training": {"mode": mode}}).training.mode == mode
    with pytest.raises(ValueError, match="model.cable_start: expected one of"):
        ModelSpec(kind="massive", output="structured", physics="chain", cable_start="bent")


@pytest.mark.slow
def test_link_chain_prior_reproduces_a_spring_bead_record(record, getkey):
    """Independent check: the truth is the spring-bead simulator at 1 ms; the chain
    prior with the same beads, rolled out at 10 ms with the record's controller,
    stays within a millimetre and its end forces along its own rollout within 1 %
    (measured 0.3 mm, 0.2 %)."""
    m = _net(SPEC, getkey(), zero=True)
    inertia = float(record.meta["settings"]["min_bead_mass"])
    assert 0.1 / 2 > inertia  # the record's beads are not floored: true inertia
    solver = SolverConfig(method="rk4", dt=0.01)
    ev = evaluate_model(m, [record], solver, inputs="controller")
    assert ev["tensions_along"] == "rollout"
    assert ev["load_position_rmse_m"] < 1e-3 and ev["drone_position_rmse_m"] < 1e-3
    assert ev["tension_drone_rel_rmse"] < 1e-2 and ev["tension_load_rel_rmse"] < 1e-2
    # the two ends really differ by the cable's weight and momentum
    _, _, _, pred, w = trajectory_errors(m, record, solver, None, "controller")
    fd, fl = record_forces(m, record, w, pred)
    assert np.all(np.isfinite(fd)) and fd.shape == record.tension_drone.shape
    gap = np.linalg.norm(fd, axis=-1) - np.linalg.norm(fl, axis=-1)
    assert np.min(gap) > 0.5 * 0.1 * 9.81
    # the massless elastic physics model is far off on the same record
    base = evaluate_model(u.ElasticCable(), [record], solver, inputs="controller")
    assert base["load_position_rmse_m"] > 10 * ev["load_position_rmse_m"]


@pytest.mark.slow
def test_chain_loss_gradient_matches_finite_differences(record, getkey):
    m = _net(dataclass_replace(SPEC, final_init=0.3), getkey())
    params, static_model = split(m)
    samples = make_samples([record])
    static = LossStatic(model=static_model, solver=SolverConfig(method="rk4", dt=0.02),
                        scales=fit_channel_scales(samples.state), substeps=1)
    batch = make_windows([record], 6, 6, inputs="controller")
    assert_matches_central_differences(trajectory_loss, params, (static, batch), [getkey(), getkey()])


def dataclass_replace(spec, **kw):
    import dataclasses

    return dataclasses.replace(spec, **kw)


def test_chain_model_save_load_round_trip(tmp_path, getkey):
    m = _net(dataclass_replace(SPEC, beads=3, min_bead_mass=0.02, final_init=0.5), getkey())
    m2, _ = load_model(save_model(tmp_path / "chain", m, n=3))
    assert m2.spec == m.spec and m2.spec.beads == 3
    p = u.presets.seed(cable_mass=0.1)
    state = _state(p, m, getkey())
    ext = u.external_wrenches(p, state, jnp.full(3, 7.0), jnp.zeros((3, 3)))
    assert eqx.tree_equal(m(0.0, state, p, ext), m2(0.0, state, p, ext))


def test_the_bead_count_is_chosen_by_convergence_on_the_data():
    """Truth: a 16-bead chain of 0.2 kg cables swinging under wiggling moments, recorded
    with its cable shape. The physics chain's error falls with beads; the count chosen is
    the fewest within `rtol` of the most beads' error in every figure (each floored at
    1 % of the one-bead error), and a heavy swinging cable needs more than one bead."""
    import jax.numpy as jnp

    from udeslung.cables.lumped import bead_nodes
    from udeslung.data.dataset import dataset_from_solution
    from udeslung.scenarios import hanging_chains
    from udeslung.ude import converged_beads

    class Wiggle(u.AbstractInputs):
        thrust: jnp.ndarray

        def __call__(self, t, state, params):
            m = 0.02 * jnp.stack([jnp.sin(9 * t + jnp.arange(3.0)), jnp.cos(7 * t + jnp.arange(3.0)),
                                  jnp.zeros(3)], -1)
            return self.thrust, m

    p = u.presets.seed(cable_mass=0.2)
    state, hold = hanging_chains(p, 16)
    truth = u.RigidChainCable(beads=16, min_bead_mass=1e-4)
    system = u.SlungLoadSystem(params=p, cable=truth, inputs=Wiggle(thrust=hold.thrust))
    sol = u.simulate(system, state, jnp.linspace(0.0, 1.0, 101), u.SolverConfig(method="rk4", dt=1e-3))
    sol.raise_if_failed()
    ds = dataset_from_solution(sol, p, "test_ude_chain")
    pos, vel = jax.vmap(lambda d, lo, c: bead_nodes(p, d, lo, c))(sol.states.drones, sol.states.load,
                                                                  sol.states.cable)
    ds = dataclasses.replace(ds, cable_pos=np.asarray(pos), cable_vel=np.asarray(vel))
    cands = (1, 2, 4, 8, 16)
    got = converged_beads([ds], u.SolverConfig(method="rk4", dt=0.01), 0.5, candidates=cands, rtol=0.5)
    errs = got["errors"]
    keys = ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
            "tension_load_rel_rmse")
    assert all(errs[c]["failed"] == 0 for c in cands)
    assert errs[1]["tension_load_rel_rmse"] > 2 * errs[16]["tension_load_rel_rmse"], errs
    bound = {k: 1.5 * max(errs[16][k], 0.01 * errs[1][k]) for k in keys}
    n = got["beads"]
    assert n > 1 and all(errs[n][k] <= bound[k] for k in keys), (n, errs)
    for c in cands:
        if c < n:
            assert any(errs[c][k] > bound[k] for k in keys), (c, errs)


def test_model_beads_auto_or_a_list_is_chosen_on_the_training_records(record, tmp_path):
    from udeslung.ude import Trainer, converged_beads
    from udeslung.ude.training import BEAD_SELECTION

    with pytest.raises(ValueError, match="model.beads: 'auto' .* applies to physics = 'chain'"):
        ModelSpec(kind="massive", output="structured", physics="rigid", beads="auto")
    with pytest.raises(ValueError, match="model.beads"):
        ModelSpec(kind="massive", output="structured", physics="chain", beads=[1, 0])
    with pytest.raises(ValueError, match="chosen on the data first"):
        ModelSpec(kind="massive", output="structured", physics="chain", beads="auto").prior()
    d = {"model": {"kind": "massive", "output": "structured", "physics": "chain", "beads": [1, 2],
                   "width": 4},
         "training": {"mode": "direct", "iterations": 2, "validation": 0.0, "horizons": [0.2]},
         "solver": {"method": "rk4", "dt": 0.02}}
    cfg = config_from_dict(d)
    assert cfg.model.beads == (1, 2) and cfg.to_dict()["model"]["beads"] == [1, 2]
    said = []
    trainer = Trainer(cfg, [record], run_dir=str(tmp_path / "run"), progress=said.append)
    want = converged_beads([record], cfg.solver, 0.2, candidates=(1, 2))["beads"]
    assert trainer.cfg.model.beads == want and isinstance(want, int)
    result = trainer.run()
    save_model(str(tmp_path / "model"), result)
    assert result.model.spec.beads == want and load_model(str(tmp_path / "model"))[0].spec.beads == want
    table = json.loads((tmp_path / "run" / BEAD_SELECTION).read_text())
    assert table["beads"] == want and set(table["errors"]) == {"1", "2"}
    assert any(f"beads: {want} (the fewest within 25% of" in m for m in said), said
