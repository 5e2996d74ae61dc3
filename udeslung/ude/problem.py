"""The losses whose gradients the gradient check measures: any model's trajectory loss
(`state_error_loss`) and the paper's UDE problem (`paper_ude_problem`: its network, its
record and the UDE training loss), with the ways through the solver to compare
(`adjoint_options`). The generic engine is `udeslung.gradcheck`."""

import dataclasses
import math
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validate import integer
from ..control.flatness import generate_dataset
from ..control.trajectories import Circle
from ..data.dataset import Dataset, initial_state
from ..dynamics import SlungLoadSystem, external_wrenches, vector_field
from ..errors import ConfigError
from ..gradcheck import cast_floating
from ..solve._integrate import integrate
from ..solve.solvers import SolverConfig
from ..system.presets import get_preset
from ..system.state import SystemState
from .data import Windows, make_samples, make_windows, record_states
from .features import cable_features, fit_normalisation
from .losses import (
    LossStatic,
    fit_channel_scales,
    substeps_for,
    tension_loss,
    tension_static,
    trajectory_loss,
)
from .models import ModelSpec, TensionNetwork, split

__all__ = ["UDEProblem", "adjoint_options", "paper_ude_problem", "state_error", "state_error_loss",
           "train_direct", "ude_loss"]


def state_error(pred: SystemState, target: SystemState):
    """Mean squared error over saved times and every drone and load state entry
    (positions m, velocities m/s, quaternions, body rates rad/s), unweighted."""
    leaves = lambda s: [s.drones.pos, s.drones.vel, s.drones.quat, s.drones.omega,
                        s.load.pos, s.load.vel, s.load.quat, s.load.omega]
    sq = [jnp.sum((a - b) ** 2) for a, b in zip(leaves(pred), leaves(target), strict=True)]
    count = sum(a.size for a in leaves(target))
    return sum(sq) / count


def state_error_loss(make_system: Callable, state0: SystemState, ts, target: SystemState,
                     solver: SolverConfig = SolverConfig()) -> Callable:
    """A trajectory loss `θ -> state_error(solve(make_system(θ)), target)` for any
    model (the paper network's UDE loss is `UDEProblem.loss`, the training loss).

    - `make_system(θ) -> SlungLoadSystem`: the model as a function of the parameters.
    - `state0`: initial `SystemState` at `ts[0]`; `ts` (T,) s; `target`: `SystemState`
      with a leading T axis (the data).
    - `solver`: method, tolerances and adjoint (`"forward"` for forward mode; for
      `"recursive"`, `solver.adjoint_checkpoints` steps are stored).

    The loss computes in the dtype of θ's leaves: system, initial state, times and
    target are cast to it. A failed solve (step budget exhausted) gives NaN.
    """
    ts = np.asarray(ts, dtype=np.float64)
    if ts.ndim != 1 or ts.shape[0] < 2 or not np.all(np.diff(ts) > 0):
        raise ConfigError(f"ts: expected increasing times (T,), T >= 2, got shape {ts.shape}")

    def loss(theta):
        dtype = jax.tree_util.tree_leaves(theta)[0].dtype
        system = cast_floating(make_system(theta), dtype)
        y0 = cast_floating(state0, dtype)
        out = integrate(vector_field, y0, jnp.asarray(ts, dtype=dtype), solver, system)
        err = state_error(out.ys, cast_floating(target, dtype))
        return jnp.where(out.result == diffrax.RESULTS.successful, err, jnp.nan)

    return loss


def ude_loss(static: LossStatic, batch: Windows) -> Callable:
    """`θ -> udeslung.ude.losses.trajectory_loss(θ, static, batch)`, the UDE training
    loss itself (through diffrax, or through the scan RK4 where `static.solver.loop`
    is `"scan"`), computing in the dtype of θ: `static` (`LossStatic`: network
    skeleton and input normalisation, channel scales) and `batch` (`Windows`: times,
    recorded states, inputs, system parameters) are cast to it with `cast_floating`.

    The function has an attribute `for_vmap`: the same loss with the network's layers
    as matrix products (`LossStatic.dense = "dot"`), which `check_gradients` vmaps
    over points θ for finite differences."""

    def make(static):
        def loss(theta):
            dtype = jax.tree_util.tree_leaves(theta)[0].dtype
            st, b = cast_floating((static, batch), dtype)
            return trajectory_loss(theta, st, b)
        return loss

    loss = make(static)
    # vmapped over many points θ (finite differences) the network's matrix products pay
    loss.for_vmap = make(dataclasses.replace(static, dense="dot"))
    return loss


