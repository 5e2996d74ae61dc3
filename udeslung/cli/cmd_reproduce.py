"""`udeslung reproduce`: run the paper's study end to end from a study plan.

The plan (`experiments/reproduce.toml` by default) lists steps, each a `udeslung`
command line (or `python SCRIPT ...` for an experiment script, run with this
interpreter), with extra arguments for `--quick` and `--smoke`, and the targets its
output must meet (a JSON value, or the ratio `key / over` of two). Every step writes
its own run folder under `--out`; the runner then writes `summary.json` (each
headline figure, its target and pass/fail) and `report.md` (the table and every PNG
the steps wrote).

`--jobs N` runs up to N steps at once, each as soon as the steps it `needs` have
finished, in N worker processes that each run one step at a time in-process as the
one-job runner does (`udeslung.cli._worker`), with each step's output in
`{out}/logs/STEP.log`. A step marked `exclusive` (one whose own wall time is a target)
runs with nothing beside it. With one job the steps run one after another in this
process. The default, `--jobs auto`, is `auto_jobs()`: the CPUs this process may use, at
most `MAX_AUTO_JOBS`.
"""

import json
import os
import platform
import queue
import shlex
import subprocess
import sys
import threading
import time
import tomllib

from . import UserError
from ._common import progress, usable_cpus, write_json

HELP = ("reproduce the paper's study end to end (data, direct and UDE training, generalisation, "
        "cable mass, gradcheck)")

MODES = ("full", "quick", "smoke")
MAX_AUTO_JOBS = 4  # each worker is a JAX process of its own; the plan is rarely wider (see docs/reproduce.md)
_STEP_KEYS = {"name", "title", "run", "quick", "smoke", "quick_run", "smoke_run", "targets", "figures",
              "needs", "exclusive", "skip_in"}
_TARGET_KEYS = {"name", "file", "key", "over", "max", "min", "note"}


def default_plan() -> str:
    here = os.path.dirname(os.path.abspath(__file__))
    return os.path.normpath(os.path.join(here, "..", "..", "experiments", "reproduce.toml"))


def add_arguments(p):
    p.add_argument("--out", default="runs/reproduce", help="output folder (default runs/reproduce)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true",
                      help="smaller settings (the plan's `quick` arguments)")
    mode.add_argument("--smoke", action="store_true",
                      help="tiny settings for the test suite: checks the pipeline, not the figures")
    p.add_argument("--plan", default=None, help="study plan TOML (default experiments/reproduce.toml)")
    p.add_argument("--only", action="append", default=[], metavar="STEP", help="run only these steps")
    p.add_argument("--jobs", default="auto", metavar="N",
                   help="run up to N independent steps at once, in N worker processes, each step's log "
                        "in OUT/logs; 1: one after another, in this process (default auto: the CPUs "
                        f"this process may use, at most {MAX_AUTO_JOBS}); the steps' own wall times "
                        "then include the wait for shared cores")


def auto_jobs(cpus: int | None = None) -> int:
    """`--jobs auto`: `cpus` (default: the CPUs this process may run on,
    `_common.usable_cpus`), at least 1 and at most `MAX_AUTO_JOBS`."""
    if cpus is None:
        return usable_cpus(MAX_AUTO_JOBS)
    return max(1, min(int(cpus), MAX_AUTO_JOBS))


def parse_jobs(value) -> int:
    """`--jobs`: a whole number >= 1, or `auto` (`auto_jobs()`)."""
    if value is None or str(value).strip().lower() == "auto":
        return auto_jobs()
    try:
        jobs = int(str(value).strip())
    except ValueError:
        raise UserError(f"--jobs: expected a whole number >= 1 or 'auto', got {value!r}") from None
    if jobs < 1:
        raise UserError(f"--jobs: must be >= 1 or 'auto', got {jobs}")
    return jobs


