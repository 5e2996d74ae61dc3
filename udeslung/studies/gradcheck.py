"""The gradient-check study of the paper's UDE: its configuration (TOML, validated
into frozen settings) and its run, every case at every point, as one JSON-ready report.

The configuration has three parts (every key optional; unknown keys are errors):

- `[problem]`: the paper's UDE problem (`udeslung.ude.paper_ude_problem`): `preset`,
  `radius`, `speed` (m, m/s, the load circle), `horizon`, `sample_dt` (s), the
  network's `width` and `depth`, the PRNG `seed`, and the `points` at which the
  gradients are checked: `"random"` (the initialisation) and `"trained"` (after
  `train_iterations` Adam iterations on the tension labels at `learning_rate`).
- `[check]`: the finite-difference `steps`, the Richardson cross-check
  (`richardson_h0`, `richardson_levels`), timing `repeats`, and how the work is spread
  (`batch`, `compile_workers`, `fd_threads`); `sequential_fd` times central
  differences as one loss call per point; `adjoint_timing` times every way through
  the solver round-robin (`timing_repeats` rounds).
- `[[case]]`: one solver configuration each (`Case`).

`run_gradcheck` measures it with `udeslung.gradcheck.check_gradients` and returns the
report that `udeslung gradcheck` writes.
"""

import dataclasses
import math
import time
from collections.abc import Callable

import numpy as np

from .. import gradcheck as gc
from .._threads import usable_cpus
from .._toml import check_keys, read_toml, section
from .._validate import flag, integer, number
from ..errors import ConfigError
from ..solve.solvers import METHODS, SolverConfig
from ..system.presets import PRESETS
from ..ude.problem import UDEProblem, adjoint_options, paper_ude_problem, train_direct

__all__ = ["ADJOINT_NAMES", "Case", "CheckSettings", "DTYPES", "GradcheckConfig", "MAX_DEPTH", "MAX_SAMPLES",
           "MAX_SEED", "MAX_STEPS", "MAX_WIDTH", "MIN_SAMPLES", "POINTS", "ProblemSettings",
           "gradcheck_config", "load_gradcheck_config", "markdown_report", "run_gradcheck", "summary"]

ADJOINT_NAMES = {"recursive": "reverse-checkpoint", "backsolve": "reverse-backsolve", "forward": "forward"}
POINTS = ("random", "trained")
DTYPES = ("float64", "float32")

# Upper bounds of the config's sizes: beyond them the check cannot run (memory, integer
# overflow in JAX), so they are reported as bad input instead of failing deep inside.
MAX_WIDTH = 10_000        # problem.width (hidden units per layer)
MAX_DEPTH = 100           # problem.depth (hidden layers)
MAX_SEED = 2**63 - 1      # problem.seed (a JAX PRNG seed is a 64-bit integer)
MIN_SAMPLES = 4           # loss samples: the recorded-input spline needs T >= 4
MAX_SAMPLES = 1_000_000   # loss samples over the horizon
MAX_STEPS = 1_000_000     # solver steps of a case (max_steps, or horizon/dt of rk4)


def _choices(where: str, v, allowed, empty_ok: bool = False) -> tuple:
    if not isinstance(v, list | tuple) or (not v and not empty_ok) or any(x not in allowed for x in v):
        got = list(v) if isinstance(v, tuple) else v
        raise ConfigError(f"{where}: expected a non-empty list from {allowed}, got {got!r}")
    return tuple(v)