@dataclasses.dataclass(frozen=True)
class UDEProblem:
    """The UDE training loss of one record, for the gradient check.

    - `theta`: trainable arrays of the tension network (`udeslung.ude.split`);
      `model`: the rest of the network (skeleton, input normalisation).
    - `windows`: the record as one `udeslung.ude.Windows` window (every sample);
      `scales`: the loss's `ChannelScales`; `sample_dt`: s between samples.
    - `make_system(θ) -> SlungLoadSystem` with the network as cable model and the
      window's inputs; `state0`, `ts` (T,) s, `target` (T, …): start state, sample
      times and recorded states (for users that integrate the model themselves).
    - `direct_loss(θ)`: the direct tension loss on the record's labels (what
      `train_direct` lowers); `record`: the record's samples as a `Dataset`.
    - `info`: JSON-ready description (preset, trajectory, parameters, loss).
    """

    theta: object
    model: object
    windows: object
    scales: object
    sample_dt: float
    make_system: Callable
    state0: SystemState
    ts: np.ndarray
    target: SystemState
    direct_loss: Callable
    record: Dataset
    info: dict

    def loss_static(self, solver: SolverConfig) -> LossStatic:
        """The `LossStatic` of the training loss with `solver`."""
        return LossStatic(model=self.model, solver=solver, scales=self.scales,
                          substeps=substeps_for(solver, self.sample_dt))

    def loss(self, solver: SolverConfig) -> Callable:
        """`θ -> udeslung.ude.losses.trajectory_loss(θ, static, windows)` (see `ude_loss`)."""
        return ude_loss(self.loss_static(solver), self.windows)

    def num_steps(self, solver: SolverConfig) -> int | None:
        """Steps of one rollout for a fixed-step solver (None for adaptive ones)."""
        if solver.method != "rk4":
            return None
        return self.loss_static(solver).substeps * (int(np.shape(self.ts)[0]) - 1)

    def at(self, theta) -> "UDEProblem":
        return dataclasses.replace(self, theta=theta)


def paper_ude_problem(*, preset: str = "seed", radius: float = 2.0, speed: float = 5.0,
                      horizon: float = 1.0, sample_dt: float = 0.1, width: int = 20, depth: int = 1,
                      seed: int = 0, record=None) -> UDEProblem:
    """The paper's UDE: its tension network (massless, free 3-vector output, 9 inputs
    → `depth` × `width` tanh → 3; 263 parameters by default) as the cable model of
    the `preset` system, and its load circle (`radius` m, `speed` m/s, exact
    flatness data) sampled every `sample_dt` s over `horizon` s as one training
    window (recorded thrusts and moments replayed as the training loss does). The
    network is at random initialisation (PRNG `seed`), inputs normalised on the
    record, force unit the record's RMS tension. The loss is the UDE training loss
    (`udeslung.ude.losses.trajectory_loss`, channel scales fitted on the record).

    `record`: a `Dataset` to take the samples from instead (its system, its
    trajectory, every `sample_dt` s from its first sample over `horizon` s; its
    sample interval must divide `sample_dt`), e.g. the study's `paper_circle.npz`
    (`udeslung.studies.records`), the same exact flatness samples without computing
    them again; `preset`, `radius` and `speed` are then not used."""
    if not (horizon > 0 and sample_dt > 0 and horizon >= sample_dt):
        raise ConfigError(f"horizon/sample_dt: need horizon >= sample_dt > 0 s, got {horizon}, {sample_dt}")
    if record is None:
        params = get_preset(preset)
        ts = np.arange(0.0, horizon + 0.5 * sample_dt, sample_dt)
        ds = generate_dataset(params, Circle(radius=radius, speed=speed), ts)
        about = {"preset": preset, "trajectory": {"type": "Circle", "radius": radius, "speed": speed}}
    else:
        ds = _record_samples(record, horizon, sample_dt)
        params = ds.system_params()
        ts = np.asarray(ds.t)
        about = {"record": record.source, "record_settings": record.meta.get("settings")}
    target = record_states(ds)
    windows = make_windows([ds], None)
    scales = fit_channel_scales(target)
    spec = ModelSpec(width=width, depth=depth)

    def feats(state, thrust, moment):
        ext = external_wrenches(params, state, thrust, moment)
        return cable_features(params, state, ext, use_accel=True, cable_inputs=False)

    x = jax.jit(jax.vmap(feats))(target, jnp.asarray(ds.thrust), jnp.asarray(ds.moment))
    x = x.reshape(-1, spec.in_size)
    rms_t = float(np.sqrt(np.mean(np.sum(ds.tension_drone**2, axis=-1))))
    norm = fit_normalisation(np.asarray(x), rms_t, use_accel=True, cable_inputs=False)
    network = TensionNetwork(spec, norm, key=jax.random.PRNGKey(seed))
    theta, model = split(network)
    inputs0 = jax.tree_util.tree_map(lambda a: a[0], windows.inputs)

    def make_system(th):
        return SlungLoadSystem(params=params, cable=eqx.combine(th, model), inputs=inputs0)

    n_params = int(sum(a.size for a in jax.tree_util.tree_leaves(theta)))
    info = {**about, "horizon_s": horizon, "sample_dt_s": sample_dt, "samples": int(ts.shape[0]),
            "network": {"inputs": spec.in_size, "width": width, "depth": depth, "outputs": spec.out_size,
                        "activation": spec.activation, "parameters": n_params},
            "loss": {"function": "udeslung.ude.losses.trajectory_loss", "windows": 1,
                     "channels": scales.names()},
            "init_seed": seed, "force_scale_N": rms_t}
    samples = make_samples([ds], require_labels=True)
    direct = tension_static(model, samples)

    def direct_loss(th):  # the Trainer's direct loss on the record's labels
        return tension_loss(th, direct, samples)

    return UDEProblem(theta=theta, model=model, windows=windows, scales=scales, sample_dt=float(sample_dt),
                      make_system=make_system, state0=initial_state(ds), ts=ts, target=target,
                      direct_loss=direct_loss, record=ds, info=info)