def load_plan(path: str) -> list[dict]:
    if not os.path.exists(path):
        raise UserError(f"--plan: {path} not found (run from a checkout of udeslung, or pass --plan)")
    try:
        with open(path, "rb") as f:
            plan = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise UserError(f"--plan: {path} is not valid TOML ({e})") from None
    unknown = set(plan) - {"step"}
    if unknown:
        raise UserError(f"plan {path}: unknown key(s) {sorted(unknown)}; allowed ['step']")
    steps = plan.get("step", [])
    names = set()
    for s in steps:
        bad = set(s) - _STEP_KEYS
        if bad:
            raise UserError(f"plan {path}: step {s.get('name')!r}: unknown key(s) {sorted(bad)}; "
                            f"allowed {sorted(_STEP_KEYS)}")
        if "name" not in s or "run" not in s:
            raise UserError(f"plan {path}: every step needs 'name' and 'run'")
        for need in s.get("needs", []):
            if need not in names:
                raise UserError(f"plan {path}: step {s['name']!r} needs {need!r}, "
                                "which is not an earlier step")
        names.add(s["name"])
        if not isinstance(s.get("exclusive", False), bool):
            raise UserError(f"plan {path}: step {s['name']!r}: 'exclusive' must be true or false")
        bad = set(s.get("skip_in", [])) - set(MODES)
        if bad:
            raise UserError(f"plan {path}: step {s['name']!r}: skip_in: unknown mode(s) {sorted(bad)}; "
                            f"allowed {list(MODES)}")
        for t in s.get("targets", []):
            bad = set(t) - _TARGET_KEYS
            if bad or not {"name", "file", "key"} <= set(t):
                raise UserError(f"plan {path}: step {s['name']!r}: a target needs name, file, key "
                                f"(and max or min); unknown {sorted(bad)}")
    return steps


def _fmt(x, subs):
    if isinstance(x, list):
        return [_fmt(v, subs) for v in x]
    return x.format(**subs) if isinstance(x, str) else x


def _lookup(obj, key):
    for part in key.split("."):
        if isinstance(obj, list):
            obj = obj[int(part)]
        else:
            obj = obj[part]
    return obj


