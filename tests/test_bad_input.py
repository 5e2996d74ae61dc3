"""Bad input gets a clear error, never a silent NaN or a traceback.

Each class of bad input is run through the CLI (`udeslung.cli.main`: exit status 2, one
line on stderr naming the file/field/array and the allowed range, no traceback) and
through the library (a `ValueError` with the same words)."""

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import udeslung as u
from udeslung.cli import main
from udeslung.data.dataset import FORMAT_VERSION, DatasetError, load_dataset
from udeslung.data.importing import (
    ImportOptions,
    column_names,
    import_record,
    load_params_file,
    parse_mapping,
)

SEED = u.get_preset("seed")
N = SEED.n
T = 8


def unit_of(name: str) -> str:
    sfx = name.rsplit("_", 1)[-1]
    if name == "t":
        return "[s]"
    if sfx in ("x", "y", "z"):
        return "[m]"
    if sfx in ("vx", "vy", "vz"):
        return "[m/s]"
    if sfx in ("wx", "wy", "wz"):
        return "[rad/s]"
    if sfx == "thrust" or name.startswith("cable"):
        return "[N]"
    if sfx in ("mx", "my", "mz"):
        return "[N m]"
    return ""


def hover_columns() -> dict[str, list[str]]:
    """A valid CSV record (a hover, no tensions): header cell → T value strings."""
    cols = {}
    for name in column_names(N):
        if name.startswith("cable"):
            continue
        if name == "t":
            v = [f"{0.1 * i:.3f}" for i in range(T)]
        elif name.endswith("_qw"):
            v = ["1"] * T
        elif name.endswith("_z") and name.startswith("drone"):
            v = ["1.0"] * T
        elif name.endswith("_thrust"):
            v = ["5.9"] * T
        else:
            v = ["0"] * T
        cols[name + unit_of(name)] = v
    return cols


def write_csv(path, cols):
    lines = [",".join(cols)] + [",".join(c[i] for c in cols.values()) for i in range(T)]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


def dataset_arrays(params=SEED) -> dict:
    t = 0.1 * np.arange(T)
    q = np.zeros((T, 4))
    q[:, 0] = 1.0
    n = params.n
    return {
        "t": t, "drone_pos": np.zeros((T, n, 3)) + [0, 0, 1.0], "drone_vel": np.zeros((T, n, 3)),
        "drone_quat": np.repeat(q[:, None], n, 1), "drone_omega": np.zeros((T, n, 3)),
        "load_pos": np.zeros((T, 3)), "load_vel": np.zeros((T, 3)), "load_quat": q,
        "load_omega": np.zeros((T, 3)), "thrust": np.full((T, n), 5.9), "moment": np.zeros((T, n, 3)),
        "params": np.array(json.dumps({"format_version": FORMAT_VERSION, "params": params.to_dict(),
                                       "generator": "test", "settings": {}})),
    }


def write_npz(path, arrays):
    with open(path, "wb") as f:
        np.savez(f, **arrays)
    return str(path)


def write_params(path, **changes):
    d = {**SEED.to_dict(), **changes}
    path.write_text(json.dumps(d))
    return str(path)


def cli_error(capsys, argv) -> str:
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err and "internal error" not in err
    return lines[0]


def _library_word(w: str) -> str:
    """What the library says where the CLI names an option: the field, not the flag
    (`'dt' (--dt)` → `'dt'`, `--ignore-unknown` → `'ignore_unknown'`)."""
    w = re.sub(r" \(--[\w-]+\)", "", w)
    return f"'{w[2:].replace('-', '_')}'" if w.startswith("--") else w


def check_both(capsys, argv, library, words):
    """The CLI's one line and the library's ValueError both contain every one of `words`
    (the library names the field where the CLI names its option, `_library_word`)."""
    line = cli_error(capsys, argv)
    for w in words:
        assert w in line, (w, line)
    with pytest.raises(ValueError) as e:
        library()
    assert "\n" not in str(e.value)
    for w in map(_library_word, words):
        assert w in str(e.value), (w, str(e.value))
    assert "(--" not in str(e.value), str(e.value)  # the library names no command-line option


@pytest.fixture
def files(tmp_path):
    """Paths of a valid CSV record and params file, and an output path."""
    return {"csv": write_csv(tmp_path / "rec.csv", hover_columns()),
            "params": write_params(tmp_path / "params.json"), "out": str(tmp_path / "out.npz"),
            "dir": tmp_path}


def import_argv(files, csv=None, params=None, *more):
    return ["import", "csv", csv or files["csv"], "--params", params or files["params"],
            "--out", files["out"], *more]


def test_the_baseline_record_is_valid(files, capsys):
    assert main(import_argv(files)) == 0
    ds = load_dataset(files["out"])
    assert ds.t.shape == (T,) and not ds.has_tensions


# --- files -------------------------------------------------------------------------


