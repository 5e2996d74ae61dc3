"""The training protocol on records with heavy cables: the chain's static shape and
recorded cable shapes as window starts, the prior's scales, the end-force term, model
selection that never ends worse than the physics prior, the held-out split in time,
direct training of a chain hybrid."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables.catenary import solve_catenary
from udeslung.cables.chain import resample_nodes, static_chain_state, static_links
from udeslung.cables.lumped import segment_rest, straight_chain
from udeslung.studies.sweep import closed_loop_dataset
from udeslung.ude import config_from_dict, split
from udeslung.ude.training import Trainer, split_in_time


@pytest.mark.parametrize("end", [(0.5, 0.0, 0.2), (0.3, 0.2, 0.1), (0.7, 0.0, 0.45)])
def test_static_links_is_the_discrete_chains_equilibrium_and_tends_to_the_catenary(end):
    """Links at their lengths exactly, the far end reached, the end forces summing to the
    chain's weight; as the beads multiply, the end forces tend to the inextensible
    catenary's (2-bead error about 15 %, 30 beads under 1 %)."""
    a, b = jnp.array([0.0, 0.0, 1.0]), jnp.asarray(end)
    mass, g = 0.2, 9.81
    cat = solve_catenary(a, b, 1.0, mass, 1e9, g)
    errors = []
    for beads in (2, 8, 30):
        rest = segment_rest(jnp.array([1.0]), beads)[0]
        pos, t, ok = static_links(a, b, rest, jnp.full(beads, mass / beads * g))
        assert bool(ok)
        nodes = np.concatenate([np.asarray(a)[None], np.asarray(pos), np.asarray(b)[None]])
        lengths = np.linalg.norm(np.diff(nodes, axis=0), axis=1)
        np.testing.assert_allclose(lengths, np.asarray(rest), atol=1e-12)
        on_drone, on_attach = np.asarray(t[0]), -np.asarray(t[-1])
        np.testing.assert_allclose(on_drone + on_attach, [0.0, 0.0, -mass * g], atol=1e-12)
        errors.append(np.linalg.norm(on_drone - np.asarray(cat.force_on_a)) / np.linalg.norm(cat.force_on_a))
    assert errors[0] > 0.03 and errors[-1] < 0.01 and errors[0] > errors[1] > errors[2], errors


def test_no_static_shape_falls_back_to_the_straight_line():
    """A chord longer than the cable has no hanging shape: `ok` is False and the model's
    start is the straight line."""
    p = u.presets.seed(cable_mass=0.1)
    load = u.BodyState.at_rest(jnp.zeros(3))
    far = u.BodyState.at_rest(jnp.asarray(p.attach) + jnp.array([[0.0, 0.0, 1.5]]))
    rest = segment_rest(jnp.array([1.0]), 3)[0]
    _, _, ok = static_links(far.pos[0], jnp.asarray(p.attach)[0], rest, jnp.full(3, 0.1))
    assert not bool(ok)
    got = static_chain_state(p, far, load, 3, p.cable_mass / 3)
    np.testing.assert_allclose(np.asarray(got.pos), np.asarray(straight_chain(p, far, load, 3).pos))


def test_resampling_a_recorded_shape_to_the_beads():
    """Nodes on the straight line resample to the straight chain; K = N − 1 … many nodes
    of a curved shape give beads on that polyline."""
    p = u.presets.seed(cable_mass=0.1)
    drones = u.BodyState.at_rest(jnp.asarray(p.attach) + jnp.array([[0.3, 0.0, 0.9]] * 3))
    load = u.BodyState.at_rest(jnp.zeros(3))
    line = straight_chain(p, drones, load, 14)  # 14 nodes at (k + ½)/14 are not the format's k/15
    frac = jnp.arange(1, 15) / 15
    a, b = drones.pos, jnp.asarray(p.attach)
    nodes = a[:, None] + frac[None, :, None] * (b - a)[:, None]
    got = resample_nodes(p, drones, load, nodes, jnp.zeros_like(nodes), 4)
    np.testing.assert_allclose(np.asarray(got.pos), np.asarray(straight_chain(p, drones, load, 4).pos),
                               atol=1e-12)
    assert line.pos.shape == (3, 14, 3)


