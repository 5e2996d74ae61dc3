"""The dataset format: exact round trip, and one clear message per class of bad file."""

import json
import zipfile

import numpy as np
import pytest

from udeslung import presets
from udeslung.control.flatness import generate_dataset
from udeslung.control.trajectories import Circle
from udeslung.data.dataset import REQUIRED, Dataset, DatasetError, load_dataset, save_dataset


@pytest.fixture(scope="module")
def generated():
    return generate_dataset(presets.seed(), Circle(radius=2.0, speed=5.0), np.arange(6) * 0.1)


def _arrays(ds: Dataset) -> dict:
    out = {k: getattr(ds, k) for k in REQUIRED + ("tension_drone", "tension_load")}
    out.update(ds.extras)
    out["params"] = np.array(json.dumps(ds.meta))
    return out


def test_round_trip_is_exact(generated, tmp_path):
    path = tmp_path / "new" / "folder" / "d.npz"  # missing folders are created
    save_dataset(path, generated)
    back = load_dataset(path)
    for k in REQUIRED + ("tension_drone", "tension_load"):
        a, b = getattr(generated, k), getattr(back, k)
        assert a.dtype == b.dtype == np.float64 and a.shape == b.shape
        assert np.array_equal(a, b), k
    assert back.meta == generated.meta
    assert sorted(back.extras) == sorted(generated.extras)
    for k, v in generated.extras.items():
        assert np.array_equal(v, back.extras[k]), k
    assert back.meta["generator"] == "udeslung.control.flatness.generate_dataset"
    assert back.meta["settings"]["trajectory"]["type"] == "Circle"
    assert back.system_params().n == 3
    np.testing.assert_array_equal(np.asarray(back.system_params().attach), np.asarray(presets.seed().attach))


def _bad(tmp_path, arrays, **savez_kw):
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays, **savez_kw)
    with pytest.raises(DatasetError) as e:
        load_dataset(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"dataset {path}: ")
    return msg


def _with(arrays, **changes):
    out = dict(arrays)
    for k, v in changes.items():
        if v is None:
            out.pop(k)
        else:
            out[k] = v
    return out


def _meta(arrays, **changes):
    meta = json.loads(str(arrays["params"]))
    for k, v in changes.items():
        if k == "params_fields":
            meta["params"].update(v)
        elif v is None:
            meta.pop(k)
        else:
            meta[k] = v
    return _with(arrays, params=np.array(json.dumps(meta)))


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(DatasetError, match="file not found"):
        load_dataset(tmp_path / "nope.npz")
    text = tmp_path / "text.npz"
    text.write_text("t,x\n0,1\n")
    with pytest.raises(DatasetError, match="not a readable .npz file"):
        load_dataset(text)
    npy = tmp_path / "one.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros(3))
    with pytest.raises(DatasetError, match="not a readable .npz file"):
        load_dataset(npy)
    broken = tmp_path / "broken.npz"
    with zipfile.ZipFile(broken, "w") as z:
        z.writestr("t.npy", b"garbage")
    with pytest.raises(DatasetError, match="array 't' is not a .npy array"):
        load_dataset(broken)


@pytest.mark.parametrize(
    "change, pattern",
    [
        (dict(drone_pos=None), "missing array 'drone_pos'"),
        (dict(moment=None), "missing array 'moment'"),
        (dict(params=None), "missing array 'params'"),
        (dict(tension_load=None), "'tension_drone' and 'tension_load' must be given together"),
        (dict(params=np.array("{not json")), "'params' is not valid JSON"),
        (dict(params=np.array(3.0)), "array 'params' must be a 0-d string"),
        (dict(params=np.array(json.dumps([1, 2]))), "'params' JSON must be an object"),
    ],
)
def test_missing_arrays_and_bad_params(generated, tmp_path, change, pattern):
    msg = _bad(tmp_path, _with(_arrays(generated), **change))
    assert pattern in msg


def test_bad_metadata(generated, tmp_path):
    a = _arrays(generated)
    assert "format_version is 99" in _bad(tmp_path, _meta(a, format_version=99))
    assert "format_version is None" in _bad(tmp_path, _meta(a, format_version=None))
    msg = _bad(tmp_path, _meta(a, params_fields={"drone_mass": -1.0}))
    assert "'params' are invalid" in msg and "SystemParams.drone_mass" in msg
    msg = _bad(tmp_path, _meta(a, params_fields={"colour": 1}))
    assert "'params' are invalid" in msg and "unknown field" in msg
    ring = presets.ring(4).to_dict()
    assert "'params' describe n=4 drones but the arrays have n=3" in _bad(
        tmp_path, _meta(a, params_fields=ring))


