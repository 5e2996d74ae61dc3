"""Losses: the UDE trajectory loss (through the solver) and the direct tension loss.

**Trajectory loss** (windowed shooting). Every window starts from its recorded state
and is integrated with the learned cable model and the recorded inputs; the error of
each state channel at every saved time is divided by that channel's scale and
squared; the mean is taken per channel group and the groups are averaged:

    L = (1/G) Σ_g  mean_{b, t>t0, components} ((ŷ_g − y_g) / σ_g)²

`σ_g` (`ChannelScales`) are chosen by `loss.scale`:

- `"prior"` (`fit_prior_scales`, the default for hybrids): the RMS error of the
  physics prior alone (correction zero) on the training windows of the selection
  horizon, each group's one number, floored (`DEFAULT_FLOORS`: 1 mm, 1 cm/s, 1e-3 of
  a unit quaternion, 0.01 rad/s; end forces 1 % of the force scale). The prior then
  scores exactly 1 per group, the loss reads as the fraction of the prior's squared
  error left, and a channel the prior already gets right (a nearly level load's
  attitude) weighs no more than its floor allows.
- `"spread"` (`fit_channel_scales`): per component standard deviations of the
  recorded channel over the training data, floored at 10 % of the group's largest
  one; groups constant on the training data carry no information and are left out.

With `loss.weights` the groups are averaged with weights w_g (default 1), and where
every record carries tension labels the **end forces** join as two more groups,
`force_drone` and `force_load` (the model's forces along its own rollout against the
recorded ones, weight `loss.force_weight` × `weights.force`). The sample at t0
(equal by construction) is excluded.

For the gradient checker: `trajectory_loss(params, static, batch)` is a
pure scalar function of the trainable arrays `params` (from `models.split`); `static`
is a `LossStatic`, `batch` a `data.Windows`.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics import SlungLoadSystem, external_wrenches, forces_and_accelerations, vector_field
from ..errors import ConfigError
from ..solve._integrate import integrate
from ..solve.solvers import SolverConfig
from ..system.state import SystemState
from .data import CHANNELS, Samples, Windows
from .models import DENSE, TensionNetwork, with_dense

__all__ = ["ChannelScales", "DEFAULT_CHANNELS", "DEFAULT_FLOORS", "FORCE_FLOOR", "FORCE_GROUPS", "LossStatic",
           "TensionStatic", "batch_errors", "combine_errors", "correction_penalty", "fit_channel_scales",
           "fit_prior_scales", "penalised_loss", "predict_forces", "resolved_weights", "rollout",
           "rollout_forces_along", "start_cable", "substeps_for", "tension_loss", "tension_static",
           "trajectory_loss", "trajectory_loss_terms", "window_errors", "with_forces"]

DEFAULT_CHANNELS = CHANNELS


FORCE_GROUPS = ("force_drone", "force_load")
DEFAULT_FLOORS = {"pos": 1e-3, "vel": 1e-2, "quat": 1e-3, "omega": 1e-2}
"""Floors of the `"prior"` channel scales by quantity: m, m/s, (unit quaternion), rad/s."""
FORCE_FLOOR = 0.01
"""Floor of the end-force scales, as a fraction of the network's force scale."""


class ChannelScales(eqx.Module):
    """Per-component scales of the informative state channels (and end forces).

    `scales`: dict channel name → array of that channel's per-sample shape ((3,),
    (4,), (n, 3) or (n, 4); `force_drone`/`force_load`: (n, 3)). Channels absent from the
    dict are not in the loss. `weights`: dict name → weight () (default: all 1).
    """

    scales: dict
    weights: dict | None = None

    def names(self):
        return sorted(self.scales)

    def weight(self, name):
        return 1.0 if self.weights is None else self.weights.get(name, 1.0)

    @property
    def has_forces(self) -> bool:
        return any(k in self.scales for k in FORCE_GROUPS)