def _git_revision() -> str | None:
    try:
        here = os.path.dirname(os.path.abspath(__file__))
        out = subprocess.run(["git", "-C", here, "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _step_argv(step, mode, subs, quiet: bool) -> tuple[list[str], str]:
    base = step.get(f"{mode}_run", step["run"])
    argv = _fmt(base, subs) + _fmt(step.get(mode, []) if mode != "full" else [], subs)
    if quiet and argv and argv[0] != "python":
        argv = ["--quiet", *argv]
    command = shlex.join(argv) if argv and argv[0] == "python" else "udeslung " + shlex.join(argv)
    return argv, command


def _script_env() -> dict:
    """The environment of a `python SCRIPT` step: the persistent compilation cache of
    the `udeslung` commands (`_common.cache_dir`), through JAX's environment variables."""
    from ._common import CACHE_MIN_COMPILE_S, cache_dir

    env = dict(os.environ)
    where = cache_dir()
    if where is not None:
        env.setdefault("JAX_COMPILATION_CACHE_DIR", where)
        env.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", str(CACHE_MIN_COMPILE_S))
    return env


def _run_here(argv) -> int:
    from . import main as cli_main

    if argv and argv[0] == "python":
        return subprocess.run([sys.executable, *argv[1:]], env=_script_env()).returncode
    try:
        return cli_main(argv)
    except SystemExit as e:  # argparse errors inside a step
        return int(e.code or 0)


class _Worker:
    """A step worker process (`udeslung.cli._worker`) and a thread that forwards its
    answers `(worker, exit status)` to `answers`; `(worker, None)` when it ended."""

    def __init__(self, k: int, answers: queue.Queue, logs: str):
        self.k, self.name = k, None
        self.err = open(os.path.join(logs, f"_worker{k}.log"), "a")
        try:
            self.proc = subprocess.Popen([sys.executable, "-m", "udeslung.cli._worker"],
                                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.err,
                                         text=True, bufsize=1)
        except BaseException:
            self.err.close()
            raise
        self.reader = threading.Thread(target=self._forward, args=(answers,), daemon=True)
        self.reader.start()

    def _forward(self, answers):
        for line in self.proc.stdout:
            answers.put((self, int(json.loads(line)["code"])))
        answers.put((self, None))

    def submit(self, name, argv, log_path):
        self.name = name
        try:
            self.proc.stdin.write(json.dumps({"argv": argv, "log": log_path}) + "\n")
            self.proc.stdin.flush()
        except OSError:  # it has died: its end-of-output answer fails this step
            pass

    def close(self, kill: bool):
        try:
            self.proc.stdin.close()
        except OSError:
            pass
        if kill:
            self.proc.terminate()
        try:
            self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.reader.join(timeout=5)
        self.proc.stdout.close()
        self.err.close()


def run(args) -> int:
    from .. import __version__

    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    jobs = parse_jobs(getattr(args, "jobs", "auto"))
    plan_path = args.plan or default_plan()
    steps = load_plan(plan_path)
    if args.only:
        unknown = set(args.only) - {s["name"] for s in steps}
        if unknown:
            raise UserError(f"--only: unknown step(s) {sorted(unknown)}; "
                            f"the plan has {[s['name'] for s in steps]}")
        steps = [s for s in steps if s["name"] in args.only]
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    subs = {"out": out, "experiments": os.path.dirname(os.path.abspath(plan_path))}
    t_all = time.perf_counter()
    revision = _git_revision()  # of the code that runs, not of a checkout changed meanwhile
    quiet = getattr(args, "quiet", False)
    not_run = {s["name"]: {"name": s["name"], "title": s.get("title", s["name"]),
                           "command": _step_argv(s, mode, subs, quiet)[1],
                           "status": f"not run in {mode} mode"}
               for s in steps if mode in s.get("skip_in", [])}
    for name in not_run:
        progress(args, f"{name}: not run in {mode} mode")
    todo = [s for s in steps if s["name"] not in not_run]
    jobs = min(jobs, max(1, len(todo)))  # no idle workers
    if jobs == 1:
        results, failed = _run_sequential(args, todo, mode, subs, quiet)
    else:
        results, failed = _run_parallel(args, todo, mode, subs, quiet, jobs, out, t_all)
    by_name = {r["name"]: r for r in results} | not_run
    results = [by_name[s["name"]] for s in steps]
    targets = [t for r in results for t in r.get("targets", [])]
    summary = {
        "mode": mode,
        "plan": plan_path,
        "udeslung_version": __version__,
        "git_revision": revision,
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count()},
        "jobs": jobs,
        "wall_s": round(time.perf_counter() - t_all, 2),
        "steps": results,
        "targets_passed": sum(t["pass"] is True for t in targets),
        "targets_total": len(targets),
    }
    write_json(os.path.join(out, "summary.json"), summary)
    with open(os.path.join(out, "report.md"), "w") as f:
        f.write(report_markdown(summary, out))
    progress(args, f"wrote {out}/summary.json and report.md: {summary['targets_passed']}/"
                   f"{summary['targets_total']} targets met, {len(failed)} step(s) failed, "
                   f"{summary['wall_s']} s")
    return 1 if failed else 0


def _finish(rec, step, code, wall_s, subs):
    rec["wall_s"] = round(wall_s, 2)
    rec["status"] = "ok" if code == 0 else f"failed (exit {code})"
    rec["targets"] = [_check_target(t, subs) for t in step.get("targets", [])]
    rec["figures"] = [f for f in _fmt(step.get("figures", []), subs) if os.path.exists(f)]


def _run_sequential(args, steps, mode, subs, quiet):
    results, failed = [], set()
    for k, step in enumerate(steps, 1):
        name = step["name"]
        argv, command = _step_argv(step, mode, subs, quiet)
        rec = {"name": name, "title": step.get("title", name), "command": command}
        missing = [n for n in step.get("needs", []) if n in failed]
        if missing:
            rec.update(status="skipped", reason=f"needs failed step(s) {missing}")
            failed.add(name)
            results.append(rec)
            progress(args, f"[{k}/{len(steps)}] {name}: skipped ({rec['reason']})")
            continue
        progress(args, f"[{k}/{len(steps)}] {name}: {rec['command']}")
        t0 = time.perf_counter()
        code = _run_here(argv)
        _finish(rec, step, code, time.perf_counter() - t0, subs)
        if code != 0:
            failed.add(name)
        results.append(rec)
        progress(args, f"[{k}/{len(steps)}] {name}: {rec['status']} in {rec['wall_s']} s")
    return results, failed


RELAY_EVERY_S = 15.0


class _Relay:
    """Echoes the newest line of each running step's log to the terminal, at most once
    every `RELAY_EVERY_S` seconds per step, so that a parallel run (whose steps write
    their progress to their logs) still shows how each step is getting on."""

    def __init__(self):
        self.logs: dict[str, list] = {}  # name -> [path, offset of the first unread line, last echo]

    def start(self, name, path):
        self.logs[name] = [path, 0, time.perf_counter()]

    def stop(self, name):
        self.logs.pop(name, None)

    def poll(self, emit):
        now = time.perf_counter()
        for name, entry in self.logs.items():
            path, offset, last = entry
            if now - last < RELAY_EVERY_S:
                continue
            try:
                with open(path, "rb") as f:
                    f.seek(offset)
                    chunk = f.read()
            except OSError:
                continue
            end = max(chunk.rfind(b"\n"), chunk.rfind(b"\r"))
            if end < 0:
                continue
            entry[1] = offset + end + 1
            text = chunk[:end].decode(errors="replace").replace("\r", "\n")
            lines = [ln.strip() for ln in text.split("\n") if ln.strip()]
            if lines:
                entry[2] = now
                emit(name, lines[-1][:160])


def _run_parallel(args, steps, mode, subs, quiet, jobs, out, t_all):
    """Start each step once the steps it needs (among those selected) are done, in
    plan order, up to `jobs` at once; an exclusive step waits for the others to end
    and holds back every later step while it runs. The steps run in `jobs` worker
    processes (`udeslung.cli._worker`), each step in whichever worker is free; a
    worker that dies fails its step and is replaced. Unless `quiet`, the newest line
    of each running step's log is echoed now and then (`_Relay`)."""
    selected = {s["name"] for s in steps}
    relay = _Relay()
    recs = {s["name"]: {"name": s["name"], "title": s.get("title", s["name"])} for s in steps}
    order = {s["name"]: k for k, s in enumerate(steps, 1)}
    logs = os.path.join(out, "logs")
    os.makedirs(logs, exist_ok=True)
    pending, running, done, failed = list(steps), {}, set(), set()
    tag = lambda name: f"[{order[name]}/{len(steps)}] {name}"
    answers: queue.Queue = queue.Queue()
    workers: list[_Worker] = []
    try:
        for k in range(jobs):
            workers.append(_Worker(k, answers, logs))
        idle = list(workers)
        while pending or running:
            for step in list(pending):
                missing = [n for n in step.get("needs", []) if n in failed]
                if missing:
                    recs[step["name"]].update(command=_step_argv(step, mode, subs, quiet)[1],
                                              status="skipped", reason=f"needs failed step(s) {missing}")
                    failed.add(step["name"])
                    pending.remove(step)
                    progress(args, f"{tag(step['name'])}: skipped ({recs[step['name']]['reason']})")
            for step in list(pending):
                if not idle or any(r["exclusive"] for r in running.values()):
                    break
                if not all(n in done or n not in selected for n in step.get("needs", [])):
                    continue
                if step.get("exclusive", False) and running:
                    break
                name = step["name"]
                argv, command = _step_argv(step, mode, subs, quiet)
                log_path = os.path.join(logs, f"{name}.log")
                worker = idle.pop(0)
                recs[name].update(command=command, log=log_path,
                                  started_s=round(time.perf_counter() - t_all, 2))
                running[name] = {"t0": time.perf_counter(), "step": step,
                                 "exclusive": bool(step.get("exclusive", False))}
                worker.submit(name, argv, log_path)
                relay.start(name, log_path)
                pending.remove(step)
                progress(args, f"{tag(name)}: started ({command}; log {log_path})")
            if not running:
                continue
            try:
                worker, code = answers.get(timeout=1.0)
            except queue.Empty:
                if not quiet:
                    relay.poll(lambda name, line: progress(args, f"{tag(name)}: {line}"))
                continue
            name, worker.name = worker.name, None
            if code is None:  # the worker died: its step crashed the interpreter, or it was killed idle
                code = worker.proc.wait() or 1
                worker.close(kill=False)
                workers.remove(worker)
                if worker in idle:
                    idle.remove(worker)
                worker = _Worker(worker.k, answers, logs)
                workers.append(worker)
            idle.append(worker)
            if name is None:
                continue
            r = running.pop(name)
            relay.stop(name)
            _finish(recs[name], r["step"], code, time.perf_counter() - r["t0"], subs)
            (done if code == 0 else failed).add(name)
            progress(args, f"{tag(name)}: {recs[name]['status']} in {recs[name]['wall_s']} s")
    finally:
        for w in workers:
            w.close(kill=bool(running))
    return [recs[s["name"]] for s in steps], failed


def _check_target(t, subs):
    path = _fmt(t["file"], subs)
    rec = {"name": t["name"], "file": path, "key": t["key"], "note": t.get("note", "")}
    if "over" in t:
        rec["over"] = t["over"]
    if "max" in t:
        rec["max"] = t["max"]
    if "min" in t:
        rec["min"] = t["min"]
    try:
        with open(path) as f:
            data = json.load(f)
        value = float(_lookup(data, t["key"]))
        if "over" in t:
            value = value / float(_lookup(data, t["over"]))
    except (OSError, KeyError, IndexError, ValueError, TypeError, ZeroDivisionError,
            json.JSONDecodeError) as e:
        rec.update(value=None, **{"pass": None}, error=f"{type(e).__name__}: {e}")
        return rec
    ok = (value <= t["max"] if "max" in t else True) and (value >= t["min"] if "min" in t else True)
    rec.update(value=value, **{"pass": bool(ok)})
    return rec


def report_markdown(summary: dict, out: str) -> str:
    lines = [f"# udeslung reproduce ({summary['mode']} mode)", "",
             f"udeslung {summary['udeslung_version']}, git {summary['git_revision']}, "
             f"{summary['machine']['platform']}, {summary['machine']['cpus']} CPUs; "
             f"total wall time {summary['wall_s']} s"
             + (f", up to {summary['jobs']} steps at once (each step's time includes waiting for "
                "shared cores)" if summary.get("jobs", 1) > 1 else "") + ".", "",
             f"**{summary['targets_passed']} of {summary['targets_total']} targets met.**", "",
             "| step | figure | value | target | pass |", "|---|---|---|---|---|"]
    for r in summary["steps"]:
        for t in r.get("targets", []):
            bounds = ([f"≤ {t['max']}"] if "max" in t else []) + ([f"≥ {t['min']}"] if "min" in t else [])
            target = " and ".join(bounds)
            value = "—" if t["value"] is None else f"{t['value']:.4g}"
            mark = {True: "yes", False: "**no**", None: "missing"}[t["pass"]]
            what = t["name"] + (f" ({t['key']} / {t['over']})" if "over" in t else "")
            lines.append(f"| {r['name']} | {what} | {value} | {target} | {mark} |")
    lines += ["", "## Steps", ""]
    for r in summary["steps"]:
        lines += [f"### {r['title']}", "", f"`{r['command']}` — {r['status']}"
                  + (f" in {r['wall_s']} s" if "wall_s" in r else ""), ""]
        for fig in r.get("figures", []):
            lines.append(f"![{os.path.basename(fig)}]({os.path.relpath(fig, out)})")
        lines.append("")
    return "\n".join(lines)
