"""Importing external records: resampling, SLERP, the differentiator, frame/unit
conversions, the CSV layout, NPZ/HDF5 key mappings, and the worked example of
docs/import.md (run exactly as written)."""

import json
import os
import re
import shlex

import h5py
import numpy as np
import pytest
import scipy.interpolate
import scipy.signal
from scipy.spatial.transform import Rotation, Slerp

import udeslung as u
from udeslung.cli import main
from udeslung.data.dataset import load_dataset
from udeslung.data.importing import (
    ImportOptions,
    column_names,
    convert_frames,
    import_record,
    load_params_file,
    omega_from_quats,
    parse_mapping,
    resample_cubic,
    resample_linear,
    slerp,
    smooth_derivative,
)
from udeslung.system.rotations import quat_to_rot, rot_to_quat, rpy_to_rot

DOC = os.path.join(os.path.dirname(__file__), "..", "docs", "import.md")
M = np.array([[0.0, 1, 0], [1, 0, 0], [0, 0, -1]])
B = np.diag([1.0, -1, -1])


def random_rotations(rng, shape):
    q = rng.normal(size=(*shape, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


# --- signal processing -------------------------------------------------------------


def test_cubic_matches_scipy_not_a_knot_on_nonuniform_knots():
    rng = np.random.default_rng(0)
    t = np.cumsum(rng.uniform(0.01, 0.05, size=40))
    x = rng.normal(size=(40, 2, 3))
    tq = np.linspace(t[0], t[-1], 333)
    ref = scipy.interpolate.CubicSpline(t, x, bc_type="not-a-knot")(tq)
    np.testing.assert_allclose(resample_cubic(t, x, tq), ref, rtol=0, atol=1e-10)


def test_cubic_exact_for_cubics_and_linear_exact_for_lines():
    rng = np.random.default_rng(1)
    t = np.sort(rng.uniform(0, 2, size=12))
    tq = np.linspace(t[0], t[-1], 50)
    cubic = lambda s: 1.0 - 2.0 * s + 0.5 * s**2 + 0.3 * s**3
    np.testing.assert_allclose(resample_cubic(t, cubic(t), tq), cubic(tq), rtol=0, atol=1e-12)
    np.testing.assert_allclose(resample_linear(t, 3 * t - 1, tq), 3 * tq - 1, rtol=0, atol=1e-12)


def test_no_extrapolation():
    t = np.linspace(0, 1, 5)
    with pytest.raises(ValueError, match="extrapolate"):
        resample_linear(t, t, np.array([0.5, 1.1]))


def test_slerp_matches_scipy_and_ignores_quaternion_sign():
    rng = np.random.default_rng(2)
    t = np.cumsum(rng.uniform(0.05, 0.2, size=10))
    q = random_rotations(rng, (10,))
    # small steps, so that "the shorter way" is the same rotation path as scipy's
    q = np.asarray(rot_to_quat(np.asarray(quat_to_rot(q[:1])) @ np.asarray(
        rpy_to_rot(np.cumsum(rng.normal(scale=0.3, size=(10, 3)), axis=0)))))
    tq = np.linspace(t[0], t[-1], 77)
    ref = Slerp(t, Rotation.from_quat(q[:, [1, 2, 3, 0]]))(tq).as_matrix()
    flipped = q * np.where(rng.uniform(size=(10, 1)) < 0.5, -1.0, 1.0)
    for qq in (q, flipped):
        out = slerp(t, qq, tq)
        np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, atol=1e-14)
        np.testing.assert_allclose(np.asarray(quat_to_rot(out)), ref, atol=1e-12)


def test_smooth_derivative_is_savitzky_golay_on_uniform_grid():
    rng = np.random.default_rng(3)
    dt = 0.01
    t = np.arange(60) * dt
    x = np.sin(3 * t)[:, None] + 0.01 * rng.normal(size=(60, 2))
    for window, order in ((11, 3), (7, 2), (5, 1)):
        ref = scipy.signal.savgol_filter(x, window, order, deriv=1, delta=dt, axis=0, mode="interp")
        np.testing.assert_allclose(smooth_derivative(t, x, window, order), ref, rtol=0, atol=1e-9)


def test_smooth_derivative_exact_for_polynomials_on_nonuniform_stamps():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.005, 0.015, size=50))
    x = np.stack([2 * t**3 - t, 1 + t**2], -1)
    dx = np.stack([6 * t**2 - 1, 2 * t], -1)
    np.testing.assert_allclose(smooth_derivative(t, x, 11, 3), dx, rtol=0, atol=1e-9)