def _record_samples(record, horizon: float, sample_dt: float):
    """`record` every `sample_dt` s from its first sample over `horizon` s."""
    t = np.asarray(record.t, dtype=float)
    dt = float(np.median(np.diff(t))) if t.size > 1 else math.nan
    every = int(round(sample_dt / dt)) if np.isfinite(dt) and dt > 0 else 0
    if every < 1 or abs(every * dt - sample_dt) > 1e-9 * max(1.0, sample_dt):
        raise ConfigError(f"record {record.source!r}: its sample interval {dt:g} s does not divide "
                         f"sample_dt = {sample_dt:g} s")
    samples = int(round(horizon / sample_dt))
    if samples * every >= t.size or t[samples * every] - t[0] < horizon - 1e-9:
        raise ConfigError(f"record {record.source!r}: spans {t[-1] - t[0]:g} s, shorter than "
                         f"horizon = {horizon:g} s")
    return record.slice(0, samples * every + 1, every)


def train_direct(problem: UDEProblem, iterations: int = 500, learning_rate: float = 1e-2) -> tuple:
    """Train the problem's network directly on the record's tension labels (the
    paper's section IV-B: Adam at a constant learning rate, the MSE of the force on
    each drone over the label RMS²), with the toolkit's `Trainer` (`training.mode =
    "direct"`) from the problem's network. Returns `(trained UDEProblem, final
    direct loss)`."""
    from .config import config_from_dict
    from .training import Trainer

    iterations = integer("train_direct.iterations", iterations, 1)
    cfg = config_from_dict({
        "model": problem.model.spec.to_dict(),
        "training": {"mode": "direct", "iterations": iterations, "checkpoint_every": iterations,
                     "validation": 0.0, "select_best": False, "validate_every": iterations},
        "optimizer": {"name": "adam", "learning_rate": learning_rate, "schedule": "constant"},
    })
    network = eqx.combine(problem.theta, problem.model)
    result = Trainer(cfg, [problem.record], init_model=network).run()
    theta, _ = split(result.model)
    return problem.at(theta), float(jax.jit(problem.direct_loss)(theta))


def adjoint_options(solver: SolverConfig, num_steps: int | None) -> dict:
    """The ways of obtaining the reverse-mode gradient of a loss solved with `solver`,
    as `{name: (SolverConfig, mode)}` (mode `"value"` for the loss itself):

    - `loss`: one forward evaluation (the baseline);
    - `checkpoint-default`: recursive checkpointing with diffrax's default number of
      checkpoints (≈ √(2·max_steps); the other steps are recomputed backwards);
    - `checkpoint-every-step`: every step stored (`adjoint_checkpoints`: the
      solver's own if set, else `num_steps` for a fixed-step solver, else the step
      budget `max_steps`);
    - `checkpoint-half` (known `num_steps` only): half the steps stored (rounded up;
      the others recomputed);
    - `backsolve`: the continuous adjoint (optimise-then-discretise);
    - fixed step only: `scan` (the same RK4 steps through the scan RK4,
      `SolverConfig(loop="scan")`, plain `jax.grad`) and `loss-scan` (its forward
      evaluation).
    """
    base = {f.name: getattr(solver, f.name) for f in dataclasses.fields(solver)}
    sv = lambda **k: SolverConfig(**{**base, **k})
    every = solver.adjoint_checkpoints or (num_steps if num_steps is not None else solver.max_steps)
    out = {
        "loss": (solver, "value"),
        "checkpoint-default": (sv(adjoint="recursive", adjoint_checkpoints=None), "reverse"),
        "checkpoint-every-step": (sv(adjoint="recursive", adjoint_checkpoints=int(every)), "reverse"),
        "backsolve": (sv(adjoint="backsolve", adjoint_checkpoints=None), "reverse"),
    }
    if num_steps is not None:
        half = (int(num_steps) + 1) // 2
        out["checkpoint-half"] = (sv(adjoint="recursive", adjoint_checkpoints=half), "reverse")
    if solver.method == "rk4":
        scan = sv(loop="scan", adjoint="recursive", adjoint_checkpoints=None)
        out["loss-scan"] = (scan, "value")
        out["scan"] = (scan, "reverse")
    return out