def test_missing_files(files, capsys):
    missing = str(files["dir"] / "nope.csv")
    check_both(capsys, import_argv(files, csv=missing),
               lambda: import_record("csv", missing, SEED), [missing, "file not found"])
    missing_p = str(files["dir"] / "nope.toml")
    check_both(capsys, import_argv(files, params=missing_p),
               lambda: load_params_file(missing_p), ["params file", missing_p, "file not found"])
    missing_d = str(files["dir"] / "nope.npz")
    check_both(capsys, ["simulate", "--data", missing_d, "--out", files["out"]],
               lambda: load_dataset(missing_d), [missing_d, "file not found"])


def test_unreadable_files(files, capsys):
    d = str(files["dir"])
    check_both(capsys, import_argv(files, csv=d), lambda: import_record("csv", d, SEED),
               ["is a directory"])
    binary = files["dir"] / "binary.csv"
    binary.write_bytes(bytes(range(256)) * 4)
    check_both(capsys, import_argv(files, csv=str(binary)),
               lambda: import_record("csv", binary, SEED), ["not a UTF-8 text file"])
    bad_toml = files["dir"] / "p.toml"
    bad_toml.write_text("drone_mass = = 1\n")
    check_both(capsys, import_argv(files, params=str(bad_toml)),
               lambda: load_params_file(bad_toml), ["params file", "not valid TOML", "line 1"])
    wrong_ext = files["dir"] / "p.yaml"
    wrong_ext.write_text("drone_mass: 1\n")
    check_both(capsys, import_argv(files, params=str(wrong_ext)),
               lambda: load_params_file(wrong_ext), [".json or .toml"])


def test_not_an_npz(files, capsys):
    text = files["dir"] / "text.npz"
    text.write_text("t,load_x\n0,1\n")
    mapping = {"load_pos": {"key": "p", "time": "t"}}
    (files["dir"] / "m.toml").write_text('[load_pos]\nkey = "p"\ntime = "t"\n')
    check_both(capsys, ["import", "npz", str(text), "--map", str(files["dir"] / "m.toml"),
                        "--params", files["params"], "--out", files["out"]],
               lambda: import_record("npz", text, SEED, mapping=mapping),
               ["not a readable .npz file", "not a zip archive"])
    check_both(capsys, ["simulate", "--data", str(text), "--out", files["out"]],
               lambda: load_dataset(text), ["not a readable .npz file"])
    good = write_npz(files["dir"] / "good.npz", dataset_arrays())
    with open(good, "rb") as f:
        data = f.read()
    truncated = files["dir"] / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    check_both(capsys, ["simulate", "--data", str(truncated), "--out", files["out"]],
               lambda: load_dataset(truncated), ["not a readable .npz file"])
    npy = files["dir"] / "one.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(DatasetError, match="single .npy array"):
        import_record("npz", npy, SEED, mapping=mapping)