def test_omega_from_quats_constant_rate_rotation():
    axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    rate = 2.0  # rad/s about a fixed axis: Ω_body = rate * axis (axis fixed in both frames)
    t = np.arange(200) * 1e-3
    q0 = np.array([np.cos(0.4), np.sin(0.4), 0.0, 0.0])
    half = 0.5 * rate * t[:, None]
    q_axis = np.concatenate([np.cos(half), np.sin(half) * axis], -1)
    q = np.asarray(u.rotations.quat_mul(np.broadcast_to(q0, q_axis.shape), q_axis))
    np.testing.assert_allclose(omega_from_quats(t, q), np.broadcast_to(rate * axis, (200, 3)),
                               rtol=0, atol=1e-8)


# --- frames ------------------------------------------------------------------------


def test_ned_level_drone_facing_north_is_enu_yaw_90():
    q_ned = np.array([[1.0, 0, 0, 0]])  # FRD body aligned with NED: facing north, level
    q = convert_frames("drone_quat", q_ned, "ned", "frd")
    R = np.asarray(quat_to_rot(q))[0]
    np.testing.assert_allclose(R[:, 0], [0, 1, 0], atol=1e-15)  # forward → north (ENU y)
    np.testing.assert_allclose(R[:, 2], [0, 0, 1], atol=1e-15)  # body up → world up
    np.testing.assert_allclose(convert_frames("load_pos", np.array([[1.0, 2, 3]]), "ned", "frd"),
                               [[2.0, 1, -3]])


def test_frame_conversion_preserves_the_physical_angular_velocity():
    rng = np.random.default_rng(5)
    q_rec = random_rotations(rng, (20,))
    omega_body_rec = rng.normal(size=(20, 3))
    omega_world_rec = np.einsum("tij,tj->ti", np.asarray(quat_to_rot(q_rec)), omega_body_rec)
    for world, body in (("ned", "frd"), ("ned", "flu"), ("enu", "frd"), ("enu", "flu")):
        R = np.asarray(quat_to_rot(convert_frames("load_quat", q_rec, world, body)))
        om_b = convert_frames("load_omega", omega_body_rec, world, body, "body")
        om_w = convert_frames("load_omega", omega_world_rec, world, body, "world")
        np.testing.assert_allclose(np.einsum("tij,tj->ti", R, om_b), om_w, atol=1e-12)


# --- options and params files --------------------------------------------------------


@pytest.mark.parametrize("field, value, words", [
    ("dt", -0.1, "> 0"), ("dt", float("nan"), "> 0"), ("interp", "quadratic", "cubic"),
    ("window", 4, "odd"), ("window", 301, "[3, 201]"), ("order", 11, "[1, 10]"),
    ("world_frame", "nwu", "enu"), ("body_frame", "rfu", "flu"), ("omega_frame", "inertial", "body"),
    ("quat_order", "zyxw", "xyzw"), ("quat_tol", 0.5, "(0, 0.1]"), ("derive_velocities", "yes", "true"),
])
def test_import_options_validated(field, value, words):
    with pytest.raises(ValueError, match=re.escape(f"'{field}'")) as e:
        ImportOptions(**{field: value})
    assert words in str(e.value)


def test_params_files_toml_json_and_preset_overrides(tmp_path):
    seed = u.get_preset("seed")
    (tmp_path / "p.json").write_text(json.dumps(seed.to_dict()))
    p = load_params_file(tmp_path / "p.json")
    for k, v in seed.to_dict().items():
        np.testing.assert_array_equal(np.asarray(getattr(p, k)), np.asarray(v))
    (tmp_path / "p.toml").write_text('preset = "x500"\ncable_length = 2.0\nload_mass = 1.2\n')
    p = load_params_file(tmp_path / "p.toml")
    assert float(p.load_mass) == 1.2 and np.all(np.asarray(p.cable_length) == 2.0)
    np.testing.assert_array_equal(np.asarray(p.attach), np.asarray(u.get_preset("x500").attach))


