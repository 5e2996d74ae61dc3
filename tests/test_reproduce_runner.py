"""The study runner on a tiny plan of its own (the real plan's smoke run is in
test_reproduce.py)."""

import json
import os
import sys

import pytest
from _checks import hover_dataset

import udeslung as u
from udeslung.cli import cmd_reproduce, main

PLAN = """
[[step]]
name = "sim"
title = "a short hover"
run = ["simulate", "--data", "{out}/hover.npz", "--out", "{out}/sim.npz"]
smoke = ["--solver", "rk4", "--step", "0.05"]

[[step.targets]]
name = "something that is not there"
file = "{out}/nothing.json"
key = "x"
max = 1.0

[[step.targets]]
name = "met"
file = "{out}/m.json"
key = "a.b.1"
max = 1.0

[[step.targets]]
name = "missed"
file = "{out}/m.json"
key = "a.b.1"
min = 0.9

[[step]]
name = "after"
needs = ["sim"]
run = ["simulate", "--help"]
"""


def test_runner_writes_summary_and_report(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    out = tmp_path / "out"
    out.mkdir()
    (out / "m.json").write_text(json.dumps({"a": {"b": [0.0, 0.5]}}))
    hover_dataset(out / "hover.npz", 3, "test")
    args = ["--quiet", "reproduce", "--smoke", "--jobs", "1", "--plan", str(plan), "--out", str(out)]
    assert main(args) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["mode"] == "smoke" and summary["jobs"] == 1
    assert [s["status"] for s in summary["steps"]] == ["ok", "ok"]
    assert summary["steps"][0]["command"].endswith("--solver rk4 --step 0.05")
    missing, met, missed = summary["steps"][0]["targets"]
    assert missing["pass"] is None and "FileNotFoundError" in missing["error"]
    assert met["pass"] is True and met["value"] == 0.5
    assert missed["pass"] is False
    assert summary["targets_total"] == 3 and summary["targets_passed"] == 1
    report = (out / "report.md").read_text()
    assert "| sim | something that is not there | — | ≤ 1.0 | missing |" in report
    assert "| sim | missed | 0.5 | ≥ 0.9 | **no** |" in report


FIGURE_STEP = """
import json, sys
from matplotlib.figure import Figure
fig = Figure(figsize=(2, 2))
fig.add_subplot().plot([0, 1])
fig.savefig(sys.argv[1] + "/fig/a.png")
json.dump({"x": 0.5}, open(sys.argv[1] + "/fig/m.json", "w"))
"""


def test_docs_gets_the_report_and_its_figures_and_only_its_own_page_is_replaced(tmp_path, capsys):
    out, docs, args = _figure_study(
        tmp_path, figures='"{out}/fig/a.png", "{out}/fig/missing.png"',
        targets='[[step.targets]]\nname = "x small"\nfile = "{out}/fig/m.json"\nkey = "x"\nmax = 1.0\n')
    (docs / "study").mkdir()  # a folder of the same name, not written by reproduce: refused
    assert main(args) == 2
    assert "--docs: " in capsys.readouterr().err
    (docs / "study").rmdir()
    assert main(args) == 0
    (docs / "study" / "stale.png").write_bytes(b"old")
    assert main(args) == 0  # its own page and folder: rewritten
    page = (docs / "study.md").read_text()
    assert page.splitlines()[1] == "# udeslung reproduce (full mode)"
    assert "| f | x small | 0.5 | ≤ 1.0 | yes |" in page
    assert "![a.png](study/fig/a.png)" in page and str(tmp_path) not in page
    assert "`python OUT/fig.py OUT` — ok" in page
    assert (docs / "study" / "fig" / "a.png").read_bytes() == (out / "fig" / "a.png").read_bytes()
    assert sorted(p.name for p in (docs / "study").rglob("*") if p.is_file()) == ["a.png"]  # stale.png gone

    (docs / "study.md").write_text("# my notes\n")
    assert main(args) == 2
    assert "--docs: " in capsys.readouterr().err and (docs / "study.md").read_text() == "# my notes\n"


def test_runner_skips_dependents_of_a_failed_step(tmp_path):
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN.replace('"--out", "{out}/sim.npz"', '"--out", "{out}/sim.npz", "--rtol", "-1"'))
    out = tmp_path / "out"
    assert main(["--quiet", "reproduce", "--jobs", "1", "--plan", str(plan), "--out", str(out)]) == 1
    steps = json.loads((out / "summary.json").read_text())["steps"]
    assert steps[0]["status"].startswith("failed")
    assert steps[1]["status"] == "skipped"


