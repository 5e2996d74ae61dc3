"""Training configuration: TOML → validated, immutable `TrainConfig`.

Sections and keys (every key optional; unknown keys are errors; a config file must list
its training data, `data.train`, while `Trainer` and `train` also take datasets in
memory):

```toml
seed = 0                         # PRNG seed (network init, mini-batches)
[data]
train = ["circle.npz"]           # datasets (relative to the config file)
validation = []                  # held-out records for model selection (else training.validation)
inputs = "recorded"              # drone inputs of rollouts: "recorded" (open loop) or
                                 #   "controller" (the record's own controller, closed loop)
cable_shape = "auto"             # a chain's beads at window starts: "auto" (the records' cable_pos /
                                 #   cable_vel where every record has them, else model.cable_start),
                                 #   "recorded" (required) or "none" (always model.cable_start)
[model]                          # ModelSpec: kind, output, physics, width, depth,
kind = "massless"                #   activation, use_accel, final_init, rigid_alpha,
                                 #   beads, min_bead_mass, cable_start (physics = "chain";
                                 #   beads = "auto" or a list: chosen on the data, resolve_beads)
[training]
mode = "ude"                     # "direct" | "ude" | "direct+ude" (warm start)
iterations = 300                 # UDE iterations (direct: direct iterations)
direct_iterations = 200          # warm-start phase of "direct+ude"
horizons = [0.2, 0.5, 1.0, 2.5]  # s, curriculum of window lengths ("full" = record)
stride = 0.5                     # window start spacing as a fraction of the horizon
batch_size = 0                   # windows per iteration (0: all)
patience = 20                    # plateau test: iterations without 1 % improvement
min_stage_iterations = 20        # a stage runs at least this long
max_stage_iterations = 0         # and at most this long (0: no limit)
on_failure = "stop"              # failed solve in a window: "stop" | "skip"
checkpoint_every = 10
validation = 0.2                 # without data.validation: the last fraction of every record (in
                                 #   time) is held out for model selection (0: select on the training
                                 #   windows of the last horizon)
validate_every = 10              # iterations between model-selection scores
select_best = true               # keep the best model on the selection windows (the physics prior,
                                 #   correction zero, is scored first), not the last iterate
[optimizer]
name = "adam"                    # "adam" | "lbfgs"
learning_rate = 0.01
schedule = "cosine"              # "cosine" | "constant" | "exponential"
final_fraction = 0.05            # lr at the end / lr at the start
clip_norm = 0.0                  # global gradient clipping (0: off)
[loss]
channels = ["load_pos", ...]     # state channels (default: all eight)
scale = "auto"                   # channel scales: "prior" (the physics prior's RMS error on the
                                 #   selection horizon, floored), "spread" (the data's spread);
                                 #   "auto": "prior" for hybrids, "spread" otherwise (losses.py)
weights = {}                     # per channel (and "force") weight, default 1
floors = {}                      # per channel scale floors (defaults losses.DEFAULT_FLOORS)
force_weight = 1.0               # end-force term of the UDE loss where every record has tensions
correction_weight = 0.0          # λ of the minimal-correction penalty (hybrids only, losses.py)
[solver]                         # SolverConfig for training and evaluation rollouts
method = "rk4"
dt = 0.01
adjoint = "recursive"            # "recursive" | "backsolve" | "forward"
```
"""

import dataclasses
import os
from typing import Any

from .._toml import check_keys, parse_toml, read_toml, section
from .._validate import flag, integer, number
from ..errors import ConfigError
from ..solve.solvers import SolverConfig
from .data import CABLE_SHAPES, CHANNELS, INPUTS
from .models import ModelSpec

__all__ = ["DEFAULT_SOLVER", "FAILURE_POLICIES", "LossSection", "MODES", "OPTIMIZERS", "OptimizerSection",
           "RUN_CONFIG", "RUN_INPUTS", "SCALES", "SCHEDULES", "TrainConfig", "TrainingSection",
           "apply_overrides", "config_from_dict", "load_config", "load_run_config", "parse_override"]

SCALES = ("auto", "prior", "spread")

DEFAULT_SOLVER = {"method": "rk4", "dt": 0.01}

MODES = ("direct", "ude", "direct+ude")
SCHEDULES = ("cosine", "constant", "exponential")
OPTIMIZERS = ("adam", "lbfgs")
FAILURE_POLICIES = ("stop", "skip")


def _bad(key, msg):
    raise ConfigError(f"config {key}: {msg}")


