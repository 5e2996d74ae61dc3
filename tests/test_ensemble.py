"""Ensembles of trainings: `udeslung train --seeds ... [--grid ...]` and `udeslung
evaluate ENSEMBLE_DIR` (`udeslung.ude.ensemble`, docs/scale.md)."""

import json
import math
import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from _checks import TINY_TRAIN_CONFIG

from udeslung.cli import main
from udeslung.ude.checkpoint import read_header
from udeslung.ude.ensemble import Member, ensemble_spread, members, spread

CONFIG = TINY_TRAIN_CONFIG


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    root = tmp_path_factory.mktemp("ensemble")
    data = root / "circle.npz"
    rc = main(["--quiet", "generate", "circle", "--duration", "0.3", "--dt", "0.05", "--out", str(data)])
    assert rc == 0
    cfg = root / "train.toml"
    cfg.write_text(CONFIG.format(data=data, iterations=8))
    env = {**os.environ, "UDESLUNG_CACHE": str(root / "cache"), "JAX_PLATFORMS": "cpu"}
    return root, data, cfg, env


@pytest.fixture(scope="module")
def ensemble(setup):
    root, data, cfg, _ = setup
    out = root / "grid"
    rc = main(["--quiet", "train", str(cfg), "--seeds", "1-2", "--grid", "model.width=4,6", "--jobs", "2",
               "--format", "png", "--out", str(out)])
    assert rc == 0
    return out


