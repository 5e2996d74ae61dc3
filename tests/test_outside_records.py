"""Records and systems from outside udeslung's generators, through the command line:
`generate --params FILE`, a record written by hand with its controller
(docs/dataset.md, "Controller arrays"), and `evaluate` with physics baselines that
have mass, the hybrid's prior beside the model, and failed rollouts counted."""

import json
import re
from pathlib import Path

import jax
import numpy as np
import pytest

import udeslung as u
from udeslung.cli import main
from udeslung.data.dataset import load_dataset

DATASET_DOC = Path(__file__).resolve().parent.parent / "docs" / "dataset.md"


def one_error_line(capsys, argv, status=2) -> str:
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == status and len(err) == 1, (rc, err)
    assert "Traceback" not in err[0] and "internal error" not in err[0]
    return err[0]


# --- generate --params FILE ---------------------------------------------------------------


def test_generate_takes_a_params_file_instead_of_a_preset(tmp_path, capsys):
    toml = tmp_path / "system.toml"
    toml.write_text('preset = "seed"\ncable_length = 1.5   # m\nload_mass = 0.3      # kg\n')
    out = tmp_path / "hover.npz"
    assert main(["--quiet", "generate", "hover", "--params", str(toml), "--duration", "0.5",
                 "--out", str(out)]) == 0
    p = load_dataset(out).system_params()
    assert np.all(np.asarray(p.cable_length) == 1.5) and float(p.load_mass) == 0.3
    # the hover holds the heavier load on the longer cables: drones 1.5 m above their attachments
    ds = load_dataset(out)
    np.testing.assert_allclose(ds.drone_pos[0, :, 2] - ds.load_pos[0, 2], 1.5, atol=1e-9)
    np.testing.assert_allclose(np.sum(ds.tension_load[0, :, 2]), 0.3 * 9.81, rtol=1e-9)
    # a full JSON file of SystemParams fields (here the x500's)
    js = tmp_path / "x500.json"
    js.write_text(json.dumps(u.get_preset("x500").to_dict()))
    assert main(["--quiet", "generate", "hover", "--params", str(js), "--duration", "0.5",
                 "--out", str(tmp_path / "x500.npz")]) == 0
    assert float(load_dataset(tmp_path / "x500.npz").system_params().load_mass) == 1.66


def test_generate_params_file_errors_are_one_line(tmp_path, capsys):
    out = str(tmp_path / "x.npz")
    missing = str(tmp_path / "nope.toml")
    line = one_error_line(capsys, ["generate", "hover", "--params", missing, "--out", out])
    assert missing in line and "params file" in line
    bad = tmp_path / "bad.toml"
    bad.write_text('preset = "seed"\ncable_lenght = 1.5\n')
    line = one_error_line(capsys, ["generate", "hover", "--params", str(bad), "--out", out])
    assert "unknown key(s) ['cable_lenght']" in line and str(bad) in line and "cable_length" in line
    bad.write_text('preset = "seed"\nload_mass = -1.0\n')
    line = one_error_line(capsys, ["generate", "hover", "--params", str(bad), "--out", out])
    assert "load_mass" in line and "-1" in line
    usage = usage_error(capsys, ["generate", "hover", "--params", str(bad), "--preset", "seed", "--out", out])
    assert "--preset" in usage and "--params" in usage and "not allowed with" in usage
    assert not Path(out).exists()


def usage_error(capsys, argv) -> str:
    """An argparse usage error: exit status 2 and one line."""
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert e.value.code == 2 and len(err) == 1, err
    return err[0]


# --- a record written by hand, with its controller -----------------------------------------


def doc_blocks():
    text = DATASET_DOC.read_text(encoding="utf-8")
    section = text[text.index('## Controller arrays (`data.inputs = "controller"`)'):]
    section = section[:section.index("\n## ", 1)]
    return re.findall(r"```python\n(.*?)```", section, re.S)


