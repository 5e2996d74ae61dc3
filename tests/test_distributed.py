"""A sweep spread over devices and processes (`udeslung.distributed`, docs/scale.md).

The commands run as child processes (each its own JAX backend: `--devices` and the
distributed runtime must be set before it starts), on 127.0.0.1, sharing one persistent
compilation cache. A member's numbers must not depend on how many processes ran it:
every file a sweep writes is compared byte for byte with the one-process run's (its
summary.json without its "run", which says who ran what and how long it took). Several
devices in one process run one multi-device program, which XLA:CPU compiles apart: its
members agree with one device's to rounding (docs/scale.md).
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

import udeslung
from udeslung.distributed import MESH_AXIS, Cluster, allgather, barrier, map_members, member_mesh, share
from udeslung.errors import ConfigError

MEMBERS = 16
# 16 chunks of one member, 1 s each: every round is a solve and a dataset written, so a
# kill after the first member's marker lands while most of the sweep is still to do.
SWEEP = ["sweep", "--trajectory", "circle", "--cable-mass", f"0:0.3:{MEMBERS}", "--duration", "1.0",
         "--dt", "0.05", "--batch", "1", "--threads", "1", "--format", "png"]
TIMEOUT_S = 300


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(argv, env, log: Path) -> subprocess.Popen:
    with open(log, "w") as f:
        return subprocess.Popen([sys.executable, "-m", "udeslung", "--quiet", *argv], env=env, stdout=f,
                                stderr=subprocess.STDOUT, start_new_session=True)


def _sweep(out: Path, env, *extra) -> None:
    log = out.with_suffix(".log")
    proc = _start([*SWEEP, "--out", str(out), *extra], env, log)
    assert proc.wait(timeout=TIMEOUT_S) == 0, log.read_text()


def _processes(out: Path, env, n: int, *extra) -> list[subprocess.Popen]:
    port = _free_port()
    return [_start([*SWEEP, "--out", str(out), "--coordinator", f"127.0.0.1:{port}", "--num-processes",
                    str(n), "--process-id", str(i), *extra], env, out.parent / f"{out.name}.{i}.log")
            for i in range(n)]


def _files(out: Path) -> dict[str, bytes]:
    """Every file of a sweep folder (summary.json without its "run"), by relative path."""
    files = {}
    for p in sorted(out.rglob("*")):
        if p.is_file() and not (p.name.startswith(".") and p.name.endswith(".tmp")):  # a kill's temporaries
            raw = p.read_bytes()
            if p.name == "summary.json":
                raw = json.dumps({k: v for k, v in json.loads(raw).items() if k != "run"}).encode()
            files[str(p.relative_to(out))] = raw
    return files


def _same(a: Path, b: Path) -> None:
    fa, fb = _files(a), _files(b)
    assert sorted(fa) == sorted(fb)
    different = [k for k in fa if fa[k] != fb[k] and not k.endswith((".png", ".pdf"))]
    assert different == []


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    root = tmp_path_factory.mktemp("distributed")
    return {**os.environ, "UDESLUNG_CACHE": str(root / "cache"), "JAX_PLATFORMS": "cpu"}


@pytest.fixture(scope="module")
def one_process(tmp_path_factory, env):
    out = tmp_path_factory.mktemp("one") / "sweep"
    _sweep(out, env)
    return out


def test_two_processes_gather_the_one_process_result(one_process, env, tmp_path):
    out = tmp_path / "two"
    procs = _processes(out, env, 2)
    for i, p in enumerate(procs):
        assert p.wait(timeout=TIMEOUT_S) == 0, (tmp_path / f"two.{i}.log").read_text()
    _same(one_process, out)
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run["processes"] == 2 and run["members_solved"] == MEMBERS
    assert run["members_solved_per_process"] == [MEMBERS // 2, MEMBERS // 2]
    assert len(list(out.glob("member_*.npz"))) == MEMBERS  # each written once, by its owner


def test_two_devices_give_the_one_device_result_to_rounding(one_process, env, tmp_path):
    from udeslung.data.dataset import load_dataset

    out = tmp_path / "devices"
    _sweep(out, env, "--devices", "2")
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run["devices_per_process"] == 2 and run["processes"] == 1
    assert sorted(_files(out)) == sorted(_files(one_process))
    for m in range(MEMBERS):
        a, b = (load_dataset(d / f"member_{m:02d}.npz") for d in (one_process, out))
        for x, y in ((a.load_pos, b.load_pos), (a.drone_pos, b.drone_pos),
                     (a.tension_drone, b.tension_drone), (a.tension_load, b.tension_load)):
            np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-12 * np.max(np.abs(x)))


def test_a_killed_process_then_a_rerun_on_fewer_processes_completes_the_same_sweep(one_process, env,
                                                                                    tmp_path):
    out = tmp_path / "killed"
    procs = _processes(out, env, 2)
    deadline = time.monotonic() + TIMEOUT_S
    while not list((out / "members").glob("member_*.json")):  # the first member is finished
        assert time.monotonic() < deadline and all(p.poll() is None for p in procs)
        time.sleep(0.005)
    os.killpg(procs[1].pid, signal.SIGKILL)  # a lost process: the other one says so and stops
    procs[1].wait()
    assert procs[0].wait(timeout=TIMEOUT_S) == 3
    last = (tmp_path / "killed.0.log").read_text().strip().splitlines()[-1]
    assert "a process of this run was lost" in last and "run the same command again" in last, last
    finished = len(list((out / "members").glob("member_*.json")))
    assert 0 < finished < MEMBERS and not (out / "summary.json").exists()
    _sweep(out, env)  # one process: the same sweep goes on
    _same(one_process, out)
    run = json.loads((out / "summary.json").read_text())["run"]
    assert run["members_finished_before"] == finished and run["members_solved"] == MEMBERS - finished


def test_a_rerun_into_a_finished_sweep_solves_nothing_and_another_sweep_is_refused(one_process, env,
                                                                                     tmp_path):
    out = tmp_path / "again"
    shutil.copytree(one_process, out)
    before = {k: v for k, v in _files(out).items() if not k.startswith("summary")}
    _sweep(out, env)
    assert json.loads((out / "summary.json").read_text())["run"]["members_solved"] == 0
    assert {k: v for k, v in _files(out).items() if not k.startswith("summary")} == before
    proc = subprocess.run([sys.executable, "-m", "udeslung", "--quiet", *SWEEP[:4], "0:0.3:4", *SWEEP[5:],
                           "--out", str(out)], env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode != 0
    (line,) = proc.stderr.strip().splitlines()
    assert "holds members of another sweep" in line and "Traceback" not in proc.stderr


def test_evaluate_spreads_its_windows_over_devices_with_the_same_figures(env, tmp_path):
    from udeslung.cli import main
    from udeslung.ude import ModelSpec, Normalisation, TensionNetwork, save_model

    data = tmp_path / "circle.npz"
    assert main(["--quiet", "generate", "circle", "--duration", "1", "--dt", "0.05", "--out", str(data)]) == 0
    spec = ModelSpec(width=6, final_init=0.1)
    net = TensionNetwork(spec, Normalisation.identity(spec.in_size), key=jax.random.PRNGKey(0))
    model = save_model(str(tmp_path / "net"), net, n=3)
    argv = ["--quiet", "evaluate", model, "--data", str(data), "--horizon", "0.2"]
    assert main([*argv, "--out", str(tmp_path / "e1.json")]) == 0  # this process: one device
    proc = subprocess.run([sys.executable, "-m", "udeslung", *argv, "--devices", "3", "--out",
                           str(tmp_path / "e3.json")], env=env, capture_output=True, text=True,
                          timeout=TIMEOUT_S)  # 5 windows: 2 + 2 + 1 and a padded copy
    assert proc.returncode == 0, proc.stderr
    figures = [{k: v for k, v in json.loads((tmp_path / f"e{d}.json").read_text()).items() if k != "model"}
               for d in (1, 3)]
    # the same figures to rounding: a device's block is a smaller vmapped batch, which XLA
    # vectorises differently (a window's last bits depend on its place in the batch)
    one, three = figures
    assert one["windows"] == three["windows"] == 5 and one["failed"] == three["failed"] == 0
    for k in ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
              "tension_load_rel_rmse"):
        assert three[k] == pytest.approx(one[k], rel=1e-12, abs=0), k
    worst = [f["records"][0]["load_position_max_m"] for f in figures]
    assert worst[1] == pytest.approx(worst[0], rel=1e-12)


@pytest.mark.parametrize("flags, says", [
    (["--coordinator", "127.0.0.1:1"], "give all three"),
    (["--coordinator", "nowhere", "--num-processes", "2", "--process-id", "0"], "expected HOST:PORT"),
    (["--coordinator", "127.0.0.1:1", "--num-processes", "2", "--process-id", "2"], "expected 0 .. 1"),
    (["--devices", "0"], "must be >= 1"),
])
def test_bad_cluster_flags_get_one_line(flags, says, env, tmp_path):
    proc = subprocess.run([sys.executable, "-m", "udeslung", "--quiet", *SWEEP, "--out", str(tmp_path / "s"),
                           *flags], env=env, capture_output=True, text=True, timeout=TIMEOUT_S)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert says in proc.stderr.strip().splitlines()[-1]


# --- the library: one process, the devices it has ------------------------------------------------


def test_map_members_runs_one_block_per_device_and_joins_them():
    mesh = member_mesh(jax.devices()[:1])
    assert mesh.axis_names == (MESH_AXIS,)
    f = map_members(lambda x, scale, name: {"y": x * scale, "name": name}, mesh)
    out = f(np.arange(6.0), np.float64(2.0), "tag")
    np.testing.assert_array_equal(out["y"], np.arange(6.0) * 2.0)
    assert out["name"] == "tag"


def test_share_is_round_robin_and_covers_every_item_once():
    shares = [share(range(7), Cluster(i, 3, (), "cpu")) for i in range(3)]
    assert shares == [[0, 3, 6], [1, 4], [2, 5]]
    barrier("alone")  # nothing to wait for in one process
    np.testing.assert_array_equal(allgather(np.array([1, 2])), [[1, 2]])


def test_the_public_api_names_the_cluster_functions():
    assert udeslung.distributed.cluster().num_processes == 1
    with pytest.raises(ConfigError, match="give all three"):
        udeslung.distributed.initialize("127.0.0.1:1")
