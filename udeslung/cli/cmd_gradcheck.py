"""`udeslung gradcheck [CONFIG] --out REPORT.json` (+ REPORT.md, REPORT.png)."""

import dataclasses
import math
import os
import time
import tomllib

import numpy as np

from .._threads import usable_cpus
from .._validate import integer, number
from ..solve.solvers import METHODS, SolverConfig, fixed_step_checkpoints
from . import UserError
from ._common import make_parent, progress, write_json

HELP = ("gradient accuracy of the paper network's UDE trajectory loss: reverse mode, forward mode "
        "and finite differences against a reference (JSON + Markdown + PNG)")

ADJOINT_NAMES = {"recursive": "reverse-checkpoint", "backsolve": "reverse-backsolve", "forward": "forward"}


def _keys(where: str, table: dict, allowed: set):
    unknown = set(table) - allowed
    if unknown:
        raise UserError(f"{where}: unknown key(s) {sorted(unknown)}; allowed {sorted(allowed)}")


def _table(where: str, v) -> dict:
    """`v` (the value of `where`) as a TOML table, or a `UserError` naming `where`."""
    if not isinstance(v, dict):
        raise UserError(f"{where}: expected a table ([{where}] section), got {v!r}")
    return v


def _pos(where, v) -> float:
    """`v` as a finite float > 0, or a `UserError` naming `where`."""
    try:
        return number(where, v, above=0)
    except ValueError as e:
        raise UserError(str(e)) from None


def _int(where, v, lo: int, hi: int | None = None) -> int:
    """`v` as an integer in [lo, hi] (`true`/`false` are not integers), or a `UserError`
    naming `where` and the range."""
    try:
        return integer(where, v, lo, hi)
    except ValueError as e:
        raise UserError(str(e)) from None


# Upper bounds of the config's sizes: beyond them the check cannot run (memory, integer
# overflow in JAX), so they are reported as bad input instead of failing deep inside.
MAX_WIDTH = 10_000        # problem.width (hidden units per layer)
MAX_DEPTH = 100           # problem.depth (hidden layers)
MAX_SEED = 2**63 - 1      # problem.seed (a JAX PRNG seed is a 64-bit integer)
MIN_SAMPLES = 4           # loss samples: the recorded-input spline needs T >= 4
MAX_SAMPLES = 1_000_000   # loss samples over the horizon
MAX_STEPS = 1_000_000     # solver steps of a case (max_steps, or horizon/dt of rk4)


