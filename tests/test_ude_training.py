"""UDE training: gradients through the solver, loss decrease, checkpoints and resume
(in process and across SIGINT/SIGKILL of the CLI), failure reports, bad input."""

import dataclasses
import json
import logging
import os
import re
import signal
import subprocess
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _checks import assert_matches_central_differences

import udeslung as u
from udeslung.data.dataset import DatasetError, dataset_from_solution, make_meta, save_dataset
from udeslung.errors import ConfigError
from udeslung.ude import (
    LossStatic,
    config_from_dict,
    fit_channel_scales,
    make_samples,
    make_windows,
    split,
    train,
    trajectory_loss,
)
from udeslung.ude.checkpoint import load_checkpoint, read_header, save_checkpoint
from udeslung.ude.data import check_compatible
from udeslung.ude.training import Trainer, TrainingError, build_model


class _Wiggle(u.AbstractInputs):
    """Hover thrust with small sinusoidal thrust and moment perturbations."""

    thrust: jax.Array
    phase: jax.Array

    def __call__(self, t, state, params):
        th = self.thrust * (1 + 0.05 * jnp.sin(8 * t + self.phase))
        m = 0.05 * jnp.stack([jnp.sin(6 * t + self.phase), jnp.cos(7 * t + self.phase),
                              0 * self.phase], -1)
        return th, m


def _record(phase, duration=0.3, samples=7):
    p = u.presets.seed()
    s0, inp, _ = u.hover(p, elastic=True)
    inputs = _Wiggle(thrust=jnp.asarray(inp.thrust), phase=jnp.arange(3.0) + phase)
    system = u.SlungLoadSystem(params=p, cable=u.ElasticCable(), inputs=inputs)
    sol = u.simulate(system, s0, jnp.linspace(0.0, duration, samples),
                     u.SolverConfig(method="tsit5", rtol=1e-10, atol=1e-12))
    sol.raise_if_failed()
    return dataset_from_solution(sol, p, "test_ude_training")


@pytest.fixture(scope="module")
def records():
    return [_record(0.0), _record(1.0)]


def _cfg(path="x.npz", **training):
    tr = {"mode": "ude", "iterations": 12, "horizons": [0.1], "stride": 0.5, "checkpoint_every": 4,
          "validation": 0.0, **training}
    return config_from_dict({
        "seed": 3, "data": {"train": [path]},
        "model": {"width": 6, "final_init": 0.1},
        "training": tr,
        "optimizer": {"learning_rate": 0.01, "schedule": "cosine"},
        "solver": {"method": "rk4", "dt": 0.025},
    })


def test_trajectory_loss_gradient_matches_finite_differences(records, getkey):
    """Reverse mode through diffrax (recursive checkpointing) vs central differences
    of the same discrete loss, float64, along two random directions: relative
    agreement better than 1e-6."""
    cfg = _cfg()
    model = build_model(cfg, records, getkey())
    params, static_model = split(model)
    samples = make_samples(records)
    static = LossStatic(model=static_model, solver=cfg.solver,
                        scales=fit_channel_scales(samples.state), substeps=2)
    batch = make_windows(records, 3, 3)
    assert_matches_central_differences(trajectory_loss, params, (static, batch), [getkey(), getkey()],
                                       min_norm=1e-6)