def _cli(*argv, env):
    return subprocess.Popen([sys.executable, "-m", "udeslung", "--quiet", *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def test_an_ensemble_is_its_members_runs_with_their_spread(setup, ensemble):
    root, _, cfg, _ = setup
    summary = json.loads((ensemble / "ensemble.json").read_text())
    rows = summary["members"]
    assert [(r["seed"], r["model.width"]) for r in rows] == [(1, "4"), (2, "4"), (1, "6"), (2, "6")]
    assert all(r["finished"] for r in rows) and summary["unfinished"] == []
    loss = [r["final_loss"] for r in rows]
    s = summary["spread"]["final_loss"]
    assert s["n"] == 4 and s["mean"] == pytest.approx(np.mean(loss), rel=1e-12)
    assert s["std"] == pytest.approx(np.std(loss, ddof=1), rel=1e-12) and s["std"] > 0
    assert s["min"] == min(loss) and s["max"] == max(loss)
    assert summary["run"]["members_trained"] == 4 and summary["run"]["jobs"] == 2
    csv_lines = (ensemble / "ensemble.csv").read_text().splitlines()
    assert len(csv_lines) == 5 and csv_lines[0].startswith("member,seed,model.width,run_dir")
    # a member is the run `udeslung train --seed S --set KEY=V` makes: byte for byte
    single = root / "single"
    assert main(["--quiet", "train", str(cfg), "--seed", "2", "--set", "model.width=6", "--format", "png",
                 "--out", str(single)]) == 0
    member = ensemble / rows[3]["run_dir"]
    for name in ("model.eqx", "model.json", "history.json"):
        assert (member / name).read_bytes() == (single / name).read_bytes(), name
    (hm, xm), (hs, xs) = (read_header(str(d / "checkpoint.ckpt")) for d in (member, single))
    assert xm == xs and hm["history"] == hs["history"]  # the header's wall time aside


def test_evaluate_reports_an_ensembles_spread(setup, ensemble, tmp_path):
    _, data, _, _ = setup
    out = tmp_path / "eval.json"
    assert main(["--quiet", "evaluate", str(ensemble), "--data", str(data), "--horizon", "0.1",
                 "--baseline", "rigid", "--out", str(out)]) == 0
    e = json.loads(out.read_text())
    assert len(e["members"]) == 4 and e["baselines"]["rigid"]["windows"] >= 1
    figures = [m["tension_drone_rel_rmse"] for m in e["members"]]
    s = e["spread"]["tension_drone_rel_rmse"]
    assert s["n"] == 4 and s["mean"] == pytest.approx(np.mean(figures)) and s["max"] == max(figures)
    assert len({m["model"] for m in e["members"]}) == 4
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "ensemble.json").write_text("{not json")
    argv = ["--quiet", "evaluate", str(bad), "--data", str(data), "--out", str(tmp_path / "b.json")]
    assert main(argv) == 2


def test_a_killed_ensemble_continues_on_two_processes_to_the_same_result(setup, ensemble, tmp_path):
    _, _, cfg, env = setup
    out = tmp_path / "killed"
    argv = ["train", str(cfg), "--seeds", "1-2", "--grid", "model.width=4,6", "--jobs", "1",
            "--format", "png", "--out", str(out)]
    proc = _cli(*argv, env=env)
    deadline = time.monotonic() + 300
    while not list((out / "members").glob("member_*.json")):  # the first member is finished
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()[1]
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.communicate()
    finished = len(list((out / "members").glob("member_*.json")))
    assert 0 < finished < 4 and not (out / "ensemble.json").exists()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    procs = [_cli(*argv, "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(i),
                  env=env) for i in range(2)]
    for p in procs:
        _, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
    summary = json.loads((out / "ensemble.json").read_text())
    assert summary["run"]["members_finished_before"] == finished
    assert summary["run"]["members_trained"] == 4 - finished and summary["run"]["processes"] == 2
    for r in json.loads((ensemble / "ensemble.json").read_text())["members"]:
        for name in ("model.eqx", "history.json"):
            assert (out / r["run_dir"] / name).read_bytes() == (ensemble / r["run_dir"] / name).read_bytes()
    assert summary["spread"] == json.loads((ensemble / "ensemble.json").read_text())["spread"]


@pytest.mark.parametrize("flags, says", [
    (["--seeds", "3-1"], "--seeds: expected A-B"),
    (["--seeds", "1,1"], "expected distinct seeds"),
    (["--grid", "model.width"], "expected KEY=V1,V2"),
    (["--seeds", "1-2", "--grid", "model.nope=1,2"], "member 0"),
    (["--devices", "2"], "apply to an ensemble"),
    (["--seeds", "1-2", "--resume"], "resumes by itself"),
])
def test_bad_ensemble_options_get_one_line(setup, flags, says, tmp_path, capsys):
    _, _, cfg, _ = setup
    try:
        rc = main(["--quiet", "train", str(cfg), *flags, "--out", str(tmp_path / "e")])
    except SystemExit as e:  # argparse's own errors
        rc = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and says in err[0], err


def test_another_ensemble_into_the_same_folder_is_refused(setup, ensemble, capsys):
    _, _, cfg, _ = setup
    rc = main(["--quiet", "train", str(cfg), "--seeds", "5-6", "--out", str(ensemble)])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "holds members of another ensemble" in line


def test_members_and_spread():
    m = members([3, 4], {"a": ["1", "2"], "b": ["x"]})
    assert [(x.index, x.seed, x.settings) for x in m] == [
        (0, 3, (("a", "1"), ("b", "x"))), (1, 4, (("a", "1"), ("b", "x"))),
        (2, 3, (("a", "2"), ("b", "x"))), (3, 4, (("a", "2"), ("b", "x")))]
    assert m[2].overrides == ["seed=3", "a=2", "b=x"] and m[2].name() == "member_002"
    assert members([7]) == [Member(0, 7)]
    s = spread([1.0, 2.0, None, float("nan"), 4.0])
    assert s["n"] == 3 and s["mean"] == pytest.approx(7 / 3) and s["min"] == 1.0 and s["max"] == 4.0
    assert s["std"] == pytest.approx(math.sqrt(((1 - 7 / 3) ** 2 + (2 - 7 / 3) ** 2 + (4 - 7 / 3) ** 2) / 2))
    assert spread([5.0])["std"] == 0.0 and spread([])["mean"] is None
    assert ensemble_spread([{"final_loss": 1.0}, None], ["final_loss"])["final_loss"]["n"] == 1
