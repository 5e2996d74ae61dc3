"""Records that are readable but impossible, values of the wrong JSON type, records too
large to hold, and the messages about them.

Each class is run through the library (`udeslung.load_dataset`, `udeslung.data...`) and,
where a command reads it, through the CLI (`udeslung.cli.main`: exit status 2, one line
on stderr, every file that was there before byte-identical and nothing written)."""

import glob
import json
import os
import warnings
import zipfile

import h5py
import numpy as np
import pytest
from _checks import cli_refused

import udeslung as u
from udeslung.cli import main
from udeslung.data import dataset as dataset_module
from udeslung.data import load_dataset, load_params_file
from udeslung.data.dataset import FORMAT_VERSION, DatasetError, npz_headers
from udeslung.data.importing import ImportOptions, _assemble, _csv, _mapped, column_names, import_record
from udeslung.errors import ConfigError, DataError, DataWarning

SEED = u.get_preset("seed")  # 3 drones, 1 m cables
N = SEED.n
ATTACH = np.asarray(SEED.attach)
REPO = os.path.join(os.path.dirname(__file__), "..")


def record(T=60, dt=0.01, radius=0.5, omega=2.0, length=1.0) -> dict:
    """A consistent record: the load circles (1 m/s), each drone `length` straight above
    its attachment point, level attitudes."""
    t = dt * np.arange(T)
    a = omega * t
    load_pos = np.stack([radius * np.cos(a), radius * np.sin(a), np.zeros(T)], -1)
    load_vel = np.stack([-radius * omega * np.sin(a), radius * omega * np.cos(a), np.zeros(T)], -1)
    q = np.zeros((T, 4))
    q[:, 0] = 1.0
    return {
        "t": t, "drone_pos": load_pos[:, None] + ATTACH + [0.0, 0.0, length],
        "drone_vel": np.repeat(load_vel[:, None], N, 1), "drone_quat": np.repeat(q[:, None], N, 1),
        "drone_omega": np.zeros((T, N, 3)), "load_pos": load_pos, "load_vel": load_vel, "load_quat": q,
        "load_omega": np.zeros((T, 3)), "thrust": np.full((T, N), 5.9), "moment": np.zeros((T, N, 3)),
    }


def meta(params=None, **more) -> dict:
    return {"format_version": FORMAT_VERSION, "params": params or SEED.to_dict(), "generator": "test",
            "settings": {}, **more}


def write_npz(path, arrays, m=None, compressed=False) -> str:
    (np.savez_compressed if compressed else np.savez)(
        path, **arrays, params=np.array(json.dumps(meta() if m is None else m)))
    return str(path)


def params_with(**changes) -> dict:
    return {**SEED.to_dict(), **changes}


def library_error(fn, cls=DataError) -> str:
    with pytest.raises(cls) as e:
        fn()
    msg = str(e.value)
    assert "\n" not in msg and "(--" not in msg, msg
    return msg


def write_csv(path, d, t_unit="s", pos_unit="m", vel_unit="m/s", sep=",", bom=False) -> str:
    """The record `d` in the CSV layout (quaternions, no tensions), values as given."""
    names = [c for c in column_names(N) if not c.startswith("cable")
             and not c.endswith(("_roll", "_pitch", "_yaw"))]
    cols, header = [], []
    units = {"x": pos_unit, "y": pos_unit, "z": pos_unit, "vx": vel_unit, "vy": vel_unit, "vz": vel_unit,
             "wx": "rad/s", "wy": "rad/s", "wz": "rad/s", "thrust": "N", "mx": "N m", "my": "N m",
             "mz": "N m"}
    arr = {"x": ("pos", 0), "y": ("pos", 1), "z": ("pos", 2), "vx": ("vel", 0), "vy": ("vel", 1),
           "vz": ("vel", 2), "qw": ("quat", 0), "qx": ("quat", 1), "qy": ("quat", 2), "qz": ("quat", 3),
           "wx": ("omega", 0), "wy": ("omega", 1), "wz": ("omega", 2)}
    for name in names:
        if name == "t":
            cols.append(d["t"])
            header.append(f"t[{t_unit}]")
            continue
        body, sfx = name.split("_", 1)
        if sfx in arr:
            kind, j = arr[sfx]
            src = d[f"load_{kind}"] if body == "load" else d[f"drone_{kind}"][:, int(body[5:]) - 1]
            cols.append(src[:, j])
        elif sfx == "thrust":
            cols.append(d["thrust"][:, int(body[5:]) - 1])
        else:
            cols.append(d["moment"][:, int(body[5:]) - 1, "xyz".index(sfx[1])])
        header.append(f"{name}[{units[sfx]}]" if sfx in units else name)
    text = sep.join(header) + "\n" + "\n".join(sep.join(f"{v:.17g}" for v in row)
                                               for row in np.stack(cols, -1)) + "\n"
    with open(path, "w", encoding="utf-8") as f:
        f.write(("\ufeff" if bom else "") + text)
    return str(path)


