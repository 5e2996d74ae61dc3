"""Nothing the user owns is lost or silently replaced: outputs never overwrite inputs or a
run's own files, training validates before it writes, a run knows its data by content,
JSON is strict, failures speak under --quiet, and every file is written atomically."""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest
from _checks import cli_refused, file_digests
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import udeslung as u
from udeslung.cli import main
from udeslung.data.dataset import dataset_from_solution, load_dataset, save_dataset
from udeslung.data.identity import dataset_sha256
from udeslung.errors import ConfigError, DataError
from udeslung.files import atomic_open, atomic_write, check_outputs, file_identity


class _Wiggle(u.AbstractInputs):
    thrust: jnp.ndarray
    phase: jnp.ndarray

    def __call__(self, t, state, params):
        th = self.thrust * (1 + 0.05 * jnp.sin(8 * t + self.phase))
        m = 0.05 * jnp.stack([jnp.sin(6 * t + self.phase), jnp.cos(7 * t + self.phase), 0 * self.phase], -1)
        return th, m


def _record(phase):
    p = u.presets.seed()
    s0, inp, _ = u.hover(p, elastic=True)
    system = u.SlungLoadSystem(params=p, cable=u.ElasticCable(),
                               inputs=_Wiggle(thrust=jnp.asarray(inp.thrust), phase=jnp.arange(3.0) + phase))
    sol = u.simulate(system, s0, jnp.linspace(0.0, 0.3, 7), u.SolverConfig(method="tsit5", rtol=1e-10,
                                                                           atol=1e-12))
    sol.raise_if_failed()
    return dataset_from_solution(sol, p, "test_safe_outputs")


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A folder with two records, a training config on the first, and a finished run."""
    d = tmp_path_factory.mktemp("safe")
    save_dataset(d / "a.npz", _record(0.0))
    save_dataset(d / "b.npz", _record(1.0))
    (d / "train.toml").write_text(
        'seed = 3\n[data]\ntrain = ["a.npz"]\n[model]\nwidth = 6\nfinal_init = 0.1\n'
        '[training]\nmode = "ude"\niterations = 2\nhorizons = [0.1]\ncheckpoint_every = 1\nvalidation = 0.0\n'
        '[solver]\nmethod = "rk4"\ndt = 0.025\n')
    assert main(["--quiet", "train", str(d / "train.toml"), "--out", str(d / "run"), "--format", "png"]) == 0
    return d


# --- an output is never an input ------------------------------------------------------------


def test_an_output_equal_to_an_input_iscli_refused(folder, capsys, tmp_path):
    run = str(folder / "run")
    data = str(folder / "a.npz")
    cli_refused(capsys, ["simulate", "--data", data, "--out", data], folder, "--out", "also an input",
                "--data")
    cli_refused(capsys, ["evaluate", run, "--data", data, "--out", os.path.join(run, "model.json")], folder,
             "--out", "model.json")
    cli_refused(capsys, ["evaluate", run, "--data", data, "--out", os.path.join(run, "config.json")], folder,
             "--out", "config.json")
    (folder / "x.json").write_text("{}")
    cli_refused(capsys, ["evaluate", run, "--data", str(folder / "x.json"), "--out", str(folder / "x.json")],
             folder, "--out", "also an input")
    # the same file under another name (a link) is the same file
    link = tmp_path / "link.npz"
    os.symlink(data, link)
    cli_refused(capsys, ["simulate", "--data", data, "--out", str(link)], folder, "also an input")
    (folder / "map.toml").write_text('t = "t"\n')
    cli_refused(capsys, ["import", "npz", data, "--params", str(folder / "p.json"), "--map",
                      str(folder / "map.toml"), "--out", data], folder, "--out", "also an input", "SOURCE")


def test_check_outputs_through_the_library(folder):
    data = str(folder / "a.npz")
    with pytest.raises(ConfigError, match="also an input"):
        check_outputs({"out": data}, {"data": os.path.join(str(folder), ".", "a.npz")})
    with pytest.raises(ConfigError, match="run folder"):
        check_outputs({"out": str(folder / "run" / "checkpoint.ckpt")}, {})
    check_outputs({"out": str(folder / "run" / "extra.json")}, {"data": data})  # a new file: fine
    check_outputs({"out": str(folder / "run" / "model.json")}, {}, run_folder_ok=["out"])


def test_generate_checks_its_output_before_the_work(folder, capsys, tmp_path):
    (tmp_path / "taken.npz").mkdir()
    cli_refused(capsys, ["generate", "hover", "--duration", "0.1", "--out", str(tmp_path / "taken.npz")],
             tmp_path, "--out", "is a folder")
    assert os.listdir(tmp_path / "taken.npz") == []


# --- train validates everything before it writes -------------------------------------------


def test_train_writes_nothing_before_it_validates(folder, capsys, tmp_path):
    (tmp_path / "bad.toml").write_text('[data]\ntrain = ["missing.npz"]\n')
    existing = tmp_path / "mine"
    existing.mkdir()
    (existing / "config.json").write_text('{"the user": "file"}\n')
    cli_refused(capsys, ["train", str(tmp_path / "bad.toml"), "--out", str(existing)], tmp_path,
                "missing.npz")
    cli_refused(capsys, ["train", str(tmp_path / "bad.toml"), "--out", str(tmp_path / "new")], tmp_path,
             "missing.npz")
    assert not (tmp_path / "new").exists()
    # a valid config never writes over a config.json that is not this run's
    good = tmp_path / "good.toml"
    good.write_text((folder / "train.toml").read_text().replace('"a.npz"', f'"{folder / "a.npz"}"'))
    cli_refused(capsys, ["train", str(good), "--out", str(existing)], tmp_path, "config.json", "exists")


# --- a run knows its data ------------------------------------------------------------------


def test_the_run_records_its_inputs_and_resume_refuses_other_data(folder, capsys, tmp_path):
    run = tmp_path / "run"
    cfg = tmp_path / "train.toml"
    data = tmp_path / "a.npz"
    save_dataset(data, load_dataset(folder / "a.npz"))
    cfg.write_text((folder / "train.toml").read_text())
    assert main(["--quiet", "train", str(cfg), "--out", str(run), "--format", "png"]) == 0
    recorded = json.loads((run / "config.json").read_text())["inputs"]
    history = json.loads((run / "history.json").read_text())
    rows = (run / "history.csv").read_text().splitlines()
    assert rows[0].startswith("iteration,") and len(rows) == len(history) + 1
    col = rows[0].split(",").index("loss")
    assert [float(r.split(",")[col]) for r in rows[1:]] == [h["loss"] for h in history]
    assert recorded["train"] == [file_identity(data)]
    assert recorded["config"]["sha256"] == file_identity(cfg)["sha256"]
    model = json.loads((run / "model.json").read_text())
    assert model["trained_on_files"][0]["sha256"] == file_identity(data)["sha256"]
    # the record replaced under the same name: resume refuses, naming the file
    save_dataset(data, load_dataset(folder / "b.npz"))
    cli_refused(capsys, ["train", str(cfg), "--out", str(run), "--resume"], tmp_path, "--resume",
             "changed", "a.npz", "--allow-data-change")
    # evaluate names the data it was given against the data the model was trained on
    out = tmp_path / "eval.json"
    assert main(["evaluate", str(run), "--data", str(data), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "warning: --data" in err and "changed since the model was trained on it" in err
    report = json.loads(out.read_text())
    assert report["data"][0]["sha256"] == file_identity(data)["sha256"] and report["data"][0]["role"] is None
    assert report["trained_on"][0]["sha256"] == recorded["train"][0]["sha256"]
    # the explicit override goes on, and says so
    assert main(["train", str(cfg), "--out", str(run), "--resume", "--allow-data-change"]) == 0
    assert "resuming on changed data" in capsys.readouterr().err


def test_the_trainer_refuses_to_resume_on_other_records(folder, tmp_path):
    from udeslung.ude import load_config
    from udeslung.ude.training import Trainer

    cfg = load_config(str(folder / "train.toml"))
    a, b = load_dataset(folder / "a.npz"), load_dataset(folder / "b.npz")
    assert dataset_sha256(a) != dataset_sha256(b)
    assert dataset_sha256(a) == dataset_sha256(load_dataset(folder / "a.npz"))
    Trainer(cfg, [a], run_dir=str(tmp_path)).run()
    with pytest.raises(DataError, match="written for other data"):
        Trainer(cfg, [b], run_dir=str(tmp_path)).run(resume=True)
    Trainer(cfg, [b], run_dir=str(tmp_path)).run(resume=True, allow_data_change=True)


# --- a run's own files, read back --------------------------------------------------------------


@pytest.mark.parametrize("text, words", [
    ("[1, 2]", ["config.json", "expected a JSON object", "list"]),
    ('{"solver": {"method": "rk4", "bogus": 1}}', ["config.json", "bogus"]),
    ('{"solver": ', ["config.json", "not valid JSON"]),
])
def test_a_bad_run_config_is_a_user_file_error(folder, capsys, tmp_path, text, words):
    run = tmp_path / "run"
    run.mkdir()
    for name in ("model.json", "model.eqx"):
        (run / name).write_bytes((folder / "run" / name).read_bytes())
    (run / "config.json").write_text(text)
    argv = ["evaluate", str(run), "--data", str(folder / "a.npz"), "--out", str(tmp_path / "e.json")]
    cli_refused(capsys, argv, tmp_path, *words)


# --- failure speaks; JSON is strict --------------------------------------------------------------


def test_a_sweep_where_every_member_fails_says_so_under_quiet(capsys, tmp_path):
    out = tmp_path / "sweep"
    rc = main(["--quiet", "sweep", "--cable-mass", "0.05,0.1", "--duration", "0.3", "--step", "0.05",
               "--min-bead-mass", "1e-4", "--no-datasets", "--format", "png", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3, err
    assert "FAILED" in err and "every one of the 2 members failed" in err
    text = (out / "summary.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))


def test_write_json_is_strict():
    from udeslung.cli._common import strict_json

    assert strict_json({"a": float("nan"), "b": [1.0, float("inf")], "c": np.float64("nan"), "d": 2}) == {
        "a": None, "b": [1.0, None], "c": None, "d": 2}


# --- atomic, durable writes ----------------------------------------------------------------------


def test_atomic_writes_are_fsynced_and_leave_nothing_on_failure(tmp_path, monkeypatch):
    import udeslung.files as files

    target = tmp_path / "kept.txt"
    target.write_text("previous")
    with pytest.raises(RuntimeError), atomic_open(target, "w") as f:
        f.write("half")
        raise RuntimeError("killed mid-write")
    assert target.read_text() == "previous" and os.listdir(tmp_path) == ["kept.txt"]
    synced = []
    real = os.fsync
    monkeypatch.setattr(files.os, "fsync", lambda fd: (synced.append(os.path.realpath(f"/proc/self/fd/{fd}")),
                                                       real(fd))[1])
    atomic_write(target, "new")
    assert target.read_text() == "new" and os.listdir(tmp_path) == ["kept.txt"]
    assert str(tmp_path) in synced  # the folder, after the rename
    assert any(os.path.basename(p).startswith(".kept.txt.") for p in synced)  # the file, before it


def test_dataset_json_and_checkpoint_writers_are_atomic(tmp_path, monkeypatch):
    """Every writer goes through `atomic_open`: a failure inside it leaves the old file."""
    import udeslung.files as files
    from udeslung.cli._common import write_json
    from udeslung.ude.checkpoint import save_checkpoint

    ds = _record(0.0)
    paths = {"ds": tmp_path / "d.npz", "js": tmp_path / "m.json", "ck": tmp_path / "c.ckpt"}
    save_dataset(paths["ds"], ds)
    write_json(paths["js"], {"a": 1})
    save_checkpoint(str(paths["ck"]), (jnp.zeros(2),), {"next_iteration": 0})
    before = file_digests(tmp_path)

    def broken(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(files.os, "replace", broken)
    for write in (lambda: save_dataset(paths["ds"], ds), lambda: write_json(paths["js"], {"a": 2}),
                  lambda: save_checkpoint(str(paths["ck"]), (jnp.ones(2),), {"next_iteration": 1})):
        with pytest.raises(OSError):
            write()
    assert file_digests(tmp_path) == before


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner, max_size=4),
    max_leaves=20)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obj=_json_values)
def test_any_value_is_written_as_strict_json(tmp_path, obj):
    """Property: whatever nested value a command writes, the file is strict JSON (no
    NaN / Infinity), reads back with every non-finite float as null and every other
    value as it was, and no temporary file is left beside it."""
    import math

    from udeslung.cli._common import write_json

    def expect(v):
        if isinstance(v, float):
            return v if math.isfinite(v) else None
        if isinstance(v, list):
            return [expect(x) for x in v]
        if isinstance(v, dict):
            return {k: expect(x) for k, x in v.items()}
        return v

    path = tmp_path / "out.json"
    write_json(path, obj)
    text = path.read_text()
    back = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert back == expect(obj)
    assert os.listdir(tmp_path) == ["out.json"]
