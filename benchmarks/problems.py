"""The problems the benchmarks time, built once and shared by the sections and scripts.

- `paper_problem`: the paper's 2.5 s circle (seed preset, load circle of radius 2 m at
  5 m/s, records every 0.1 s) with the paper's tension network (9 → 20 tanh → 3, 263
  parameters), trained directly on the exact tensions so that the trajectory is
  physical, embedded as the cable model (`PaperProblem`).
- `NumpyPaperModel`: the same right-hand side in plain NumPy, the SciPy baseline's
  model; `scipy_solve_ivp` imports SciPy's integrator lazily (None without SciPy).
- `paper_training_data`: the paper's circle as an exact flatness `Dataset`.
- `lumped_setup`, `saved_times`, `perturbed_states`, `ude_batch`: the batch sweeps'
  closed-loop lumped-cable problem and the UDE solved for a batch of initial states.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np

from udeslung.dynamics import SlungLoadSystem
from udeslung.solve import SolverConfig, simulate
from udeslung.system.state import SystemState
from udeslung.ude import paper_ude_problem, train_direct
from udeslung.ude.models import with_dense


@dataclasses.dataclass(frozen=True)
class PaperProblem:
    """The paper's circle with its tension network, trained directly
    (`udeslung.ude.paper_ude_problem` + `train_direct`). `problem` is the
    `udeslung.ude.UDEProblem`; `system` the `SlungLoadSystem` at the trained parameters;
    `direct_loss` the direct-training loss reached."""

    problem: object
    system: SlungLoadSystem
    direct_loss: float

    @property
    def ts(self):
        """Saved times (s), shape (T,)."""
        return jnp.asarray(self.problem.ts)

    @property
    def state0(self):
        """The record's first state (`SystemState`)."""
        return self.problem.state0


def elementwise_layers(system: SlungLoadSystem) -> SlungLoadSystem:
    """`system` with its tension network's layers elementwise (`TensionNetwork.dense`):
    how the toolkit evaluates one trajectory at a time."""
    return dataclasses.replace(system, cable=with_dense(system.cable, "elementwise"))


def paper_problem(horizon: float = 2.5, direct_iterations: int = 300) -> PaperProblem:
    """The forward problem over `horizon` s, its network trained directly for
    `direct_iterations` iterations."""
    prob = paper_ude_problem(horizon=horizon)
    prob, dl = train_direct(prob, direct_iterations)
    return PaperProblem(problem=prob, system=prob.make_system(prob.theta), direct_loss=dl)


class NumpyPaperModel:
    """The forward problem's right-hand side in plain NumPy (vectorised over the n
    drones), as a Python user would write it for `scipy.integrate.solve_ivp`.

    State vector (13 (n + 1),): drones' pos, vel, quat, omega (each (n, k) row-major),
    then the load's pos, vel, quat, omega. Frames as in `udeslung.system.state`.
    """

    def __init__(self, system: SlungLoadSystem):
        p = system.params
        self.n = p.n
        g = lambda x: np.asarray(x, dtype=np.float64)
        self.m, self.J, self.mL, self.JL = (
            g(p.drone_mass),
            g(p.drone_inertia),
            float(p.load_mass),
            g(p.load_inertia),
        )
        self.Jinv, self.JLinv = np.linalg.inv(self.J), np.linalg.inv(self.JL)
        self.rho, self.grav = g(p.attach), float(p.g)
        self.cd, self.cL = g(p.drone_drag), float(p.load_drag)
        self.quat_gain = float(system.quat_gain)
        net = system.cable
        if net.spec.output != "vector" or net.spec.massive or not net.spec.use_accel:
            raise ValueError("NumpyPaperModel: only the paper's network (massless, vector output, 9 inputs)")
        self.layers = [(g(lay.weight), g(lay.bias)) for lay in net.mlp.layers]
        self.mean, self.scale, self.fs = g(net.norm.mean), g(net.norm.scale), float(net.norm.force_scale)
        interp = getattr(system.inputs, "interp", system.inputs)  # SampledInputs or ude WindowInputs
        self.ts = g(interp.ts)
        self.coeffs = [g(c) for c in interp.coeffs]  # d, c, b, a as diffrax stores them

    def unflatten(self, y):
        n = self.n
        i = 0

        def take(*shape):
            nonlocal i
            k = int(np.prod(shape))
            out = y[i : i + k].reshape(shape)
            i += k
            return out

        d = [take(n, 3), take(n, 3), take(n, 4), take(n, 3)]
        ld = [take(3), take(3), take(4), take(3)]
        return d, ld

    @staticmethod
    def flatten_state(state: SystemState) -> np.ndarray:
        parts = [
            state.drones.pos,
            state.drones.vel,
            state.drones.quat,
            state.drones.omega,
            state.load.pos,
            state.load.vel,
            state.load.quat,
            state.load.omega,
        ]
        return np.concatenate([np.asarray(x, dtype=np.float64).ravel() for x in parts])

    @staticmethod
    def rot(q):
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        return np.stack(
            [
                np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
            ],
            -2,
        )

    def qdot(self, q, w):
        qw, qv = q[..., :1], q[..., 1:]
        dw = -np.sum(qv * w, axis=-1, keepdims=True)
        dv = qw * w + np.cross(qv, w)
        return (
            0.5 * np.concatenate([dw, dv], -1) + self.quat_gain * (1 - np.sum(q * q, -1, keepdims=True)) * q
        )

    def inputs(self, t):
        t = min(max(t, self.ts[0]), self.ts[-1])
        idx = min(max(int(np.searchsorted(self.ts, t, side="left")) - 1, 0), self.ts.size - 2)
        fr = t - self.ts[idx]
        d, c, b, a = (x[idx] for x in self.coeffs)
        v = a + fr * (b + fr * (c + fr * d))
        return v[:, 0], v[:, 1:]

    def __call__(self, t, y):
        (x, v, q, w), (xl, vl, ql, wl) = self.unflatten(y)
        e3 = np.array([0.0, 0.0, 1.0])
        thrust, moment = self.inputs(t)
        R, RL = self.rot(q), self.rot(ql)
        f_ext = thrust[:, None] * R[:, :, 2] - self.m[:, None] * self.grav * e3 - self.cd[:, None] * v
        fL_ext = -self.mL * self.grav * e3 - self.cL * vl
        # features: relative position, velocity, cable-free relative acceleration (load frame)
        rho_w = self.rho @ RL.T
        wl_w = RL @ wl
        p, pdot = xl + rho_w, vl + np.cross(wl_w, rho_w)
        aL0 = fL_ext / self.mL
        alL0 = self.JLinv @ (-np.cross(wl, self.JL @ wl))
        pdd0 = aL0 + (np.cross(alL0, self.rho) + np.cross(wl, np.cross(wl, self.rho))) @ RL.T
        feats = np.concatenate(
            [(x - p) @ RL, (v - pdot) @ RL, (f_ext / self.m[:, None] - pdd0) @ RL], axis=-1
        )
        h = (feats - self.mean) / self.scale
        for k, (W, b) in enumerate(self.layers):
            h = h @ W.T + b
            if k < len(self.layers) - 1:
                h = np.tanh(h)
        on_drone = (self.fs * h) @ RL.T
        on_load = -on_drone
        fL = fL_ext + on_load.sum(0)
        mL = np.cross(self.rho, on_load @ RL).sum(0)
        acc = (f_ext + on_drone) / self.m[:, None]
        alpha = np.einsum("nij,nj->ni", self.Jinv, moment - np.cross(w, np.einsum("nij,nj->ni", self.J, w)))
        accL = fL / self.mL
        alphaL = self.JLinv @ (mL - np.cross(wl, self.JL @ wl))
        return np.concatenate(
            [
                v.ravel(),
                acc.ravel(),
                self.qdot(q, w).ravel(),
                alpha.ravel(),
                vl,
                accL,
                self.qdot(ql, wl),
                alphaL,
            ]
        )