def fit_channel_scales(states, channels=DEFAULT_CHANNELS, floor: float = 0.1,
                       tiny: float = 1e-9) -> ChannelScales:
    """Scales from recorded training states `states` (a `SystemState` with any
    leading axes, e.g. all samples of all records); see the module docstring."""
    out = {}
    for name in channels:
        if name not in CHANNELS:
            raise ConfigError(f"loss.channels: unknown channel {name!r}; allowed {CHANNELS}")
        body, k = name.split("_")
        x = np.asarray(getattr(states.load if body == "load" else states.drones, k))
        tail = 1 if body == "load" else 2
        x = x.reshape(-1, *x.shape[x.ndim - tail:])
        std = x.std(axis=0)
        top = float(std.max())
        if top < tiny:
            continue
        out[name] = jnp.asarray(np.maximum(std, floor * top))
    if not out:
        raise ConfigError("loss.channels: every selected channel is constant on the training data")
    return ChannelScales(scales=out)


def with_forces(scales: ChannelScales, labels_drone, labels_load, weights: dict | None = None
                ) -> ChannelScales:
    """`scales` (`"spread"`) with the end-force groups added, each scaled by the RMS
    force norm of its labels (B, n, 3) N, and `weights` (name → weight, default 1)."""
    rms = lambda x: jnp.sqrt(jnp.mean(jnp.sum(jnp.asarray(x) ** 2, -1)))
    out = {**scales.scales, "force_drone": rms(labels_drone), "force_load": rms(labels_load)}
    return ChannelScales(scales=out, weights=None if weights is None
                         else {k: float(weights.get(k, 1.0)) for k in out})


def resolved_weights(loss_section, forces: bool) -> dict:
    """Group weights from a `LossSection`: `weights[channel]` (default 1) for every
    state channel; for `force_drone` and `force_load`, `weights["force"]` (default 1)
    × `force_weight` (when `forces`)."""
    w = {c: float(loss_section.weights.get(c, 1.0)) for c in loss_section.channels}
    if forces:
        f = float(loss_section.weights.get("force", 1.0)) * float(loss_section.force_weight)
        w.update({k: f for k in FORCE_GROUPS})
    return w


class LossStatic(eqx.Module):
    """The non-trained part of the trajectory loss: model skeleton (from `split`),
    solver and channel scales; optionally the recorded samples (`Samples`, labels
    dropped) and weight of the minimal-correction penalty (`correction_penalty`).
    `dense`: how the network's layers are computed in the rollouts
    (`udeslung.ude.models.with_dense`; `"auto"` by the number of windows)."""

    model: TensionNetwork
    solver: SolverConfig
    scales: ChannelScales
    substeps: int = eqx.field(static=True, default=1)
    penalty_samples: Samples | None = None
    penalty_weight: float = 0.0
    dense: str = eqx.field(static=True, default="auto")

    def __check_init__(self):
        if self.dense not in DENSE:
            raise ConfigError(f"LossStatic.dense: expected one of {DENSE}, got {self.dense!r}")


def substeps_for(solver: SolverConfig, sample_dt: float) -> int:
    """RK4 steps per sample interval: `round(sample_dt / solver.dt)`, at least 1."""
    return max(1, int(round(sample_dt / solver.dt))) if solver.dt else 1


def rollout(model, params, ts, state0, inputs, solver: SolverConfig, substeps: int = 1, cable=None):
    """Integrate one window from `state0` at `ts[0]`, saving at `ts`. Returns
    `(states (H+1, …), ok)` with `ok` False if the solver failed or went non-finite.

    Only the drones and the load of `state0` are used: a cable model with its own
    state (beads) starts from the recorded cable shape `cable = (pos, vel)` (n, K, 3)
    where given (`state_from_nodes`), else from `model.init_state` of the bodies, and
    the returned states carry that cable state.

    With `solver.method == "rk4"` the steps are exactly `substeps` equal steps per
    sample interval, every step kept (`udeslung.solve.integrate`, `save_steps=True`),
    so every window of a batch takes the same steps and the saved times are step
    ends. Other methods use their adaptive controller.
    """
    system = SlungLoadSystem(params=params, cable=model, inputs=inputs)
    state0 = SystemState(drones=state0.drones, load=state0.load,
                         cable=start_cable(model, params, state0, cable))
    out = integrate(vector_field, state0, ts, solver, system,
                    substeps=substeps if solver.method == "rk4" else None, save_steps=True)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(out.ys)]))
    return out.ys, (out.result == diffrax.RESULTS.successful) & finite


def start_cable(model, params, state0, cable=None):
    """The cable model's state at a window's start: from the recorded shape `cable =
    (pos, vel)` (n, K, 3) where given, else `model.init_state`."""
    if cable is None:
        return model.init_state(params, state0.drones, state0.load)
    return model.state_from_nodes(params, state0.drones, state0.load, cable[0], cable[1])