@dataclasses.dataclass(frozen=True)
class Case:
    """One solver configuration to check: `method` with `rtol`/`atol` (adaptive) or
    `dt` (fixed step, s); the reference at `reference_rtol`/`reference_atol`
    (adaptive methods; a fixed-step method's reference is the same discrete loss).
    `dtypes`: the dtypes measured (float64 always); `adjoints`: the AD methods
    (recursive checkpointing, backsolve, forward mode), `float32_adjoints` those also
    measured in float32; `fd`: finite differences too. `max_steps`: the solver's step
    budget, which also sizes diffrax's checkpoint buffers (None: the exact step count
    for rk4, every step stored by recursive checkpointing; 4096 for adaptive
    methods)."""

    name: str
    method: str
    dt: float | None = None
    rtol: float = 1e-8
    atol: float = 1e-10
    reference_rtol: float = 1e-12
    reference_atol: float = 1e-14
    dtypes: tuple = DTYPES
    adjoints: tuple = ("recursive", "backsolve", "forward")
    float32_adjoints: tuple = ("recursive",)
    fd: bool = True
    max_steps: int | None = None

    @classmethod
    def from_dict(cls, d, i: int) -> "Case":
        where = f"case[{i}]"
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: expected a table, got {d!r}")
        check_keys(where, d, {f.name for f in dataclasses.fields(cls)})
        if "name" not in d or "method" not in d:
            raise ConfigError(f"{where}: needs 'name' and 'method'")
        kw = dict(d)
        for k in ("dtypes", "adjoints", "float32_adjoints"):
            if k in kw:
                allowed = DTYPES if k == "dtypes" else tuple(ADJOINT_NAMES)
                kw[k] = _choices(f"{where}.{k}", kw[k], allowed, empty_ok=k == "float32_adjoints")
        if not isinstance(kw["name"], str) or not kw["name"]:
            raise ConfigError(f"{where}.name: must be a non-empty string, got {kw['name']!r}")
        if kw["method"] not in METHODS:
            raise ConfigError(f"{where}.method: expected one of {METHODS}, got {kw['method']!r}")
        for k in ("dt", "rtol", "atol", "reference_rtol", "reference_atol"):
            if k in kw:
                kw[k] = number(f"{where}.{k}", kw[k], above=0)
        if "fd" in kw:
            flag(f"{where}.fd", kw["fd"])
        if "max_steps" in kw:
            integer(f"{where}.max_steps", kw["max_steps"], 1, MAX_STEPS)
        if kw["method"] == "rk4" and "dt" not in kw:
            raise ConfigError(f"{where}.dt: method 'rk4' needs a fixed step dt > 0 s")
        if "float64" not in kw.get("dtypes", ("float64",)):
            raise ConfigError(f"{where}.dtypes: must include 'float64' (the reference dtype)")
        return cls(**kw)

    def solver(self, horizon: float, adjoint="recursive", reference=False) -> SolverConfig:
        """The `SolverConfig` of this case over `horizon` s with `adjoint`; `reference`:
        at the reference tolerances."""
        if self.method == "rk4":
            steps = self.max_steps or int(np.ceil(horizon / self.dt - 1e-9)) + 1
            return SolverConfig(method="rk4", dt=self.dt, adjoint=adjoint, max_steps=steps,
                                adjoint_checkpoints=steps if adjoint == "recursive" else None)
        rtol, atol = (self.reference_rtol, self.reference_atol) if reference else (self.rtol, self.atol)
        return SolverConfig(method=self.method, rtol=rtol, atol=atol, dt=self.dt, adjoint=adjoint,
                            max_steps=self.max_steps or 4096)


@dataclasses.dataclass(frozen=True)
class ProblemSettings:
    """`[problem]` (module docstring); validated on construction."""

    preset: str = "seed"
    radius: float = 2.0
    speed: float = 5.0
    horizon: float = 1.0
    sample_dt: float = 0.1
    width: int = 20
    depth: int = 1
    seed: int = 0
    train_iterations: int = 500
    learning_rate: float = 1e-2
    points: tuple = POINTS

    def __post_init__(self):
        if not isinstance(self.preset, str) or self.preset not in PRESETS:
            raise ConfigError(f"problem.preset: expected one of {sorted(PRESETS)}, got {self.preset!r}")
        for k in ("radius", "speed", "horizon", "sample_dt", "learning_rate"):
            object.__setattr__(self, k, number(f"problem.{k}", getattr(self, k), above=0))
        for k, lo, hi in (("width", 1, MAX_WIDTH), ("depth", 0, MAX_DEPTH), ("seed", 0, MAX_SEED),
                          ("train_iterations", 0, None)):
            integer(f"problem.{k}", getattr(self, k), lo, hi)
        # the samples every sample_dt s over the horizon, as `paper_ude_problem` takes them
        ratio = self.horizon / self.sample_dt
        samples = int(round(ratio)) + 1 if ratio < MAX_SAMPLES else math.inf
        if not MIN_SAMPLES <= samples <= MAX_SAMPLES:
            raise ConfigError(f"problem.horizon / problem.sample_dt: must give {MIN_SAMPLES} to "
                              f"{MAX_SAMPLES} loss samples (horizon >= {MIN_SAMPLES - 1} × sample_dt), got "
                              f"horizon = {self.horizon:g} s, sample_dt = {self.sample_dt:g} s: "
                              + (f"{samples} samples" if samples < math.inf else f"{ratio:.3g} samples"))
        _choices("problem.points", self.points, POINTS)


