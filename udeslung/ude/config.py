"""Training configuration: TOML → validated, immutable `TrainConfig`.

Sections and keys (every key optional except `data.train`; unknown keys are errors):

```toml
seed = 0                         # PRNG seed (network init, mini-batches)
[data]
train = ["circle.npz"]           # datasets (relative to the config file)
inputs = "recorded"              # drone inputs of rollouts: "recorded" (open loop) or
                                 #   "controller" (the record's own controller, closed loop)
[model]                          # ModelSpec: kind, output, physics, width, depth,
kind = "massless"                #   activation, use_accel, final_init, rigid_alpha,
                                 #   beads, min_bead_mass (physics = "chain")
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
[optimizer]
name = "adam"                    # "adam" | "lbfgs"
learning_rate = 0.01
schedule = "cosine"              # "cosine" | "constant" | "exponential"
final_fraction = 0.05            # lr at the end / lr at the start
clip_norm = 0.0                  # global gradient clipping (0: off)
[loss]
channels = ["load_pos", ...]     # state channels (default: all eight)
correction_weight = 0.0          # λ of the minimal-correction penalty (hybrids only, losses.py)
[solver]                         # SolverConfig for training and evaluation rollouts
method = "rk4"
dt = 0.01
adjoint = "recursive"            # "recursive" | "backsolve" | "forward"
```
"""

import dataclasses
import os
import tomllib
from typing import Any

from .._validate import number
from ..solve.solvers import ADJOINTS, METHODS, SolverConfig
from .data import CHANNELS, INPUTS
from .models import ModelSpec

MODES = ("direct", "ude", "direct+ude")
SCHEDULES = ("cosine", "constant", "exponential")
OPTIMIZERS = ("adam", "lbfgs")
FAILURE_POLICIES = ("stop", "skip")


def _bad(key, msg):
    raise ValueError(f"config {key}: {msg}")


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

    def __post_init__(self):
        if self.mode not in MODES:
            _bad("training.mode", f"expected one of {MODES}, got {self.mode!r}")
        if self.on_failure not in FAILURE_POLICIES:
            _bad("training.on_failure", f"expected one of {FAILURE_POLICIES}, got {self.on_failure!r}")
        for k in ("iterations", "direct_iterations", "batch_size", "patience", "min_stage_iterations",
                  "max_stage_iterations", "checkpoint_every"):
            v = getattr(self, k)
            lo = 1 if k in ("iterations", "patience", "checkpoint_every") else 0
            if not isinstance(v, int) or isinstance(v, bool) or v < lo:
                _bad(f"training.{k}", f"must be an integer >= {lo}, got {v!r}")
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

    def __post_init__(self):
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

    train: tuple
    seed: int = 0
    inputs: str = "recorded"
    model: ModelSpec = ModelSpec()
    training: TrainingSection = TrainingSection()
    optimizer: OptimizerSection = OptimizerSection()
    loss: LossSection = LossSection()
    solver: dict = dataclasses.field(default_factory=lambda: {"method": "rk4", "dt": 0.01})

    def __post_init__(self):
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            _bad("seed", f"must be an integer >= 0, got {self.seed!r}")
        if not self.train:
            _bad("data.train", "must list at least one dataset file")
        if self.inputs not in INPUTS:
            _bad("data.inputs", f"expected one of {INPUTS}, got {self.inputs!r}")
        if self.loss.correction_weight and self.model.physics == "none":
            _bad("loss.correction_weight", "penalises a hybrid's learned correction; model.physics = "
                 f"'none' has no physics prior to prefer (got {self.loss.correction_weight})")
        if self.model.stateful and self.training.mode != "ude":
            _bad("training.mode", f"must be 'ude' with model.physics = 'chain': the model's beads are "
                 "state that recorded data does not hold, so there are no states to fit tension labels "
                 f"at; got {self.training.mode!r}")
        if self.optimizer.name == "lbfgs":
            if self.training.batch_size:
                _bad("training.batch_size", "must be 0 (all windows) with optimizer.name = 'lbfgs': "
                     f"its line search needs the same loss every iteration, got {self.training.batch_size}")
            if self.optimizer.clip_norm:
                _bad("optimizer.clip_norm", "applies to Adam only; must be 0 with optimizer.name = "
                     f"'lbfgs', got {self.optimizer.clip_norm}")
        self.solver_config()

    def solver_config(self) -> SolverConfig:
        allowed = {"method", "rtol", "atol", "dt", "max_steps", "adjoint", "adjoint_checkpoints"}
        unknown = set(self.solver) - allowed
        if unknown:
            _bad("solver", f"unknown key(s) {sorted(unknown)}; allowed {sorted(allowed)}")
        if self.solver.get("method", "rk4") not in METHODS:
            _bad("solver.method", f"expected one of {METHODS}, got {self.solver.get('method')!r}")
        if self.solver.get("adjoint", "recursive") not in ADJOINTS:
            _bad("solver.adjoint", f"expected one of {ADJOINTS}, got {self.solver.get('adjoint')!r}")
        kw = {"method": "rk4", "dt": 0.01, **self.solver}
        try:
            return SolverConfig(**kw)
        except ValueError as e:  # "SolverConfig.dt: …" → "config solver.dt: …"
            field, _, msg = str(e).partition(": ")
            _bad(field.replace("SolverConfig.", "solver.", 1), msg)

    def to_dict(self) -> dict:
        return {
            "seed": self.seed, "data": {"train": list(self.train), "inputs": self.inputs},
            "model": self.model.to_dict(),
            "training": {**dataclasses.asdict(self.training), "horizons": list(self.training.horizons)},
            "optimizer": dataclasses.asdict(self.optimizer),
            "loss": {"channels": list(self.loss.channels), "correction_weight": self.loss.correction_weight},
            "solver": dict(self.solver),
        }