@dataclasses.dataclass(frozen=True)
class Case:
    """One solver configuration to check: `method` with `rtol`/`atol` (adaptive) or
    `dt` (fixed step, s); the reference at `reference_rtol`/`reference_atol`
    (adaptive methods; a fixed-step method's reference is the same discrete loss).
    `max_steps`: the solver's step budget, which also sizes diffrax's checkpoint
    buffers (None: the exact step count for rk4, 4096 for adaptive methods).
    `checkpoint_every_step` (rk4): recursive checkpointing stores every step
    (`SolverConfig.adjoint_checkpoints`), so the backward pass recomputes nothing;
    false (the default) stores `fixed_step_checkpoints(steps)`, the toolkit's choice,
    which is every step too since 2026-12-20 (half of them before; see
    docs/gradcheck.md for what each adjoint costs)."""

    name: str
    method: str
    dt: float | None = None
    rtol: float = 1e-8
    atol: float = 1e-10
    reference_rtol: float = 1e-12
    reference_atol: float = 1e-14
    dtypes: tuple = ("float64", "float32")
    adjoints: tuple = ("recursive", "backsolve", "forward")
    float32_adjoints: tuple = ("recursive",)
    fd: bool = True
    max_steps: int | None = None
    checkpoint_every_step: bool = False

    @classmethod
    def from_dict(cls, d: dict, i: int) -> "Case":
        where = f"case[{i}]"
        if not isinstance(d, dict):
            raise UserError(f"{where}: expected a [[case]] table, got {d!r}")
        _keys(where, d, {f.name for f in dataclasses.fields(cls)})
        if "name" not in d or "method" not in d:
            raise UserError(f"{where}: needs 'name' and 'method'")
        if not isinstance(d["name"], str) or not d["name"]:
            raise UserError(f"{where}.name: must be a non-empty string, got {d['name']!r}")
        if d["method"] not in METHODS:
            raise UserError(f"{where}.method: expected one of {METHODS}, got {d['method']!r}")
        kw = dict(d)
        for k in ("dt", "rtol", "atol", "reference_rtol", "reference_atol"):
            if k in kw:
                kw[k] = _pos(f"{where}.{k}", kw[k])
        for k in ("fd", "checkpoint_every_step"):
            if k in kw and not isinstance(kw[k], bool):
                raise UserError(f"{where}.{k}: must be true or false, got {kw[k]!r}")
        if "max_steps" in kw:
            _int(f"{where}.max_steps", kw["max_steps"], 1, MAX_STEPS)
        if d["method"] == "rk4" and "dt" not in kw:
            raise UserError(f"{where}.dt: method 'rk4' needs a fixed step dt > 0 s")
        for k, allowed in (("dtypes", ("float64", "float32")), ("adjoints", tuple(ADJOINT_NAMES)),
                           ("float32_adjoints", tuple(ADJOINT_NAMES))):
            if k in kw:
                v = kw[k]
                if not isinstance(v, list) or (not v and k != "float32_adjoints") or \
                        any(x not in allowed for x in v):
                    raise UserError(f"{where}.{k}: expected a non-empty list from {allowed}, got {v!r}")
                kw[k] = tuple(v)
        if "float64" not in kw.get("dtypes", ("float64",)):
            raise UserError(f"{where}.dtypes: must include 'float64' (the reference dtype)")
        return cls(**kw)

    def solver(self, horizon: float, adjoint="recursive", reference=False) -> SolverConfig:
        if self.method == "rk4":
            steps = self.max_steps or int(np.ceil(horizon / self.dt - 1e-9)) + 1
            ck = (steps if self.checkpoint_every_step else fixed_step_checkpoints(steps)) \
                if adjoint == "recursive" else None
            return SolverConfig(method="rk4", dt=self.dt, adjoint=adjoint, max_steps=steps,
                                adjoint_checkpoints=ck)
        rtol, atol = (self.reference_rtol, self.reference_atol) if reference else (self.rtol, self.atol)
        return SolverConfig(method=self.method, rtol=rtol, atol=atol, dt=self.dt, adjoint=adjoint,
                            max_steps=self.max_steps or 4096)


PROBLEM_KEYS = {"preset": "seed", "radius": 2.0, "speed": 5.0, "horizon": 1.0, "sample_dt": 0.1,
                "width": 20, "depth": 1, "seed": 0, "train_iterations": 500, "learning_rate": 1e-2,
                "points": ["random", "trained"]}
CHECK_KEYS = {"steps": [10.0**-k for k in range(1, 13)], "richardson_h0": [1e-2, 1e-3, 1e-4],
              "richardson_levels": 4,
              "repeats": 5, "fd_repeats": 1, "batch": 64, "sequential_fd": True,
              "adjoint_timing": True, "timing_repeats": 9, "compile_workers": 2, "fd_threads": "auto"}