@pytest.fixture(scope="module")
def records():
    """Closed-loop spring-bead truth records with 0.15 kg cables (the truth is not the model)."""
    from udeslung.control.trajectories import Circle, Hover

    p = u.presets.seed()
    ts = np.arange(0.0, 1.01, 0.02)
    return [closed_loop_dataset(p, Circle(radius=1.0, speed=2.0), ts, cable_mass=0.15),
            closed_loop_dataset(p, Hover(), ts, cable_mass=0.15)]


def _cfg(**over):
    d = {"seed": 0, "data": {"train": ["x.npz"], "inputs": "controller"},
         "model": {"kind": "massive", "output": "structured", "physics": "chain", "beads": 2, "width": 6,
                   "final_init": 0.0, "min_bead_mass": 0.005},
         "training": {"mode": "ude", "iterations": 4, "horizons": [0.2], "validate_every": 2,
                      "checkpoint_every": 4, "validation": 0.2},
         "optimizer": {"learning_rate": 0.01}, "solver": {"method": "rk4", "dt": 0.01}}
    for k, v in over.items():
        d[k] = {**d.get(k, {}), **v}
    return config_from_dict(d)


def test_the_prior_scores_one_and_a_harmful_step_is_not_kept(records):
    """`loss.scale = "prior"` (the hybrid default): where no floor binds, the prior alone
    scores exactly 1 on the windows the scales come from (with the default floors, at
    most 1). A learning rate far too large makes every iterate worse; the selected model
    is then the prior itself (correction zero), and its score is the prior's: never worse
    than the start, by construction."""
    tiny = {c: 1e-12 for c in ("load_pos", "load_vel", "load_quat", "load_omega", "drone_pos", "drone_vel",
                               "drone_quat", "drone_omega", "force")}
    exact = Trainer(_cfg(training={"validation": 0.0, "iterations": 1}, loss={"floors": tiny}), records).run()
    assert exact.selection["prior"] == pytest.approx(1.0, abs=1e-12)
    cfg = _cfg(training={"validation": 0.0}, optimizer={"learning_rate": 3.0, "schedule": "constant"})
    res = Trainer(cfg, records).run()
    sel = res.selection
    assert sel["prior"] <= 1.0 + 1e-12 and sel["initial"] == pytest.approx(sel["prior"], rel=1e-12)
    assert sel["on"].startswith("the training windows")
    later = [v for k, v in sel["scores"].items() if k != "0"]
    assert later and min(later) > sel["prior"], sel
    assert sel["best_iteration"] == 0 and sel["best"] == sel["prior"]
    for leaf in jax.tree_util.tree_leaves(split(res.model)[0]):
        np.testing.assert_array_equal(np.asarray(leaf), 0.0)
    last = Trainer(_cfg(training={"validation": 0.0, "select_best": False},
                        optimizer={"learning_rate": 3.0, "schedule": "constant"}), records).run()
    assert any(np.any(np.asarray(x) != 0) for x in jax.tree_util.tree_leaves(split(last.model)[0]))


