"""Losses: the UDE trajectory loss (through the solver) and the direct tension loss.

**Trajectory loss** (windowed shooting). Every window starts from its recorded state
and is integrated with the learned cable model and the recorded inputs; the error of
each state channel at every saved time is divided by that channel's scale and
squared; the mean is taken per channel group and the groups are averaged:

    L = (1/G) Σ_g  mean_{b, t>t0, components} ((ŷ_g − y_g) / σ_g)²

`σ_g` (`ChannelScales`) are per component standard deviations of the recorded
channel over the training data, floored at 10 % of the group's largest one; groups
that are constant on the training data (e.g. the load's attitude on a level circle)
carry no information and are left out. The sample at t0 (equal by construction)
is excluded. This replaces the paper's sum over 48 raw entries, half of them zero.

For the gradient checker: `trajectory_loss(params, static, batch)` is a
pure scalar function of the trainable arrays `params` (from `models.split`); `static`
is a `LossStatic`, `batch` a `data.Windows`.
"""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics import SlungLoadSystem, external_wrenches, vector_field
from ..errors import ConfigError
from ..solve._integrate import integrate
from ..solve.solvers import SolverConfig
from ..system.state import SystemState
from .data import CHANNELS, Samples, Windows
from .models import DENSE, TensionNetwork, with_dense

DEFAULT_CHANNELS = CHANNELS


class ChannelScales(eqx.Module):
    """Per-component scales of the informative state channels.

    `scales`: dict channel name → array of that channel's per-sample shape ((3,),
    (4,), (n, 3) or (n, 4)). Channels absent from the dict are not in the loss.
    """

    scales: dict

    def names(self):
        return sorted(self.scales)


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


def rollout(model, params, ts, state0, inputs, solver: SolverConfig, substeps: int = 1):
    """Integrate one window from `state0` at `ts[0]`, saving at `ts`. Returns
    `(states (H+1, …), ok)` with `ok` False if the solver failed or went non-finite.

    Only the drones and the load of `state0` are used: a cable model with its own
    state (beads) starts from `model.init_state` of them (recorded data holds no cable
    state), and the returned states carry that cable state.

    With `solver.method == "rk4"` the steps are exactly `substeps` equal steps per
    sample interval, every step kept (`udeslung.solve.integrate`, `save_steps=True`),
    so every window of a batch takes the same steps and the saved times are step
    ends. Other methods use their adaptive controller.
    """
    system = SlungLoadSystem(params=params, cable=model, inputs=inputs)
    state0 = SystemState(drones=state0.drones, load=state0.load,
                         cable=model.init_state(params, state0.drones, state0.load))
    out = integrate(vector_field, state0, ts, solver, system,
                    substeps=substeps if solver.method == "rk4" else None, save_steps=True)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(out.ys)]))
    return out.ys, (out.result == diffrax.RESULTS.successful) & finite


def _channel(state, name):
    body, k = name.split("_")
    return getattr(state.load if body == "load" else state.drones, k)


def window_errors(pred, target, scales: ChannelScales):
    """Mean squared scaled error per channel group (excluding t0): dict name → ()."""
    out = {}
    for name, sc in scales.scales.items():
        e = (_channel(pred, name)[1:] - _channel(target, name)[1:]) / sc[None]
        out[name] = jnp.mean(e**2)
    return out


def trajectory_loss_terms(params, static: LossStatic, batch: Windows):
    """Per-window loss (B,) and success flags (B,) (failed windows give NaN/inf loss)."""
    model = with_dense(eqx.combine(params, static.model), static.dense, windows=batch.ts.shape[0])

    def one(ts, target, inputs, p):
        state0 = jax.tree_util.tree_map(lambda x: x[0], target)
        pred, ok = rollout(model, p, ts, state0, inputs, static.solver, static.substeps)
        errs = window_errors(pred, target, static.scales)
        return jnp.mean(jnp.stack(list(errs.values()))), ok

    return jax.vmap(one)(batch.ts, batch.target, batch.inputs, batch.params)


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