def load_config(path: str | None) -> dict:
    """Read and validate the TOML config; returns the resolved config dict."""
    raw = {}
    if path is not None:
        if not os.path.isfile(path):
            raise FileNotFoundError(f"config file not found: {path}")
        try:
            with open(path, "rb") as f:
                raw = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise UserError(f"{path}: not valid TOML: {e}") from None
    _keys("config", raw, {"problem", "check", "case"})
    prob = {**PROBLEM_KEYS, **_table("problem", raw.get("problem", {}))}
    _keys("problem", prob, set(PROBLEM_KEYS))
    from ..system.presets import PRESETS

    if not isinstance(prob["preset"], str) or prob["preset"] not in PRESETS:
        raise UserError(f"problem.preset: expected one of {sorted(PRESETS)}, got {prob['preset']!r}")
    for k in ("radius", "speed", "horizon", "sample_dt", "learning_rate"):
        prob[k] = _pos(f"problem.{k}", prob[k])
    for k, lo, hi in (("width", 1, MAX_WIDTH), ("depth", 0, MAX_DEPTH), ("seed", 0, MAX_SEED),
                      ("train_iterations", 0, None)):
        _int(f"problem.{k}", prob[k], lo, hi)
    # the samples every sample_dt s over the horizon, as `gradcheck.paper_ude_problem` takes them
    ratio = prob["horizon"] / prob["sample_dt"]
    samples = int(round(ratio)) + 1 if ratio < MAX_SAMPLES else math.inf
    if not MIN_SAMPLES <= samples <= MAX_SAMPLES:
        raise UserError(f"problem.horizon / problem.sample_dt: must give {MIN_SAMPLES} to {MAX_SAMPLES} "
                        f"loss samples (horizon >= {MIN_SAMPLES - 1} × sample_dt), got horizon = "
                        f"{prob['horizon']:g} s, sample_dt = {prob['sample_dt']:g} s: "
                        + (f"{samples} samples" if samples < math.inf else f"{ratio:.3g} samples"))
    if not isinstance(prob["points"], list) or not prob["points"] or \
            any(p not in ("random", "trained") for p in prob["points"]):
        raise UserError(f"problem.points: expected a non-empty list from ['random', 'trained'], "
                        f"got {prob['points']!r}")
    chk = {**CHECK_KEYS, **_table("check", raw.get("check", {}))}
    _keys("check", chk, set(CHECK_KEYS))
    if not isinstance(chk["steps"], list) or not chk["steps"]:
        raise UserError(f"check.steps: expected a non-empty list of steps > 0, got {chk['steps']!r}")
    chk["steps"] = [_pos("check.steps[]", h) for h in chk["steps"]]
    h0 = chk["richardson_h0"]
    if isinstance(h0, list) and not h0:
        raise UserError("check.richardson_h0: expected a step > 0 or a non-empty list of steps > 0, got []")
    chk["richardson_h0"] = [_pos("check.richardson_h0[]", h) for h in (h0 if isinstance(h0, list) else [h0])]
    for k, lo in (("richardson_levels", 2), ("repeats", 1), ("fd_repeats", 1), ("batch", 1),
                  ("timing_repeats", 1), ("compile_workers", 1)):
        _int(f"check.{k}", chk[k], lo)
    if chk["fd_threads"] == "auto":
        chk["fd_threads"] = usable_cpus(4)
    elif not isinstance(chk["fd_threads"], int) or isinstance(chk["fd_threads"], bool) \
            or chk["fd_threads"] < 1:
        raise UserError(f"check.fd_threads: must be an integer >= 1 or 'auto', got {chk['fd_threads']!r}")
    for k in ("sequential_fd", "adjoint_timing"):
        if not isinstance(chk[k], bool):
            raise UserError(f"check.{k}: must be true or false, got {chk[k]!r}")
    cases_raw = raw.get("case", [{"name": "rk4", "method": "rk4", "dt": 0.01}])
    if not isinstance(cases_raw, list) or not cases_raw:
        raise UserError("case: expected one or more [[case]] tables")
    cases = [Case.from_dict(c, i) for i, c in enumerate(cases_raw)]
    for i, c in enumerate(cases):
        if c.method == "rk4" and c.max_steps is None and not prob["horizon"] / c.dt <= MAX_STEPS - 1:
            raise UserError(f"case[{i}].dt: rk4 over problem.horizon = {prob['horizon']:g} s needs "
                            f"horizon / dt <= {MAX_STEPS - 1} steps, got dt = {c.dt:g} s "
                            f"({prob['horizon'] / c.dt:.3g} steps)")
    if len({c.name for c in cases}) != len(cases):
        raise UserError("case: names must be unique")
    return {"problem": prob, "check": chk, "case": [dataclasses.asdict(c) for c in cases]}


def add_arguments(p):
    p.add_argument("config", nargs="?", default=None,
                   help="TOML config (see experiments/gradcheck.toml; default: one RK4 case, "
                        "built-in settings)")
    p.add_argument("--out", default="gradcheck.json",
                   help="report JSON; the Markdown table and the PNG are written beside it")
    p.add_argument("--data", metavar="RECORD.npz",
                   help="take the problem's samples from this record (dataset format; e.g. "
                        "paper_circle.npz of experiments/ude_data.py) instead of computing the "
                        "circle's flatness samples; problem.preset, radius and speed are then unused")