def import_csv(csv, params, folder) -> list[str]:
    return ["import", "csv", str(csv), "--params", str(params), "--out", str(folder / "o.npz")]


@pytest.fixture
def params_file(tmp_path):
    p = tmp_path / "params.json"
    p.write_text(json.dumps(SEED.to_dict()))
    return str(p)


# --- the project's own records pass ---------------------------------------------------------


def test_consistent_records_pass_and_so_do_elastic_and_sagging_cables(tmp_path):
    assert load_dataset(write_npz(tmp_path / "ok.npz", record())).n == N
    # a taut elastic cable is a little longer than L; a sagging cable with mass shorter
    for length in (1.03, 0.6):
        load_dataset(write_npz(tmp_path / f"l{length}.npz", record(length=length)))
    # a hover (nothing moves) with zero velocities
    hover = record(omega=0.0)
    load_dataset(write_npz(tmp_path / "hover.npz", hover))
    # about half a turn between samples: the trapezoid of the velocities cannot integrate
    # them (it would give a ratio of 20), so they are not checked
    load_dataset(write_npz(tmp_path / "coarse.npz", record(dt=0.1, omega=0.98 * np.pi / 0.1)))


def test_the_mujoco_records_pass():
    """The study's MuJoCo records (present in a checkout that has run it; `udeslung
    generate` output is loaded by tests/test_dataset.py)."""
    records = sorted(glob.glob(os.path.join(REPO, "runs", "external8", "records", "*.npz")))
    for p in records:
        assert load_dataset(p).n == 3


# --- 1a: the chord against the cable length ---------------------------------------------


@pytest.mark.parametrize("change, words", [
    ("positions_mm", ["times cable_length = 1 m", "at most 1.5 L + 0.05 m",
                      "drone_pos and load_pos in mm where metres are expected?"]),
    ("attach_mm", ["at most 1.5 L + 0.05 m", "attach in mm where metres are expected?"]),
    ("length_mm", ["cable_length = 1000 m", "at least 0.05 L",
                   "cable_length in mm where metres are expected?"]),
    ("length_cm", ["cable_length = 100 m", "cable_length in cm where metres are expected?"]),
    ("length_tiny", ["is 1 m at sample 0", "1e+12 times cable_length = 1e-12 m",
                     "check the units of drone_pos, load_pos, attach and cable_length"]),
])
def test_a_chord_that_a_cable_cannot_span_names_the_unit_mistake(tmp_path, capsys, change, words):
    d, p = record(), SEED.to_dict()
    if change == "positions_mm":
        d = {**d, **{k: d[k] * 1000 for k in ("drone_pos", "load_pos", "drone_vel", "load_vel")}}
    elif change == "attach_mm":
        p["attach"] = (ATTACH * 1000).tolist()
    elif change == "length_mm":
        p["cable_length"] = [1000.0] * N
    elif change == "length_cm":
        p["cable_length"] = [100.0] * N
    else:
        p["cable_length"] = [1e-12] * N
    path = write_npz(tmp_path / "bad.npz", d, meta(p))
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert msg.startswith(f"dataset {path}: cable ")
    for w in words:
        assert w in msg, (w, msg)
    line = cli_refused(capsys, ["simulate", "--data", path, "--out", str(tmp_path / "out.npz")], tmp_path)
    assert line == f"udeslung simulate: error: {msg}"