def test_held_out_tail_end_forces_and_resume(records, tmp_path):
    """The last 20 % of every record is held out (the parts share the cut sample); the
    end forces join the loss as two groups; a stopped and resumed run selects the same
    model, bit for bit."""
    head, tail = split_in_time(records, 0.2)
    assert head[0].t[-1] == tail[0].t[0] == pytest.approx(0.8)
    cfg = _cfg(optimizer={"learning_rate": 0.003})
    trainer = Trainer(cfg, records, run_dir=str(tmp_path / "a"))
    assert trainer.forces and [d.t.shape[0] for d in trainer.validation] == [11, 11]
    full = trainer.run()
    assert {"force_drone", "force_load"} <= set(trainer.scales.scales)
    assert full.selection["best"] <= full.selection["prior"]
    calls = {"k": 0}

    def stop():
        calls["k"] += 1
        return calls["k"] == 3

    part = Trainer(cfg, records, run_dir=str(tmp_path / "b"), should_stop=stop).run()
    assert part.interrupted
    resumed = Trainer(cfg, records, run_dir=str(tmp_path / "b")).run(resume=True)
    assert resumed.selection == full.selection
    for a, b in zip(jax.tree_util.tree_leaves(full.model), jax.tree_util.tree_leaves(resumed.model),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_direct_training_of_a_chain_hybrid(records):
    """Direct training fits a chain hybrid's end forces at the recorded states, its beads
    on their static shape: the tension loss falls below the prior's."""
    cfg = _cfg(training={"mode": "direct", "iterations": 30, "validate_every": 10},
               optimizer={"learning_rate": 0.01})
    res = Trainer(cfg, records).run()
    losses = [h["loss"] for h in res.history]
    assert losses[-1] < 0.8 * losses[0]
    assert res.selection["best"] <= res.selection["prior"]


def test_full_horizon_needs_records_of_one_length(records):
    cfg = _cfg(training={"horizons": ["full"], "validation": 0.0})
    short = records[1].slice(0, 31)
    with pytest.raises(ValueError, match="'full' means whole records, but the records have 2 different"):
        Trainer(cfg, [records[0], short]).run()


def test_loss_section_validation(records):
    for key, value, match in (("scale", "median", "loss.scale: expected one of"),
                              ("weights", {"load_spin": 1.0}, "loss.weights: unknown channel"),
                              ("floors", {"load_pos": 0.0}, "loss.floors.load_pos: must be"),
                              ("force_weight", -1.0, "loss.force_weight: must be")):
        with pytest.raises(ValueError, match=match):
            _cfg(loss={key: value})
    with pytest.raises(ValueError, match="training.validation: must be"):
        _cfg(training={"validation": 0.7})
    with pytest.raises(ValueError, match="data.cable_shape: expected one of"):
        _cfg(data={"cable_shape": "guess"})
    with pytest.raises(ValueError, match="loss.scale: 'prior' needs a hybrid"):
        Trainer(_cfg(model={"physics": "none", "output": "vector"}, loss={"scale": "prior"}), records)


def test_bead_corrections_act_on_the_cables_own_dynamics(tmp_path):
    """`model.bead_correction`: with the correction zero the hybrid is the link chain
    exactly; a non-zero bead network changes the beads' accelerations (the cable's own
    dynamics) and, through the link solve, the end forces; the model saves and loads."""
    import equinox as eqx

    from udeslung.cables import RigidChainCable
    from udeslung.ude import ModelSpec, Normalisation, TensionNetwork, load_model, save_model, zero_correction
    from udeslung.ude.models import bead_features

    with pytest.raises(ValueError, match="model.bead_correction: acts on a chain's beads"):
        ModelSpec(kind="massive", output="structured", physics="rigid", bead_correction=True)
    spec = ModelSpec(kind="massive", output="structured", physics="chain", beads=3, width=5,
                     bead_correction=True, cable_start="static")
    net = TensionNetwork(spec, Normalisation.identity(spec.in_size, 1.5), key=jax.random.PRNGKey(0))
    p = u.presets.seed(cable_mass=0.15)
    drones = u.BodyState.at_rest(jnp.asarray(p.attach) + jnp.array([[0.2, 0.0, 0.95], [0.0, 0.2, 0.95],
                                                                     [-0.2, 0.1, 0.95]]))
    load = u.BodyState.at_rest(jnp.zeros(3))
    state = u.SystemState(drones=drones, load=load, cable=net.init_state(p, drones, load))
    assert bead_features(p, state).shape == (3, 3, 11)
    ext = u.external_wrenches(p, state, jnp.full(3, 8.0), jnp.zeros((3, 3)))
    chain = RigidChainCable(beads=3, start="static")(0.0, state, p, ext)
    zero = zero_correction(net)(0.0, state, p, ext)
    for a, b in ((zero.on_drone, chain.on_drone), (zero.on_load, chain.on_load),
                 (zero.state_dot.vel, chain.state_dot.vel)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
    bumped = eqx.tree_at(lambda m: m.bead_mlp.layers[-1].bias, zero_correction(net),
                         jnp.array([0.0, 0.0, 0.5]))
    out = bumped(0.0, state, p, ext)
    assert np.max(np.abs(np.asarray(out.state_dot.vel - chain.state_dot.vel))) > 1e-3
    assert np.max(np.abs(np.asarray(out.on_drone - chain.on_drone))) > 1e-4
    save_model(str(tmp_path / "model"), bumped, 3)
    back, _ = load_model(str(tmp_path))
    np.testing.assert_array_equal(np.asarray(back.bead_mlp.layers[-1].bias), [0.0, 0.0, 0.5])