@dataclasses.dataclass(frozen=True)
class CheckSettings:
    """`[check]` (module docstring); validated on construction. `fd_threads` may be
    `"auto"` (the CPUs this process may use, at most 4)."""

    steps: tuple = tuple(10.0**-k for k in range(1, 13))
    richardson_h0: tuple = (1e-2, 1e-3, 1e-4)
    richardson_levels: int = 4
    repeats: int = 5
    fd_repeats: int = 1
    batch: int = 64
    sequential_fd: bool = True
    adjoint_timing: bool = True
    timing_repeats: int = 9
    compile_workers: int = 2
    fd_threads: int | str = "auto"

    def __post_init__(self):
        if not isinstance(self.steps, tuple) or not self.steps:
            raise ConfigError(f"check.steps: expected a non-empty list of steps > 0, got {self.steps!r}")
        object.__setattr__(self, "steps", tuple(number("check.steps[]", h, above=0) for h in self.steps))
        h0 = self.richardson_h0
        if isinstance(h0, tuple) and not h0:
            raise ConfigError("check.richardson_h0: expected a step > 0 or a non-empty list of steps > 0, "
                              "got []")
        object.__setattr__(self, "richardson_h0", tuple(number("check.richardson_h0[]", h, above=0)
                                                        for h in (h0 if isinstance(h0, tuple) else (h0,))))
        for k, lo in (("richardson_levels", 2), ("repeats", 1), ("fd_repeats", 1), ("batch", 1),
                      ("timing_repeats", 1), ("compile_workers", 1)):
            integer(f"check.{k}", getattr(self, k), lo)
        t = self.fd_threads
        if t != "auto" and (not isinstance(t, int) or isinstance(t, bool) or t < 1):
            raise ConfigError(f"check.fd_threads: must be an integer >= 1 or 'auto', got {t!r}")
        for k in ("sequential_fd", "adjoint_timing"):
            flag(f"check.{k}", getattr(self, k))

    @property
    def threads(self) -> int:
        """`fd_threads` resolved (`"auto"`: the usable CPUs, at most 4)."""
        return usable_cpus(4) if self.fd_threads == "auto" else int(self.fd_threads)


@dataclasses.dataclass(frozen=True)
class GradcheckConfig:
    """A whole gradient-check study (module docstring)."""

    problem: ProblemSettings = ProblemSettings()
    check: CheckSettings = CheckSettings()
    cases: tuple = (Case(name="rk4", method="rk4", dt=0.01),)

    def __post_init__(self):
        if not self.cases:
            raise ConfigError("case: expected one or more [[case]] tables")
        for i, c in enumerate(self.cases):
            hz = self.problem.horizon
            if c.method == "rk4" and c.max_steps is None and not hz / c.dt <= MAX_STEPS - 1:
                raise ConfigError(f"case[{i}].dt: rk4 over problem.horizon = {hz:g} s needs horizon / dt "
                                  f"<= {MAX_STEPS - 1} steps, got dt = {c.dt:g} s ({hz / c.dt:.3g} steps)")
        if len({c.name for c in self.cases}) != len(self.cases):
            raise ConfigError("case: names must be unique")

    def to_dict(self) -> dict:
        """JSON-ready, as written into the report."""
        d = dataclasses.asdict(self)
        return {"problem": d["problem"], "check": d["check"], "case": d["cases"]}


def gradcheck_config(d: dict) -> GradcheckConfig:
    """Validate a config dict (as from TOML): `ConfigError` naming the field."""
    check_keys("config", d, {"problem", "check", "case"})
    cases = d.get("case", [{"name": "rk4", "method": "rk4", "dt": 0.01}])
    if not isinstance(cases, list) or not cases:
        raise ConfigError("case: expected one or more [[case]] tables")
    return GradcheckConfig(problem=section(ProblemSettings, "problem", d.get("problem", {})),
                           check=section(CheckSettings, "check", d.get("check", {})),
                           cases=tuple(Case.from_dict(c, i) for i, c in enumerate(cases)))


def load_gradcheck_config(path: str | None) -> GradcheckConfig:
    """Read and validate a TOML config (None: the built-in settings)."""
    return gradcheck_config({} if path is None else read_toml(path, "config"))


def summary(points: dict) -> dict:
    """The acceptance figures, per point and case (`"point/case"`)."""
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