def test_training_lowers_the_loss_and_resume_is_bit_identical(records, tmp_path):
    """A tiny 6-wide network from a random start: 12 Adam iterations on a decaying
    learning rate lower the UDE loss by at least 5× (the descent is smooth, about 26×
    whatever the CPU or XLA's optimisation level; a constant rate of twice the size
    overshoots into a chaotic regime where the final loss depends on round-off). A run
    stopped after 6 iterations (as SIGINT does) and resumed from its checkpoint ends
    with bit-identical parameters and history."""
    cfg = _cfg()
    full = train(cfg, records, run_dir=str(tmp_path / "a"))
    losses = [h["loss"] for h in full.history]
    assert len(losses) == 12 and losses[-1] < losses[0] / 5, losses
    calls = {"k": 0}

    def stop():
        calls["k"] += 1
        return calls["k"] == 6

    part = Trainer(cfg, records, run_dir=str(tmp_path / "b"), should_stop=stop).run()
    assert part.interrupted and part.iterations == 6
    assert read_header(str(tmp_path / "b" / "checkpoint.ckpt"))[0]["next_iteration"] == 6
    resumed = Trainer(cfg, records, run_dir=str(tmp_path / "b")).run(resume=True)
    assert [h["loss"] for h in resumed.history] == losses
    for a, b in zip(jax.tree_util.tree_leaves(full.model), jax.tree_util.tree_leaves(resumed.model),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_lbfgs_stage_compiles_one_step(records, caplog):
    """L-BFGS compiles one program per curriculum stage, the loss and its gradient
    (its line search runs on the host and calls it; optax's zoom search would trace
    more copies). optax initialises L-BFGS's counters weak-typed and its first update
    returns them strongly typed; `init_opt_state` casts them once, so there is no
    second compile either. L-BFGS lowers the loss."""
    cfg = config_from_dict({
        "seed": 3, "data": {"train": ["x.npz"]}, "model": {"width": 6, "final_init": 0.1},
        "training": {"mode": "ude", "iterations": 4, "horizons": [0.1], "stride": 0.5,
                     "checkpoint_every": 4, "validation": 0.0},
        "optimizer": {"name": "lbfgs"}, "solver": {"method": "rk4", "dt": 0.025},
    })
    caplog.set_level(logging.WARNING, logger="jax")
    jax.config.update("jax_log_compiles", True)  # global: the stages compile on worker threads
    try:
        res = train(cfg, records)
    finally:
        jax.config.update("jax_log_compiles", False)
    compiled = [r.getMessage().split(" with ")[0] for r in caplog.records
                if r.getMessage().startswith("Compiling jit(_ude")]
    assert compiled == ["Compiling jit(_ude_value_grad)"], compiled
    losses = [h["loss"] for h in res.history]
    assert len(losses) == 4 and losses[-1] < losses[0], losses


def test_failed_solve_names_the_batch_member_and_skip_policy(records, tmp_path):
    """A record whose drone body rates are absurd (1e100 rad/s) overflows in the solve
    (the attitude blows up within one step): the run stops
    naming the member and record and keeps the last checkpoint; with
    `on_failure = "skip"` that member is dropped and training continues on the rest."""
    bad = dataclasses.replace(records[1], drone_omega=np.full_like(records[1].drone_omega, 1e100),
                              source="bad.npz")
    with pytest.raises(TrainingError, match=r"iteration 0: solve failed.*member\(s\) 5 \(record 1 'bad.npz'"):
        train(_cfg(), [records[0], bad], run_dir=str(tmp_path / "stop"))
    msgs = []
    res = train(_cfg(on_failure="skip", iterations=3), [records[0], bad], progress=msgs.append)
    assert res.iterations == 3 and np.isfinite(res.final_loss)
    assert any("skipping failed batch member(s) 5 (record 1" in m for m in msgs), msgs


def test_an_update_to_non_finite_parameters_stops_training(records, tmp_path, monkeypatch):
    # the last iteration's update is followed by no loss that would show it: the save
    # before the checkpoint checks the parameters themselves
    import optax

    import udeslung.ude.training as training

    monkeypatch.setattr(training, "_optimizer", lambda section, steps: optax.scale(float("nan")))
    with pytest.raises(TrainingError, match=r"iteration 0: the update made the parameters non-finite"):
        train(_cfg(mode="direct", iterations=1, checkpoint_every=1), records, run_dir=str(tmp_path / "r"))
    assert not os.path.exists(tmp_path / "r" / "model.eqx")


def test_progress_states_the_rate_the_time_so_far_and_the_time_to_go(records, tmp_path):
    said = []
    res = train(_cfg(mode="direct", iterations=4, checkpoint_every=4), records, progress=said.append,
                progress_every=2)
    # the result saves itself: it knows its drone count
    from udeslung.ude import load_model, save_model

    assert load_model(save_model(tmp_path / "m", res))[1]["n"] == res.n == 3
    with pytest.raises(ConfigError, match="n .the number of drones"):
        save_model(tmp_path / "bare", res.model)
    lines = [m for m in said if m.startswith("iteration ")]
    assert len(lines) == 2, said
    head = r"^iteration {}/4 \[direct\] loss \S+  \([0-9.]+ s/it, \d+ s elapsed"
    assert re.search(head.format(2) + r", about \d+ s to go\)$", lines[0]), lines[0]
    assert re.search(head.format(4) + r"\)$", lines[1]), lines[1]


def test_nan_in_data_or_parameters_is_a_clear_error(records, tmp_path):
    with pytest.raises(DatasetError, match="array 'thrust' has a non-finite value"):
        dataclasses.replace(records[0], thrust=np.where(np.arange(7)[:, None] == 2, np.nan,
                                                        records[0].thrust))
    cfg = _cfg(mode="direct", iterations=2, checkpoint_every=1)
    run = str(tmp_path / "r")
    train(cfg, records, run_dir=run)
    path = os.path.join(run, "checkpoint.ckpt")
    header, payload = read_header(path)
    from udeslung.ude.training import make_optimizer

    model = build_model(cfg, records, jax.random.PRNGKey(0))
    opt = make_optimizer(cfg, 2)
    _, (m, st, key, best) = load_checkpoint(path, (model, opt.init(split(model)[0]), jax.random.PRNGKey(0),
                                                   model))
    m = eqx.tree_at(lambda x: x.mlp.layers[0].weight, m, m.mlp.layers[0].weight.at[0, 0].set(jnp.nan))
    header = {k: v for k, v in header.items() if k not in ("version", "sha256")}
    save_checkpoint(path, (m, st, key, best), {**header, "next_iteration": 1})
    with pytest.raises(ValueError, match="model parameters: contain NaN"):
        Trainer(cfg, records, run_dir=run).run(resume=True)


def test_dataset_with_other_n_is_rejected():
    p4 = u.presets.ring(4)
    s, inp, _ = u.hover(p4)
    T = 3
    rep = lambda x: np.repeat(np.asarray(x)[None], T, 0)
    ds = u.data.dataset.Dataset(
        t=np.arange(T, dtype=float), **{f"drone_{k}": rep(getattr(s.drones, k)) for k in
                                         ("pos", "vel", "quat", "omega")},
        **{f"load_{k}": rep(getattr(s.load, k)) for k in ("pos", "vel", "quat", "omega")},
        thrust=rep(inp.thrust), moment=rep(inp.moment), tension_drone=None, tension_load=None,
        meta=make_meta(p4, "test"))
    with pytest.raises(ValueError, match="dataset has n=4 drones but the model was trained for n=3"):
        check_compatible([ds], 3)


def _cli(*args, env):
    code = "import sys; from udeslung.cli import main; sys.exit(main())"
    return subprocess.Popen([sys.executable, "-c", code, *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc, timeout):
    """Wait for `proc`, closing its pipes: `(returncode, stdout, stderr)`."""
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _wait_checkpoint(path, at_least, proc, timeout=240):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if os.path.exists(path):
            try:
                if read_header(path)[0]["next_iteration"] >= at_least:
                    return
            except Exception:  # noqa: BLE001 - mid-rename; retry
                pass
        assert proc.poll() is None, _finish(proc, 10)
        time.sleep(0.02)
    raise AssertionError("no checkpoint appeared")


@pytest.mark.slow
def test_cli_sigint_and_sigkill_then_resume_is_bit_identical(records, tmp_path):
    """`udeslung train` (direct mode, checkpoint every iteration) interrupted by
    SIGINT (exit 130, checkpoint saved), resumed, killed by SIGKILL, resumed again:
    its final checkpoint payload (model, optimiser state, key) and loss history are
    bit-identical to an uninterrupted run's. `udeslung evaluate` then works on it."""
    data = tmp_path / "rec.npz"
    save_dataset(data, records[0])
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(f"""seed = 1
[data]
train = ["{data}"]
[model]
width = 8
[training]
mode = "direct"
iterations = 600
checkpoint_every = 1
validation = 0.0
[optimizer]
learning_rate = 0.01
""")
    env = {**os.environ, "UDESLUNG_CACHE": str(tmp_path / "cache"), "JAX_PLATFORMS": "cpu"}
    a, b = tmp_path / "a", tmp_path / "b"
    pa = _cli("--quiet", "train", str(cfg), "--out", str(a), "--format", "png", env=env)
    rc, _, err = _finish(pa, 400)
    assert rc == 0, err
    ck = str(b / "checkpoint.ckpt")
    pb = _cli("train", str(cfg), "--out", str(b), env=env)
    _wait_checkpoint(ck, 20, pb)
    pb.send_signal(signal.SIGINT)
    out, err = pb.communicate(timeout=120)
    assert pb.returncode == 130, err
    assert "interrupted: checkpoint saved" in err
    k1 = read_header(ck)[0]["next_iteration"]
    assert 20 <= k1 < 450
    pb = _cli("train", str(cfg), "--out", str(b), "--resume", env=env)
    _wait_checkpoint(ck, k1 + 100, pb)
    pb.send_signal(signal.SIGKILL)
    _finish(pb, 60)
    assert read_header(ck)[0]["next_iteration"] < 600
    pb = _cli("--quiet", "train", str(cfg), "--out", str(b), "--resume", "--format", "png", env=env)
    rc, _, err = _finish(pb, 400)
    assert rc == 0, err
    ha, xa = read_header(str(a / "checkpoint.ckpt"))
    hb, xb = read_header(ck)
    assert xa == xb
    assert ha["history"] == hb["history"] and len(ha["history"]) == 600
    ma, mb = (json.loads((d / "metrics.json").read_text()) for d in (a, b))
    assert ma["seed"] == mb["seed"] == 1 and ma["final_loss"] == mb["final_loss"]
    assert ma["tension_drone_rel_rmse"] < 0.2
    pe = _cli("--quiet", "evaluate", str(a), "--data", str(data), "--horizon", "0.1",
              "--out", str(tmp_path / "e.json"), env=env)
    rc, _, err = _finish(pe, 300)
    assert rc == 0, err
    e = json.loads((tmp_path / "e.json").read_text())
    assert e["horizon_s"] == 0.1 and e["load_position_rmse_m"] >= 0
    pe = _cli("train", str(cfg), "--out", str(a), env=env)
    rc, _, err = _finish(pe, 120)
    assert rc == 2 and "already holds a run" in err


def test_minimal_correction_penalty(records, getkey):
    """`loss.correction_weight`: the UDE loss gains λ · mean(z²) of the hybrid's
    learned outputs at the recorded states; zero for a zero correction, validated."""
    from udeslung.ude import zero_correction
    from udeslung.ude.data import Samples
    from udeslung.ude.losses import correction_penalty, penalised_loss

    cfg = config_from_dict({"data": {"train": ["x.npz"]}, "loss": {"correction_weight": 0.5},
                            "model": {"output": "structured", "physics": "elastic", "final_init": 1.0}})
    assert config_from_dict(cfg.to_dict()) == cfg
    model = build_model(cfg, records, getkey())
    s = make_samples(records)
    samples = Samples(t=s.t, state=s.state, thrust=s.thrust, moment=s.moment, params=s.params,
                      tension_drone=None, tension_load=None)
    for m, positive in ((model, True), (zero_correction(model), False)):
        params, static_model = split(m)
        static = LossStatic(model=static_model, solver=cfg.solver,
                            scales=fit_channel_scales(s.state), penalty_samples=samples, penalty_weight=0.5)
        pen = float(correction_penalty(params, static))
        z = jax.vmap(lambda st, th, mo, p, m=m: m.raw_outputs(p, st, u.external_wrenches(p, st, th, mo)))(
            s.state, s.thrust, s.moment, s.params)
        np.testing.assert_allclose(pen, float(jnp.mean(z**2)), rtol=1e-14)
        assert (pen > 1e-3) if positive else (pen == 0.0)
        np.testing.assert_allclose(float(penalised_loss(1.0, params, static)), 1.0 + 0.5 * pen, rtol=1e-14)
    with pytest.raises(ValueError, match="loss.correction_weight: must be a finite number >= 0"):
        config_from_dict({"data": {"train": ["x.npz"]}, "loss": {"correction_weight": -1.0}})
    with pytest.raises(ValueError, match="loss.correction_weight: penalises a hybrid's learned correction"):
        config_from_dict({"data": {"train": ["x.npz"]}, "loss": {"correction_weight": 0.1}})
