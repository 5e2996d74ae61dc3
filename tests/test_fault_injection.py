"""Fault injection: `udeslung train`, `udeslung sweep` and `udeslung reproduce` killed
with SIGKILL at seeded random moments, then resumed (`train --resume`) or run again
(a sweep rerun into its folder resumes from its members' completion markers; reproduce
has no resume: a rerun redoes every step).

Each command first runs once uninterrupted (the baseline, which also gives its wall
time T); its folder is then moved aside, so that the chain that follows writes the same
paths (the files record some of them). The chain: start, kill (SIGKILL to the command's
process group: the command and any child it started) at `uniform(0, 1) * T` after the
start, check the folder, start again (resuming where the command can), ... until the
command's quota of kills is reached; a last uninterrupted start finishes it. A start
that ends before its kill time is not killed: its wall time becomes T (the machine's load
changes as the chains end).

The kill times come from `random.Random` seeded per command, so each chain draws the
same fractions of T on every run; where they land in the command's work still depends
on the machine's speed. A kill at a random moment rarely falls inside a write, so each
chain then has two watched starts, killed the moment a chosen file of the baseline (one
figure, one other file, drawn with the same generator) appears or changes: a file
written in place is caught part-written there, one renamed into place whole. Checked:

(b) after every kill, every file under its final name is complete: JSON parses, a
    `.npz` loads (`load_dataset`), a checkpoint reads (`read_header`, which checks its
    SHA-256) and its loss history is a prefix of the baseline's; every other file is
    one the baseline also has, with the same content (the commands are deterministic,
    so a file written whole is the baseline's). The temporaries of `udeslung.files`
    (`.NAME.*.tmp`) are not final names: a kill leaves them behind, by design. Figures
    (`.png`) are checked apart (`test_a_killed_command_leaves_no_figure_half_written`).
(a) the finished chain's folder holds the baseline's files, each byte-identical to the
    baseline's, wall-clock timings excepted (`_comparable`: a JSON file with timing fields
    is compared without them, a checkpoint without its header's `wall_s`, a report without
    its times).

The three chains run at once, each in its own processes (the machine's cores are
shared); the commands share one persistent compilation cache (`UDESLUNG_CACHE`).
"""

import concurrent.futures
import dataclasses
import json
import os
import random
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from _checks import TINY_TRAIN_CONFIG, hover_dataset

from udeslung.data.dataset import load_dataset
from udeslung.ude.checkpoint import read_header

SEED = 11
KILLS = {"train": 2, "sweep": 3, "reproduce": 15}  # 20 in all: the study is the quickest to run
MAX_STARTS = 40  # per chain: starts that end before their kill time do not count as kills
TIMEOUT_S = 300  # any one process

# Fields that hold wall-clock times: left out of every comparison (they differ from run to run).
# metrics.json and a checkpoint's header: wall_s; the sweep's summary.json: its "run" (the
# wall time, throughput and how many members this run solved, which a resumed run lowers);
# the study's summary.json: wall_s (of the study and of each
# step) and started_s; report.md and study.md: "total wall time X s" and "in X s".
TIMINGS = {"wall_s", "started_s", "throughput_sim_s_per_wall_s"}
MD_TIMINGS = (re.compile(r"total wall time [0-9.]+ s"), re.compile(r" in [0-9.]+ s\b"))

TRAIN_CONFIG = TINY_TRAIN_CONFIG.replace("{iterations}", "40")

SWEEP = ["sweep", "--trajectory", "circle", "--cable-mass", "0:0.3:3", "--duration", "0.3", "--dt", "0.05",
         "--batch", "2", "--threads", "1", "--format", "png"]

PLAN = """
[[step]]
name = "sim"
run = ["simulate", "--data", "{configs}/hover.npz", "--out", "{out}/sim/hover.npz", "--solver", "rk4",
       "--step", "0.05"]

[[step]]
name = "again"
needs = ["sim"]
run = ["simulate", "--data", "{out}/sim/hover.npz", "--out", "{out}/sim/again.npz", "--solver", "rk4",
       "--step", "0.05"]

[[step]]
name = "fig"
needs = ["again"]
run = ["python", "{configs}/fig.py", "{out}"]
figures = ["{out}/fig/a.png"]
[[step.targets]]
name = "x small"
file = "{out}/fig/m.json"
key = "x"
max = 1.0
"""

