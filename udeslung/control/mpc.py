"""Receding-horizon correction of the drone references through a cable model.

Every `replan` seconds the predictive controller looks `horizon` seconds ahead: from
the measured drones and load (and the cables' state it estimates), it rolls out a cable
model (a physics chain, a trained chain hybrid, the truth's own model) with the
geometric controller in the loop, tracking the feed-forward reference plus offsets
δ_j (n, 3) m of each drone's position reference at `knots` equally spaced times of the
horizon (linear in between; the velocity reference gets δ's slope), and descends

    J(δ) = mean_t |x_L(t) + d − x_L,des(t)|² / σ_x² + w · mean_j |δ_j|² / σ_δ²
           + mean_t Σ_i max(f_i(t) − (1 − h) f_max,i, 0)² / σ_f²

a nonlinear least-squares problem in δ (the last term keeps a headroom h of every
drone's thrust limit `thrust_max` free for the feedback; the controller saturates the
thrust at the limit in the prediction as in flight), by at most `iterations` Levenberg–Marquardt
steps (`optimistix.LevenbergMarquardt`: the residuals' Jacobian by forward-mode
autodiff through the solver, diffrax; with K·n·3 unknowns against the horizon's
3·samples residuals, forward mode is the cheaper direction), warm-started from the
previous plan moved on by one replanning interval. A first-order method (Adam) was
tried first: scale-free, it moves every offset by about its step size whatever the
gradient, and with a few steps per replanning it destabilised the loop. `d` (m,
world) is the disturbance estimate of offset-free MPC: each replanning adds the
difference between where the load is and where the last plan predicted it, so that a
model's steady bias is integrated out. The first `replan` seconds of the plan are then
flown. The bounded number of iterations bounds the cost of a replanning step.

The cables' state of a model with beads is estimated from the feed-forward's reference
beads at that time, moved with the measured ends (each bead by the offsets of the
measured drone and attachment point from the reference's, interpolated along the cable
at its station; `estimate_beads`), or (`beads_from = "model"`) carried by the model as
an observer, the last plan's predicted beads moved the same way; the oracle's are
measured. On the seed circle with 0.225 kg cables in an 8-bead truth (6 s, a physics
chain of 2 beads) the observer drifted (the load's error grew to 2 cm by 5 s) where the
reference estimate held it near 0.26 cm, and the disturbance estimate made that 0.29 cm:
the defaults are the reference estimate without the disturbance estimate.

Frames: world (z up), SI.
"""

import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..cables.lumped import LumpedCableState
from ..dynamics import SlungLoadSystem, vector_field
from ..errors import ConfigError
from ..solve._integrate import integrate
from ..solve.solvers import SolverConfig
from ..system.kinematics import attachment_points
from ..system.state import SystemState

__all__ = ["MPCSettings", "OffsetReference", "Planner", "estimate_beads"]


@dataclasses.dataclass(frozen=True)
class MPCSettings:
    """- `horizon` s, `replan` s (≤ horizon), `knots` (≥ 2) per horizon.
    - `iterations` (≥ 1): Levenberg–Marquardt steps per replanning, at most.
    - `effort`: w, the weight of the offsets; `position_scale` σ_x m, `offset_scale` σ_δ m.
    - `thrust_headroom` h (in [0, 0.9]): the fraction of each drone's thrust limit the
      plan keeps free; `thrust_scale` σ_f N.
    - `dt`: the model rollout's RK4 step, s. `disturbance`: the offset-free estimate d
      (module docstring) on. `beads_from`: how the model's beads are estimated,
      `"reference"` (the feed-forward's reference beads, moved with the measured ends)
      or `"model"` (the last plan's predicted beads, moved the same way).

    The defaults weigh a 1 cm offset of every drone at every knot like a 1 cm load error
    along the whole horizon. Weaker (w = 0.1, σ_δ = 0.1 m) the far knots, which the
    horizon hardly sees, grew unchecked and the loop diverged within 3 s."""

    horizon: float = 0.5
    replan: float = 0.1
    knots: int = 6
    iterations: int = 2
    effort: float = 1.0
    position_scale: float = 0.01
    offset_scale: float = 0.01
    thrust_headroom: float = 0.1
    thrust_scale: float = 0.1
    dt: float = 0.02
    disturbance: bool = False
    beads_from: str = "reference"

    def __post_init__(self):
        from .._validate import flag, integer, number

        for name in ("horizon", "replan", "position_scale", "offset_scale", "thrust_scale", "dt"):
            number(f"mpc.{name}", getattr(self, name), above=0)
        number("mpc.effort", self.effort, at_least=0)
        number("mpc.thrust_headroom", self.thrust_headroom, at_least=0, at_most=0.9)
        integer("mpc.knots", self.knots, 2)
        integer("mpc.iterations", self.iterations, 1)
        flag("mpc.disturbance", self.disturbance)
        if self.beads_from not in ("model", "reference"):
            raise ConfigError(f"mpc.beads_from: expected 'model' or 'reference', got {self.beads_from!r}")
        if self.replan > self.horizon:
            raise ConfigError(f"mpc.replan: {self.replan} s is longer than the horizon {self.horizon} s")


