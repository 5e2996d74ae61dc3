"""Training tension networks: `direct` (tension labels), `ude` (trajectories through
the solver) and `direct+ude` (UDE warm-started from direct training).

**Default trajectory scheme: windowed shooting with a horizon curriculum.** The
recorded state is the full state, so every window of the record starts from its
recorded state (multiple shooting with the shooting nodes pinned to the data: no
extra node variables, no continuity penalty needed). The window length starts short
(0.2 s) and grows (0.5 s, 1 s, the whole record) when the loss plateaus. Short
windows keep the open-loop error, which grows exponentially for a quadrotor system
replaying recorded thrusts, in the regime where the loss is nearly quadratic in the
network's error; the last stage fits the whole record, which is what is judged.

Gradients are reverse-mode autodiff through `diffrax.diffeqsolve` with the adjoint of
`SolverConfig.adjoint` (recursive checkpointing by default). Windows are batched
under `vmap`. One jitted step per curriculum stage: no recompiles inside a stage.

**Model selection: never worse than the start.** A selection set is held out
(`data.validation` records, or the last `training.validation` fraction of every
record in time; with neither, the training windows of the last horizon). Before the
first step the physics prior alone (a hybrid with its correction zero) and the
initial network are scored on it; every `training.validate_every` iterations and at
the end the current model is, and the best is what training returns
(`training.select_best`). The score is the loss itself (trajectory windows of the
last horizon; the tension loss in direct training), so the returned model is never
worse on the selection set than the prior the hybrid starts from.

**Determinism.** Network initialisation and mini-batches come from one PRNG key
(`seed`): the key for iteration k is `fold_in(key, k)`, so a resumed run draws the
same batches as an uninterrupted one. Checkpoints hold the model, optimiser state,
key, counters and loss history; resuming from any checkpoint reproduces the
uninterrupted run bit for bit on the same machine.
"""

import concurrent.futures
import dataclasses
import functools
import math
import os
import time
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..data.dataset import Dataset
from ..data.identity import dataset_sha256
from ..dynamics import external_wrenches
from ..errors import ConfigError, DataError, SolverError
from .checkpoint import load_checkpoint, read_header, save_checkpoint
from .config import TrainConfig
from .data import Samples, Windows, check_compatible, make_samples, make_windows
from .features import cable_features, fit_normalisation
from .lbfgs import Evaluation, lbfgs_optimizer, lbfgs_step, strong_state
from .losses import (
    ChannelScales,
    LossStatic,
    fit_channel_scales,
    fit_prior_scales,
    penalised_loss,
    resolved_weights,
    start_cable,
    substeps_for,
    tension_loss,
    tension_static,
    trajectory_loss_terms,
    with_forces,
)
from .models import TensionNetwork, split, zero_correction

__all__ = ["BEAD_SELECTION", "CHECKPOINT", "TrainResult", "Trainer", "TrainingError", "build_model",
           "force_scale", "init_opt_state", "make_optimizer", "resolve_beads", "split_in_time", "train",
           "training_features"]

CHECKPOINT = "checkpoint.ckpt"
BEAD_SELECTION = "beads.json"
"""Where a run whose `model.beads` is chosen on the data records the choice
(`resolve_beads`'s table)."""


def resolve_beads(cfg: TrainConfig, datasets: list[Dataset]) -> tuple[TrainConfig, dict | None]:
    """`cfg` with `model.beads` chosen on `datasets` where it is `"auto"` or a list of
    candidates (`ModelSpec.choose_beads`), and the choice (`converged_beads`' result,
    JSON-ready: `beads`, `rtol`, `horizon_s`, `errors` per candidate); `(cfg, None)`
    where the bead count is given. The physics chain is evaluated with `cfg`'s solver,
    inputs and cable start on windows of the curriculum's last horizon."""
    if not cfg.model.choose_beads:
        return cfg, None
    from .evaluation import converged_beads

    last = cfg.training.horizons[-1]
    horizon = None if last == "full" else float(last)
    spec = cfg.model
    sel = converged_beads(datasets, cfg.solver, horizon, candidates=spec.bead_candidates, inputs=cfg.inputs,
                          cable_shape=cfg.cable_shape, min_bead_mass=spec.min_bead_mass)
    sel = {**sel, "errors": {str(k): v for k, v in sel["errors"].items()}}
    return dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, beads=int(sel["beads"]))), sel


class TrainingError(SolverError):
    """Training stopped: non-finite loss or gradient, or a failed solve."""


def force_scale(datasets: list[Dataset]) -> float:
    """Unit of the network's force outputs (N): the hover share of the suspended
    weight, `(m_L + Σ m_c) g / n`, averaged over the records (label-free)."""
    vals = []
    for ds in datasets:
        p = ds.system_params()
        vals.append((float(p.load_mass) + float(np.sum(p.cable_mass))) * float(p.g) / p.n)
    return float(np.mean(vals))