# The plan's script writes its own files whole (temporary file, then rename): only
# udeslung's writes are under test.
FIGURE_SCRIPT = """
import json, os, sys
from matplotlib.figure import Figure
folder = os.path.join(sys.argv[1], "fig")
os.makedirs(folder, exist_ok=True)
fig = Figure(figsize=(2, 2))
fig.add_subplot().plot([0, 1, 0.5])
fig.savefig(os.path.join(folder, ".a.png.tmp"), format="png")
os.replace(os.path.join(folder, ".a.png.tmp"), os.path.join(folder, "a.png"))
with open(os.path.join(folder, ".m.json.tmp"), "w") as f:
    json.dump({"x": 0.5}, f)
os.replace(os.path.join(folder, ".m.json.tmp"), os.path.join(folder, "m.json"))
"""


def _temporary(path: Path) -> bool:
    """A temporary file of `udeslung.files.atomic_open` (or of the plan's script)."""
    return path.name.startswith(".") and path.name.endswith(".tmp")


def _final_files(folder: Path) -> dict[str, Path]:
    """The files under their final names below `folder`, by relative path."""
    return {str(p.relative_to(folder)): p for p in sorted(folder.rglob("*"))
            if p.is_file() and not _temporary(p)}


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k not in TIMINGS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _comparable(path: Path):
    """The content of `path` that must equal the baseline's: its bytes, but for the
    wall-clock timings (`TIMINGS`, `MD_TIMINGS`): a JSON file that has timing fields as
    its JSON without them, a checkpoint as its header without them and its payload, a
    report (`.md`) without its times. Raises if the file is not complete (JSON that does
    not parse, a dataset that does not load, a checkpoint whose checksum fails)."""
    if path.suffix == ".ckpt":
        header, payload = read_header(str(path))
        return _strip(header), payload
    raw = path.read_bytes()
    if path.suffix == ".npz":
        load_dataset(path)
    elif path.suffix == ".json":
        data = json.loads(raw)
        if isinstance(data, dict) and "sweep" in data:  # a sweep's summary.json
            data = {k: v for k, v in data.items() if k != "run"}
            return json.dumps(_strip(data), sort_keys=True)
        if _strip(data) != data:
            return json.dumps(_strip(data), sort_keys=True)
    elif path.suffix == ".md":
        text = raw.decode()
        for pattern in MD_TIMINGS:
            text = pattern.sub("", text)
        return text
    return raw


@dataclasses.dataclass
class Chain:
    """One command's baseline and kill chain (`_run_chain`)."""

    name: str
    argv: object  # (folder, resume) -> the command line after `udeslung --quiet`, writing below folder
    resumable: object  # folder -> True if the next start resumes (train: a checkpoint exists)
    prepare: object = None  # folder -> None: made ready for the baseline and for the chain
    kills: int = 0
    watched_kills: int = 0
    starts: int = 0
    expected_s: float = 0.0  # T: the wall time of the latest uninterrupted start
    finished_early: int = 0
    temporaries: int = 0
    baseline_s: float = 0.0
    wall_s: float = 0.0
    problems: list = dataclasses.field(default_factory=list)
    figure_problems: list = dataclasses.field(default_factory=list)  # (b) on a .png


def _start(argv, env, log: Path):
    with open(log, "ab") as err:
        return subprocess.Popen([sys.executable, "-m", "udeslung", "--quiet", *argv], env=env,
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err,
                                start_new_session=True)


def _kill(proc):
    os.killpg(proc.pid, signal.SIGKILL)  # the command and any child it started
    proc.wait(timeout=60)


def _stat(path: Path):
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _kill_when_written(proc, path: Path) -> None:
    """Kill `proc` the moment the file `path` appears or changes (a new inode, size or
    time): a file written in place is then caught part-written; one renamed into place
    is whole."""
    before = _stat(path)
    while proc.poll() is None:
        if _stat(path) != before:
            _kill(proc)
            return
        time.sleep(0.0005)