def rollout_forces_along(model, params, ts, states, inputs):
    """The cable forces of `model` at every saved state of one rollout: `(on_drone,
    on_load)` (H+1, n, 3) N world."""
    system = SlungLoadSystem(params=params, cable=model, inputs=inputs)

    def at(t, state):
        _, _, cf, _ = forces_and_accelerations(t, state, system)
        return cf.on_drone, cf.on_load

    return jax.vmap(at)(ts, states)


def _channel(state, name):
    body, k = name.split("_")
    return getattr(state.load if body == "load" else state.drones, k)


def window_errors(pred, target, scales: ChannelScales, forces=None, labels=None):
    """Mean squared scaled error per channel group (excluding t0): dict name → ().
    `forces`, `labels`: the model's and the recorded end forces `(on_drone, on_load)`
    (H+1, n, 3) N, for the groups `force_drone`, `force_load` of `scales`."""
    out = {}
    for name, sc in scales.scales.items():
        if name in FORCE_GROUPS:
            if forces is None:
                continue
            j = FORCE_GROUPS.index(name)
            e = (forces[j][1:] - labels[j][1:]) / (sc if sc.ndim == 0 else sc[None])
        else:
            e = (_channel(pred, name)[1:] - _channel(target, name)[1:]) / (sc if sc.ndim == 0 else sc[None])
        out[name] = jnp.mean(e**2)
    return out


def combine_errors(errs: dict, scales: ChannelScales):
    """The weighted mean Σ w_g e_g / Σ w_g of per-group errors `errs` (`window_errors`)."""
    w = {k: scales.weight(k) for k in errs}
    total = sum(w.values())
    return sum(w[k] * v for k, v in errs.items()) / total


def batch_errors(model, batch: Windows, solver: SolverConfig, substeps: int, scales: ChannelScales):
    """Per-group errors (`window_errors`: dict name → (B,)) and success flags (B,) of
    `model`'s rollouts of every window of `batch`; the end-force groups where `scales`
    has them and the windows carry tension labels."""
    forces = scales.has_forces and batch.tension is not None

    def one(ts, target, inputs, p, cable, tension):
        state0 = jax.tree_util.tree_map(lambda x: x[0], target)
        pred, ok = rollout(model, p, ts, state0, inputs, solver, substeps, cable)
        f = rollout_forces_along(model, p, ts, pred, inputs) if forces else None
        return window_errors(pred, target, scales, f, tension), ok

    return jax.vmap(one)(batch.ts, batch.target, batch.inputs, batch.params, batch.cable, batch.tension)


def trajectory_loss_terms(params, static: LossStatic, batch: Windows):
    """Per-window loss (B,) and success flags (B,) (failed windows give NaN/inf loss)."""
    model = with_dense(eqx.combine(params, static.model), static.dense, windows=batch.ts.shape[0])
    errs, ok = batch_errors(model, batch, static.solver, static.substeps, static.scales)
    return combine_errors(errs, static.scales), ok


def correction_penalty(params, static: LossStatic):
    """Mean square of a hybrid's learned outputs (dimensionless: units of
    `force_scale`) at the recorded states and inputs of `static.penalty_samples`.

    Added to the UDE loss with weight λ = `static.penalty_weight` (config
    `loss.correction_weight`), it prefers, among corrections that fit the
    trajectories equally well, the smallest: the physics prior wherever the data do
    not say otherwise (the minimal-norm principle of APHYNITY, Yin et al., ICLR 2021).
    The network's inputs are body features only, so models with cable state are
    penalised at the recorded states too."""
    model = eqx.combine(params, static.model)
    s = static.penalty_samples

    def one(state, thrust, moment, p):
        return model.raw_outputs(p, state, external_wrenches(p, state, thrust, moment))

    z = jax.vmap(one)(s.state, s.thrust, s.moment, s.params)
    return jnp.mean(z**2)


def penalised_loss(data_loss, params, static: LossStatic):
    """`data_loss + λ · correction_penalty` (just `data_loss` when λ = 0)."""
    if static.penalty_samples is None or not static.penalty_weight:
        return data_loss
    return data_loss + static.penalty_weight * correction_penalty(params, static)