def training_features(spec, samples: Samples) -> np.ndarray:
    def one(state, thrust, moment, p):
        ext = external_wrenches(p, state, thrust, moment)
        return cable_features(p, state, ext, use_accel=spec.use_accel, cable_inputs=spec.massive)

    f = jax.jit(jax.vmap(one))(samples.state, samples.thrust, samples.moment, samples.params)
    return np.asarray(f).reshape(-1, spec.in_size)


def build_model(cfg: TrainConfig, datasets: list[Dataset], key) -> TensionNetwork:
    """A freshly initialised network with its normalisation fitted to `datasets`."""
    samples = make_samples(datasets)
    norm = fit_normalisation(training_features(cfg.model, samples), force_scale(datasets),
                             cfg.model.use_accel, cfg.model.massive)
    return TensionNetwork(cfg.model, norm, key=key)


def make_optimizer(cfg: TrainConfig, steps: int) -> optax.GradientTransformation:
    """The optax optimiser of `cfg.optimizer` for a phase of `steps` iterations
    (cached: the same settings give the same object, so jitted steps are reused)."""
    return _optimizer(cfg.optimizer, int(steps))


@functools.lru_cache(maxsize=64)
def _optimizer(o, steps: int) -> optax.GradientTransformation:
    if o.name == "lbfgs":
        return lbfgs_optimizer()  # the direction; the step length from `lbfgs_step`'s line search
    else:
        steps = max(int(steps), 1)
        if o.schedule == "cosine":
            lr = optax.cosine_decay_schedule(o.learning_rate, steps, alpha=o.final_fraction)
        elif o.schedule == "exponential":
            lr = optax.exponential_decay(o.learning_rate, steps, o.final_fraction)
        else:
            lr = o.learning_rate
        opt = optax.adam(lr)
    if o.clip_norm > 0:
        opt = optax.chain(optax.clip_by_global_norm(o.clip_norm), opt)
    return opt


def _is_lbfgs(cfg):
    return cfg.optimizer.name == "lbfgs"


def init_opt_state(opt: optax.GradientTransformation, params):
    """`opt.init(params)` with every leaf strongly typed.

    optax initialises some scalars (L-BFGS's counters) as weak-typed; the state a
    step returns is not, so the second step would compile again. Casting once here
    keeps one compile per stage."""
    return strong_state(opt.init(params))


@eqx.filter_jit
def _ude_step(params, opt_state, static: LossStatic, batch: Windows, weights, opt):
    """One Adam step: `(params, opt_state, loss, terms, ok, |grad|)`."""
    loss, terms, ok, grads = _ude_value_grad(params, static, batch, weights)
    updates, opt_state = opt.update(grads, opt_state, params)
    return eqx.apply_updates(params, updates), opt_state, loss, terms, ok, optax.tree.norm(grads)


def _ude_value_grad(params, static: LossStatic, batch: Windows, weights):
    """Weighted mean of the per-window losses, their terms and success flags, and the
    gradient: `(loss, terms (B,), ok (B,), grads)`."""
    def loss_aux(p):
        terms, ok = trajectory_loss_terms(p, static, batch)
        safe = jnp.where(weights > 0, terms, 0.0)
        return penalised_loss(jnp.sum(weights * safe) / jnp.sum(weights), p, static), (terms, ok)

    (loss, (terms, ok)), grads = eqx.filter_value_and_grad(loss_aux, has_aux=True)(params)
    return loss, terms, ok, grads


_ude_value_grad_jit = eqx.filter_jit(_ude_value_grad)


@eqx.filter_jit
def _direct_step(params, opt_state, static, samples: Samples, opt):
    """One Adam step on the tension labels: `(params, opt_state, loss, |grad|)`."""
    loss, grads = eqx.filter_value_and_grad(tension_loss)(params, static, samples)
    updates, opt_state = opt.update(grads, opt_state, params)
    return eqx.apply_updates(params, updates), opt_state, loss, optax.tree.norm(grads)


@eqx.filter_jit
def _direct_value_grad(params, static, samples: Samples):
    loss, grads = eqx.filter_value_and_grad(tension_loss)(params, static, samples)
    return loss, grads, optax.tree.norm(grads)


_tension_loss_jit = eqx.filter_jit(tension_loss)
_score_terms = eqx.filter_jit(trajectory_loss_terms)


@eqx.filter_jit
def _cable_states(model, samples: Samples):
    """The cable model's own state at every sample (B, …): `losses.start_cable`."""
    return jax.vmap(lambda p, s, c: start_cable(model, p, s, c))(samples.params, samples.state, samples.cable)


@dataclasses.dataclass
class TrainResult:
    """`model`: the selected model (`training.select_best`: the best on the selection
    set, possibly the prior; else the last iterate). `selection`: how it was chosen —
    `on` (what the selection set is), `prior` / `initial` (their scores), `best`,
    `best_iteration` (0: the start; k: after k iterations), `last` (the last iterate's
    score), `scores` (iteration → score)."""

    model: TensionNetwork
    history: list
    iterations: int
    wall_s: float
    final_loss: float
    interrupted: bool
    n: int
    selection: dict | None = None