def test_bad_shapes_dtypes_values(generated, tmp_path):
    a = _arrays(generated)
    T = a["t"].shape[0]
    msg = _bad(tmp_path, _with(a, drone_vel=a["drone_vel"][..., :2]))
    assert "array 'drone_vel' has shape (6, 3, 2)" in msg
    assert "array 'load_pos' has shape (5, 3)" in _bad(tmp_path, _with(a, load_pos=a["load_pos"][:-1]))
    assert "array 'thrust' must be a floating-point array, got dtype int64" in _bad(
        tmp_path, _with(a, thrust=np.ones((T, 3), dtype=np.int64)))
    assert "array 'moment' must be a floating-point array" in _bad(
        tmp_path, _with(a, moment=np.full((T, 3, 3), "x")))
    assert "array 't' must have shape (T,) with T >= 2" in _bad(
        tmp_path, {k: v[:1] if k != "params" else v for k, v in a.items()})
    nan = a["load_omega"].copy()
    nan[2, 1] = np.nan
    assert "array 'load_omega' has a non-finite value (NaN or inf) at index (2, 1)" in _bad(
        tmp_path, _with(a, load_omega=nan))
    inf = a["tension_drone"].copy()
    inf[0, 0, 0] = np.inf
    assert "array 'tension_drone' has a non-finite value" in _bad(tmp_path, _with(a, tension_drone=inf))
    t = a["t"].copy()
    t[3] = t[2]
    assert "array 't' must be strictly increasing; t[2]" in _bad(tmp_path, _with(a, t=t))
    q = a["drone_quat"].copy()
    q[1, 2] *= 1.01
    assert "array 'drone_quat' must hold unit quaternions" in _bad(tmp_path, _with(a, drone_quat=q))
    q = a["load_quat"] * 0.5
    assert "array 'load_quat' must hold unit quaternions" in _bad(tmp_path, _with(a, load_quat=q))
    obj = np.empty(T, dtype=object)
    obj[:] = [{"a": 1}] * T
    assert "array 'notes' cannot be read without pickle" in _bad(tmp_path, _with(a, notes=obj),
                                                                 allow_pickle=True)
    assert "extra array 'label' must be numeric" in _bad(tmp_path, _with(a, label=np.array(["a"] * T)))


def test_dataset_constructor_validates(generated):
    kw = {k: getattr(generated, k) for k in REQUIRED + ("tension_drone", "tension_load")}
    with pytest.raises(DatasetError, match="array 'drone_omega' has shape"):
        Dataset(**{**kw, "drone_omega": kw["drone_omega"][:, :2]}, meta=generated.meta)
    with pytest.raises(DatasetError, match="'params' JSON must be an object"):
        Dataset(**kw, meta={"format_version": 1})


def test_cli_simulate_replays_a_generated_dataset(tmp_path):
    """`udeslung simulate --data FILE --cable-model rigid` replays the dataset's inputs
    (cubic interpolation of dt = 0.1 s samples) from its first state."""
    from udeslung.cli import main

    data, out = tmp_path / "circle.npz", tmp_path / "replay.npz"
    assert main(["--quiet", "generate", "circle", "--duration", "0.5", "--out", str(data)]) == 0
    argv = ["--quiet", "simulate", "--data", str(data), "--cable-model", "rigid", "--out", str(out)]
    assert main(argv) == 0
    ds, sim = load_dataset(data), load_dataset(out)
    np.testing.assert_array_equal(sim.t, ds.t)
    np.testing.assert_array_equal(sim.load_pos[0], ds.load_pos[0])
    err = sim.meta["settings"]["load_position_error_m"]["max"]
    assert err == pytest.approx(float(np.max(np.linalg.norm(sim.load_pos - ds.load_pos, axis=-1))))
    assert err < 0.01  # interpolated inputs: the error is the interpolation's, not the model's


def test_a_solutions_quaternions_are_written_normalised():
    import equinox as eqx
    import jax.numpy as jnp

    from udeslung.cables import RigidCable
    from udeslung.data.dataset import dataset_from_solution
    from udeslung.dynamics import SlungLoadSystem
    from udeslung.scenarios import hover
    from udeslung.solve.simulate import simulate
    from udeslung.solve.solvers import SolverConfig

    p = presets.seed()
    state, inputs, _ = hover(p)
    system = SlungLoadSystem(params=p, cable=RigidCable(), inputs=inputs)
    sol = simulate(system, state, jnp.linspace(0.0, 0.1, 6), SolverConfig(method="rk4", dt=0.01))
    # a solver's truncation error takes the norm off 1; the attitude is the normalised one's
    off = eqx.tree_at(lambda s: (s.states.drones.quat, s.states.load.quat), sol,
                      (1.001 * sol.states.drones.quat, 0.999 * sol.states.load.quat))
    ds = dataset_from_solution(off, p, "test")
    np.testing.assert_allclose(ds.drone_quat, np.asarray(sol.states.drones.quat), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(ds.load_quat, np.asarray(sol.states.load.quat), rtol=1e-15, atol=1e-15)