def trajectory_loss(params, static: LossStatic, batch: Windows, weights=None):
    """Scalar UDE loss (see the module docstring); `weights` (B,) ≥ 0 optionally
    masks windows (weight 0 drops one)."""
    losses, _ = trajectory_loss_terms(params, static, batch)
    if weights is None:
        return jnp.mean(losses)
    return jnp.sum(weights * losses) / jnp.sum(weights)


def predict_forces(model: TensionNetwork, samples: Samples):
    """Model cable forces at recorded states and inputs: `(on_drone, on_load)`, each
    (B, n, 3) N world."""

    def one(t, state, thrust, moment, p):
        ext = external_wrenches(p, state, thrust, moment)
        cf = model(t, state, p, ext)
        return cf.on_drone, cf.on_load

    return jax.vmap(one)(samples.t, samples.state, samples.thrust, samples.moment, samples.params)


class TensionStatic(eqx.Module):
    model: TensionNetwork
    rms_drone: jax.Array
    rms_load: jax.Array


def tension_static(model: TensionNetwork, samples: Samples) -> TensionStatic:
    """Label RMS (N) used to normalise the direct loss."""
    rms = lambda x: jnp.sqrt(jnp.mean(jnp.sum(x**2, axis=-1)))
    return TensionStatic(model=model, rms_drone=rms(samples.tension_drone),
                         rms_load=rms(samples.tension_load))


def tension_loss(params, static: TensionStatic, samples: Samples):
    """Direct loss: mean squared force error over label RMS², drone end (and load end
    for models with cable mass, whose two ends differ)."""
    model = eqx.combine(params, static.model)
    d, lo = predict_forces(model, samples)
    ld = jnp.mean(jnp.sum((d - samples.tension_drone) ** 2, -1)) / static.rms_drone**2
    if not model.spec.massive:
        return ld
    ll = jnp.mean(jnp.sum((lo - samples.tension_load) ** 2, -1)) / static.rms_load**2
    return 0.5 * (ld + ll)


@eqx.filter_jit
def _prior_errors(model, windows: Windows, solver: SolverConfig, substeps: int, channels: tuple,
                  forces: bool):
    """Per-group mean squared errors (B,) and success flags (B,) of `model`'s rollouts."""
    unit = ChannelScales(scales={c: jnp.ones(()) for c in channels + (FORCE_GROUPS if forces else ())})
    return batch_errors(model, windows, solver, substeps, unit)


def fit_prior_scales(prior, windows: Windows, solver: SolverConfig, substeps: int, channels=DEFAULT_CHANNELS,
                     floors: dict | None = None, weights: dict | None = None, force_scale: float = 1.0,
                     forces: bool = False) -> ChannelScales:
    """`"prior"` channel scales (module docstring): each group's RMS error of the cable
    model `prior` (a hybrid with its correction zero) over the rollouts of `windows`,
    floored by `floors` (channel name or quantity → value; defaults `DEFAULT_FLOORS`,
    end forces `FORCE_FLOOR · force_scale` N). `forces`: add the end-force groups
    (`windows.tension` must be set). Raises `SolverError` if a prior rollout fails."""
    from ..errors import SolverError

    for name in channels:
        if name not in CHANNELS:
            raise ConfigError(f"loss.channels: unknown channel {name!r}; allowed {CHANNELS}")
    if forces and windows.tension is None:
        raise ConfigError("fit_prior_scales: forces=True needs windows with tension labels")
    errs, ok = _prior_errors(prior, windows, solver, int(substeps), tuple(channels), bool(forces))
    ok = np.asarray(ok)
    errs = {k: np.asarray(v) for k, v in errs.items()}
    bad = ~ok | ~np.all(np.isfinite(np.stack(list(errs.values()))), axis=0)
    if np.all(bad):
        raise SolverError("loss.scale 'prior': every rollout of the physics prior failed on the selection "
                          "windows; use loss.scale = 'spread'")
    floors = dict(floors or {})
    out = {}
    for k, e in errs.items():
        if k in FORCE_GROUPS:
            floor = floors.get("force", FORCE_FLOOR * force_scale)
        else:
            floor = floors.get(k, DEFAULT_FLOORS[k.split("_")[1]])
        rms = float(np.sqrt(np.mean(e[~bad])))
        out[k] = jnp.asarray(max(rms, floor))
    return ChannelScales(scales=out, weights=None if weights is None
                         else {k: float(weights.get(k, 1.0)) for k in out})