def _section(cls, d, name):
    if not isinstance(d, dict):
        _bad(name, f"must be a table, got {type(d).__name__}")
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = set(d) - fields
    if unknown:
        _bad(name, f"unknown key(s) {sorted(unknown)}; allowed {sorted(fields)}")
    kw = {k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()}
    return cls(**kw)


def config_from_dict(d: dict, base_dir: str | None = None) -> TrainConfig:
    """Validate a config dict (as from TOML or `TrainConfig.to_dict`). Relative data
    paths are resolved against `base_dir`."""
    allowed = {"seed", "data", "model", "training", "optimizer", "loss", "solver"}
    unknown = set(d) - allowed
    if unknown:
        _bad("top level", f"unknown key(s) {sorted(unknown)}; allowed {sorted(allowed)}")
    data = d.get("data", {})
    if not isinstance(data, dict):
        _bad("data", "must be a table")
    if set(data) - {"train", "inputs"}:
        _bad("data", f"unknown key(s) {sorted(set(data) - {'train', 'inputs'})}; allowed ['inputs', 'train']")
    train = data.get("train")
    if isinstance(train, str):
        train = [train]
    if not isinstance(train, list) or not all(isinstance(p, str) for p in train):
        _bad("data.train", f"must be a list of dataset paths, got {train!r}")
    if base_dir is not None:
        train = [p if os.path.isabs(p) else os.path.normpath(os.path.join(base_dir, p)) for p in train]
    try:
        model = ModelSpec.from_dict(d.get("model", {}))
    except TypeError as e:
        _bad("model", str(e))
    solver = d.get("solver", {"method": "rk4", "dt": 0.01})
    if not isinstance(solver, dict):
        _bad("solver", "must be a table")
    return TrainConfig(
        train=tuple(train), seed=d.get("seed", 0), inputs=data.get("inputs", "recorded"), model=model,
        training=_section(TrainingSection, d.get("training", {}), "training"),
        optimizer=_section(OptimizerSection, d.get("optimizer", {}), "optimizer"),
        loss=_section(LossSection, d.get("loss", {}), "loss"),
        solver=dict(solver),
    )


def parse_override(s: str) -> tuple[list[str], Any]:
    """`"a.b=VALUE"` → (["a", "b"], value), VALUE parsed as TOML (bare words as strings)."""
    if "=" not in s:
        raise ValueError(f"--set: expected KEY=VALUE, got {s!r}")
    key, raw = s.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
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
                raise ValueError(f"--set {s}: {k!r} is not a table")
        node[keys[-1]] = value
    return d


def load_config(path: str, overrides: list[str] = ()) -> TrainConfig:
    """Read a TOML config, apply `--set` overrides, validate."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"config {path}: file not found")
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"config {path}: not valid TOML ({e})") from None
    base = os.path.dirname(os.path.abspath(path))
    return config_from_dict(apply_overrides(d, list(overrides)), base_dir=base)