def _check_after_kill(chain: Chain, baseline: dict, work: Path, label: str):
    """(b): every file under its final name is complete (module docstring)."""
    chain.temporaries = sum(_temporary(p) for p in work.rglob("*"))
    for rel, path in _final_files(work).items():
        problems = chain.figure_problems if path.suffix == ".png" else chain.problems
        try:
            got = _comparable(path)
        except Exception as e:  # noqa: BLE001 - reported with the file's name
            problems.append(f"{label}: {rel} is not complete ({type(e).__name__}: {e})")
            continue
        if rel not in baseline:
            problems.append(f"{label}: {rel} is not a file of the uninterrupted run")
        elif path.suffix == ".ckpt":
            want = baseline[rel]
            history, total = got[0]["history"], len(want[0]["history"])
            if history != want[0]["history"][:len(history)]:
                problems.append(f"{label}: {rel}: its loss history is not the uninterrupted run's")
            if len(history) == total and got != want:
                problems.append(f"{label}: {rel}: the last checkpoint differs from the uninterrupted run's")
        elif got != baseline[rel]:
            problems.append(f"{label}: {rel} ({path.stat().st_size} bytes, the uninterrupted run's "
                            f"{(Path(work).parent / 'baseline' / rel).stat().st_size}) differs from the "
                            "uninterrupted run's: a partial file")


def _run_chain(chain: Chain, root: Path, env: dict) -> Chain:
    t_all = time.perf_counter()
    rng = random.Random(f"{SEED}-{chain.name}")
    work, log = root / "work", root / "stderr.log"
    root.mkdir(parents=True, exist_ok=True)
    work.mkdir()
    if chain.prepare is not None:
        chain.prepare(work)
    t0 = time.perf_counter()
    proc = _start(chain.argv(work, False), env, log)
    if proc.wait(timeout=TIMEOUT_S) != 0:
        chain.problems.append(f"the uninterrupted run failed (exit {proc.returncode}); see {log}")
        return chain
    chain.baseline_s = chain.expected_s = time.perf_counter() - t0
    work.rename(root / "baseline")  # the chain writes the same paths
    work.mkdir()
    if chain.prepare is not None:
        chain.prepare(work)
    baseline = {rel: _comparable(p) for rel, p in _final_files(root / "baseline").items()}
    # the files a watched start is killed at: one figure and one other file of the baseline's
    figures = sorted(rel for rel in baseline if rel.endswith(".png"))
    others = sorted(rel for rel in baseline if not rel.endswith(".png"))
    watched = [rng.choice(group) for group in (figures, others) if group]
    while chain.starts < MAX_STARTS and (chain.kills < KILLS[chain.name] or watched):
        resume = chain.resumable(work)
        how = "resumed" if resume else "fresh"
        t0 = time.perf_counter()
        proc = _start(chain.argv(work, resume), env, log)
        chain.starts += 1
        if chain.kills < KILLS[chain.name]:  # at a random moment
            at = rng.uniform(0.0, 1.0) * chain.expected_s
            label = f"kill {chain.kills + 1} ({how} start, at {at:.2f} s)"
            try:
                proc.wait(timeout=at)
            except subprocess.TimeoutExpired:
                _kill(proc)
        else:  # the moment a chosen file is written
            target = watched.pop(0)
            label = f"watched kill ({how} start, as {target} was written)"
            _kill_when_written(proc, work / target)
        if proc.returncode == -signal.SIGKILL:
            if label.startswith("kill"):
                chain.kills += 1
            else:
                chain.watched_kills += 1
            _check_after_kill(chain, baseline, work, label)
        elif proc.returncode == 0:
            chain.finished_early += 1
            chain.expected_s = time.perf_counter() - t0
        else:
            chain.problems.append(f"start {chain.starts} ({how}) failed with exit {proc.returncode} "
                                  f"after a kill; see {log}")
            return chain
    proc = _start(chain.argv(work, chain.resumable(work)), env, log)
    if proc.wait(timeout=TIMEOUT_S) != 0:
        chain.problems.append(f"the last start failed (exit {proc.returncode}); see {log}")
        return chain
    final = {rel: _comparable(p) for rel, p in _final_files(work).items()}
    if sorted(final) != sorted(baseline):
        chain.problems.append(f"the files differ: {sorted(set(final) ^ set(baseline))}")
    chain.problems += [f"(a): {rel} differs from the uninterrupted run's" for rel in sorted(baseline)
                       if rel in final and final[rel] != baseline[rel]]
    chain.wall_s = time.perf_counter() - t_all
    return chain