def split_in_time(datasets: list[Dataset], fraction: float) -> tuple[list[Dataset], list[Dataset]]:
    """`(first parts, last parts)`: every record cut at the sample nearest to
    `(1 − fraction)` of its duration; the two parts share the sample at the cut."""
    head, tail = [], []
    for ds in datasets:
        T = ds.t.shape[0]
        cut = int(round((1.0 - fraction) * (T - 1)))
        if cut < 3 or cut > T - 4:  # a part's input spline needs 4 samples
            raise ConfigError(f"training.validation: a held-out fraction {fraction} of record {ds.source} "
                              f"({T} samples) leaves fewer than 4 samples on one side; use data.validation "
                              "records, a different fraction, or 0 (select on the training windows)")
        head.append(ds.slice(0, cut + 1))
        tail.append(ds.slice(cut, T))
    return head, tail


def _record_dt(datasets):
    return float(np.median(np.diff(datasets[0].t)))


def _horizon_samples(h, datasets) -> tuple[int, float]:
    """(samples, seconds) of horizon `h` (s, or "full") on `datasets`: at most the
    shortest record; "full" needs records of one length."""
    lengths = sorted({ds.t.shape[0] for ds in datasets})
    dt = _record_dt(datasets)
    if h == "full":
        if len(lengths) > 1:
            raise ConfigError(f"training.horizons: 'full' means whole records, but the records have "
                              f"{len(lengths)} different lengths ({lengths[0]}..{lengths[-1]} samples); "
                              "give the horizons in seconds")
        k = lengths[0] - 1
    else:
        k = min(max(1, int(round(float(h) / dt))), lengths[0] - 1)
    return k, k * dt


def _stage_horizon(cfg, datasets, stage) -> tuple[int, float]:
    """(samples, seconds) of curriculum stage `stage`."""
    return _horizon_samples(cfg.training.horizons[stage], datasets)


def _plateau(history, stage, stage_start, it, tr) -> bool:
    done = it - stage_start + 1
    if tr.max_stage_iterations and done >= tr.max_stage_iterations:
        return True
    if done < max(tr.min_stage_iterations, tr.patience + 1):
        return False
    losses = [h["loss"] for h in history if h["phase"] == "ude" and h["stage"] == stage]
    before, recent = losses[:-tr.patience], losses[-tr.patience:]
    return bool(before) and min(recent) > 0.99 * min(before)