# --- the worked example of docs/import.md ----------------------------------------------


def doc_blocks():
    with open(DOC, encoding="utf-8") as f:
        text = f.read()
    return re.findall(r"```(python|console)\n(.*?)```", text, re.S)


def test_docs_worked_example(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    blocks = doc_blocks()
    assert [k for k, _ in blocks] == ["python", "console", "python"]
    ns: dict = {}
    for kind, code in blocks:
        if kind == "python":
            exec(compile(code, DOC, "exec"), ns)
            continue
        commands = [ln[2:] for ln in code.splitlines() if ln.startswith("$ ")]
        assert commands
        for cmd in commands:
            argv = shlex.split(cmd)
            assert argv[0] == "udeslung"
            assert main(argv[1:]) == 0
    out = capsys.readouterr().out.split("\n")
    assert out[:3] == ["0.013 1.973 (197,)",
                       "['drone_vel', 'load_omega', 'load_vel']", "False"]
    ds, truth = ns["ds"], ns["truth"]
    # the derived drone velocities against a central difference of the analytic flight
    h = 1e-6
    vel = (truth(ds.t + h)["drone_pos"] - truth(ds.t - h)["drone_pos"]) / (2 * h)
    assert np.max(np.abs(ds.drone_vel - vel)) < 1e-4
    derived = ds.meta["settings"]["derived"]
    assert "Savitzky-Golay" in derived["load_vel"] and "window 11" in derived["load_vel"]
    assert ds.meta["settings"]["world_frame"] == "ned" and ds.meta["settings"]["body_frame"] == "frd"
    np.testing.assert_allclose(np.diff(ds.t), 0.01, atol=1e-12)


# --- CSV layout and NPZ/HDF5 mappings on one record -------------------------------------


def record(n=3, T=40, dt=0.02, seed=0):
    """A smooth synthetic record in udeslung's frames, with tensions."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * dt
    c = rng.normal(size=(4, n + 1, 3))
    wave = lambda k, i: np.sin(np.outer(t, c[k, i]) + c[(k + 1) % 4, i])
    bodies = []
    seed_attach = np.array([[-0.42, -0.27, 0.0], [0.48, -0.27, 0.0], [-0.06, 0.55, 0.0]])
    for i in range(n + 1):  # the load at 1 m, each drone 0.9 m above an attachment point of the seed preset
        rpy = 0.3 * wave(0, i)
        above = [0.0, 0.0, 1.0] if i == 0 else seed_attach[(i - 1) % 3] + [0.0, 0.0, 1.9]
        bodies.append(dict(pos=0.1 * wave(1, i) + above, vel=0.1 * wave(2, i),
                           quat=np.asarray(rot_to_quat(np.asarray(rpy_to_rot(rpy)))),
                           omega=wave(3, i), rpy=rpy))
    d = {"t": t}
    for k in ("pos", "vel", "quat", "omega", "rpy"):
        d[f"load_{k}"] = bodies[0][k]
        d[f"drone_{k}"] = np.stack([b[k] for b in bodies[1:]], 1)
    d["thrust"] = 5.0 + wave(0, 0)[:, :1] * np.arange(1, n + 1)
    d["moment"] = 0.01 * np.stack([wave(1, i) for i in range(1, n + 1)], 1)
    d["tension_drone"] = np.stack([wave(2, i) for i in range(n)], 1)
    d["tension_load"] = -d["tension_drone"]
    return d


def write_csv(path, d, columns, n):
    """The record `d` in the CSV layout (SI units), only `columns` (names of the layout)."""
    header, values = [], []
    for name in columns:
        if name == "t":
            header.append("t[s]")
            values.append(d["t"])
            continue
        m = re.match(r"^(load|drone(\d+))_(.+)$", name)
        if m:
            d_i = None if m.group(1) == "load" else int(m.group(2)) - 1
            sfx = m.group(3)
            kinds = {"x": ("pos", 0), "y": ("pos", 1), "z": ("pos", 2), "vx": ("vel", 0), "vy": ("vel", 1),
                     "vz": ("vel", 2), "qw": ("quat", 0), "qx": ("quat", 1), "qy": ("quat", 2),
                     "qz": ("quat", 3), "wx": ("omega", 0), "wy": ("omega", 1), "wz": ("omega", 2),
                     "roll": ("rpy", 0), "pitch": ("rpy", 1), "yaw": ("rpy", 2)}
            if sfx in kinds:
                kind, j = kinds[sfx]
                arr = d[f"load_{kind}"] if d_i is None else d[f"drone_{kind}"][:, d_i]
                unit = {"pos": "m", "vel": "m/s", "quat": None, "omega": "rad/s", "rpy": "deg"}[kind]
                values.append(np.degrees(arr[:, j]) if kind == "rpy" else arr[:, j])
            elif sfx == "thrust":
                values.append(d["thrust"][:, d_i])
                unit = "N"
            else:
                values.append(d["moment"][:, d_i, "xyz".index(sfx[1])])
                unit = "N m"
        else:
            m = re.match(r"^cable(\d+)_(drone|load)_f([xyz])$", name)
            values.append(d[f"tension_{m.group(2)}"][:, int(m.group(1)) - 1, "xyz".index(m.group(3))])
            unit = "N"
        header.append(name if unit is None else f"{name}[{unit}]")
    np.savetxt(path, np.stack(values, -1), delimiter=",", header=",".join(header), comments="",
               fmt="%.17g")


ARRAYS = ("load_pos", "load_vel", "load_quat", "load_omega", "drone_pos", "drone_vel", "drone_quat",
          "drone_omega", "thrust", "moment", "tension_drone", "tension_load")


def test_csv_with_every_column_round_trips_exactly(tmp_path):
    n = 3
    d = record(n)
    write_csv(tmp_path / "r.csv", d, column_names(n), n)
    ds = import_record("csv", tmp_path / "r.csv", u.get_preset("seed"))
    np.testing.assert_array_equal(ds.t, d["t"])
    for k in ARRAYS:
        np.testing.assert_allclose(getattr(ds, k), d[k], rtol=0, atol=1e-15, err_msg=k)
    assert ds.has_tensions and ds.meta["settings"]["derived"] == {}


def test_csv_split_over_files_resampled_onto_one_time_base(tmp_path):
    n = 3
    d = record(n, T=200, dt=0.005)
    names = column_names(n)
    inputs = [c for c in names if re.search(r"_(thrust|m[xyz])$", c)]
    mocap = ["t"] + [c for c in names if c != "t" and c not in inputs and not c.startswith("cable")]
    write_csv(tmp_path / "mocap.csv", d, mocap, n)
    sub = {k: v[::4] for k, v in d.items()}  # 50 Hz log, every 4th sample
    write_csv(tmp_path / "log.csv", sub, ["t"] + inputs, n)
    opts = ImportOptions(interp="cubic")
    ds = import_record("csv", [tmp_path / "mocap.csv", tmp_path / "log.csv"], u.get_preset("seed"), opts)
    keep = d["t"] <= sub["t"][-1] + 1e-12
    np.testing.assert_array_equal(ds.t, d["t"][keep])  # the first source's timestamps
    np.testing.assert_allclose(ds.load_pos, d["load_pos"][keep], atol=1e-15)
    np.testing.assert_allclose(ds.thrust, d["thrust"][keep], atol=2e-5)  # spline of a 50 Hz sine
    assert not ds.has_tensions


def test_npz_and_hdf5_with_mapping_convert_units_order_frames(tmp_path):
    n = 3
    d = record(n, T=60, dt=0.01)
    src = {"mocap_t": d["t"] * 1000.0, "imu_t": d["t"][::2]}  # ms; s at half the rate
    src["load_p_mm"] = (d["load_pos"] @ M.T) * 1000.0
    src["load_v"] = d["load_vel"] @ M.T
    to_ned = lambda q: np.asarray(rot_to_quat(M @ np.asarray(quat_to_rot(q)) @ B))
    src["load_q_xyzw"] = to_ned(d["load_quat"])[..., [1, 2, 3, 0]]
    R_load = np.asarray(quat_to_rot(d["load_quat"]))
    world_omega = np.einsum("tij,tj->ti", R_load, d["load_omega"])  # world-frame angular velocity
    src["load_w_world_deg"] = np.degrees(world_omega @ M.T)[::2]
    for i in range(n):
        src[f"uav{i}_p"] = d["drone_pos"][:, i] @ M.T
        src[f"uav{i}_v"] = (d["drone_vel"][:, i] @ M.T) * 1000.0
        src[f"uav{i}_q"] = to_ned(d["drone_quat"][:, i])
    src["gyro"] = d["drone_omega"] @ B
    src["thrust"] = d["thrust"]
    src["moment_nmm"] = (d["moment"] @ B) * 1000.0
    np.savez(tmp_path / "rec.npz", **src)
    mapping = {
        "load_pos": {"key": "load_p_mm", "time": "mocap_t", "time_unit": "ms", "unit": "mm"},
        "load_vel": {"key": "load_v", "time": "mocap_t", "time_unit": "ms"},
        "load_quat": {"key": "load_q_xyzw", "time": "mocap_t", "time_unit": "ms", "order": "xyzw"},
        "load_omega": {"key": "load_w_world_deg", "time": "imu_t", "unit": "deg/s", "frame": "world"},
        "drone_pos": {"keys": [f"uav{i}_p" for i in range(n)], "time": "mocap_t", "time_unit": "ms"},
        "drone_vel": {"keys": [f"uav{i}_v" for i in range(n)], "time": ["mocap_t"] * n,
                      "time_unit": "ms", "unit": "mm/s"},
        "drone_quat": {"keys": [f"uav{i}_q" for i in range(n)], "time": "mocap_t", "time_unit": "ms"},
        "drone_omega": {"key": "gyro", "time": "mocap_t", "time_unit": "ms"},
        "thrust": {"key": "thrust", "time": "mocap_t", "time_unit": "ms"},
        "moment": {"key": "moment_nmm", "time": "mocap_t", "time_unit": "ms", "unit": "N mm"},
    }
    toml = "".join(f"[{a}]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in spec.items())
                   for a, spec in mapping.items())
    (tmp_path / "map.toml").write_text(toml)
    assert len(parse_mapping(tmp_path / "map.toml")) == len(mapping)
    opts = ImportOptions(world_frame="ned", interp="linear")
    ds = import_record("npz", tmp_path / "rec.npz", u.get_preset("seed"), opts, mapping=tmp_path / "map.toml")
    # the time base: the mocap stamps inside the IMU's span [0, 0.58] s
    keep = d["t"] <= d["t"][::2][-1] + 1e-12
    np.testing.assert_allclose(ds.t, d["t"][keep], atol=1e-15)
    for k in ("load_pos", "load_vel", "load_quat", "drone_pos", "drone_vel", "drone_quat", "drone_omega",
              "thrust", "moment"):
        ref = d[k][keep]
        got = getattr(ds, k)
        if k.endswith("_quat"):
            got = got * np.sign(np.sum(got * ref, axis=-1, keepdims=True))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12, err_msg=k)
    # world-frame omega at 50 Hz, to the body frame, linearly resampled to 100 Hz: exact on
    # the common stamps, O(h²) between them
    err = np.abs(ds.load_omega - d["load_omega"][keep])
    assert np.max(err[::2]) < 1e-12 and np.max(err) < 5e-3
    assert not ds.has_tensions

    with h5py.File(tmp_path / "rec.h5", "w") as f:
        for k, v in src.items():
            f.create_dataset(f"log/{k}", data=v)
    h5map = {a: {**spec, **({"keys": [f"/log/{s}" for s in spec["keys"]]} if "keys" in spec else
                            {"key": f"log/{spec['key']}"}),
                 "time": ([f"log/{s}" for s in spec["time"]] if isinstance(spec["time"], list)
                          else f"log/{spec['time']}")}
             for a, spec in mapping.items()}
    ds5 = import_record("hdf5", tmp_path / "rec.h5", u.get_preset("seed"), opts, mapping=h5map)
    for k in ("t",) + ARRAYS[:10]:
        np.testing.assert_array_equal(getattr(ds5, k), getattr(ds, k), err_msg=k)


def test_cli_import_writes_a_loadable_dataset(tmp_path, capsys):
    n = 3
    d = record(n)
    write_csv(tmp_path / "r.csv", d, column_names(n), n)
    (tmp_path / "p.toml").write_text('preset = "seed"\n')
    out = tmp_path / "new" / "folder" / "r.npz"  # made, as by every command that writes
    rc = main(["import", "csv", str(tmp_path / "r.csv"), "--params", str(tmp_path / "p.toml"),
               "--out", str(out), "--dt", "0.01", "--interp", "linear"])
    assert rc == 0
    assert "wrote" in capsys.readouterr().err
    ds = load_dataset(out)
    assert ds.t.shape == (79,) and ds.has_tensions
    np.testing.assert_allclose(ds.t[1] - ds.t[0], 0.01, atol=1e-15)
    assert ds.meta["settings"]["interpolation"] == {"vectors": "linear", "quaternions": "slerp"}


def test_csv_attitudes_as_roll_pitch_yaw_in_degrees(tmp_path):
    n = 3
    d = record(n)
    write_csv(tmp_path / "r.csv", d, column_names(n, attitude="rpy"), n)
    assert "load_roll[deg]" in (tmp_path / "r.csv").read_text().splitlines()[0]
    ds = import_record("csv", tmp_path / "r.csv", u.get_preset("seed"))
    for k in ("load_quat", "drone_quat"):
        R, ref = np.asarray(quat_to_rot(getattr(ds, k))), np.asarray(quat_to_rot(d[k]))
        np.testing.assert_allclose(R, ref, rtol=0, atol=1e-13, err_msg=k)


def test_mapping_rpy_order_in_degrees(tmp_path):
    n = 3
    d = record(n)
    src = {"t": d["t"], "att_deg": np.degrees(d["drone_rpy"]), "q": d["load_quat"]}
    for k in ("load_pos", "load_vel", "load_omega", "drone_pos", "drone_vel", "drone_omega", "thrust",
              "moment"):
        src[k] = d[k]
    np.savez(tmp_path / "r.npz", **src)
    mapping = {k: {"key": k, "time": "t"} for k in src if k not in ("t", "att_deg", "q")}
    mapping["drone_quat"] = {"key": "att_deg", "time": "t", "order": "rpy", "unit": "deg"}
    mapping["load_quat"] = {"key": "q", "time": "t"}
    ds = import_record("npz", tmp_path / "r.npz", u.get_preset("seed"), mapping=mapping)
    R, ref = np.asarray(quat_to_rot(ds.drone_quat)), np.asarray(quat_to_rot(d["drone_quat"]))
    np.testing.assert_allclose(R, ref, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match=r"\[drone_quat\].*unit \[mm\] is not a unit of angle"):
        parse_mapping({"drone_quat": {"key": "att_deg", "time": "t", "order": "rpy", "unit": "mm"}})


def test_csv_drones_in_separate_files_at_different_rates(tmp_path):
    n = 3
    d = record(n, T=100, dt=0.01)  # file A: 100 Hz
    e = record(n, T=80, dt=0.0125)  # file B: 80 Hz, same flight (record is a function of t)
    names = column_names(n)
    first = [c for c in names if c == "t" or c.startswith(("load_", "drone1_"))]
    others = ["t"] + [c for c in names if c.startswith(("drone2_", "drone3_"))]
    write_csv(tmp_path / "a.csv", d, first, n)
    write_csv(tmp_path / "b.csv", e, others, n)
    ds = import_record("csv", [tmp_path / "a.csv", tmp_path / "b.csv"], u.get_preset("seed"))
    keep = d["t"] <= e["t"][-1] + 1e-12
    np.testing.assert_array_equal(ds.t, d["t"][keep])
    np.testing.assert_allclose(ds.drone_pos[:, 0], d["drone_pos"][keep, 0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(ds.drone_pos[:, 1:], d["drone_pos"][keep, 1:], rtol=0, atol=1e-5)
    R, ref = np.asarray(quat_to_rot(ds.drone_quat)), np.asarray(quat_to_rot(d["drone_quat"][keep]))
    assert np.max(np.abs(R - ref)) < 1e-3  # SLERP between 80 Hz samples
    assert "a.csv" in ds.meta["settings"]["time_base"]


def test_cli_import_cuts_a_time_span(tmp_path, capsys):
    # --t0/--t1: only the time base inside [t0, t1] (inclusive, the record's clock) is
    # kept, with the same values as the whole import there (the spline is fitted on the
    # whole record, so the cut adds no end effect).
    n = 3
    d = record(n)  # t = 0 … 0.78 s every 0.02 s
    write_csv(tmp_path / "r.csv", d, column_names(n), n)
    (tmp_path / "p.toml").write_text('preset = "seed"\n')
    base = ["import", "csv", str(tmp_path / "r.csv"), "--params", str(tmp_path / "p.toml"), "--quiet"]
    assert main([*base, "--out", str(tmp_path / "all.npz")]) == 0
    assert main([*base, "--out", str(tmp_path / "cut.npz"), "--t0", "0.2", "--t1", "0.5"]) == 0
    whole, cut = load_dataset(tmp_path / "all.npz"), load_dataset(tmp_path / "cut.npz")
    keep = (whole.t >= 0.2 - 1e-12) & (whole.t <= 0.5 + 1e-12)
    np.testing.assert_array_equal(cut.t, whole.t[keep])
    assert abs(cut.t[0] - 0.2) < 1e-12 and abs(cut.t[-1] - 0.5) < 1e-12  # inclusive
    for k in ("load_pos", "drone_quat", "thrust", "tension_drone"):
        np.testing.assert_allclose(getattr(cut, k), getattr(whole, k)[keep], rtol=0, atol=1e-12, err_msg=k)
    assert cut.meta["settings"]["time_span"] == [0.2, 0.5]
    # on a uniform grid the cut starts the grid at t0; one bound alone
    assert main([*base, "--out", str(tmp_path / "grid.npz"), "--dt", "0.05", "--t0", "0.13"]) == 0
    grid = load_dataset(tmp_path / "grid.npz")
    assert abs(grid.t[0] - 0.13) < 1e-12 and grid.t[-1] <= 0.78 + 1e-12
    np.testing.assert_allclose(np.diff(grid.t), 0.05, atol=1e-12)


@pytest.mark.parametrize("span, words", [
    (["--t0", "0.5", "--t1", "0.5"], ["'t1'", "must be after t0 = 0.5 s", "empty time span", "(--t1)"]),
    (["--t0", "0.6", "--t1", "0.2"], ["'t1'", "must be after t0 = 0.6 s", "(--t1)"]),
    (["--t0", "2", "--t1", "3"], ["[2, 3] s lies outside the span every array covers", "(--t0)"]),
    (["--t0", "0.301", "--t1", "0.309"], ["holds fewer than 2 samples", "(--t0)"]),
    (["--t1", "abc"], ["'t1'", "expected a finite number of seconds", "'abc'"]),
])
def test_cli_import_refuses_an_empty_span_in_one_line(tmp_path, capsys, span, words):
    n = 3
    write_csv(tmp_path / "r.csv", record(n), column_names(n), n)
    (tmp_path / "p.toml").write_text('preset = "seed"\n')
    out = tmp_path / "x.npz"
    rc = main(["import", "csv", str(tmp_path / "r.csv"), "--params", str(tmp_path / "p.toml"), "--out",
               str(out), *span])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    for w in words:
        assert w in err[0], (w, err[0])
    assert "Traceback" not in err[0] and not out.exists()