class OffsetReference(eqx.Module):
    """`base.drone_reference(t)` with each drone's position reference moved by δ(t):
    `offsets` (K, n, 3) m at times `t0 + j·spacing`, linear in between and held
    outside; the velocity reference gets δ's slope (zero outside)."""

    base: eqx.Module
    t0: jax.Array
    spacing: float = eqx.field(static=True)
    offsets: jax.Array

    def drone_reference(self, t):
        ref = self.base.drone_reference(t)
        k = self.offsets.shape[0]
        s = (t - self.t0) / self.spacing
        j = jnp.clip(jnp.floor(s), 0, k - 2).astype(int)
        w = jnp.clip(s - j, 0.0, 1.0)
        a, b = self.offsets[j], self.offsets[j + 1]
        inside = (s >= 0) & (s <= k - 1)
        slope = jnp.where(inside, 1.0, 0.0) * (b - a) / self.spacing
        return eqx.tree_at(lambda r: (r.pos, r.vel), ref, (ref.pos + a + w * (b - a), ref.vel + slope))


def estimate_beads(params, state: SystemState, ref_state: SystemState) -> LumpedCableState:
    """A model's beads at `state` (measured drones and load) from a state of the model
    `ref_state` (with beads: a prediction, or the feed-forward's reference): each bead
    moved by the offsets of the measured drone and attachment point from `ref_state`'s,
    interpolated at its station (b + ½)/N along the cable (world frame)."""
    beads = ref_state.cable
    nb = beads.pos.shape[1]
    s = ((jnp.arange(nb) + 0.5) / nb)[None, :, None]
    p, pd = attachment_points(params, state.load)
    pr, pdr = attachment_points(params, ref_state.load)
    dx = (1 - s) * (state.drones.pos - ref_state.drones.pos)[:, None] + s * (p - pr)[:, None]
    dv = (1 - s) * (state.drones.vel - ref_state.drones.vel)[:, None] + s * (pd - pdr)[:, None]
    return LumpedCableState(pos=beads.pos + dx, vel=beads.vel + dv)


class Planner(eqx.Module):
    """One replanning step: `plan(offsets, state, t, disturbance) -> (offsets, the
    predicted state at t + replan)`, jitted.

    - `params`, `model` (the cable model the controller predicts with), `table` (the
      tabulated feed-forward reference), `gains`, `cable_weight_feedforward`: the
      controller as flown; `trajectory`: the load's desired path; `settings`."""

    params: eqx.Module
    model: eqx.Module
    table: eqx.Module
    gains: eqx.Module
    trajectory: eqx.Module
    settings: MPCSettings = eqx.field(static=True)
    cable_weight_feedforward: bool = eqx.field(static=True)

    def _rollout(self, offsets, state, t):
        """`(times (S + 1,) s, states, the controller's thrust (S + 1, n) N)` of the
        model flown for one horizon from `state` at `t` with the references moved by
        `offsets`."""
        from .geometric import GeometricController

        st = self.settings
        spacing = st.horizon / (st.knots - 1)
        ref = OffsetReference(self.table, t, spacing, offsets)
        controller = GeometricController(ref, self.gains, self.cable_weight_feedforward)
        system = SlungLoadSystem(params=self.params, cable=self.model, inputs=controller)
        steps = int(round(st.horizon / st.dt))
        ts = t + st.dt * jnp.arange(steps + 1)
        solver = SolverConfig(method="rk4", dt=st.dt, adjoint="forward")  # LM's Jacobian: forward mode
        ys = integrate(vector_field, state, ts, solver, system, substeps=1, save_steps=True).ys
        thrust = jax.vmap(lambda tk, y: controller(tk, y, self.params)[0])(ts, ys)
        return ts, ys, thrust

    def residuals(self, offsets, args):
        """The weighted residuals whose squares sum to J (`MPCSettings`)."""
        state, t, disturbance = args
        st = self.settings
        ts, ys, thrust = self._rollout(offsets, state, t)
        want = jax.vmap(self.trajectory.position)(ts)
        per = 1.0 / np.sqrt(ts.shape[0] - 1)
        track = (ys.load.pos[1:] + disturbance[None] - want[1:]) * (per / st.position_scale)
        effort = offsets * (np.sqrt(st.effort / st.knots) / st.offset_scale)
        over = jnp.maximum(thrust[1:] - (1.0 - st.thrust_headroom) * self.params.thrust_max[None], 0.0)
        return track, effort, over * (per / st.thrust_scale)

    def cost(self, offsets, state, t, disturbance):
        """J of `offsets` (K, n, 3) m from `state` at time `t` s."""
        return sum(jnp.sum(r**2) for r in self.residuals(offsets, (state, t, disturbance)))

    @eqx.filter_jit
    def plan(self, offsets, state, t, disturbance):
        import optimistix as optx

        st = self.settings
        sol = optx.least_squares(self.residuals, optx.LevenbergMarquardt(rtol=1e-8, atol=1e-10), offsets,
                                 (state, t, disturbance), max_steps=st.iterations, throw=False)
        x = sol.value
        k = int(round(st.replan / st.dt))
        return x, jax.tree_util.tree_map(lambda y: y[k], self._rollout(x, state, t)[1])


def shift(offsets, settings: MPCSettings):
    """The plan moved on by one replanning interval (linear in the knots, the last held)."""
    spacing = settings.horizon / (settings.knots - 1)
    s = np.arange(settings.knots) + settings.replan / spacing
    j = np.clip(np.floor(s).astype(int), 0, settings.knots - 2)
    w = np.clip(s - j, 0.0, 1.0)[:, None, None]
    return offsets[j] * (1 - w) + offsets[j + 1] * w


def wall_ms(fn, *args):
    """`(fn(*args), wall time in ms)` after `block_until_ready`."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return out, 1e3 * (time.perf_counter() - t0)