@dataclasses.dataclass(frozen=True)
class TrainingSection:
    mode: str = "ude"
    iterations: int = 300
    direct_iterations: int = 200
    horizons: tuple = (0.2, 0.5, 1.0, "full")
    stride: float = 0.5
    batch_size: int = 0
    patience: int = 20
    min_stage_iterations: int = 20
    max_stage_iterations: int = 0
    on_failure: str = "stop"
    checkpoint_every: int = 10
    validation: float = 0.2
    validate_every: int = 10
    select_best: bool = True

    def __post_init__(self):
        if self.mode not in MODES:
            _bad("training.mode", f"expected one of {MODES}, got {self.mode!r}")
        if self.on_failure not in FAILURE_POLICIES:
            _bad("training.on_failure", f"expected one of {FAILURE_POLICIES}, got {self.on_failure!r}")
        for k in ("iterations", "direct_iterations", "batch_size", "patience", "min_stage_iterations",
                  "max_stage_iterations", "checkpoint_every", "validate_every"):
            integer(f"config training.{k}", getattr(self, k), 1 if k in ("iterations", "patience",
                                                                          "checkpoint_every",
                                                                          "validate_every") else 0)
        number("config training.validation", self.validation, at_least=0, at_most=0.5)
        flag("config training.select_best", self.select_best)
        if not isinstance(self.horizons, tuple | list):
            _bad("training.horizons", f"must be a list of horizons (s, or \"full\"), got {self.horizons!r}")
        if not self.horizons:
            _bad("training.horizons", "must list at least one horizon")
        for h in self.horizons:
            if not (h == "full" or (isinstance(h, int | float) and not isinstance(h, bool)
                                    and 0 < h < float("inf"))):
                _bad("training.horizons",
                     f"each horizon must be a finite number > 0 s or \"full\", got {h!r}")
        if (isinstance(self.stride, bool) or not isinstance(self.stride, int | float)
                or not 0 < self.stride <= 1):
            _bad("training.stride", f"must be in (0, 1] (fraction of the horizon), got {self.stride!r}")


@dataclasses.dataclass(frozen=True)
class OptimizerSection:
    name: str = "adam"
    learning_rate: float = 0.01
    schedule: str = "cosine"
    final_fraction: float = 0.05
    clip_norm: float = 0.0

    def __post_init__(self):
        if self.name not in OPTIMIZERS:
            _bad("optimizer.name", f"expected one of {OPTIMIZERS}, got {self.name!r}")
        if self.schedule not in SCHEDULES:
            _bad("optimizer.schedule", f"expected one of {SCHEDULES}, got {self.schedule!r}")
        for key, kw in (("learning_rate", dict(above=0)), ("final_fraction", dict(above=0, at_most=1)),
                        ("clip_norm", dict(at_least=0))):
            try:
                number(f"optimizer.{key}", getattr(self, key), **kw)
            except ValueError as e:
                _bad(f"optimizer.{key}", str(e).split(": ", 1)[1])


@dataclasses.dataclass(frozen=True)
class LossSection:
    channels: tuple = CHANNELS
    correction_weight: float = 0.0
    scale: str = "auto"
    weights: dict = dataclasses.field(default_factory=dict)
    floors: dict = dataclasses.field(default_factory=dict)
    force_weight: float = 1.0

    def __post_init__(self):
        if self.scale not in SCALES:
            _bad("loss.scale", f"expected one of {SCALES}, got {self.scale!r}")
        for key, table, allowed, kw in (("weights", self.weights, CHANNELS + ("force",), dict(at_least=0)),
                                        ("floors", self.floors, CHANNELS + ("force",), dict(above=0))):
            if not isinstance(table, dict):
                _bad(f"loss.{key}", f"must be a table of {{channel = number}}, got {table!r}")
            for c, v in table.items():
                if c not in allowed:
                    _bad(f"loss.{key}", f"unknown channel {c!r}; allowed {allowed}")
                number(f"config loss.{key}.{c}", v, **kw)
        number("config loss.force_weight", self.force_weight, at_least=0)
        w = self.correction_weight
        if isinstance(w, bool) or not isinstance(w, int | float) or not (w >= 0 and w < float("inf")):
            _bad("loss.correction_weight", f"must be a finite number >= 0, got {w!r}")
        if not isinstance(self.channels, tuple | list):
            _bad("loss.channels", f"must be a list of channels from {CHANNELS}, got {self.channels!r}")
        for c in self.channels:
            if c not in CHANNELS:
                _bad("loss.channels", f"unknown channel {c!r}; allowed {CHANNELS}")
        if not self.channels:
            _bad("loss.channels", "must list at least one channel")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """The whole, resolved training configuration (see the module docstring)."""

    train: tuple = ()
    seed: int = 0
    inputs: str = "recorded"
    validation_data: tuple = ()
    cable_shape: str = "auto"
    model: ModelSpec = ModelSpec()
    training: TrainingSection = TrainingSection()
    optimizer: OptimizerSection = OptimizerSection()
    loss: LossSection = LossSection()
    solver: SolverConfig = SolverConfig(**DEFAULT_SOLVER)

    def __post_init__(self):
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            _bad("seed", f"must be an integer >= 0, got {self.seed!r}")
        if not isinstance(self.solver, SolverConfig):
            _bad("solver", f"must be a SolverConfig, got {type(self.solver).__name__}")
        if self.inputs not in INPUTS:
            _bad("data.inputs", f"expected one of {INPUTS}, got {self.inputs!r}")
        if self.cable_shape not in CABLE_SHAPES:
            _bad("data.cable_shape", f"expected one of {CABLE_SHAPES}, got {self.cable_shape!r}")
        if self.loss.correction_weight and self.model.physics == "none":
            _bad("loss.correction_weight", "penalises a hybrid's learned correction; model.physics = "
                 f"'none' has no physics prior to prefer (got {self.loss.correction_weight})")
        if self.optimizer.name == "lbfgs":
            if self.training.batch_size:
                _bad("training.batch_size", "must be 0 (all windows) with optimizer.name = 'lbfgs': "
                     f"its line search needs the same loss every iteration, got {self.training.batch_size}")
            if self.optimizer.clip_norm:
                _bad("optimizer.clip_norm", "applies to Adam only; must be 0 with optimizer.name = "
                     f"'lbfgs', got {self.optimizer.clip_norm}")

    def to_dict(self) -> dict:
        return {
            "seed": self.seed, "data": {"train": list(self.train), "validation": list(self.validation_data),
                                        "inputs": self.inputs, "cable_shape": self.cable_shape},
            "model": self.model.to_dict(),
            "training": {**dataclasses.asdict(self.training), "horizons": list(self.training.horizons)},
            "optimizer": dataclasses.asdict(self.optimizer),
            "loss": {**dataclasses.asdict(self.loss), "channels": list(self.loss.channels)},
            "solver": self.solver.to_dict(),
        }