def test_a_hand_written_record_carries_its_controller_and_rolls_out(tmp_path, monkeypatch, capsys):
    from udeslung.ude.data import _REF_FIELDS, has_controller, make_windows
    from udeslung.ude.evaluation import rollout_windows

    monkeypatch.chdir(tmp_path)
    write, use = doc_blocks()
    ns = {}
    exec(compile(write, "docs/dataset.md", "exec"), ns)
    # the docs name every field the library looks for, and the gains' keys
    text = DATASET_DOC.read_text(encoding="utf-8")
    for f in _REF_FIELDS:
        assert f"`reference_{f}`" in text, f
    for key in ("kx", "kv", "kr", "komega"):
        assert f"`{key}`" in text, key
    exec(compile(use, "docs/dataset.md", "exec"), ns)
    report = ns["report"]
    assert report["failed_windows"] == [] and report["load_position_rmse_m"] < 1e-9
    ds = ns["ds"]
    assert has_controller(ds) and ds.meta["generator"] == "my simulator"

    # The law's feed-forward is the record's thrust at the recorded hover (the cable's
    # weight added from the params), so the controller really is in the loop:
    w = make_windows([ds], 50, inputs="controller")
    first = jax.tree_util.tree_map(lambda x: x[0], w)
    s0 = jax.tree_util.tree_map(lambda x: x[0], first.target)
    thrust, moment = first.inputs(first.ts[0], s0, first.params)
    np.testing.assert_allclose(np.asarray(thrust), ds.thrust[0], rtol=1e-12)
    assert float(np.max(np.abs(np.asarray(moment)))) < 1e-12
    # ... and a reference 5 cm further along world x pulls the rigid-cable system there
    # (recorded inputs: it stays at the hover)
    shifted = ds.extras["reference_pos"] + np.array([0.05, 0.0, 0.0])
    ds2 = type(ds)(**{**{k: getattr(ds, k) for k in ds.__dataclass_fields__},
                      "extras": {**ds.extras, "reference_pos": shifted}})
    solver = u.SolverConfig(method="rk4", dt=0.01)
    for inputs, lo, hi in (("controller", 0.02, 0.06), ("recorded", -1e-9, 1e-9)):
        win = make_windows([ds2], 100, inputs=inputs)
        pred, ok = rollout_windows(u.RigidCable(), win, solver, 1)
        dx = float(np.asarray(pred.load.pos)[0, -1, 0])
        assert bool(ok[0]) and lo < dx < hi, (inputs, dx)


# --- evaluate: baselines with mass, the prior beside the model, failed rollouts -------------


def _save_net(path, spec):
    from udeslung.ude import Normalisation, TensionNetwork, save_model

    net = TensionNetwork(spec, Normalisation.identity(spec.in_size), key=jax.random.PRNGKey(0))
    return save_model(path, net, n=3)