def run_gradcheck(cfg: GradcheckConfig, record=None, progress: Callable[[str], None] | None = None,
                  on_case: Callable[[dict], None] | None = None) -> tuple[dict, list]:
    """Run the study: every case of `cfg` at every point. `record`: a `Dataset` to take
    the problem's samples from (`paper_ude_problem`). `on_case(partial_report)` is
    called after each case (the CLI writes it, so a killed check leaves what it
    measured). Returns `(report, panels)`: the JSON-ready report and the
    finite-difference sweeps to draw, `(title, fd_sweep, methods)` each."""
    say = progress or (lambda m: None)
    pc, chk = cfg.problem, cfg.check
    t_start = time.perf_counter()
    say("building the paper-network UDE problem ("
        + ("flatness data" if record is None else f"samples of {record.source}") + ", network) ...")
    base = paper_ude_problem(preset=pc.preset, radius=pc.radius, speed=pc.speed, horizon=pc.horizon,
                             sample_dt=pc.sample_dt, width=pc.width, depth=pc.depth, seed=pc.seed,
                             record=record)
    problems: dict[str, tuple[UDEProblem, dict]] = {}
    if "random" in pc.points:
        problems["random"] = (base, {"point": "random initialisation", "seed": pc.seed})
    if "trained" in pc.points:
        say(f"training directly on tensions ({pc.train_iterations} Adam iterations) ...")
        trained, dl = train_direct(base, pc.train_iterations, pc.learning_rate)
        problems["trained"] = (trained, {"point": "trained directly on tension labels (paper IV-B)",
                                         "iterations": pc.train_iterations, "direct_loss": dl})
    losses = {}  # one loss object per solver configuration: compiled once for every point

    def loss(solver: SolverConfig):
        if solver not in losses:
            losses[solver] = base.loss(solver)
        return losses[solver]

    cache = {}  # compiled functions, shared by every point and case (keyed by loss object and dtype)
    points, panels = {}, []
    config = cfg.to_dict()
    for pname, (prob, pinfo) in problems.items():
        points[pname] = {"info": pinfo, "cases": {}}
        for case in cfg.cases:
            say(f"[{pname} / {case.name}]")
            hz = pc.horizon
            methods = [gc.ADMethod(ADJOINT_NAMES[a], loss(case.solver(hz, a)),
                                   "forward" if a == "forward" else "reverse",
                                   dtypes=DTYPES if a in case.float32_adjoints else ("float64",))
                       for a in case.adjoints]
            rep = gc.check_gradients(
                prob.theta, methods=methods, fd_loss=loss(case.solver(hz)) if case.fd else None,
                reference_loss=loss(case.solver(hz, reference=True)), steps=chk.steps, dtypes=case.dtypes,
                richardson_h0=chk.richardson_h0, richardson_levels=chk.richardson_levels,
                repeats=chk.repeats, fd_repeats=chk.fd_repeats, batch=chk.batch,
                time_sequential_fd=chk.sequential_fd and case.fd, cache=cache,
                compile_workers=chk.compile_workers, fd_threads=chk.threads,
                progress=lambda m, p=pname, c=case.name: say(f"  [{p} / {c}] {m}"))
            rep["case"] = dataclasses.asdict(case)
            first = pname == next(iter(problems))
            if "float32" in case.dtypes and first:
                # the reverse pass only where float32 reverse mode is measured
                rep["float32_audit"] = gc.float32_audit(prob.theta, loss(case.solver(hz)),
                                                        reverse=bool(case.float32_adjoints))
            if chk.adjoint_timing and first:
                sv = case.solver(hz)
                opts = adjoint_options(sv, base.num_steps(sv))
                rep["adjoint_timing"] = gc.time_gradients(
                    prob.theta, {k: (loss(s), mode) for k, (s, mode) in opts.items()},
                    repeats=chk.timing_repeats, cache=cache, compile_workers=chk.compile_workers,
                    progress=lambda m, p=pname, c=case.name: say(f"  [{p} / {c}] adjoints: {m}"))
            points[pname]["cases"][case.name] = rep
            if rep["fd_sweep"]:
                panels.append((f"{pname} / {case.name}", rep["fd_sweep"], rep["methods"]))
            if on_case is not None:
                on_case({"config": config, "problem": base.info, "points": points, "partial": True,
                         "summary": summary(points), "wall_s": time.perf_counter() - t_start})
    report = {"config": config, "problem": base.info, "points": points, "summary": summary(points),
              "wall_s": time.perf_counter() - t_start}
    return report, panels


def markdown_report(report: dict) -> str:
    """The report as Markdown: the problem, then one table per point and case."""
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
            lines.append(gc.markdown_table(rep, f"{cname}: {solver}"))
            if "adjoint_timing" in rep:
                lines += [gc.adjoint_timing_table(rep["adjoint_timing"]), ""]
    lines.append(f"Wall time of the whole check: {report['wall_s']:.0f} s.")
    return "\n".join(lines) + "\n"