class Trainer:
    """Runs a `TrainConfig` on in-memory datasets; checkpoints to `run_dir` if given.

    `progress(msg)` is called with a one-line status; `should_stop()` is polled after
    every iteration (SIGINT): the run then saves a checkpoint and returns with
    `interrupted=True`. `init_model`: the network to start from (its `spec` must be
    `cfg.model`) instead of a fresh one from `cfg.seed` (`build_model`).
    `on_iteration(entry)` is called after every iteration with its history entry (a
    dict: `iteration`, `phase`, `stage`, `horizon_s`, `loss`, and `selection` where the
    selection set was scored), e.g. `udeslung.ude.tensorboard.TensorBoardLog`.
    """

    def __init__(self, cfg: TrainConfig, datasets: list[Dataset], run_dir: str | None = None,
                 progress: Callable[[str], None] | None = None,
                 should_stop: Callable[[], bool] | None = None, progress_every: int = 10,
                 init_model: TensionNetwork | None = None, validation: list[Dataset] | None = None,
                 on_iteration: Callable[[dict], None] | None = None):
        self.init_model = init_model
        self.cfg = cfg
        self.datasets = list(datasets)
        self.data_sha256 = {"train": [dataset_sha256(ds) for ds in self.datasets],
                            "validation": [dataset_sha256(ds) for ds in validation or []]}
        self.n = check_compatible(self.datasets)
        if validation:
            self.validation, self.selection_on = list(validation), "validation records"
            check_compatible(self.validation, self.n)
        elif cfg.training.validation > 0:
            self.datasets, self.validation = split_in_time(self.datasets, cfg.training.validation)
            self.selection_on = f"the last {cfg.training.validation:g} of every training record (held out)"
        else:
            self.validation, self.selection_on = None, "the training windows of the last horizon"
        self.run_dir = run_dir  # made when the run starts (`run`)
        self.progress = progress or (lambda msg: None)
        self.bead_selection = None
        if cfg.model.choose_beads:  # on the training part of the records, never the held-out part
            self.progress(f"model.beads = {cfg.model.beads!r}: the physics chain's error on the training "
                          f"records with {', '.join(map(str, cfg.model.bead_candidates))} beads ...")
            cfg, self.bead_selection = resolve_beads(cfg, self.datasets)
            self.cfg = cfg
            self.progress(f"beads: {cfg.model.beads} (the fewest within {self.bead_selection['rtol']:.0%} of "
                          f"the most beads' error; {BEAD_SELECTION} in the run folder)")
        if init_model is not None and init_model.spec != cfg.model:
            raise ConfigError(f"init_model: its spec {init_model.spec} is not the config's model {cfg.model}")
        self.on_iteration = on_iteration or (lambda entry: None)
        self.should_stop = should_stop or (lambda: False)
        self.progress_every = progress_every
        tr = cfg.training
        if tr.mode == "direct":
            self.phases = [("direct", tr.iterations)]
        elif tr.mode == "ude":
            self.phases = [("ude", tr.iterations)]
        else:
            self.phases = [("direct", tr.direct_iterations), ("ude", tr.iterations)]
        self.phases = [(p, k) for p, k in self.phases if k > 0]
        self.total = sum(k for _, k in self.phases)
        self.direct_only = all(p == "direct" for p, _ in self.phases)
        direct = any(p == "direct" for p, _ in self.phases)
        self.samples = make_samples(self.datasets, require_labels=direct, cable_shape=cfg.cable_shape)
        self.val_samples = (make_samples(self.validation, require_labels=direct, cable_shape=cfg.cable_shape)
                            if self.validation is not None else None)
        self.forces = (not self.direct_only and cfg.loss.force_weight > 0
                       and all(ds.has_tensions for ds in self.datasets))
        self.weights = resolved_weights(cfg.loss, self.forces)
        scale = cfg.loss.scale if cfg.loss.scale != "auto" else ("prior" if cfg.model.physics != "none"
                                                                  else "spread")
        if scale == "prior" and cfg.model.physics == "none":
            raise ConfigError("loss.scale: 'prior' needs a hybrid (model.physics other than 'none'), "
                              "whose prior's errors set the scales; use 'spread'")
        self.scale_mode = scale
        self.scales = fit_channel_scales(self.samples.state, cfg.loss.channels)
        if self.forces:
            self.scales = with_forces(self.scales, self.samples.tension_drone, self.samples.tension_load,
                                      self.weights)
        elif cfg.loss.weights:
            self.scales = ChannelScales(scales=self.scales.scales,
                                        weights={k: self.weights.get(k, 1.0) for k in self.scales.scales})
        self._contexts: dict = {}
        self._selection = None

    @property
    def checkpoint_path(self):
        return None if self.run_dir is None else os.path.join(self.run_dir, CHECKPOINT)

    def _phase_at(self, it):
        start = 0
        for name, k in self.phases:
            if it < start + k:
                return name, start, k
            start += k
        return self.phases[-1][0], start - self.phases[-1][1], self.phases[-1][1]

    def _save(self, model, opt_state, key, counters, history, wall, best_model, selection):
        if self.checkpoint_path is None:
            return
        save_checkpoint(self.checkpoint_path, (model, opt_state, key, best_model),
                        {**counters, "history": history, "wall_s": wall, "seed": self.cfg.seed,
                         "selection": selection, "data_sha256": self.data_sha256})

    # -- model selection -------------------------------------------------------------------

    def _selection_context(self, static_model):
        """The selection set's windows (or samples, direct training) and loss statics."""
        if self._selection is not None:
            return self._selection
        cfg = self.cfg
        if self.direct_only:
            samples = self.val_samples if self.val_samples is not None else self.samples
            samples = self._with_cable_state(static_model, samples)
            self._selection = {"samples": samples, "static": tension_static(static_model, samples)}
            return self._selection
        last = len(cfg.training.horizons) - 1
        if self.validation is not None:
            h = cfg.training.horizons[last]
            lengths = [ds.t.shape[0] - 1 for ds in self.validation]
            dt = _record_dt(self.validation)
            k = min(lengths) if h == "full" else min(max(1, int(round(float(h) / dt))), min(lengths))
            windows = make_windows(self.validation, k, k, inputs=cfg.inputs, cable_shape=cfg.cable_shape,
                                   tensions=self.forces and all(ds.has_tensions for ds in self.validation))
            datasets = self.validation
        else:
            k, _ = _stage_horizon(cfg, self.datasets, last)
            stride = max(1, int(round(cfg.training.stride * k)))
            windows = make_windows(self.datasets, k, stride, inputs=cfg.inputs, cable_shape=cfg.cable_shape,
                                   tensions=self.forces)
            datasets = self.datasets
        self._selection = {"windows": windows, "horizon_s": k * _record_dt(datasets),
                           "substeps": substeps_for(cfg.solver, _record_dt(datasets))}
        return self._selection

    def _fit_scales(self, static_model, params):
        """The `"prior"` scales: the prior's errors on the training windows of the last horizon."""
        cfg = self.cfg
        last = len(cfg.training.horizons) - 1
        k, _ = _stage_horizon(cfg, self.datasets, last)
        stride = max(1, int(round(cfg.training.stride * k)))
        windows = make_windows(self.datasets, k, stride, inputs=cfg.inputs, cable_shape=cfg.cable_shape,
                               tensions=self.forces)
        prior = zero_correction(eqx.combine(params, static_model))
        self.progress(f"loss scales: the physics prior's errors on {windows.size} training windows of "
                      f"{k * _record_dt(self.datasets):.3g} s")
        sub = substeps_for(cfg.solver, _record_dt(self.datasets))
        self.scales = fit_prior_scales(prior, windows, cfg.solver, sub, cfg.loss.channels,
                                       floors=cfg.loss.floors, weights=self.weights,
                                       force_scale=float(static_model.norm.force_scale), forces=self.forces)

    def _score(self, params, static_model) -> float:
        """The selection loss of `params` (inf if a rollout fails)."""
        ctx = self._selection_context(static_model)
        if self.direct_only:
            return float(_tension_loss_jit(params, ctx["static"], ctx["samples"]))
        static = LossStatic(model=static_model, solver=self.cfg.solver, scales=self.scales,
                            substeps=ctx["substeps"])
        terms, ok = _score_terms(params, static, ctx["windows"])
        terms, ok = np.asarray(terms), np.asarray(ok)
        if not np.all(ok & np.isfinite(terms)):
            return float("inf")
        return float(np.mean(terms))

    def _with_cable_state(self, static_model, samples: Samples) -> Samples:
        """`samples` whose states carry the cable model's own state (beads), from the
        recorded cable shape or `init_state` (stateless models: unchanged)."""
        model = static_model
        first = jax.tree_util.tree_map(lambda x: x[0], samples)
        probe = jax.eval_shape(lambda: start_cable(model, first.params, first.state, first.cable))
        if probe is None:
            return samples
        cable = _cable_states(model, samples)
        state = dataclasses.replace(samples.state, cable=cable)
        return dataclasses.replace(samples, state=state)

    def _check_same_data(self, header, allow_data_change):
        """Refuse to resume on other data than the checkpoint's (`run`)."""
        saved = header.get("data_sha256")
        if saved is None or saved == self.data_sha256:
            return
        for part in ("train", "validation"):
            was, now = saved.get(part, []), self.data_sha256[part]
            if was == now:
                continue
            if len(was) != len(now):
                what = f"{len(was)} {part} record(s) then, {len(now)} now"
            else:
                k = next(i for i, (a, b) in enumerate(zip(was, now, strict=True)) if a != b)
                src = (self.datasets if part == "train" else []) or []
                name = f" '{src[k].source}'" if k < len(src) else ""
                what = f"{part} record {k}{name} has SHA-256 {now[:12]}…, the checkpoint's {was[:12]}…"
            if allow_data_change:
                self.progress(f"warning: resuming on other data than {self.checkpoint_path} was written "
                              f"for ({what}), as asked (allow_data_change)")
                return
            raise DataError(f"checkpoint {self.checkpoint_path}: written for other data ({what}); resume on "
                            "the records it was trained on, or allow the change explicitly "
                            "(allow_data_change=True; command line: --allow-data-change)")

    def run(self, resume: bool = False, allow_data_change: bool = False) -> TrainResult:
        """Train; `resume`: continue from the run folder's checkpoint, which must have been
        written for the same records (by content, `udeslung.data.identity.dataset_sha256`)
        unless `allow_data_change`."""
        cfg, tr = self.cfg, self.cfg.training
        if self.run_dir is not None:
            os.makedirs(self.run_dir, exist_ok=True)
            if self.bead_selection is not None:
                import json

                from ..files import atomic_write

                atomic_write(os.path.join(self.run_dir, BEAD_SELECTION),
                             json.dumps(self.bead_selection, indent=2, sort_keys=True) + "\n")
        t_start = time.perf_counter()
        key = jax.random.PRNGKey(cfg.seed)
        init_key, batch_key = jax.random.split(key)
        model = self.init_model if self.init_model is not None else build_model(cfg, self.datasets, init_key)
        history: list = []
        counters = {"next_iteration": 0, "stage": 0, "stage_start": 0}
        wall_before = 0.0
        selection = None
        if resume:
            header, _ = read_header(self.checkpoint_path)
            self._check_same_data(header, allow_data_change)
            k = dict(self.phases).get(header.get("opt_phase"), self.phases[0][1])
            opt = make_optimizer(cfg, k)
            like = (model, init_opt_state(opt, split(model)[0]), key, model)
            header, (model, opt_state, key, best_model) = load_checkpoint(self.checkpoint_path, like)
            selection = header["selection"]
            init_key, batch_key = jax.random.split(key)
            history = header["history"]
            counters = {k: header[k] for k in ("next_iteration", "stage", "stage_start", "opt_phase")}
            wall_before = float(header.get("wall_s", 0.0))
            self.progress(f"resumed from {self.checkpoint_path} at iteration {counters['next_iteration']}")
        _check_finite_model(model)
        params, static_model = split(model)
        if any(p == "direct" for p, _ in self.phases):
            self.samples = self._with_cable_state(static_model, self.samples)
        if self.scale_mode == "prior" and not self.direct_only:
            self._fit_scales(static_model, params)
        if selection is None and tr.select_best:
            selection, best_model = self._initial_selection(model, params, static_model)
        elif selection is None:  # no selection: nothing is scored, the last iterate is returned
            selection, best_model = {"on": None, "prior": None, "initial": None, "scores": {}, "last": None,
                                     "best": None, "best_iteration": None}, model
        best_params = split(best_model)[0]
        it = counters["next_iteration"]
        interrupted = False
        cur_phase = None
        restored = (opt_state, header.get("opt_phase")) if resume else None
        step_ctx = None
        last_loss = history[-1]["loss"] if history else float("nan")
        t_iter, it_said = time.perf_counter(), it
        lbfgs = _is_lbfgs(cfg)
        current = None  # L-BFGS: the loss and gradient at `params` (recomputed after a change of problem)
        while it < self.total:
            phase, pstart, pk = self._phase_at(it)
            if phase != cur_phase:
                opt = make_optimizer(cfg, pk)
                if restored is not None and restored[1] == phase:
                    opt_state = restored[0]
                else:
                    opt_state = init_opt_state(opt, params)
                    if phase == "ude":
                        counters.update(stage=0, stage_start=it)
                restored = None
                cur_phase = phase
                counters["opt_phase"] = phase
                step_ctx = None
            if step_ctx is None:
                if phase == "ude" and (phase, counters["stage"]) not in self._contexts:
                    self._prepare_stages(it, counters["stage"], static_model, params, opt_state, opt,
                                         batch_key)
                step_ctx = self._context(phase, counters["stage"], static_model)
                if phase == "ude":
                    self.progress(f"UDE stage {counters['stage']}: horizon {step_ctx['horizon_s']:.3g} s "
                                  f"({step_ctx['samples']} samples), {step_ctx['windows'].size} windows")
                    program = step_ctx["program"].result()
                current = None
            entry = {"iteration": it, "phase": phase,
                     "stage": counters["stage"] if phase == "ude" else -1,
                     "horizon_s": step_ctx["horizon_s"] if phase == "ude" else 0.0}
            if phase == "direct":
                if lbfgs:
                    evaluate = functools.partial(self._direct_evaluation, step_ctx)
                    if current is None:
                        current = self._checked(it, evaluate(params), "direct training")
                    loss = current.value
                    params, current, opt_state, info = lbfgs_step(evaluate, params, current, opt_state, opt)
                    entry["evaluations"] = info.evaluations
                else:
                    params, opt_state, loss, gnorm = _direct_step(params, opt_state, step_ctx["static"],
                                                                  self.samples, opt)
                    loss, gnorm = float(loss), float(gnorm)
                    if not (math.isfinite(loss) and math.isfinite(gnorm)):
                        self._fail(it, f"non-finite {'loss' if not math.isfinite(loss) else 'gradient'} "
                                       f"({loss}) in direct training")
            elif lbfgs:
                if current is None:
                    batch, weights = self._batch(step_ctx, batch_key, it)
                    step_ctx.update(batch=batch, weights=weights)
                    evaluate = functools.partial(self._ude_evaluation, program, step_ctx)
                    current = evaluate(params)
                    kept = self._usable(it, batch, weights, *current.aux)
                    if kept[1] is not weights:
                        step_ctx.update(batch=kept[0], weights=kept[1])
                        current = evaluate(params)
                    current = self._checked(it, current, "")
                loss = current.value
                params, current, opt_state, info = lbfgs_step(evaluate, params, current, opt_state, opt)
                entry["evaluations"] = info.evaluations
            else:
                batch, weights = self._batch(step_ctx, batch_key, it)
                good = (params, opt_state)
                out = program(params, opt_state, step_ctx["static"], batch, weights, opt)
                kept = self._usable(it, batch, weights, out[3], out[4])
                if kept[1] is not weights:
                    out = program(*good, step_ctx["static"], *kept, opt)
                params, opt_state, loss, gnorm = out[0], out[1], float(out[2]), float(out[5])
                if not (math.isfinite(loss) and math.isfinite(gnorm)):
                    self._fail(it,
                               f"non-finite {'loss' if not math.isfinite(loss) else 'gradient'} ({loss})")
            entry["loss"] = loss
            history.append(entry)
            last_loss = loss
            counters["next_iteration"] = it + 1
            if phase == "ude" and counters["stage"] < len(tr.horizons) - 1 and _plateau(
                    history, counters["stage"], counters["stage_start"], it, tr):
                counters.update(stage=counters["stage"] + 1, stage_start=it + 1)
                step_ctx = None
                if lbfgs:  # the curvature pairs of the old horizon's loss do not describe the new one
                    opt_state = init_opt_state(opt, params)
            it += 1
            model = eqx.combine(params, static_model)
            if tr.select_best and (it % tr.validate_every == 0 or it == self.total):
                score = self._score(params, static_model)
                entry["selection"] = score
                selection["scores"][str(it)] = score
                selection["last"] = score
                if score < selection["best"]:
                    selection.update(best=score, best_iteration=it)
                    best_params = params
            self.on_iteration(entry)
            if it % self.progress_every == 0 or it == self.total:
                now = time.perf_counter()
                per = (now - t_iter) / max(1, it - it_said)  # the recent rate (s per iteration)
                to_go = f", about {(self.total - it) * per:.0f} s to go" if it < self.total else ""
                self.progress(f"iteration {it}/{self.total} [{phase}"
                              + (f", horizon {entry['horizon_s']:.3g} s" if phase == "ude" else "")
                              + f"] loss {loss:.4e}  ({per:.3f} s/it, {now - t_start:.0f} s elapsed{to_go})")
                t_iter, it_said = now, it
            stop = self.should_stop()
            if it % tr.checkpoint_every == 0 or it == self.total or stop:
                if not _is_finite(params):  # the last update is checked by no later loss
                    self._fail(it - 1, "the update made the parameters non-finite (NaN or inf)")
                self._save(model, opt_state, key, counters, history,
                           wall_before + time.perf_counter() - t_start,
                           eqx.combine(best_params, static_model), selection)
            if stop and it < self.total:
                interrupted = True
                self.progress(f"interrupted: checkpoint saved at iteration {it}"
                              + (f" ({self.checkpoint_path}); `run(resume=True)` continues it"
                                 if self.checkpoint_path else ""))
                break
        model = eqx.combine(best_params if tr.select_best else params, static_model)
        if not interrupted and tr.select_best:
            prior = selection["prior"]
            self.progress(f"selected: the best on the selection set, iteration {selection['best_iteration']} "
                          f"(score {selection['best']:.4g}; physics prior "
                          f"{'n/a' if prior is None else f'{prior:.4g}'}; on {selection['on']})")
        return TrainResult(model=model, history=history, iterations=it,
                           wall_s=wall_before + time.perf_counter() - t_start,
                           final_loss=float(last_loss), interrupted=interrupted, n=self.n,
                           selection={**selection, "selected": "best" if tr.select_best else "last"})

    def _initial_selection(self, model, params, static_model):
        """Score the physics prior (hybrids) and the initial model: `(selection, best model)`."""
        hybrid = self.cfg.model.physics != "none"
        zero = split(zero_correction(model))[0]
        same = all(bool(np.array_equal(np.asarray(a), np.asarray(b)))
                   for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(zero),
                                   strict=True))
        prior = self._score(zero, static_model) if hybrid else None
        initial = prior if (hybrid and same) else self._score(params, static_model)
        sel = {"on": self.selection_on, "prior": prior, "initial": initial, "scores": {"0": initial},
               "last": initial}
        if hybrid and prior <= initial:
            sel.update(best=prior, best_iteration=0, start="prior")
            best = zero_correction(model)
        else:
            sel.update(best=initial, best_iteration=0, start="initial")
            best = model
        self.progress(f"selection set: {self.selection_on}; score of the "
                      + (f"physics prior {prior:.4g}, " if hybrid else "") + f"initial model {initial:.4g}")
        return sel, best

    def _usable(self, it, batch: Windows, weights, terms, ok):
        """`(batch, weights)`, or (policy `skip`) copies without the windows whose solve
        failed (`ok` False or a non-finite term); stop under policy `stop` or when every
        window failed."""
        terms, ok = np.asarray(terms), np.asarray(ok)
        bad = np.nonzero(~(ok & np.isfinite(terms)) & (np.asarray(weights) > 0))[0]
        if not bad.size:
            return batch, weights
        desc = ", ".join(self._describe(batch, b) for b in bad[:5])
        if self.cfg.training.on_failure == "stop" or bad.size == int(np.sum(np.asarray(weights) > 0)):
            self._fail(it, f"solve failed (non-finite state or solver error) in batch member(s) {desc}")
        self.progress(f"iteration {it}: skipping failed batch member(s) {desc}")
        keep = np.asarray(weights) > 0
        keep[bad] = False
        # a zero weight is not enough: a NaN in a masked member's solve still poisons the
        # reverse pass, so the failed members are replaced by a copy of a kept one
        idx = np.where(keep, np.arange(batch.size), int(np.nonzero(keep)[0][0]))
        return batch.take(idx), jnp.asarray(np.where(keep, np.asarray(weights), 0.0))

    def _ude_evaluation(self, program, ctx, params) -> Evaluation:
        loss, terms, ok, grads = program(params, ctx["static"], ctx["batch"], ctx["weights"])
        live = np.asarray(ctx["weights"]) > 0
        loss = float(loss)
        finite = (math.isfinite(loss) and bool(np.all(np.asarray(ok)[live]))
                  and math.isfinite(float(optax.tree.norm(grads))))
        return Evaluation(value=loss, grads=grads, aux=(terms, ok), finite=finite)

    def _direct_evaluation(self, ctx, params) -> Evaluation:
        loss, grads, gnorm = _direct_value_grad(params, ctx["static"], self.samples)
        loss, gnorm = float(loss), float(gnorm)
        return Evaluation(value=loss, grads=grads, aux=None,
                          finite=math.isfinite(loss) and math.isfinite(gnorm))

    def _checked(self, it, e: Evaluation, where: str) -> Evaluation:
        if not e.finite:
            what = "loss" if not math.isfinite(e.value) else "gradient"
            self._fail(it, f"non-finite {what} ({e.value})" + (f" in {where}" if where else ""))
        return e

    def _stage_minimum(self) -> int:
        """The fewest iterations a curriculum stage can last (`_plateau`)."""
        tr = self.cfg.training
        least = max(tr.min_stage_iterations, tr.patience + 1)
        return min(least, tr.max_stage_iterations) if tr.max_stage_iterations else least

    def _prepare_stages(self, it, stage, static_model, params, opt_state, opt, batch_key):
        """Build the window sets of this and every later curriculum stage the remaining
        iterations can reach, and compile each stage's program on worker threads (XLA
        compiles outside the GIL): stage k + 1 compiles while stage k iterates. Each
        context's `program` is a future of the compiled step (Adam) or loss-and-gradient
        (L-BFGS)."""
        lbfgs = _is_lbfgs(self.cfg)
        pool = concurrent.futures.ThreadPoolExecutor(max_workers=2, thread_name_prefix="udeslung-compile")
        budget = self.total - it
        for k in range(stage, len(self.cfg.training.horizons)):
            if k > stage and budget <= (k - stage) * self._stage_minimum():
                break
            ctx = self._context("ude", k, static_model)
            batch, weights = self._batch(ctx, batch_key, it)
            if lbfgs:
                lower = functools.partial(_ude_value_grad_jit.lower, params, ctx["static"], batch, weights)
            else:
                lower = functools.partial(_ude_step.lower, params, opt_state, ctx["static"], batch,
                                          weights, opt)
            ctx["program"] = pool.submit(lambda lower=lower: lower().compile())
        pool.shutdown(wait=False)

    def _context(self, phase, stage, static_model):
        key = (phase, stage)
        if key not in self._contexts:
            self._contexts[key] = self._new_context(phase, stage, static_model)
        return self._contexts[key]

    def _new_context(self, phase, stage, static_model):
        if phase == "direct":
            return {"static": tension_static(static_model, self.samples)}
        k, hs = _stage_horizon(self.cfg, self.datasets, stage)
        stride = max(1, int(round(self.cfg.training.stride * k)))
        windows = make_windows(self.datasets, k, stride, inputs=self.cfg.inputs,
                               cable_shape=self.cfg.cable_shape, tensions=self.forces)
        solver = self.cfg.solver
        lam = self.cfg.loss.correction_weight
        penalty = None
        if lam:
            s = self.samples
            penalty = Samples(t=s.t, state=s.state, thrust=s.thrust, moment=s.moment, params=s.params,
                              tension_drone=None, tension_load=None, cable=None)
        static = LossStatic(model=static_model, solver=solver, scales=self.scales,
                            substeps=substeps_for(solver, _record_dt(self.datasets)),
                            penalty_samples=penalty, penalty_weight=float(lam))
        return {"static": static, "windows": windows, "horizon_s": hs, "samples": k}

    def _batch(self, ctx, batch_key, it):
        w: Windows = ctx["windows"]
        bs = self.cfg.training.batch_size
        if bs and bs < w.size:
            idx = jax.random.choice(jax.random.fold_in(batch_key, it), w.size, (bs,), replace=False)
            w = w.take(np.sort(np.asarray(idx)))
        return w, jnp.ones(w.size)

    def _describe(self, batch: Windows, b: int) -> str:
        r, s = int(batch.record[b]), int(batch.start[b])
        ds = self.datasets[r]
        return f"{b} (record {r} '{ds.source}', window from t = {ds.t[s]:.4g} s)"

    def _fail(self, it, why):
        path = self.checkpoint_path
        if path is not None:
            if os.path.exists(path):
                done = read_header(path)[0]["next_iteration"]
                note = f"the last good checkpoint is {path} (iteration {done})"
            else:
                note = "no checkpoint had been written yet"
        else:
            note = "no run directory, nothing saved"
        raise TrainingError(f"training stopped at iteration {it}: {why}; {note}")


def _is_finite(tree) -> bool:
    return all(bool(np.all(np.isfinite(np.asarray(leaf))))
               for leaf in jax.tree_util.tree_leaves(eqx.filter(tree, eqx.is_array)))


def _check_finite_model(model):
    if not _is_finite(model):
        raise DataError("model parameters: contain NaN or inf (a corrupted or diverged model); "
                         "all parameters must be finite")


def train(cfg: TrainConfig, datasets: list[Dataset], run_dir: str | None = None, resume: bool = False,
          **kw) -> TrainResult:
    """Train per `cfg` (see `Trainer`; `validation=` held-out records)."""
    allow = kw.pop("allow_data_change", False)
    return Trainer(cfg, datasets, run_dir=run_dir, **kw).run(resume=resume, allow_data_change=allow)