@pytest.mark.parametrize(
    "text, message",
    [
        ("[[step]]\nname='a'\nrun=[]\nbogus=1\n", "unknown key"),
        ("[[step]]\nrun=['simulate']\n", "needs 'name' and 'run'"),
        ("[[step]]\nname='a'\nrun=[]\nneeds=['b']\n", "not an earlier step"),
        ("oops = [", "not valid TOML"),
    ],
)
def test_bad_plans_exit_2_with_one_line(tmp_path, capsys, text, message):
    plan = tmp_path / "plan.toml"
    plan.write_text(text)
    assert main(["reproduce", "--plan", str(plan), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


SLEEPER = """
import json, sys, time
t0 = time.time()
time.sleep(float(sys.argv[2]))
json.dump({"start": t0, "end": time.time()}, open(sys.argv[1], "w"))
print("slept", sys.argv[2])
sys.exit(int(sys.argv[3]))
"""


def _sleep_step(name, seconds=0.6, code=0, **extra):
    lines = [f'[[step]]\nname = "{name}"',
             f'run = ["python", "{{out}}/sleep.py", "{{out}}/{name}.json", "{seconds}", "{code}"]']
    lines += [f"{k} = {json.dumps(v)}" for k, v in extra.items()]
    return "\n".join(lines) + "\n"


def test_parallel_runner_overlaps_independent_steps_and_respects_needs_and_exclusive(tmp_path):
    # a ∥ b; c needs a and is exclusive, so it waits for b too and holds back d (which needs a
    # as well, so that it is ready no sooner than c, whichever of a and b ends first: the
    # workers start up at different speeds); f fails, so e (needing it) is skipped; g is not
    # run in smoke mode and h, which needs it, still runs.
    plan = tmp_path / "plan.toml"
    # (a and b sleep long enough to overlap although the second worker may start a second late)
    plan.write_text(_sleep_step("a", 1.5) + _sleep_step("b", 2.5)
                    + _sleep_step("c", needs=["a"], exclusive=True) + _sleep_step("d", needs=["a"])
                    + _sleep_step("f", 0.1, code=3) + _sleep_step("e", needs=["f"])
                    + _sleep_step("g", skip_in=["smoke"]) + _sleep_step("h", 0.1, needs=["g"]))
    out = tmp_path / "out"
    out.mkdir()
    (out / "sleep.py").write_text(SLEEPER)
    code = main(["--quiet", "reproduce", "--smoke", "--jobs", "2", "--plan", str(plan), "--out", str(out)])
    assert code == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["jobs"] == 2
    status = {s["name"]: s["status"] for s in summary["steps"]}
    assert [s["name"] for s in summary["steps"]] == list("abcdfegh")
    assert status == {"a": "ok", "b": "ok", "c": "ok", "d": "ok", "f": "failed (exit 3)", "h": "ok",
                      "e": "skipped", "g": "not run in smoke mode"}
    t = {n: json.loads((out / f"{n}.json").read_text()) for n in "abcdh"}
    assert t["a"]["start"] < t["b"]["end"] and t["b"]["start"] < t["a"]["end"]  # a and b overlapped
    assert t["c"]["start"] >= max(t["a"]["end"], t["b"]["end"])  # exclusive: alone
    assert t["d"]["start"] >= t["c"]["end"]
    assert not (out / "g.json").exists()
    assert (out / "logs" / "b.log").read_text().strip() == "slept 2.5"
    assert "up to 2 steps at once" in (out / "report.md").read_text()


def test_jobs_and_skip_in_are_validated(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text("[[step]]\nname='a'\nrun=['simulate', '--help']\nskip_in=['fast']\n")
    assert main(["reproduce", "--plan", str(plan), "--out", str(tmp_path / "o")]) == 2
    assert "skip_in: unknown mode(s) ['fast']" in capsys.readouterr().err
    plan.write_text("[[step]]\nname='a'\nrun=['simulate', '--help']\n")
    assert main(["reproduce", "--jobs", "0", "--plan", str(plan), "--out", str(tmp_path / "o")]) == 2
    assert "--jobs: must be >= 1 or 'auto', got 0" in capsys.readouterr().err
    assert main(["reproduce", "--jobs", "two", "--plan", str(plan), "--out", str(tmp_path / "o")]) == 2
    assert "--jobs: expected a whole number >= 1 or 'auto', got 'two'" in capsys.readouterr().err


def test_auto_jobs_is_the_usable_cpus_capped_and_never_below_one(monkeypatch):
    from udeslung.cli import cmd_reproduce as r

    assert [r.auto_jobs(n) for n in (1, 2, 3, 64)] == [1, 2, 3, r.MAX_AUTO_JOBS]
    assert r.auto_jobs(0) == 1
    monkeypatch.setattr(r.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    assert r.auto_jobs() == 2 and r.parse_jobs("auto") == 2 and r.parse_jobs(" AUTO ") == 2
    assert r.parse_jobs("3") == 3
    from udeslung.cli import cmd_sweep

    assert cmd_sweep.parse_threads("auto") == 2 and cmd_sweep.parse_threads("3") == 3


def test_worker_runs_steps_in_process_and_survives_a_failing_one(tmp_path):
    # the protocol of `udeslung.cli._worker`: one JSON request per line, one answer per step;
    # a `python` step is a child of the worker, its output goes to the step's log
    import subprocess
    import sys

    script = tmp_path / "pid.py"
    script.write_text("import os\nprint('parent', os.getppid())\n")
    proc = subprocess.Popen([sys.executable, "-m", "udeslung.cli._worker"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    requests = [(["no-such-command"], "bad.log"), (["--quiet", "simulate", "--help"], "help.log"),
                (["python", str(script)], "pid.log")]
    out, _ = proc.communicate("".join(json.dumps({"argv": a, "log": str(tmp_path / log)}) + "\n"
                                      for a, log in requests), timeout=120)
    assert [json.loads(line)["code"] for line in out.splitlines()] == [2, 0, 0]
    assert proc.returncode == 0
    assert "invalid choice: 'no-such-command'" in (tmp_path / "bad.log").read_text()
    assert "usage: udeslung simulate" in (tmp_path / "help.log").read_text()
    assert (tmp_path / "pid.log").read_text().split() == ["parent", str(proc.pid)]


TICKER = """
import sys, time
for k in range(1, 30):
    print(f"tick {k}", flush=True)
    time.sleep(0.1)
print("half a line, not yet ended", end="", flush=True)
time.sleep(1.0)
"""


def test_parallel_runner_echoes_the_newest_line_of_each_running_steps_log(tmp_path, capsys, monkeypatch):
    from udeslung.cli import cmd_reproduce

    monkeypatch.setattr(cmd_reproduce, "RELAY_EVERY_S", 0.5)
    plan = tmp_path / "plan.toml"
    plan.write_text('[[step]]\nname = "t"\nrun = ["python", "{out}/tick.py"]\n' + _sleep_step("a", 0.1))
    for name, quiet in (("out", []), ("quiet", ["--quiet"])):
        out = tmp_path / name
        out.mkdir()
        (out / "sleep.py").write_text(SLEEPER)
        (out / "tick.py").write_text(TICKER)
        assert main([*quiet, "reproduce", "--jobs", "2", "--plan", str(plan), "--out", str(out)]) == 0
        err = capsys.readouterr().err
        echoed = [ln for ln in err.splitlines() if ln.startswith("[1/2] t: tick ")]
        if quiet:
            assert "tick" not in err
            continue
        assert echoed, err
        ticks = [int(ln.split()[-1]) for ln in echoed]
        assert ticks == sorted(set(ticks))  # the newest line each time, never one twice
        assert "half a line" not in err  # whole lines only


KILLER = """
import os, signal
os.kill(os.getppid(), signal.SIGKILL)
"""


def test_parallel_runner_replaces_a_worker_that_dies(tmp_path):
    # k kills the worker running it: k fails, the others still run (one of them after k,
    # in the replacement worker)
    plan = tmp_path / "plan.toml"
    plan.write_text('[[step]]\nname = "k"\nrun = ["python", "{out}/kill.py"]\n'
                    + _sleep_step("a", 0.1) + _sleep_step("b", 0.1, needs=["k"]) + _sleep_step("c", 0.1))
    out = tmp_path / "out"
    out.mkdir()
    (out / "sleep.py").write_text(SLEEPER)
    (out / "kill.py").write_text(KILLER)
    code = main(["--quiet", "reproduce", "--jobs", "2", "--plan", str(plan), "--out", str(out)])
    assert code == 1
    status = {s["name"]: s["status"] for s in json.loads((out / "summary.json").read_text())["steps"]}
    assert status == {"k": "failed (exit -9)", "a": "ok", "b": "skipped", "c": "ok"}


DELAYED_KILLER = """
import os, subprocess, sys
code = f"import os, signal, time; time.sleep(1.0); os.kill({os.getppid()}, signal.SIGKILL)"
subprocess.Popen([sys.executable, "-c", code], start_new_session=True)
"""


def test_parallel_runner_replaces_a_worker_killed_while_idle(tmp_path):
    # k returns at once and has its worker killed a second later, while it waits for c and
    # d (which need the 3 s step a): they must run in the replacement, not be sent to the
    # dead worker (the runner would then wait for them for ever, hence the timeout)
    import subprocess
    import sys

    plan = tmp_path / "plan.toml"
    plan.write_text(_sleep_step("a", 3.0) + '[[step]]\nname = "k"\nrun = ["python", "{out}/kill.py"]\n'
                    + _sleep_step("c", 0.1, needs=["a"]) + _sleep_step("d", 0.1, needs=["a"]))
    out = tmp_path / "out"
    out.mkdir()
    (out / "sleep.py").write_text(SLEEPER)
    (out / "kill.py").write_text(DELAYED_KILLER)
    run = subprocess.run([sys.executable, "-m", "udeslung", "--quiet", "reproduce", "--jobs", "2",
                          "--plan", str(plan), "--out", str(out)], timeout=120)
    assert run.returncode == 0
    status = {s["name"]: s["status"] for s in json.loads((out / "summary.json").read_text())["steps"]}
    assert status == {"a": "ok", "k": "ok", "c": "ok", "d": "ok"}


def test_the_default_plan_needs_only_the_installed_package():
    """The study runs from a wheel in any folder: its plan and every config a step
    names ship in the package (`udeslung/studies/configs/`), and no step runs a script
    of the source tree."""
    import importlib.resources
    import pathlib

    from udeslung.cli import _commands
    from udeslung.cli import cmd_reproduce as r

    plan = r.default_plan()
    configs = pathlib.Path(plan).parent
    assert configs == pathlib.Path(str(importlib.resources.files("udeslung.studies").joinpath("configs")))
    for step in r.load_plan(plan):
        for key in ("run", "quick_run", "smoke_run", "quick", "smoke"):
            argv = step.get(key, [])
            assert not argv or argv[0] != "python", (step["name"], key, argv)
            if key.endswith("run"):
                assert argv == [] or argv[0] in _commands(), (step["name"], argv)
            for arg in argv:
                if "{configs}/" in arg:
                    assert (configs / arg.split("{configs}/", 1)[1]).is_file(), (step["name"], arg)
                assert "experiments" not in arg, (step["name"], arg)


def test_a_step_that_needs_an_absent_extra_is_reported_skipped(tmp_path):
    """`requires`: a step whose optional extra is not installed does not run; the study
    says so (status `skipped: needs the optional extra …`) and still succeeds."""
    plan = tmp_path / "plan.toml"
    plan.write_text("[[step]]\nname='a'\nrun=['simulate', '--help']\nrequires=['no_such_extra_module']\n")
    out = tmp_path / "out"
    assert main(["--quiet", "reproduce", "--jobs", "1", "--plan", str(plan), "--out", str(out)]) == 0
    (step,) = json.loads((out / "summary.json").read_text())["steps"]
    assert step["status"] == ("skipped: needs the optional extra no_such_extra_module "
                              "(pip install 'udeslung[no_such_extra_module]')")


def _files(*folders):
    """Every file under `folders`, path → bytes (to check that nothing was written)."""
    return {str(p): p.read_bytes() for d in folders if d.exists()
            for p in sorted(d.rglob("*")) if p.is_file()}


@pytest.mark.parametrize(
    "name",
    ["../escape", "logs/../../escape", "a/b", "/abs", "", ".hidden", "_worker0", "a..b", "-x", "a b", 5],
)
def test_a_step_name_that_could_leave_its_folder_is_refused_before_anything_is_written(tmp_path, capsys,
                                                                                         name):
    # a step's name is the name of its log (OUT/logs/NAME.log): a bad one is a one-line
    # plan error, before the output folder or any log is touched
    plan = tmp_path / "plan.toml"
    plan.write_text(f"[[step]]\nname = {json.dumps(name)}\nrun = ['simulate', '--help']\n")
    out = tmp_path / "out"
    (out / "logs").mkdir(parents=True)
    (out / "logs" / "old.log").write_text("kept\n")
    (out / "summary.json").write_text('{"old": true}\n')
    (tmp_path / "escape.log").write_text("outside\n")
    before = _files(tmp_path)
    for jobs in ("1", "2"):
        assert main(["--quiet", "reproduce", "--jobs", jobs, "--plan", str(plan), "--out", str(out)]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1, err
        assert err.startswith(f"udeslung reproduce: error: plan {plan}: step {name!r}: ")
        assert "a step name must match [A-Za-z0-9][A-Za-z0-9_.-]*" in err and "no '..'" in err
        assert _files(tmp_path) == before


def test_two_steps_of_one_name_are_refused(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text("[[step]]\nname = 'a'\nrun = ['simulate', '--help']\n" * 2)
    out = tmp_path / "out"
    assert main(["reproduce", "--plan", str(plan), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"udeslung reproduce: error: plan {plan}: step 'a': two steps have this name; "
                   "step names must be unique")
    assert not out.exists()


@pytest.mark.parametrize("figure", ["{out}/../outside.png", "{out}/fig/../../outside.png", "/elsewhere/x.png",
                                    "{out}", "{configs}/x.png"])
def test_docs_refuses_a_figure_whose_copy_would_leave_docs_study(tmp_path, capsys, figure):
    # the copy of a figure is DOCS/study/<its path under OUT>: a figure outside OUT would be
    # copied outside DOCS/study, so the plan is refused before any step runs
    plan = tmp_path / "plan.toml"
    plan.write_text(f'[[step]]\nname = "f"\nrun = ["python", "{{out}}/fig.py", "{{out}}"]\n'
                    f"figures = [{json.dumps(figure)}]\n")
    out, docs = tmp_path / "out", tmp_path / "docs"
    (out / "fig").mkdir(parents=True)
    (out / "fig.py").write_text(FIGURE_STEP)
    (docs / "study").mkdir(parents=True)
    (docs / "study.md").write_text(cmd_reproduce.GENERATED + "\n# an earlier study\n")
    (docs / "study" / "old.png").write_bytes(b"old figure")
    (tmp_path / "outside.png").write_bytes(b"not a copy")
    before = _files(tmp_path)
    args = ["--quiet", "reproduce", "--jobs", "1", "--plan", str(plan), "--out", str(out),
            "--docs", str(docs)]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert err.startswith(f"udeslung reproduce: error: plan {plan}: step 'f': figure ")
    assert "is not inside --out" in err
    assert _files(tmp_path) == before  # the step did not run (it would write fig/a.png)


def test_publish_checks_every_copy_before_it_removes_the_old_figures(tmp_path):
    # the same check in `publish` itself, given a summary whose figure lies outside OUT
    out, docs = tmp_path / "out", tmp_path / "docs"
    (out / "fig").mkdir(parents=True)
    (out / "fig" / "a.png").write_bytes(b"a")
    (docs / "study").mkdir(parents=True)
    (docs / "study.md").write_text(cmd_reproduce.GENERATED + "\n")
    (docs / "study" / "old.png").write_bytes(b"old")
    (tmp_path / "x.png").write_bytes(b"x")
    before = _files(tmp_path)
    summary = {"plan": str(tmp_path / "plan.toml"),
               "steps": [{"name": "s", "figures": [str(out / "fig" / "a.png"), str(tmp_path / "x.png")]}]}
    with pytest.raises(u.ConfigError, match=r"step 's': figure .*x.png is not inside --out"):
        cmd_reproduce.publish(summary, str(out), str(docs))
    assert _files(tmp_path) == before


def test_docs_refuses_a_study_folder_that_is_a_link(tmp_path, capsys):
    plan = tmp_path / "plan.toml"
    plan.write_text('[[step]]\nname = "f"\nrun = ["simulate", "--help"]\n')
    docs, elsewhere = tmp_path / "docs", tmp_path / "elsewhere"
    docs.mkdir()
    elsewhere.mkdir()
    (elsewhere / "keep.png").write_bytes(b"keep")
    (docs / "study.md").write_text(cmd_reproduce.GENERATED + "\n")
    (docs / "study").symlink_to(elsewhere, target_is_directory=True)
    before = _files(docs, elsewhere)
    assert main(["reproduce", "--plan", str(plan), "--out", str(tmp_path / "out"), "--docs", str(docs)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"udeslung reproduce: error: --docs: {docs / 'study'} is a link, not the folder "
                   "reproduce --docs writes; move it away or choose another folder")
    assert _files(docs, elsewhere) == before and not (tmp_path / "out").exists()


def _figure_study(tmp_path, figures: str = '"{out}/fig/a.png"', targets: str = ""):
    """A one-step plan whose step draws `OUT/fig/a.png` (`FIGURE_STEP`), published with
    `--docs`: `(out, docs, argv)`. `figures`: the step's figure list (TOML items);
    `targets`: TOML appended to the step."""
    plan = tmp_path / "plan.toml"
    plan.write_text('[[step]]\nname = "f"\nrun = ["python", "{out}/fig.py", "{out}"]\n'
                    f'figures = [{figures}]\n' + targets)
    out, docs = tmp_path / "out", tmp_path / "docs"
    (out / "fig").mkdir(parents=True)
    docs.mkdir()
    (out / "fig.py").write_text(FIGURE_STEP)
    args = ["--quiet", "reproduce", "--jobs", "1", "--plan", str(plan), "--out", str(out),
            "--docs", str(docs)]
    return out, docs, args


@pytest.mark.parametrize("fails", ["report.md", "summary.json", "study.md", "a.png"])
def test_the_runners_files_are_replaced_whole_or_not_at_all(tmp_path, capsys, monkeypatch, fails):
    # the last step of each atomic write (the rename over the final name) fails: the earlier
    # file is still there, byte for byte, and no temporary file is left behind
    import os

    out, docs, args = _figure_study(tmp_path)
    assert main(args) == 0
    (out / "fig.py").write_text(FIGURE_STEP.replace("[0, 1]", "[1, 0]"))  # the rerun's figure differs
    kept = [p for p in (out / "report.md", out / "summary.json", docs / "study.md") if p.name == fails]
    before = {p: p.read_bytes() for p in kept}
    real = os.replace

    def replace(src, dst, *a, **k):
        if os.path.basename(dst) == fails:
            raise OSError(5, "Input/output error (simulated)", dst)
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "simulated" in err and fails in err
    assert {p: p.read_bytes() for p in kept} == before
    assert not [p for p in tmp_path.rglob("*.tmp")]
    if fails == "a.png":
        assert not (docs / "study" / "fig" / "a.png").exists()


def test_a_first_publish_cut_short_does_not_block_the_next_one(tmp_path, capsys, monkeypatch):
    # killed (here: failing) while it copies the figures of its first page: the page is
    # written first, so the next run owns docs/study and replaces it
    import os

    out, docs, args = _figure_study(tmp_path)
    real = os.replace

    def replace(src, dst, *a, **k):
        if os.path.basename(dst) == "a.png":
            raise OSError(5, "Input/output error (simulated)", dst)
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    assert main(args) == 2
    assert "simulated" in capsys.readouterr().err
    assert (docs / "study.md").read_text().startswith(cmd_reproduce.GENERATED)
    monkeypatch.undo()
    assert main(args) == 0
    assert (docs / "study" / "fig" / "a.png").read_bytes() == (out / "fig" / "a.png").read_bytes()


FAILING_PLAN = """
[[step]]
name = "bad"
run = ["simulate", "--data", "{out}/no_such.npz", "--out", "{out}/sim.npz"]

[[step]]
name = "after"
needs = ["bad"]
run = ["simulate", "--help"]

[[step]]
name = "good"
run = ["simulate", "--help"]
"""


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_failed_and_skipped_steps_are_reported_under_quiet(tmp_path, capsys, jobs):
    plan = tmp_path / "plan.toml"
    plan.write_text(FAILING_PLAN)
    out = tmp_path / "out"
    assert main(["--quiet", "reproduce", "--jobs", jobs, "--plan", str(plan), "--out", str(out)]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    why = f"udeslung simulate: error: dataset {out}/no_such.npz"
    failed = [ln for ln in lines if ln.startswith("[1/3] bad: failed (exit 2) in ")]
    assert len(failed) == 1, lines
    if jobs == "2":  # the step's own error line is in its log, and repeated here
        assert f"(log {out}/logs/bad.log: {why}" in failed[0]
    else:  # the step ran in this process and printed it itself
        assert any(ln.startswith(why) for ln in lines), lines
    assert "[2/3] after: skipped (needs failed step(s) ['bad'])" in lines
    assert lines[-1].startswith(f"wrote {out}/summary.json and report.md: 0/0 targets met, "
                                "2 step(s) failed (bad, after), ")
    assert not any("good" in ln for ln in lines)  # progress stays quiet
    # and a bad plan under --quiet: one line, exit status 2
    plan.write_text("[[step]]\nname = 'a/b'\nrun = []\n")
    assert main(["--quiet", "reproduce", "--jobs", jobs, "--plan", str(plan), "--out", str(out)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_worker_dies_with_the_reproduce_process_that_started_it(tmp_path):
    # The parent starts a worker and gives it a long step, then is SIGKILLed: the worker
    # must not run on (and write) after it; without the request it would wait 60 s.
    import signal
    import subprocess
    import textwrap
    import time

    log = tmp_path / "step.log"
    parent = textwrap.dedent(f"""
        import json, subprocess, sys, time
        w = subprocess.Popen([sys.executable, "-m", "udeslung.cli._worker"], stdin=subprocess.PIPE,
                             stdout=subprocess.PIPE, text=True)
        w.stdin.write(json.dumps({{"argv": ["python", "-c", "import time; time.sleep(60)"],
                                   "log": {str(log)!r}}}) + "\\n")
        w.stdin.flush()
        print(w.pid, flush=True)
        time.sleep(120)
    """)
    proc = subprocess.Popen([sys.executable, "-c", parent], stdout=subprocess.PIPE, text=True)
    worker = int(proc.stdout.readline())
    deadline = time.monotonic() + 60
    while not log.exists() and time.monotonic() < deadline:  # the worker has taken the step
        time.sleep(0.1)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stdout.close()
    deadline = time.monotonic() + 10
    alive = True
    while alive and time.monotonic() < deadline:
        try:
            os.kill(worker, 0)
            with open(f"/proc/{worker}/stat") as f:
                alive = f.read().split(")")[1].split()[0] != "Z"
        except (ProcessLookupError, FileNotFoundError):
            alive = False
        time.sleep(0.1)
    assert not alive, "the worker outlived the process that started it"


def test_a_step_is_shown_as_the_user_would_type_it():
    from udeslung.cli.cmd_reproduce import shown_command

    subs = {"out": "/abs/runs/x", "configs": "/site/udeslung/studies/configs"}
    ran = "udeslung --quiet train /site/udeslung/studies/configs/a.toml --out /abs/runs/x/a --set 'k=[1, 2]'"
    shown = shown_command(ran, subs, "runs/x")
    assert shown == "udeslung train CONFIGS/a.toml --out runs/x/a --set 'k=[1, 2]'"