def _summary(points: dict) -> dict:
    """The acceptance figures, per point and case."""
    out = {}
    for pname, pt in points.items():
        for cname, rep in pt["cases"].items():
            rows = {(r["name"], r["dtype"]): r for r in rep["methods"]}
            s = {"richardson_vs_reference": rep["reference"]["richardson"]["rel_l2"]}
            for (name, dname), r in rows.items():
                s[f"{name}_{dname}_rel_l2"] = r["rel_l2"]
            for dname, by in rep["fd_sweep"].items():
                c = by.get("central")
                if c:
                    s[f"central_best_{dname}"] = {"step": c["best_step"], "rel_l2": c["best_rel_l2"]}
            s.update(rep["timing"].get("ratios", {}))
            s.update({f"{k}_min": v for k, v in rep["timing"].get("ratios_min", {}).items()})
            for k, r in rep.get("adjoint_timing", {}).get("functions", {}).items():
                if r["mode"] != "value":
                    s[f"adjoint_timing/{k}_over_loss"] = r["ratio"]
                    s[f"adjoint_timing/{k}_over_loss_min"] = r["ratio_min"]
            out[f"{pname}/{cname}"] = s
    return out


def run(args) -> int:
    cfg = load_config(args.config)
    out = args.out
    if not out.endswith(".json"):
        raise UserError(f"--out: expected a .json path, got {out!r}")
    make_parent("--out", out)
    from .. import gradcheck as gc
    from ..plots.gradcheck import plot_fd_sweeps
    from ._common import compile_cache

    compile_cache(False)  # it reports compile times

    prob_cfg, chk = cfg["problem"], cfg["check"]
    cases = [Case(**{**c, **{k: tuple(c[k]) for k in ("dtypes", "adjoints", "float32_adjoints")}})
             for c in cfg["case"]]
    t_start = time.perf_counter()
    record = None
    if getattr(args, "data", None):
        from ..data.dataset import load_dataset

        record = load_dataset(args.data)
    progress(args, "building the paper-network UDE problem ("
             + ("flatness data" if record is None else f"samples of {args.data}") + ", network) ...")
    base = gc.paper_ude_problem(**{k: prob_cfg[k] for k in ("preset", "radius", "speed", "horizon",
                                                             "sample_dt", "width", "depth", "seed")},
                                record=record)
    problems = {}
    if "random" in prob_cfg["points"]:
        problems["random"] = (base, {"point": "random initialisation", "seed": prob_cfg["seed"]})
    if "trained" in prob_cfg["points"]:
        progress(args, f"training directly on tensions ({prob_cfg['train_iterations']} Adam iterations) ...")
        trained, dl = gc.train_direct(base, prob_cfg["train_iterations"], prob_cfg["learning_rate"])
        problems["trained"] = (trained, {"point": "trained directly on tension labels (paper IV-B)",
                                         "iterations": prob_cfg["train_iterations"],
                                         "direct_loss": dl})
    losses = {}  # one loss object per solver configuration: compiled once for every point

    def loss(solver: SolverConfig, rollout: str = "diffrax"):
        key = (tuple(getattr(solver, f.name) for f in dataclasses.fields(solver)), rollout)
        if key not in losses:
            losses[key] = base.loss(solver, rollout)
        return losses[key]

    cache = {}  # compiled functions, shared by every point and case (keyed by loss object and dtype)
    points = {}
    panels = []
    for pname, (prob, pinfo) in problems.items():
        points[pname] = {"info": pinfo, "cases": {}}
        for case in cases:
            progress(args, f"[{pname} / {case.name}]")
            hz = prob_cfg["horizon"]
            both = ("float64", "float32")
            methods = [gc.ADMethod(ADJOINT_NAMES[a], loss(case.solver(hz, a)),
                                   "forward" if a == "forward" else "reverse",
                                   dtypes=both if a in case.float32_adjoints else ("float64",))
                       for a in case.adjoints]
            rep = gc.check_gradients(
                prob.theta, methods=methods, fd_loss=loss(case.solver(hz)) if case.fd else None,
                reference_loss=loss(case.solver(hz, reference=True)), steps=chk["steps"],
                dtypes=case.dtypes,
                richardson_h0=chk["richardson_h0"], richardson_levels=chk["richardson_levels"],
                repeats=chk["repeats"], fd_repeats=chk["fd_repeats"], batch=chk["batch"],
                time_sequential_fd=chk["sequential_fd"] and case.fd, cache=cache,
                compile_workers=chk["compile_workers"], fd_threads=chk["fd_threads"],
                progress=lambda m, p=pname, c=case.name: progress(args, f"  [{p} / {c}] {m}"))
            rep["case"] = dataclasses.asdict(case)
            if "float32" in case.dtypes and pname == next(iter(problems)):
                # the reverse pass only where float32 reverse mode is measured
                rep["float32_audit"] = gc.float32_audit(prob.theta, loss(case.solver(hz)),
                                                        reverse=bool(case.float32_adjoints))
            if chk["adjoint_timing"] and pname == next(iter(problems)):
                sv = case.solver(hz)
                opts = gc.adjoint_options(sv, base.num_steps(sv))
                rep["adjoint_timing"] = gc.time_gradients(
                    prob.theta, {k: (loss(s, r), mode) for k, (s, r, mode) in opts.items()},
                    repeats=chk["timing_repeats"], cache=cache, compile_workers=chk["compile_workers"],
                    progress=lambda m, p=pname, c=case.name: progress(args, f"  [{p} / {c}] adjoints: {m}"))
            points[pname]["cases"][case.name] = rep
            if rep["fd_sweep"]:
                panels.append((f"{pname} / {case.name}", rep["fd_sweep"], rep["methods"]))
            write_json(out, {"config": cfg, "problem": base.info, "points": points, "partial": True,
                             "summary": _summary(points), "wall_s": time.perf_counter() - t_start})
    report = {"config": cfg, "problem": base.info, "points": points, "summary": _summary(points),
              "wall_s": time.perf_counter() - t_start}
    write_json(out, report)
    stem = out[:-5]
    with open(stem + ".md", "w") as f:
        f.write(markdown_report(report))
    if panels:
        plot_fd_sweeps(panels, stem + ".png")
    progress(args, f"wrote {out}, {stem}.md" + (f", {stem}.png" if panels else "")
             + f" ({report['wall_s']:.0f} s)")
    return 0