def scipy_solve_ivp():
    """`scipy.integrate.solve_ivp`, or None where SciPy is not installed (the baseline
    is then reported as missing and the rest runs)."""
    try:
        from scipy.integrate import solve_ivp

        return solve_ivp
    except ImportError:
        return None


def paper_training_data(sample_dt: float = 0.01, duration: float = 2.5):
    """The paper's circle as an exact flatness `Dataset` (seed preset), sampled every
    `sample_dt` s over `duration` s."""
    from udeslung.control.flatness import generate_dataset
    from udeslung.control.trajectories import Circle
    from udeslung.system.presets import seed

    ts = np.arange(0.0, duration + 0.5 * sample_dt, sample_dt)
    return generate_dataset(seed(), Circle(radius=2.0, speed=5.0), ts)


def lumped_setup(duration: float, beads: int = 2, dt: float = 1e-3):
    """The sweeps' closed-loop pieces for the paper circle over `duration` s: `(params,
    ref, cable, state0, solver)`, a `LumpedCable` of `beads` beads under the geometric
    controller, RK4 at `dt` s, the beads at the explicit-stability mass floor."""
    from udeslung.cables.lumped import rk4_bead_mass_floor
    from udeslung.control.trajectories import Circle
    from udeslung.studies.sweep import closed_loop_setup
    from udeslung.system.presets import seed

    params = seed()
    solver = SolverConfig(method="rk4", dt=dt)
    floor = rk4_bead_mass_floor(params, beads, dt)
    _, ref, cable, state0 = closed_loop_setup(
        params, Circle(radius=2.0, speed=5.0), beads=beads, duration=duration, min_bead_mass=floor
    )
    return params, ref, cable, state0, solver


def saved_times(duration: float, save_dt: float = 0.01):
    """Saved times 0, `save_dt`, … , `duration` s, shape (T,)."""
    return jnp.asarray(np.arange(0.0, duration + 0.5 * save_dt, save_dt))


def perturbed_states(state0: SystemState, batch: int, scale: float = 0.02, seed: int = 0) -> SystemState:
    """`batch` copies of `state0` (a leading batch axis on every leaf) with the load
    displaced by up to `scale` m, the same displacement applied to the drones so that
    the cables keep their length."""
    d = jnp.asarray(np.random.default_rng(seed).uniform(-scale, scale, (batch, 3)))
    drones = eqx.tree_at(
        lambda b: b.pos,
        jtu.tree_map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), state0.drones),
        state0.drones.pos[None] + d[:, None, :],
    )
    load = eqx.tree_at(
        lambda b: b.pos,
        jtu.tree_map(lambda x: jnp.broadcast_to(x, (batch, *x.shape)), state0.load),
        state0.load.pos[None] + d,
    )
    return SystemState(drones=drones, load=load, cable=None)


@eqx.filter_jit
def ude_batch(system, states, ts, solver):
    """`simulate` vmapped over the batch axis of `states` (one `Solution` per member)."""
    return jax.vmap(simulate, in_axes=(None, 0, None, None))(system, states, ts, solver)