def test_the_importer_refuses_positions_in_mm_labelled_metres(tmp_path, capsys, params_file):
    d = record()
    d = {**d, **{k: d[k] * 1000 for k in ("drone_pos", "load_pos", "drone_vel", "load_vel")}}
    csv = write_csv(tmp_path / "mm.csv", d)
    msg = library_error(lambda: import_record("csv", csv, SEED))
    assert "drone_pos and load_pos in mm where metres are expected?" in msg and csv in msg
    line = cli_refused(capsys, import_csv(csv, params_file, tmp_path), tmp_path)
    assert "in mm where metres are expected?" in line
    # the same file with its units said is imported
    ok = write_csv(tmp_path / "ok.csv", d, pos_unit="mm", vel_unit="mm/s")
    assert import_record("csv", ok, SEED).n == N


# --- 1b, 1c: sample rate and time units ----------------------------------------------------


@pytest.mark.parametrize("dt, words", [(2.0, ["sample rate 0.5 Hz", "milliseconds labelled seconds?"]),
                                       (1e-6, ["sample rate 1e+06 Hz", "seconds labelled milliseconds"])])
def test_a_sample_rate_outside_1_hz_to_100_khz_is_a_warning(tmp_path, capsys, params_file, dt, words):
    d = record(omega=0.0, dt=dt)
    path = write_npz(tmp_path / "r.npz", d)
    with pytest.warns(DataWarning) as w:
        ds = load_dataset(path)
    assert ds.t.shape[0] == 60 and len(w) == 1
    for word in words:
        assert word in str(w[0].message)
    csv = write_csv(tmp_path / "r.csv", d)
    out = tmp_path / "o.npz"
    assert main(["--quiet", "import", "csv", csv, "--params", params_file, "--out", str(out)]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("udeslung import: warning: dataset ")
    for word in words:
        assert word in lines[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataWarning)
        assert load_dataset(out).t.shape[0] == 60


def test_a_time_unit_mistake_shows_between_positions_and_velocities(tmp_path, capsys, params_file):
    d = record()
    # timestamps in ms read as seconds: a 1000x slower record whose velocities say otherwise
    slow = {**d, "t": d["t"] * 1000}
    path = write_npz(tmp_path / "ms.npz", slow)
    with warnings.catch_warnings():
        warnings.simplefilter("error", DataWarning)  # the error comes first
        msg = library_error(lambda: load_dataset(path), DatasetError)
    assert "arrays 'drone_pos' and 'drone_vel' disagree" in msg and "a ratio of 0.001" in msg
    assert "timestamps 1000x too large" in msg
    # a CSV header t[ms] on seconds: a 1000x faster record
    csv = write_csv(tmp_path / "s.csv", d, t_unit="ms")
    msg = library_error(lambda: import_record("csv", csv, SEED))
    assert "a ratio of 1e+03" in msg and "seconds labelled ms, e.g. a CSV header t[ms] on seconds?" in msg
    line = cli_refused(capsys, import_csv(csv, params_file, tmp_path), tmp_path)
    assert "t[ms] on seconds" in line
    # recorded velocities of zero while the load moves
    still = {**d, "load_vel": np.zeros_like(d["load_vel"])}
    msg = library_error(lambda: load_dataset(write_npz(tmp_path / "z.npz", still)), DatasetError)
    assert "'load_pos' and 'load_vel'" in msg
    assert "the recorded velocities are zero while the positions move" in msg


# --- 1d: physical bounds ---------------------------------------------------------------------


@pytest.mark.parametrize("field, value, words", [
    ("drone_mass", 1e-9, ["drone_mass", "1e-09 kg", "[1e-06, 10000] kg"]),
    ("load_mass", 225.0e3, ["load_mass", "2.25e+05 kg", "in g where kg is expected?"]),
    ("g", 9810.0, ["'g'", "9810 m/s^2", "[0, 100]"]),
    ("load_inertia", (np.eye(3) * 1e7).tolist(), ["load_inertia", "an eigenvalue is 1e+07 kg m^2"]),
    ("cable_ea", 1e13, ["cable_ea", "1e+13 N"]),
    ("cable_mass", 2e4, ["cable_mass", "2e+04 kg"]),
])
def test_values_outside_wide_physical_bounds(tmp_path, capsys, field, value, words):
    path = write_npz(tmp_path / "r.npz", record(), meta(params_with(**{field: value})))
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert msg.startswith(f"dataset {path}: 'params': field '{field}'")
    for w in words:
        assert w in msg, (w, msg)
    pfile = tmp_path / "p.json"
    pfile.write_text(json.dumps(params_with(**{field: value})))
    msg = library_error(lambda: load_params_file(pfile), ConfigError)
    assert msg.startswith(f"params file {pfile}: field '{field}'")
    csv = write_csv(tmp_path / "r.csv", record())
    line = cli_refused(capsys, import_csv(csv, pfile, tmp_path), tmp_path)
    assert f"field '{field}'" in line


# --- 2: JSON and TOML types are not coerced -------------------------------------------------


@pytest.mark.parametrize("field, value, words", [
    ("load_mass", True, ["field 'load_mass'", "got the boolean true"]),
    ("load_mass", "0.225", ["field 'load_mass'", "got the string '0.225'"]),
    ("load_mass", None, ["field 'load_mass'", "got null"]),
    ("drone_mass", [0.5, False, 0.5], ["field 'drone_mass'", "the boolean false at [1]"]),
    ("cable_length", [1.0, "1", 1.0], ["field 'cable_length'", "the string '1' at [1]"]),
    ("attach", [[0.4, 0.0, 0.0], [0.0, 0.4], [-0.4, -0.4, 0.0]], ["field 'attach'", "ragged list"]),
    ("load_inertia", {"xx": 1.0}, ["field 'load_inertia'", "got a table"]),
    ("cable_length", [1.0, 1.0], ["cable_length", "expected shape (3,) or ()", "got (2,)"]),
])
def test_wrong_json_types_are_errors_by_field_name(tmp_path, capsys, params_file, field, value, words):
    pfile = tmp_path / "p.json"
    pfile.write_text(json.dumps(params_with(**{field: value})))
    msg = library_error(lambda: load_params_file(pfile), ConfigError)
    assert msg.startswith(f"params file {pfile}: ")
    for w in words:
        assert w in msg, (w, msg)
    path = write_npz(tmp_path / "r.npz", record(), meta(params_with(**{field: value})))
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert msg.startswith(f"dataset {path}: ")
    for w in words:
        assert w in msg, (w, msg)
    csv = write_csv(tmp_path / "r.csv", record())
    line = cli_refused(capsys, import_csv(csv, pfile, tmp_path), tmp_path)
    assert words[0] in line
    line = cli_refused(capsys, ["simulate", "--data", path, "--out", str(tmp_path / "o.npz")], tmp_path)
    assert words[-1] in line


def test_toml_booleans_and_strings_are_not_numbers(tmp_path):
    for text, words in [("load_mass = true\n", "got the boolean true"),
                        ('load_mass = "0.225"\n', "got the string '0.225'"),
                        ("cable_length = [1.0, true, 1.0]\n", "the boolean true at [1]")]:
        p = tmp_path / "p.toml"
        p.write_text('preset = "seed"\n' + text)
        msg = library_error(lambda p=p: load_params_file(p), ConfigError)
        assert msg.startswith(f"params file {p}: field ") and words in msg, msg
    p.write_text('preset = "seed"\nload_mass = 1\ncable_length = [1, 1.0, 2]\n')  # integers are numbers
    assert float(load_params_file(p).load_mass) == 1.0


# --- 3: bounded memory on large files -------------------------------------------------------


def _claiming(path, shapes: dict, keep_data=("params",)):
    """An .npz whose members' headers claim `shapes` but hold no data (a few bytes): it
    can be refused from its headers alone, never read."""
    with zipfile.ZipFile(path, "w") as zf:
        for name, shape in shapes.items():
            with zf.open(name + ".npy", "w") as f:
                header = {"descr": "<f8", "fortran_order": False, "shape": shape}
                np.lib.format.write_array_header_1_0(f, header)
        with zf.open("params.npy", "w") as f:
            np.lib.format.write_array(f, np.array(json.dumps(meta())))
    return str(path)


def test_load_dataset_refuses_a_record_over_the_limits_from_its_headers(tmp_path, capsys):
    T = dataset_module.MAX_SAMPLES + 1
    shapes = {"t": (T,), "drone_pos": (T, N, 3), "load_pos": (T, 3)}
    path = _claiming(tmp_path / "long.npz", shapes)
    assert os.path.getsize(path) < 10_000
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert msg.startswith(f"dataset {path}: array 't' has 1,000,001 samples, more than udeslung reads "
                          "(1,000,000, MAX_SAMPLES)")
    assert f"udeslung import npz {path} --map MAP.toml" in msg and "--t0 A --t1 B" in msg and "--dt DT" in msg
    import jax

    from udeslung.ude import ModelSpec, Normalisation, TensionNetwork, save_model

    spec = ModelSpec()
    model = save_model(tmp_path / "model", TensionNetwork(spec, Normalisation.identity(spec.in_size),
                                                          key=jax.random.PRNGKey(0)), n=N)
    for command in (["simulate", "--data", path, "--out", str(tmp_path / "o.npz")],
                    ["evaluate", model, "--data", path, "--out", str(tmp_path / "o.json")]):
        line = cli_refused(capsys, command, tmp_path)
        assert f"error: dataset {path}: array 't' has 1,000,001 samples" in line
    wide = _claiming(tmp_path / "wide.npz", {"t": (10,), "notes": (10, 30_000_000)})
    msg = library_error(lambda: load_dataset(wide), DatasetError)
    assert "its arrays hold 2.24 GiB, more than udeslung reads (2 GiB, MAX_BYTES)" in msg
    headers = npz_headers(path, "x")
    assert headers["drone_pos"].shape == (T, N, 3) and headers["t"].offset is not None


def _source(tmp_path, T=600, dt=0.005, compressed=False):
    """An NPZ source (SI, wxyz) of the consistent record and its identity mapping."""
    d = record(T=T, dt=dt)
    path = tmp_path / ("c.npz" if compressed else "s.npz")
    (np.savez_compressed if compressed else np.savez)(path, **d)
    mapping = {k: {"key": k, "time": "t"} for k in d if k != "t"}
    return str(path), mapping, d


@pytest.mark.parametrize("opts", [ImportOptions(), ImportOptions(dt=0.003),
                                  ImportOptions(t0=0.5, t1=2.0, interp="linear"),
                                  ImportOptions(dt=0.01, t0=0.2, derive_velocities=True)],
                         ids=["own-times", "dt", "t0-t1", "dt-t0-derived"])
def test_a_streamed_import_equals_the_whole_record_import(tmp_path, monkeypatch, opts):
    path, mapping, d = _source(tmp_path)
    if opts.derive_velocities:
        mapping = {k: v for k, v in mapping.items() if not k.endswith("_vel")}
    whole = import_record("npz", path, SEED, opts, mapping=mapping)
    monkeypatch.setattr(_mapped, "STREAM_BYTES", 0)
    monkeypatch.setattr(_assemble, "CHUNK", 40)
    calls = []
    prepare = _assemble._prepare
    monkeypatch.setattr(_assemble, "_prepare",
                        lambda cut, *a: calls.append(len(cut[0].t)) or prepare(cut, *a))
    streamed = import_record("npz", path, SEED, opts, mapping=mapping)
    assert len(calls) > 3 and max(calls) < 200  # read chunk by chunk, never whole
    np.testing.assert_array_equal(streamed.t, whole.t)
    for k in ("drone_pos", "drone_vel", "drone_quat", "drone_omega", "load_pos", "load_vel", "load_quat",
              "load_omega", "thrust", "moment"):
        np.testing.assert_allclose(getattr(streamed, k), getattr(whole, k), rtol=0, atol=1e-12, err_msg=k)
    assert streamed.meta == whole.meta


def test_a_streamed_import_of_a_span_reads_only_that_span(tmp_path, monkeypatch):
    path, mapping, _ = _source(tmp_path, T=3000, dt=0.001)
    monkeypatch.setattr(_mapped, "STREAM_BYTES", 0)
    rows = []
    read = _assemble.LazyArray.read
    monkeypatch.setattr(_assemble.LazyArray, "read",
                        lambda self, lo, hi: rows.append(hi - lo) or read(self, lo, hi))
    ds = import_record("npz", path, SEED, ImportOptions(t0=1.0, t1=1.2), mapping=mapping)
    assert ds.t.shape[0] == 201
    most = 201 + 2 * _assemble._margin(ImportOptions())  # the span and a margin either side
    slices = [r for r in rows if r > 1]  # (the others: single timestamps, the ends and a bisection)
    # each array and its timestamps once, and the time base (the first array's timestamps in the span)
    assert max(slices) <= most and len(slices) == 2 * len(mapping) + 1


def test_a_streamed_import_reads_fortran_order_members(tmp_path, monkeypatch):
    d = record(T=300)
    path = tmp_path / "f.npz"
    np.savez(path, **{k: np.asfortranarray(v) for k, v in d.items()})
    assert npz_headers(str(path), "x")["drone_pos"].fortran_order
    mapping = {k: {"key": k, "time": "t"} for k in d if k != "t"}
    whole = import_record("npz", path, SEED, ImportOptions(dt=0.005), mapping=mapping)
    monkeypatch.setattr(_mapped, "STREAM_BYTES", 0)
    monkeypatch.setattr(_assemble, "CHUNK", 30)
    streamed = import_record("npz", path, SEED, ImportOptions(dt=0.005), mapping=mapping)
    for k in ("drone_pos", "drone_quat", "thrust"):
        np.testing.assert_allclose(getattr(streamed, k), getattr(whole, k), rtol=0, atol=1e-12, err_msg=k)


def test_hdf5_is_streamed_by_slices(tmp_path, monkeypatch):
    d = record(T=400)
    path = tmp_path / "r.h5"
    with h5py.File(path, "w") as f:
        for k, v in d.items():
            f[f"rec/{k}"] = v
    mapping = {k: {"key": f"rec/{k}", "time": "rec/t"} for k in d if k != "t"}
    whole = import_record("hdf5", path, SEED, ImportOptions(dt=0.004), mapping=mapping)
    monkeypatch.setattr(_mapped, "STREAM_BYTES", 0)
    monkeypatch.setattr(_assemble, "CHUNK", 30)
    streamed = import_record("hdf5", path, SEED, ImportOptions(dt=0.004), mapping=mapping)
    np.testing.assert_allclose(streamed.load_pos, whole.load_pos, rtol=0, atol=1e-12)
    np.testing.assert_allclose(streamed.drone_quat, whole.drone_quat, rtol=0, atol=1e-12)


def test_the_importer_refuses_early_what_it_cannot_stream(tmp_path, capsys, monkeypatch, params_file):
    path, mapping, _ = _source(tmp_path)
    mfile = tmp_path / "m.json"
    mfile.write_text(json.dumps(mapping))
    # more time-base samples than a dataset holds, without a span or a grid
    monkeypatch.setattr(_mapped, "MAX_SAMPLES", 100)
    monkeypatch.setattr(_assemble, "MAX_SAMPLES", 100)
    msg = library_error(lambda: import_record("npz", path, SEED, mapping=mapping))
    assert "holds 600 samples, more than a dataset holds (100, MAX_SAMPLES)" in msg
    assert "'t0' and 't1'" in msg and "'dt'" in msg
    argv = ["import", "npz", path, "--map", str(mfile), "--params", params_file,
            "--out", str(tmp_path / "o.npz")]
    line = cli_refused(capsys, argv, tmp_path)
    assert "'t0' (--t0)" in line
    assert main([*argv, "--t0", "0.5", "--t1", "0.9"]) == 0 and capsys.readouterr()
    os.remove(tmp_path / "o.npz")
    # a compressed member too large to read whole
    cpath, _, _ = _source(tmp_path, compressed=True)
    monkeypatch.setattr(_mapped, "WHOLE_BYTES", 1000)
    msg = library_error(lambda: import_record("npz", cpath, SEED, ImportOptions(dt=0.01), mapping=mapping))
    assert "is compressed" in msg and "np.savez, not np.savez_compressed" in msg
    # a file shorter than its headers say
    T = 2000
    claim = _claiming(tmp_path / "claim.npz", {"t": (T,), "load_pos": (T, 3)})
    msg = library_error(lambda: import_record("npz", claim, SEED, ImportOptions(dt=0.01),
                                              mapping={"load_pos": {"key": "load_pos", "time": "t"}}))
    assert f"NPZ {claim}: cannot read array 't'" in msg


def test_a_csv_file_far_over_the_limit_is_refused_before_it_is_read(tmp_path, capsys, monkeypatch,
                                                                     params_file):
    csv = write_csv(tmp_path / "r.csv", record(T=200))
    monkeypatch.setattr(_csv, "MAX_SAMPLES", 50)
    monkeypatch.setattr(_csv, "_SNIFF_BYTES", 4096)
    msg = library_error(lambda: import_record("csv", csv, SEED))
    assert "far more than one import reads from a CSV file (50 data lines, MAX_SAMPLES)" in msg
    line = cli_refused(capsys, import_csv(csv, params_file, tmp_path), tmp_path)
    assert "split it by time" in line
    monkeypatch.setattr(_csv, "MAX_SAMPLES", 150)  # not far over: streamed, and stopped at the limit
    msg = library_error(lambda: import_record("csv", csv, SEED))
    assert "more than 150 data lines" in msg


# --- 4: messages ------------------------------------------------------------------------------


def test_a_transposed_array_is_reported_against_n_from_the_params(tmp_path, capsys):
    d = record(T=8)
    path = write_npz(tmp_path / "r.npz", {**d, "drone_pos": np.swapaxes(d["drone_pos"], 0, 1)})
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert ("array 'drone_pos' has shape (3, 8, 3), expected (8, 3, 3) (T=8 samples from 't', n=3 drones "
            "from the params (attach has 3 rows)); transposed?") in msg
    assert "(8, 8, 3)" not in msg
    line = cli_refused(capsys, ["simulate", "--data", path, "--out", str(tmp_path / "o.npz")], tmp_path)
    assert "expected (8, 3, 3)" in line


@pytest.mark.parametrize("version, found", [("1", "the string '1'"), (True, "the boolean true"),
                                            (1.0, "1.0"), (2, "2")])
def test_format_version_must_be_the_integer_1(tmp_path, version, found):
    path = write_npz(tmp_path / "r.npz", record(), meta(format_version=version))
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert f"format_version is {found}; expected the integer 1 (this udeslung reads version 1)" in msg


def test_truncated_json_names_the_file(tmp_path, capsys, params_file):
    text = json.dumps(SEED.to_dict())
    pfile = tmp_path / "cut.json"
    pfile.write_text(text[: len(text) // 2])
    msg = library_error(lambda: load_params_file(pfile), ConfigError)
    assert msg.startswith(f"params file {pfile}: not valid JSON")
    csv = write_csv(tmp_path / "r.csv", record())
    line = cli_refused(capsys, import_csv(csv, pfile, tmp_path), tmp_path)
    assert str(pfile) in line and "not valid JSON" in line
    m = json.dumps(meta())
    path = tmp_path / "r.npz"
    np.savez(path, **record(), params=np.array(m[: len(m) // 2]))
    msg = library_error(lambda: load_dataset(path), DatasetError)
    assert msg.startswith(f"dataset {path}: 'params' is not valid JSON")
    data = (tmp_path / "r.npz").read_bytes()
    (tmp_path / "half.npz").write_bytes(data[: len(data) // 2])
    half = str(tmp_path / "half.npz")
    line = cli_refused(capsys, ["simulate", "--data", half, "--out", str(tmp_path / "o.npz")], tmp_path)
    assert f"dataset {tmp_path / 'half.npz'}: not a readable .npz file" in line


def test_csv_with_a_byte_order_mark_is_read(tmp_path):
    d = record()
    ds = import_record("csv", write_csv(tmp_path / "bom.csv", d, bom=True), SEED)
    np.testing.assert_allclose(ds.load_pos, d["load_pos"], rtol=0, atol=1e-15)


@pytest.mark.parametrize("sep, name", [(";", "semicolons (';')"), ("\t", "tabs")])
def test_csv_with_another_delimiter_says_which(tmp_path, capsys, params_file, sep, name):
    csv = write_csv(tmp_path / "r.csv", record(), sep=sep)
    msg = library_error(lambda: import_record("csv", csv, SEED))
    assert msg == (f"CSV {csv}: the header (line 1) seems to use {name} between its columns; udeslung reads "
                   "comma-separated values (',', and '.' as the decimal point): write the file with commas")
    line = cli_refused(capsys, import_csv(csv, params_file, tmp_path), tmp_path)
    assert "drone3" not in line and len(line) < 300
    # a comma header over semicolon-separated data lines
    with open(write_csv(tmp_path / "mixed.csv", record())) as f:
        text = f.read().splitlines()
    with open(tmp_path / "mixed.csv", "w") as f:
        f.write("\n".join([text[0]] + [row.replace(",", ";") for row in text[1:]]) + "\n")
    msg = library_error(lambda: import_record("csv", tmp_path / "mixed.csv", SEED))
    assert "line 2 has 1 fields" in msg
    assert "it seems to use semicolons (';') where udeslung expects commas" in msg
