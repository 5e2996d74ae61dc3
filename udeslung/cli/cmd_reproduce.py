"""`udeslung reproduce`: run the paper's study end to end from a study plan.

The plan (`experiments/reproduce.toml` by default) lists steps, each a `udeslung`
command line (or `python SCRIPT ...` for an experiment script, run with this
interpreter), with extra arguments for `--quick` and `--smoke`, and the targets its
output must meet (a JSON value, or the ratio `key / over` of two). Every step writes
its own run folder under `--out`; the runner then writes `summary.json` (each
headline figure, its target and pass/fail) and `report.md` (the table and every PNG
the steps wrote).
"""

import json
import os
import platform
import shlex
import subprocess
import sys
import time
import tomllib

from . import UserError
from ._common import progress, write_json

HELP = ("reproduce the paper's study end to end (data, direct and UDE training, generalisation, "
        "cable mass, gradcheck)")

MODES = ("full", "quick", "smoke")
_STEP_KEYS = {"name", "title", "run", "quick", "smoke", "quick_run", "smoke_run", "targets", "figures",
              "needs"}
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


def run(args) -> int:
    from .. import __version__
    from . import main as cli_main

    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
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
    results, failed = [], set()
    t_all = time.perf_counter()
    for k, step in enumerate(steps, 1):
        name = step["name"]
        base = step.get(f"{mode}_run", step["run"])
        argv = _fmt(base, subs) + _fmt(step.get(mode, []) if mode != "full" else [], subs)
        if getattr(args, "quiet", False) and argv and argv[0] != "python":
            argv = ["--quiet", *argv]
        if argv and argv[0] == "python":
            command = shlex.join(argv)
        else:
            command = "udeslung " + shlex.join(argv)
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
        try:
            if argv and argv[0] == "python":
                code = subprocess.run([sys.executable, *argv[1:]]).returncode
            else:
                code = cli_main(argv)
        except SystemExit as e:  # argparse errors inside a step
            code = int(e.code or 0)
        rec["wall_s"] = round(time.perf_counter() - t0, 2)
        rec["status"] = "ok" if code == 0 else f"failed (exit {code})"
        if code != 0:
            failed.add(name)
        rec["targets"] = [_check_target(t, subs) for t in step.get("targets", [])]
        rec["figures"] = [f for f in _fmt(step.get("figures", []), subs) if os.path.exists(f)]
        results.append(rec)
        progress(args, f"[{k}/{len(steps)}] {name}: {rec['status']} in {rec['wall_s']} s")
    targets = [t for r in results for t in r.get("targets", [])]
    summary = {
        "mode": mode,
        "plan": plan_path,
        "udeslung_version": __version__,
        "git_revision": _git_revision(),
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "cpus": os.cpu_count()},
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
             f"total wall time {summary['wall_s']} s.", "",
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