def markdown_report(report: dict) -> str:
    from ..gradcheck import adjoint_timing_table, markdown_table

    info = report["problem"]
    net = info["network"]
    if "record" in info:
        where = f"the samples of the record `{info['record']}`"
    else:
        where = (f"preset `{info['preset']}`, load circle r = {info['trajectory']['radius']} m at "
                 f"{info['trajectory']['speed']} m/s")
    lines = ["# Gradient check", "",
             f"UDE trajectory loss of the paper's tension network ({net['inputs']} → {net['depth']}×"
             f"{net['width']} {net['activation']} → {net['outputs']}, {net['parameters']} parameters), "
             f"{where}, {info['horizon_s']} s sampled every {info['sample_dt_s']} s.", ""]
    for pname, pt in report["points"].items():
        lines += [f"## {pname}: {pt['info']['point']}", ""]
        for cname, rep in pt["cases"].items():
            c = rep["case"]
            solver = (f"{c['method']}, dt = {c['dt']} s" if c["method"] == "rk4" else
                      f"{c['method']}, rtol = {c['rtol']:g}, atol = {c['atol']:g} (reference "
                      f"rtol = {c['reference_rtol']:g}, atol = {c['reference_atol']:g})")
            lines.append(markdown_table(rep, f"{cname}: {solver}"))
            if "adjoint_timing" in rep:
                lines += [adjoint_timing_table(rep["adjoint_timing"]), ""]
    lines.append(f"Wall time of the whole check: {report['wall_s']:.0f} s.")
    return "\n".join(lines) + "\n"