def config_from_dict(d: dict, base_dir: str | None = None) -> TrainConfig:
    """Validate a config dict (as from TOML or `TrainConfig.to_dict`). Relative data
    paths are resolved against `base_dir`."""
    if not isinstance(d, dict):
        raise ConfigError(f"config: expected a table of sections, got a {type(d).__name__}")
    check_keys("config top level", d, {"seed", "data", "model", "training", "optimizer", "loss", "solver"})
    data = check_keys("config data", d.get("data", {}), {"train", "validation", "inputs", "cable_shape"})

    def paths(key):
        v = data.get(key, [])
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list | tuple) or not all(isinstance(p, str) for p in v):
            _bad(f"data.{key}", f"must be a list of dataset paths, got {v!r}")
        if base_dir is not None:
            v = [p if os.path.isabs(p) else os.path.normpath(os.path.join(base_dir, p)) for p in v]
        return tuple(v)

    train, validation = paths("train"), paths("validation")
    try:
        model = ModelSpec.from_dict(d.get("model", {}))
    except TypeError as e:
        _bad("model", str(e))
    solver = SolverConfig.from_dict(d.get("solver", {}), "config solver", defaults=DEFAULT_SOLVER)
    return TrainConfig(
        train=train, validation_data=validation, seed=d.get("seed", 0), inputs=data.get("inputs", "recorded"),
        cable_shape=data.get("cable_shape", "auto"), model=model,
        training=section(TrainingSection, "config training", d.get("training", {})),
        optimizer=section(OptimizerSection, "config optimizer", d.get("optimizer", {})),
        loss=section(LossSection, "config loss", d.get("loss", {})),
        solver=solver,
    )


def parse_override(s: str) -> tuple[list[str], Any]:
    """`"a.b=VALUE"` → (["a", "b"], value), VALUE parsed as TOML (bare words as strings)."""
    if "=" not in s:
        raise ConfigError(f"override {s!r}: expected KEY=VALUE")
    key, raw = s.split("=", 1)
    try:
        value = parse_toml(f"v = {raw}", "override")["v"]
    except ConfigError:
        value = raw
    return key.strip().split("."), value


def apply_overrides(d: dict, overrides: list[str]) -> dict:
    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in d.items()}
    for s in overrides:
        keys, value = parse_override(s)
        node = d
        for k in keys[:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {s!r}: {k!r} is not a table")
        node[keys[-1]] = value
    return d


def load_config(path: str, overrides: list[str] = ()) -> TrainConfig:
    """Read a TOML config file, apply `KEY=VALUE` overrides, validate. The file must
    list its training data (`data.train`)."""
    d = read_toml(path, "config")
    base = os.path.dirname(os.path.abspath(path))
    cfg = config_from_dict(apply_overrides(d, list(overrides)), base_dir=base)
    if not cfg.train:
        _bad("data.train", f"{path} must list at least one dataset file")
    return cfg


RUN_CONFIG = "config.json"
RUN_INPUTS = "inputs"
"""Key of a run's `config.json` beside the configuration's sections: the identity (path,
size, SHA-256) of each file the run read (`udeslung.files.file_identity`)."""


def load_run_config(run_dir: str) -> tuple[TrainConfig, dict]:
    """`(config, inputs)` of a run folder's `config.json` (as `udeslung train` writes
    it): the validated configuration and the identity of the files the run read
    (`RUN_INPUTS`; `{}` where the file records none). Errors name the file."""
    import json

    path = os.path.join(run_dir, RUN_CONFIG)
    try:
        with open(path, encoding="utf-8") as f:
            d = json.load(f)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found (not a run folder written by udeslung train?)") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{path}: not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise ConfigError(f"{path}: expected a JSON object of configuration sections, got a "
                          f"{type(d).__name__}")
    d = dict(d)
    inputs = d.pop(RUN_INPUTS, {})
    try:
        return config_from_dict(d), inputs if isinstance(inputs, dict) else {}
    except ConfigError as e:
        raise ConfigError(f"{path}: {e}", field=e.field) from None
