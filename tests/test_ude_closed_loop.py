"""Closed-loop rollouts: the record's controller in the UDE rollout (`data.inputs =
"controller"`). Independent check: a closed-loop record made with a known cable model
is reproduced by rolling that same model out with the record's controller (the
closed loop forgives the interpolated reference), while replaying its recorded
thrusts open loop drifts."""

import jax
import numpy as np
import pytest

import udeslung as u
from udeslung.cables import ElasticCable
from udeslung.control.trajectories import Circle
from udeslung.data.dataset import load_dataset, save_dataset
from udeslung.solve.solvers import SolverConfig
from udeslung.studies.sweep import closed_loop_record
from udeslung.ude import config_from_dict
from udeslung.ude.data import has_controller, make_windows
from udeslung.ude.evaluation import evaluate_model, rollout_windows

DT = 0.02


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    ts = np.arange(0.0, 2.0 + 0.5 * DT, DT)
    ds = closed_loop_record(u.presets.seed(), Circle(radius=2.0, speed=5.0), ts, ElasticCable())
    path = tmp_path_factory.mktemp("cl") / "closed_loop.npz"
    save_dataset(path, ds)
    return load_dataset(path)  # through the file format: what a user's run sees


def _errors(ds, inputs):
    w = make_windows([ds], None, None, inputs=inputs)
    pred, ok = rollout_windows(ElasticCable(), w, SolverConfig(method="rk4", dt=0.01), 2)
    assert bool(np.all(ok))
    return np.linalg.norm(np.asarray(pred.load.pos) - np.asarray(w.target.load.pos), axis=-1)


@pytest.mark.slow
def test_controller_rollout_reproduces_a_closed_loop_record(record):
    assert has_controller(record)
    closed = _errors(record, "controller")
    opened = _errors(record, "recorded")
    # measured: 3.4e-5 m closed loop vs 0.13 m open loop over 2 s (seed preset, 50 Hz record)
    assert closed.max() < 2e-4
    assert opened.max() > 100 * closed.max()
    m = evaluate_model(ElasticCable(), [record], SolverConfig(method="rk4", dt=0.01), inputs="controller")
    assert m["inputs"] == "controller" and m["load_position_rmse_m"] < 2e-4


@pytest.mark.slow
def test_controller_windows_batch_under_vmap(record):
    """Short closed-loop windows from every sample batch like open-loop ones: same
    shapes, the gains broadcast per window, one rollout per window."""
    w = make_windows([record], 10, 5, inputs="controller")
    assert w.inputs.gains.kx.shape == (w.size, record.n)
    pred, ok = rollout_windows(ElasticCable(), w, SolverConfig(method="rk4", dt=0.01), 2)
    assert bool(np.all(ok))
    err = np.abs(np.asarray(pred.drones.pos) - np.asarray(w.target.drones.pos))
    assert err.max() < 1e-4
    assert jax.tree_util.tree_structure(w.inputs) == jax.tree_util.tree_structure(w.take([0, 1]).inputs)


def test_records_without_a_controller_are_rejected_by_name(tmp_path):
    from udeslung.control.flatness import generate_dataset

    ds = generate_dataset(u.presets.seed(), Circle(radius=2.0, speed=5.0), np.arange(0.0, 0.2, DT))
    assert not has_controller(ds)
    msg = r"data.inputs 'controller': record 0 .*does not carry its controller"
    with pytest.raises(ValueError, match=msg):
        make_windows([ds], 5, 5, inputs="controller")
    with pytest.raises(ValueError, match=r"data.inputs: expected one of"):
        make_windows([ds], 5, 5, inputs="closed")


def test_config_validates_data_inputs():
    cfg = config_from_dict({"data": {"train": ["a.npz"], "inputs": "controller"}})
    assert cfg.inputs == "controller" and cfg.to_dict()["data"]["inputs"] == "controller"
    assert config_from_dict({"data": {"train": ["a.npz"]}}).inputs == "recorded"
    with pytest.raises(ValueError, match=r"config data.inputs: expected one of \('recorded', 'controller'\)"):
        config_from_dict({"data": {"train": ["a.npz"], "inputs": "open"}})
    with pytest.raises(ValueError, match=r"config data: unknown key\(s\) \['input'\]"):
        config_from_dict({"data": {"train": ["a.npz"], "input": "controller"}})
    with pytest.raises(ValueError, match=r"config top level: unknown key\(s\) \['extra'\]"):
        config_from_dict({"data": {"train": ["a.npz"]}, "extra": 1})


@pytest.mark.parametrize("case", ["shape", "nan", "text", "gain", "missing gain"])
def test_malformed_controller_arrays_are_one_line_naming_the_array(record, case, tmp_path):
    import dataclasses

    from udeslung.errors import DataError

    extras, settings = dict(record.extras), dict(record.meta["settings"])
    gains = dict(settings["controller_gains"])
    if case == "shape":
        extras["reference_rot"] = extras["reference_rot"][..., 0]  # (T, n, 3): the first column only
        want = r"reference_rot: expected shape \(\d+, 3, 3, 3\).*got \(\d+, 3, 3\)"
    elif case == "nan":
        pos = np.array(extras["reference_pos"])
        pos[7, 1, 2] = np.nan
        extras["reference_pos"] = pos
        want = r"reference_pos: non-finite values at sample 7 \(t = 0\.14 s\)"
    elif case == "text":
        extras["reference_thrust"] = np.full(extras["reference_thrust"].shape, "1.5")
        want = r"reference_thrust: expected numbers, got dtype <U3"
    elif case == "gain":
        gains["kx"] = [-1.0, 2.0, 2.0]
        want = r"controller_gains: ControllerGains.kx: every gain must be finite and > 0"
    else:
        del gains["komega"]
        want = r"controller_gains: expected keys kx, kv, kr, komega, missing komega"
    settings["controller_gains"] = gains
    bad = dataclasses.replace(record, extras=extras, meta={**record.meta, "settings": settings})
    assert has_controller(bad)
    with pytest.raises(DataError, match=want) as e:
        make_windows([bad], None, None, inputs="controller")
    assert len(str(e.value).splitlines()) == 1 and str(e.value).startswith(record.source)