@pytest.fixture(scope="module")
def chains(tmp_path_factory):
    root = tmp_path_factory.mktemp("faults")
    inputs = root / "inputs"
    inputs.mkdir()
    env = {**os.environ, "UDESLUNG_CACHE": str(root / "cache"), "JAX_PLATFORMS": "cpu"}
    hover_dataset(inputs / "hover.npz", 5, "test_fault_injection")
    (inputs / "fig.py").write_text(textwrap.dedent(FIGURE_SCRIPT))
    (inputs / "plan.toml").write_text(PLAN)
    record = inputs / "circle.npz"
    (inputs / "train.toml").write_text(TRAIN_CONFIG.format(data=record))

    def train_argv(work, resume):
        return ["train", str(inputs / "train.toml"), "--out", str(work / "run"), "--format", "png",
                *(["--resume"] if resume else [])]

    train = Chain("train", train_argv, lambda work: (work / "run" / "checkpoint.ckpt").exists())
    sweep = Chain("sweep", lambda work, resume: [*SWEEP, "--out", str(work / "sweep")], lambda work: False)
    plan = str(inputs / "plan.toml")

    def study_argv(work, resume):
        return ["reproduce", "--jobs", "1", "--plan", plan, "--out", str(work / "out"),
                "--docs", str(work / "docs")]

    study = Chain("reproduce", study_argv, lambda work: False, prepare=lambda work: (work / "docs").mkdir())

    def prepare_train():  # a short exact record (differential flatness), then the chain
        made = subprocess.run([sys.executable, "-m", "udeslung", "--quiet", "generate", "circle",
                               "--duration", "0.3", "--dt", "0.05", "--out", str(record)], env=env,
                              timeout=TIMEOUT_S, capture_output=True, text=True)
        assert made.returncode == 0, made.stderr
        return _run_chain(train, root / "train", env)

    t0 = time.perf_counter()
    with concurrent.futures.ThreadPoolExecutor(max_workers=3) as pool:
        jobs = [pool.submit(prepare_train), pool.submit(_run_chain, sweep, root / "sweep", env),
                pool.submit(_run_chain, study, root / "reproduce", env)]
        done = {c.name: c for c in (j.result() for j in jobs)}
    kills, watched = (sum(getattr(c, k) for c in done.values()) for k in ("kills", "watched_kills"))
    print(f"\nfault injection: {kills} kills at random moments and {watched} as a chosen file was written, "
          f"in {time.perf_counter() - t0:.0f} s")
    for c in done.values():
        print(f"  {c.name}: baseline {c.baseline_s:.1f} s, {c.kills} + {c.watched_kills} kills in {c.starts} "
              f"starts ({c.finished_early} ended before their kill), {c.temporaries} temporaries at the last "
              f"kill, chain {c.wall_s:.0f} s")
        for line in c.figure_problems:
            print(f"    {line}")
    return done


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(KILLS))
def test_a_killed_command_leaves_only_whole_files_and_resumes_to_the_same_result(chains, name):
    chain = chains[name]
    assert chain.problems == [], "\n".join(chain.problems)
    assert chain.kills == KILLS[name], (chain.kills, chain.starts)


@pytest.mark.slow
def test_at_least_twenty_kills_in_all(chains):
    assert sum(c.kills for c in chains.values()) >= 20


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(KILLS))
def test_a_killed_command_leaves_no_figure_half_written(chains, name):
    # every figure is written atomically (`udeslung.plots._style.save`); the study's are
    # the plan's (its script writes them whole) and the copies `reproduce --docs` makes
    assert chains[name].figure_problems == [], "\n".join(chains[name].figure_problems)