@pytest.fixture(scope="module")
def heavy_record(tmp_path_factory):
    """A 1 s closed-loop circle flown with 0.2 kg cables (2 beads), sampled at 50 Hz."""
    out = tmp_path_factory.mktemp("heavy") / "heavy.npz"
    assert main(["--quiet", "generate", "circle", "--cable-model", "lumped", "--cable-mass", "0.2",
                 "--duration", "1", "--dt", "0.02", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_evaluate_physics_baselines_with_mass_and_the_prior(tmp_path, capsys, heavy_record):
    from udeslung.ude import ModelSpec

    # a chain hybrid whose correction starts at zero: its prior alone is the model itself
    model = _save_net(tmp_path / "hybrid", ModelSpec(kind="massive", output="structured", physics="chain",
                                                     beads=2, width=6, final_init=0.0))
    out = tmp_path / "eval.json"
    assert main(["--quiet", "evaluate", model, "--data", str(heavy_record), "--inputs", "controller",
                 "--baseline", "elastic", "--baseline", "chain", "--baseline", "lumped",
                 "--out", str(out)]) == 0
    ev = json.loads(out.read_text())
    base = ev["baselines"]
    assert set(base) == {"elastic", "chain", "lumped"} and ev["baseline"]["model"] == "elastic"
    assert base["chain"]["beads"] == base["lumped"]["beads"] == 2  # the chain hybrid's beads
    for fig in (ev, ev["prior"], *base.values()):
        assert fig["failed"] == 0 and fig["windows"] == 1 and fig["failed_windows"] == []
    # the truth's own model (spring beads, same mass, length and beads) follows the record;
    # the link chain with the record's mass is within millimetres; massless cables are not
    assert base["lumped"]["load_position_rmse_m"] < 1e-3
    assert base["chain"]["load_position_rmse_m"] < 5e-3
    assert base["elastic"]["load_position_rmse_m"] > 10 * base["chain"]["load_position_rmse_m"]
    assert base["chain"]["tensions_along"] == "rollout"
    assert base["elastic"]["tensions_along"] == "recorded states"
    assert base["chain"]["tension_load_rel_rmse"] < 0.1 < base["elastic"]["tension_load_rel_rmse"]
    # the hybrid's prior is reported beside the model, on the same windows
    assert ev["prior"]["model"] == "chain"
    for k in ("load_position_rmse_m", "tension_drone_rel_rmse"):
        assert abs(ev["prior"][k] - ev[k]) <= 1e-9 * ev[k], k


def test_massless_baselines_take_the_chord_of_a_sagging_cable(tmp_path, heavy_record):
    # A massless cable's length in a window: at most L, and short enough to span the
    # recorded chord at the window's start with the recorded tension (elastic).
    from udeslung.ude.evaluation import massless_lengths

    ds = load_dataset(heavy_record)
    starts = np.arange(ds.t.shape[0])
    rigid, elastic = massless_lengths(ds, starts, "rigid"), massless_lengths(ds, starts, "elastic")
    assert np.all(rigid <= 1.0) and np.all(elastic <= rigid)
    assert np.min(rigid) < 1.0 - 1e-3  # the 0.2 kg cables sag: chords a millimetre and more short of L
    # a taut massless elastic record keeps its length L: its chord is L (1 + T/EA)
    out = tmp_path / "elastic_hover.npz"
    assert main(["--quiet", "simulate", "--cable-model", "elastic", "--trajectory", "hover", "--duration",
                 "0.2", "--dt", "0.05", "--out", str(out)]) == 0
    el = load_dataset(out)
    starts = np.arange(el.t.shape[0])
    np.testing.assert_allclose(massless_lengths(el, starts, "elastic"), 1.0, rtol=1e-9)
    # a rigid record (chord L): the rigid baseline keeps L, the elastic one is as long as
    # carries the recorded tension over that chord
    flat = load_dataset(_flat_record(tmp_path))
    starts = np.arange(flat.t.shape[0])
    np.testing.assert_allclose(massless_lengths(flat, starts, "rigid"), 1.0, rtol=1e-12)
    tension = np.linalg.norm(flat.tension_drone, axis=-1)
    np.testing.assert_allclose(massless_lengths(flat, starts, "elastic"), 1.0 / (1.0 + tension / 2000.0),
                               rtol=1e-12)


def _flat_record(folder):
    out = folder / "flat.npz"
    if not out.exists():
        argv = ["--quiet", "generate", "circle", "--duration", "1", "--dt", "0.05", "--out", str(out)]
        assert main(argv) == 0
    return out


def test_evaluate_counts_and_names_non_finite_rollouts(tmp_path, capsys, monkeypatch):
    # A rollout that goes non-finite (here the second window of every call, made NaN) is
    # counted and named, and the figures are those of the other windows, never NaN.
    from udeslung.ude import ModelSpec, evaluation

    data = _flat_record(tmp_path)
    model = _save_net(tmp_path / "net", ModelSpec(width=6, final_init=0.0))
    argv = ["--quiet", "evaluate", model, "--data", str(data), "--horizon", "0.25", "--baseline", "elastic"]
    assert main([*argv, "--out", str(tmp_path / "clean.json")]) == 0
    clean = json.loads((tmp_path / "clean.json").read_text())
    real = evaluation.rollout_windows

    def poisoned(model, windows, solver, substeps=1, devices=None):
        pred, ok = real(model, windows, solver, substeps, devices)
        pred = jax.tree_util.tree_map(lambda x: x.at[1, -1].set(np.nan) if x.ndim >= 2 else x, pred)
        return pred, ok

    monkeypatch.setattr(evaluation, "rollout_windows", poisoned)
    assert main([*argv, "--out", str(tmp_path / "bad.json")]) == 0
    bad = json.loads((tmp_path / "bad.json").read_text())
    for fig, ref in ((bad, clean), (bad["baseline"], clean["baseline"])):
        assert fig["windows"] == ref["windows"] == 4 and fig["failed"] == 1
        assert fig["failed_windows"] == [f"record 0 ('{data}') window t = 0.25…0.5 s"]
        assert fig["load_position_rmse_m"] is not None and np.isfinite(fig["load_position_rmse_m"])
        assert fig["records"][0]["failed"] == 1
    assert "NaN" not in (tmp_path / "bad.json").read_text()


def test_evaluate_option_errors(tmp_path, capsys):
    from udeslung.ude import ModelSpec

    data = _flat_record(tmp_path)
    model = _save_net(tmp_path / "net", ModelSpec(width=6))
    out = str(tmp_path / "e.json")
    argv = ["evaluate", model, "--data", str(data), "--out", out]
    line = one_error_line(capsys, [*argv, "--baseline-beads", "3"])
    assert "--baseline-beads applies to --baseline chain or lumped only" in line
    line = one_error_line(capsys, [*argv, "--baseline", "chain", "--baseline-beads", "0"])
    assert "--baseline-beads" in line and ">= 1" in line
    line = usage_error(capsys, [*argv, "--baseline", "catenary"])
    assert "invalid choice: 'catenary'" in line and "'chain'" in line and "'lumped'" in line