def test_missing_array(files, capsys):
    arrays = dataset_arrays()
    del arrays["thrust"]
    path = write_npz(files["dir"] / "ds.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["missing array 'thrust'"])
    cols = hover_columns()
    del cols["drone2_qz"]
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["['drone2_qz'] are missing", "drone_quat"])
    cols = {k: v for k, v in hover_columns().items() if "_thrust" not in k}
    csv = write_csv(files["dir"] / "r2.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["missing required array(s)", "thrust (drone 1)"])
    cols = {k: v for k, v in hover_columns().items() if "_v" not in k}
    csv = write_csv(files["dir"] / "r3.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["load_vel", "--derive-velocities"])
    src = write_npz(files["dir"] / "src.npz", {"t": np.arange(5.0), "p": np.zeros((5, 3))})
    mapping = files["dir"] / "m.toml"
    mapping.write_text('[load_pos]\nkey = "pos"\ntime = "t"\n')
    check_both(capsys, ["import", "npz", src, "--map", str(mapping), "--params", files["params"],
                        "--out", files["out"]],
               lambda: import_record("npz", src, SEED, mapping=mapping),
               ["missing array 'pos'", "needed for load_pos"])


def test_wrong_shape_or_dtype(files, capsys):
    arrays = dataset_arrays()
    arrays["drone_vel"] = np.zeros((T, N, 2))
    path = write_npz(files["dir"] / "ds.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["'drone_vel'", f"({T}, {N}, 2)", f"expected ({T}, {N}, 3)"])
    arrays = dataset_arrays()
    arrays["thrust"] = np.full((T, N), 6, dtype=np.int64)
    path = write_npz(files["dir"] / "ds2.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["'thrust'", "floating-point", "int64"])
    src = write_npz(files["dir"] / "src.npz", {"t": np.arange(5.0), "p": np.zeros((5, 2)),
                                               "name": np.array(["a"] * 5)})
    mapping = files["dir"] / "m.json"
    mapping.write_text(json.dumps({"load_pos": {"key": "p", "time": "t"}}))
    argv = ["import", "npz", src, "--map", str(mapping), "--params", files["params"], "--out", files["out"]]
    check_both(capsys, argv, lambda: import_record("npz", src, SEED, mapping=mapping),
               ["'load_pos'", "(5, 2)", "expected (5, 3)"])
    mapping.write_text(json.dumps({"load_pos": {"key": "name", "time": "t"}}))
    check_both(capsys, argv, lambda: import_record("npz", src, SEED, mapping=mapping),
               ["'name'", "dtype <U1", "numeric"])
    mapping.write_text(json.dumps({"load_pos": {"key": "p", "time": "p"}}))
    check_both(capsys, argv, lambda: import_record("npz", src, SEED, mapping=mapping),
               ["timestamps must have shape (T,)"])
    cols = hover_columns()
    cols["drone1_x[m]"][3] = "1.0.2"
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["line 5", "'drone1_x'", "'1.0.2' is not a number"])


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_nan_or_inf(files, capsys, value):
    cols = hover_columns()
    cols["load_vy[m/s]"][2] = value
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["'load_vel'", "non-finite", "sample 2 (line 4)"])
    arrays = dataset_arrays()
    arrays["load_omega"][5, 1] = float(value)
    path = write_npz(files["dir"] / "ds.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["'load_omega'", "non-finite", "(5, 1)"])


@pytest.mark.parametrize("kind", ["duplicate", "decreasing"])
def test_non_increasing_timestamps(files, capsys, kind):
    cols = hover_columns()
    cols["t[s]"][4] = cols["t[s]"][3] if kind == "duplicate" else "0.1"
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["strictly increasing", kind, "sample 3 (line 5)", "sample 4 (line 6)"])
    arrays = dataset_arrays()
    arrays["t"][4] = arrays["t"][3] if kind == "duplicate" else 0.1
    path = write_npz(files["dir"] / "ds.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["'t'", "strictly increasing", "t[3]"])


def test_non_unit_quaternions(files, capsys):
    cols = hover_columns()
    cols["drone3_qw"][6] = "1.1"
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["'drone_quat'", "unit quaternions", "quat_tol = 0.001", "|q| = 1.1", "line 8"])
    # within --quat-tol they are normalised, and the dataset holds unit quaternions
    cols["drone3_qw"][6] = "1.0004"
    csv = write_csv(files["dir"] / "r.csv", cols)
    ds = import_record("csv", csv, SEED)
    np.testing.assert_allclose(np.linalg.norm(ds.drone_quat, axis=-1), 1.0, atol=1e-15)
    arrays = dataset_arrays()
    arrays["load_quat"][1] = [0.5, 0.5, 0.0, 0.0]
    path = write_npz(files["dir"] / "ds.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["'load_quat'", "unit quaternions", "within 1e-06"])


# --- physical parameters -------------------------------------------------------------

BAD_PARAMS = [
    ({"drone_mass": [0.5, -0.1, 0.5]}, ["drone_mass", "> 0 kg"]),
    ({"load_mass": 0.0}, ["load_mass", "> 0 kg"]),
    ({"cable_length": [1.0, 0.0, 1.0]}, ["cable_length", "> 0 m"]),
    ({"cable_mass": -0.1}, ["cable_mass", ">= 0 kg"]),
    ({"cable_ea": 0.0}, ["cable_ea", "> 0 N"]),
    ({"load_inertia": [[0.0, 0, 0], [0, 0, 0], [0, 0, 0]]}, ["load_inertia", "positive definite"]),
    ({"drone_inertia": [[1.0, 0, 0], [0, 1, 0], [0, 0, -1]]}, ["drone_inertia", "positive definite"]),
    ({"load_inertia": [[1.0, 2.0, 0], [2.0, 1, 0], [0, 0, 1]]}, ["load_inertia", "positive definite"]),
    ({"load_inertia": [[1.0, 0.1, 0], [0, 1, 0], [0, 0, 1]]}, ["load_inertia", "symmetric"]),
    ({"attach": [[-0.5, 0, 0], [0.0, 0, 0], [0.5, 0, 0]]}, ["attach", "rank 5 < 6", "collinear"]),
    ({"attach": [[0.1, 0, 0], [0.1, 0, 0], [0.5, 0, 0]]}, ["attach", "pairwise distinct"]),
    ({"drone_mass": [0.5, 0.5]}, ["drone_mass", "expected shape (3,)"]),
    ({"load_mass": "heavy"}, ["load_mass", "number"]),
    ({"g": -9.81}, ["SystemParams.g", ">= 0"]),
    ({"drone_mas": 1.0}, ["unknown key(s) ['drone_mas']", "allowed", "drone_mass"]),
]


@pytest.mark.parametrize("changes, words", BAD_PARAMS, ids=[str(list(c)[0]) for c, _ in BAD_PARAMS])
def test_bad_params_file(files, capsys, changes, words):
    path = write_params(files["dir"] / "p.json", **changes)
    check_both(capsys, import_argv(files, params=path), lambda: load_params_file(path),
               ["params file", *words])


def test_bad_params_direct_construction():
    with pytest.raises(ValueError, match=r"SystemParams.drone_mass: must be > 0 kg"):
        u.SystemParams(**{**SEED.to_dict(), "drone_mass": -1.0})
    with pytest.raises(ValueError, match=r"SystemParams.load_mass: expected a number"):
        u.SystemParams(**{**SEED.to_dict(), "load_mass": "heavy"})


def test_params_file_needs_an_object_and_required_fields(files, capsys):
    p = files["dir"] / "list.json"
    p.write_text("[1, 2, 3]")
    check_both(capsys, import_argv(files, params=str(p)), lambda: load_params_file(p),
               ["must hold one object"])
    p = files["dir"] / "few.toml"
    p.write_text("load_mass = 1.0\n")
    check_both(capsys, import_argv(files, params=str(p)), lambda: load_params_file(p),
               ["missing field(s)", "drone_mass", "preset"])
    p = files["dir"] / "preset.toml"
    p.write_text('preset = "x600"\n')
    check_both(capsys, import_argv(files, params=str(p)), lambda: load_params_file(p),
               ["unknown preset 'x600'", "seed"])


def test_record_with_other_n_than_params(files, capsys):
    cols = hover_columns()
    cols["drone4_x[m]"] = ["0"] * T
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["'drone4_x'", "drone 4", "n=3"])
    arrays = dataset_arrays()
    arrays["params"] = np.array(json.dumps({"format_version": FORMAT_VERSION,
                                            "params": u.presets.ring(4).to_dict()}))
    path = write_npz(files["dir"] / "ds.npz", arrays)
    check_both(capsys, ["simulate", "--data", path, "--out", files["out"]],
               lambda: load_dataset(path), ["n=4", "n=3"])


# --- options and config keys -----------------------------------------------------------

BAD_OPTIONS = [
    (["--window", "4"], {"window": 4}, ["'window' (--window)", "odd", "[3, 201]"]),
    (["--window", "five"], {"window": "five"}, ["'window'", "integer"]),
    (["--order", "11"], {"order": 11}, ["'order' (--order)", "[1, 10]"]),
    (["--dt", "-0.01"], {"dt": -0.01}, ["'dt' (--dt)", "> 0"]),
    (["--dt", "fast"], {"dt": "fast"}, ["'dt'", "number"]),
    (["--interp", "quadratic"], {"interp": "quadratic"}, ["'interp'", "['cubic', 'linear']"]),
    (["--world-frame", "nwu"], {"world_frame": "nwu"}, ["'world_frame' (--world-frame)", "['enu', 'ned']"]),
    (["--body-frame", "up"], {"body_frame": "up"}, ["'body_frame'", "['flu', 'frd']"]),
    (["--omega-frame", "imu"], {"omega_frame": "imu"}, ["'omega_frame'", "['body', 'world']"]),
    (["--quat-order", "wzyx"], {"quat_order": "wzyx"}, ["'quat_order'", "['wxyz', 'xyzw', 'rpy']"]),
    (["--quat-tol", "1"], {"quat_tol": 1.0}, ["'quat_tol' (--quat-tol)", "(0, 0.1]"]),
]


@pytest.mark.parametrize("argv, kw, words", BAD_OPTIONS, ids=[a[0] + a[1] for a, _, _ in BAD_OPTIONS])
def test_out_of_range_import_options(files, capsys, argv, kw, words):
    check_both(capsys, import_argv(files, None, None, *argv), lambda: ImportOptions(**kw), words)


def test_cli_argument_errors_are_one_line(files, capsys):
    for argv, words in [
        (["import", "xls", files["csv"], "--params", files["params"], "--out", files["out"]],
         ["FORMAT", "['csv', 'npz', 'hdf5']"]),
        (["import", "csv", files["csv"], "--out", files["out"]], ["--params is required"]),
        (["import", "csv", files["csv"], "--params", files["params"]], ["--out is required"]),
        (["import", "csv", files["csv"], "--params", files["params"], "--out", "x.csv"], ["--out", ".npz"]),
        (["import", "npz", files["csv"], "--params", files["params"], "--out", files["out"]],
         ["needs a key mapping", "--map"]),
    ]:
        line = cli_error(capsys, argv)
        for w in words:
            assert w in line, (w, line)


def test_bad_csv_header(files, capsys):
    for change, words in [
        (("load_qW", None), ["unknown column 'load_qW'", "--ignore-unknown"]),
        (("load_x[kg]", "load_x[m]"), ["column 'load_x'", "unit [kg]", "[m], [cm], [mm]"]),
        (("load_x", "load_x[m]"), ["column 'load_x' needs a unit", "[m], [cm], [mm]"]),
        (("load_qw[deg]", "load_qw"), ["column 'load_qw'", "unit [deg]"]),
        (("t[h]", "t[s]"), ["column 't'", "[s], [ms], [us]"]),
    ]:
        cols = hover_columns()
        new, old = change
        if old is None:
            cols[new] = ["0"] * T
        else:
            cols = {(new if k == old else k): v for k, v in cols.items()}
        csv = write_csv(files["dir"] / "r.csv", cols)
        check_both(capsys, import_argv(files, csv=csv), lambda c=csv: import_record("csv", c, SEED), words)
    csv = write_csv(files["dir"] / "r.csv", hover_columns())
    with open(csv) as f:
        text = f.read()
    with open(csv, "w") as f:
        f.write(text.replace("load_y[m]", "load_x[m]", 1))
    check_both(capsys, import_argv(files, csv=csv), lambda: import_record("csv", csv, SEED),
               ["'load_x' appears twice"])
    cols = hover_columns()
    cols["battery[V]"] = ["12"] * T
    csv = write_csv(files["dir"] / "r.csv", cols)
    assert main(import_argv(files, csv, None, "--ignore-unknown")) == 0


BAD_MAPPINGS = [
    ({"load_position": {"key": "p", "time": "t"}}, ["unknown array(s) ['load_position']", "load_pos"]),
    ({"load_pos": {"key": "p", "time": "t", "units": "mm"}}, ["[load_pos]", "unknown key(s) ['units']",
                                                              "allowed"]),
    ({"load_pos": {"key": "p", "time": "t", "unit": "furlong"}},
     ["[load_pos]", "[furlong]", "[m], [cm], [mm]"]),
    ({"load_pos": {"time": "t"}}, ["[load_pos]", "exactly one of 'key'"]),
    ({"load_pos": {"key": "p"}}, ["[load_pos]", "missing 'time'"]),
    ({"load_pos": {"key": "p", "time": "t", "order": "xyzw"}}, ["'order' applies to quaternion"]),
    ({"load_quat": {"key": "q", "time": "t", "order": "wzyx"}}, ["'order' must be one of", "xyzw"]),
    ({"load_omega": {"key": "w", "time": "t", "frame": "imu"}}, ["'frame' must be one of", "world"]),
    ({"drone_pos": {"keys": ["a", "b"], "time": ["t1", "t2", "t3"]}}, ["one per entry of 'keys'"]),
    ({"load_pos": {"key": 3, "time": "t"}}, ["'key' must be a source key"]),
    ({"load_pos": {"key": "p", "time": "t", "time_unit": "min"}}, ["time_unit", "[s], [ms], [us]"]),
]


@pytest.mark.parametrize("mapping, words", BAD_MAPPINGS, ids=[str(i) for i in range(len(BAD_MAPPINGS))])
def test_bad_mapping(files, capsys, mapping, words):
    src = write_npz(files["dir"] / "src.npz", {"t": np.arange(5.0), "p": np.zeros((5, 3))})
    path = files["dir"] / "m.json"
    path.write_text(json.dumps(mapping))
    check_both(capsys, ["import", "npz", src, "--map", str(path), "--params", files["params"],
                        "--out", files["out"]], lambda: parse_mapping(path), words)


def test_console_script_exit_status_and_one_line(files):
    """The real process: exit status 2, one line on stderr, no traceback."""
    params = write_params(files["dir"] / "p.json", load_mass=-1.0)
    code = "import sys; from udeslung.cli import main; sys.exit(main(sys.argv[1:]))"
    proc = subprocess.run([sys.executable, "-c", code, *import_argv(files, params=params)],
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "JAX_PLATFORMS": "cpu"})
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "load_mass" in lines[0] and "> 0 kg" in lines[0]


@pytest.mark.parametrize("argv, words", [
    (["import"], ["required", "FORMAT, SOURCE"]),
    (["import", "csv", "r.csv", "--window"], ["--window", "expected one argument"]),
    (["import", "csv", "r.csv", "--no-such-option"], ["unrecognized arguments", "--no-such-option"]),
    # the numeric option types name the allowed range, not argparse's "invalid parse value"
    (["sweep", "--cable-mass", "0", "--out", "o", "--radius", "-1"],
     ["argument --radius: must be a finite number > 0, got -1.0"]),
    (["simulate", "--duration", "inf"], ["argument --duration: must be a finite number > 0, got inf"]),
    (["simulate", "--rtol", "nan"], ["argument --rtol: must be a finite number > 0, got nan"]),
    (["simulate", "--duration", "x"], ["argument --duration: expected a number, got 'x'"]),
    (["sweep", "--cable-mass", "0", "--out", "o", "--batch", "0"], ["argument --batch: must be >= 1, got 0"]),
    (["sweep", "--cable-mass", "0", "--out", "o", "--beads", "1.5"],
     ["argument --beads: expected a whole number, got '1.5'"]),
    (["sweep", "--cable-mass", "0", "--out", "o", "--threads", "0"],
     ["argument --threads: must be >= 1 or 'auto', got 0"]),
    (["sweep", "--cable-mass", "0", "--out", "o", "--threads", "two"],
     ["argument --threads: expected a whole number >= 1 or 'auto', got 'two'"]),
])
def test_argparse_usage_errors_are_one_line(capsys, argv, words):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    for w in words:
        assert w in err


@pytest.mark.parametrize("argv, words", [
    (["generate", "circle", "--cable-mass", "0.3"], ["--cable-mass applies to --cable-model lumped only"]),
    (["generate", "circle", "--beads", "0"], ["--beads applies to --cable-model lumped only"]),
    (["generate", "circle", "--pretension", "5"],
     ["--pretension applies to --internal-force pretension only", "min-norm"]),
    (["generate", "circle", "--duration", "1e15"], ["1e+16 samples", "more than a dataset holds (1e+06)"]),
    (["generate", "circle", "--speed", "1e-300"], ["samples, more than a dataset holds", "--dt"]),
    (["simulate", "--duration", "1e9", "--dt", "0.001"], ["1e+12 samples", "more than a dataset holds"]),
])
def test_options_that_would_be_ignored_and_grids_too_large_are_errors(capsys, tmp_path, argv, words):
    line = cli_error(capsys, [*argv, "--out", str(tmp_path / "never.npz")])
    for w in words:
        assert w in line, (w, line)
    assert not (tmp_path / "never.npz").exists()


@pytest.mark.slow
def test_a_solve_too_coarse_for_a_dataset_names_the_option(capsys, tmp_path):
    # RK4 at 0.05 s lets the attitude quaternions drift ~1e-5 from unit norm in 0.5 s
    line = cli_error(capsys, ["--quiet", "simulate", "--solver", "rk4", "--step", "0.05", "--duration", "0.5",
                              "--out", str(tmp_path / "never.npz")])
    assert "quaternions drifted" in line and "take a smaller --step (now 0.05 s)" in line
    assert not (tmp_path / "never.npz").exists()


def test_import_onto_a_grid_too_fine_is_an_error(files, capsys):
    line = cli_error(capsys, import_argv(files, None, None, "--dt", "1e-9"))
    assert "samples, more than a dataset holds (1e+06); choose a larger dt" in line


def test_a_failed_solve_is_one_line_with_status_3_not_an_internal_error(capsys, monkeypatch):
    from udeslung.cli import cmd_simulate

    def fail(args):
        raise u.SolverError("simulate failed: solver stopped: max steps reached")

    monkeypatch.setattr(cmd_simulate, "run", fail)
    assert main(["simulate", "--out", "never.npz"]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["udeslung simulate: error: simulate failed: solver stopped: max steps reached"]
    assert issubclass(u.SolverError, RuntimeError)


def test_not_an_hdf5_file(files, capsys):
    mapping = files["dir"] / "m.toml"
    mapping.write_text('[load_pos]\nkey = "p"\ntime = "t"\n')
    check_both(capsys, ["import", "hdf5", files["csv"], "--map", str(mapping), "--params", files["params"],
                        "--out", files["out"]],
               lambda: import_record("hdf5", files["csv"], SEED, mapping=mapping),
               ["HDF5", "not a readable HDF5 file"])


def test_hdf5_without_h5py_says_how_to_install(files, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "h5py", None)  # as if h5py were not installed
    mapping = {"load_pos": {"key": "p", "time": "t"}}
    with pytest.raises(ValueError, match=r"needs the h5py package: pip install 'udeslung\[hdf5\]'"):
        import_record("hdf5", files["csv"], SEED, mapping=mapping)


def test_trajectory_needing_a_slack_cable(files, capsys):
    """A load decelerated downward faster than g would need pushing cables: refused,
    naming the cable and the time (CLI `udeslung generate` and `generate_dataset`)."""
    from udeslung.control.flatness import generate_dataset
    from udeslung.control.trajectories import RestToRest

    argv = ["generate", "rest-to-rest", "--duration", "0.3", "--dt", "0.05", "--quiet",
            "--out", files["out"]]
    move = RestToRest(start=(0.0, 0.0, 0.0), end=(2.0, 0.0, 1.0), duration=0.3)
    check_both(capsys, argv, lambda: generate_dataset(SEED, move, np.linspace(0.0, 0.3, 7)),
               ["would go slack", "cable", "t = "])
    assert not os.path.exists(files["out"])


def test_too_few_samples_for_cubic_or_the_differentiator(files, capsys):
    cols = hover_columns()
    inputs = {k: v[:3] for k, v in cols.items() if k == "t[s]" or "_thrust" in k or "_m" in k}
    rest = {k: v for k, v in cols.items() if k not in inputs or k == "t[s]"}
    mocap = write_csv(files["dir"] / "mocap.csv", rest)
    path = files["dir"] / "log.csv"
    path.write_text("\n".join([",".join(inputs)] + [",".join(c[i] for c in inputs.values())
                                                    for i in range(3)]) + "\n")
    argv = ["import", "csv", mocap, str(path), "--params", files["params"], "--out", files["out"],
            "--dt", "0.05"]
    check_both(capsys, argv, lambda: import_record("csv", [mocap, path], SEED, ImportOptions(dt=0.05)),
               ["cubic interpolation needs at least 4 samples, got 3"])
    assert main(argv + ["--interp", "linear"]) == 0
    capsys.readouterr()
    cols = {k: v for k, v in hover_columns().items() if "_v" not in k}
    csv = write_csv(files["dir"] / "r.csv", cols)
    check_both(capsys, import_argv(files, csv, None, "--derive-velocities"),
               lambda: import_record("csv", csv, SEED, ImportOptions(derive_velocities=True)),
               ["cannot derive", "at least window = 11 samples, got 8"])
    assert main(import_argv(files, csv, None, "--derive-velocities", "--window", "5", "--order", "2")) == 0
    assert sorted(load_dataset(files["out"]).meta["settings"]["derived"]) == ["drone_vel", "load_vel"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cell=st.tuples(st.integers(0, T - 1), st.integers(0, 200)),
       token=st.sampled_from(["", "nan", "1e400", "-inf", "abc", "0x10", "1,2", " 7 ", "-0", "1e-300",
                              "2", "--1", "1e", "∞"]))
def test_any_corrupted_cell_gives_a_value_error_or_a_valid_dataset(tmp_path, cell, token):
    """Never another exception type (that would be a traceback in the CLI), never NaN out."""
    cols = hover_columns()
    row, j = cell
    name = list(cols)[j % len(cols)]
    cols[name][row] = token
    csv = write_csv(tmp_path / "fuzz.csv", cols)
    try:
        ds = import_record("csv", csv, SEED, ImportOptions(interp="linear"))
    except ValueError as e:
        assert "\n" not in str(e)
        return
    for k in ("t", "drone_pos", "drone_quat", "load_pos", "thrust", "moment"):
        assert np.all(np.isfinite(getattr(ds, k)))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(field=st.sampled_from(sorted(SEED.to_dict())),
       value=st.sampled_from([-1.0, 0.0, float("nan"), float("inf"), "x", [], [[1.0]], None, {"a": 1},
                              [1.0, "2", 3.0], [[1.0, 0.0], [0.0, 1.0]], 1e308]))
def test_any_bad_params_field_gives_a_value_error_naming_it(tmp_path, field, value):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({**SEED.to_dict(), field: value}))
    try:
        p = load_params_file(path)
    except ValueError as e:
        assert field in str(e) and "\n" not in str(e)
        return
    for k, v in p.to_dict().items():  # accepted: then every field is finite
        assert np.all(np.isfinite(v)), k


# --- trained models and training configs (udeslung.ude) ---------------------------------


@pytest.fixture
def model_file(tmp_path):
    import jax

    from udeslung.ude import ModelSpec, Normalisation, TensionNetwork, save_model

    spec = ModelSpec()
    net = TensionNetwork(spec, Normalisation.identity(spec.in_size), key=jax.random.PRNGKey(0))
    return save_model(tmp_path / "model", net, n=N)


def test_model_file_from_another_version_or_corrupted(files, capsys, model_file):
    from udeslung.ude import load_model

    data = write_npz(files["dir"] / "ds.npz", dataset_arrays())
    argv = ["evaluate", model_file, "--data", data, "--out", str(files["dir"] / "eval.json")]
    with open(model_file) as f:
        header_text = f.read()
    header = json.loads(header_text)
    with open(model_file, "w") as f:
        json.dump({**header, "version": 99}, f)
    check_both(capsys, argv, lambda: load_model(model_file), ["format version 99", "reads version 1"])
    with open(model_file, "w") as f:
        f.write(header_text[: len(header_text) // 2])
    check_both(capsys, argv, lambda: load_model(model_file), [model_file, "not valid JSON"])
    with open(model_file, "w") as f:
        f.write(header_text)
    weights = model_file[: -len(".json")] + ".eqx"
    with open(weights, "rb") as f:
        blob = bytearray(f.read())
    blob[len(blob) // 2] ^= 0xFF
    with open(weights, "wb") as f:
        f.write(bytes(blob))
    check_both(capsys, argv, lambda: load_model(model_file), [weights, "checksum mismatch"])


def test_dataset_whose_n_differs_from_the_model(files, capsys, model_file):
    from udeslung.ude.data import check_compatible

    data = write_npz(files["dir"] / "ring4.npz", dataset_arrays(u.presets.ring(4)))
    check_both(capsys, ["evaluate", model_file, "--data", data, "--out", str(files["dir"] / "eval.json")],
               lambda: check_compatible([load_dataset(data)], N), ["n=4", f"n={N}"])


def test_prior_of_a_model_without_physics(files, capsys, model_file):
    data = write_npz(files["dir"] / "ds.npz", dataset_arrays())
    line = cli_error(capsys, ["evaluate", model_file, "--prior", "--data", data, "--out",
                              str(files["dir"] / "eval.json")])
    assert "--prior" in line and "no physics prior" in line and "model.physics = 'none'" in line


BAD_CONFIGS = [
    ("seeds = 1\n", ["unknown key(s) ['seeds']", "allowed", "'seed'"]),
    ("[training]\niteratons = 5\n", ["training", "unknown key(s) ['iteratons']", "'iterations'"]),
    ("[training]\niterations = -5\n", ["training.iterations", ">= 1"]),
    ("[model]\nwidht = 5\n", ["unknown key(s) ['widht']", "'width'"]),
    ("[model]\nwidth = true\n", ["model.width", "integer >= 1", "True"]),
    ("[model]\ndepth = false\n", ["model.depth", "integer >= 0", "False"]),
    ("[optimizer]\nlearning_rate = -1.0\n", ["optimizer.learning_rate", "> 0"]),
    ("[optimizer]\nlearning_rate = inf\n", ["optimizer.learning_rate", "finite number > 0", "inf"]),
    ("[optimizer]\nfinal_fraction = true\n", ["optimizer.final_fraction", "in (0, 1]", "True"]),
    ("[training]\nhorizons = 0.5\n", ["training.horizons", "must be a list of horizons", "0.5"]),
    ('[training]\nhorizons = "full"\n', ["training.horizons", "must be a list of horizons", "'full'"]),
    ("[training]\nhorizons = [inf]\n", ["training.horizons", "finite number > 0 s", "inf"]),
    ('[loss]\nchannels = "load_pos"\n', ["loss.channels", "must be a list of channels", "'load_pos'"]),
    ('[solver]\ndt = "0.01"\n', ["solver.dt", "finite number > 0 s", "'0.01'"]),
    ("[solver]\nmax_steps = 1.5\n", ["solver.max_steps", "integer >= 1", "1.5"]),
    ('[model]\nuse_accel = "False"\n', ["model.use_accel", "true or false", "'False'"]),
    ('[model]\nfinal_init = "x"\n', ["model.final_init", "finite number >= 0", "'x'"]),
    ("[data]\ntrain = 3\n", ["data.train", "list of dataset paths"]),
    ('[training]\nvalidation = 0.9\n', ["training.validation", "[0, 0.5]", "0.9"]),
    ('[loss]\nscale = "median"\n', ["loss.scale", "expected one of", "'median'"]),
    ('[data]\ncable_shape = "guess"\n', ["data.cable_shape", "expected one of", "'guess'"]),
    ('[model]\nphysics = "chain"\noutput = "structured"\n', ["model.kind", "needs kind='massive'"]),
]


@pytest.mark.parametrize("text, words", BAD_CONFIGS, ids=[str(i) for i in range(len(BAD_CONFIGS))])
def test_bad_training_config(files, capsys, text, words):
    from udeslung.ude import load_config

    path = files["dir"] / "train.toml"
    data = '[data]\ntrain = ["ds.npz"]\n' if "[data]" not in text else ""
    path.write_text(text + data if text.startswith("seeds") else data + text)
    check_both(capsys, ["train", str(path), "--out", str(files["dir"] / "run")],
               lambda: load_config(str(path)), words)


def test_an_output_path_that_is_a_file_is_a_user_error(files, capsys):
    (files["dir"] / "train.toml").write_text('[data]\ntrain = ["ds.npz"]\n')
    blocker = files["dir"] / "taken"
    blocker.write_text("")
    line = cli_error(capsys, ["train", str(files["dir"] / "train.toml"), "--out", str(blocker)])
    assert "--out" in line and "taken" in line and "exists and is not a folder" in line


@pytest.mark.parametrize("command", [
    ["generate", "hover", "--duration", "0.1"], ["simulate"], ["evaluate", "no-such-run", "--data", "x.npz"],
    ["gradcheck"],
    ["import", "csv", "CSV", "--params", "PARAMS"],
])
def test_a_file_among_the_output_folders_fails_before_the_work(files, capsys, monkeypatch, command):
    # `--out /etc/passwd/x.npz`: refused at once, naming the file, not after the solve
    from udeslung.cli import _common

    blocker = files["dir"] / "taken"
    blocker.write_text("")
    out = str(blocker / "sub" / ("x.json" if command[0] in ("evaluate", "gradcheck") else "x.npz"))
    monkeypatch.setattr(_common, "compile_cache", lambda enabled: pytest.fail("the work started"))
    from udeslung.cli import cmd_import

    monkeypatch.setattr(cmd_import, "import_record", lambda *a, **k: pytest.fail("the import started"))
    command = [{"CSV": str(files["csv"]), "PARAMS": str(files["params"])}.get(a, a) for a in command]
    line = cli_error(capsys, ["--quiet", *command, "--out", out])
    assert line.endswith(f"--out: cannot make the folder {blocker / 'sub'}: {blocker} is a file"), line


def test_a_missing_run_to_evaluate_is_named_as_typed(files, capsys):
    line = cli_error(capsys, ["evaluate", "no-such-run", "--data", "x.npz", "--out",
                              str(files["dir"] / "e.json")])
    assert line == ("udeslung evaluate: error: RUN_DIR no-such-run: not found (expected a `udeslung train` "
                    "run folder, an ensemble's folder or a model .json)"), line
