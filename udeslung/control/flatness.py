"""Differential flatness of the n-drone slung load with massless rigid cables (n ≥ 3).

Flat outputs: the load pose `(x_L(t), R_L(t))` (a trajectory of
`udeslung.control.trajectories`) and each drone's yaw. Everything else follows exactly
(see `docs/flatness.md`), with time derivatives by nested forward-mode autodiff:

1. Load wrench, **load frame**:
   `W = [R_Lᵀ(m_L(ẍ_L + g e₃) + c_L ẋ_L) ; J_L Ω̇_L + Ω_L × J_L Ω_L]`.
2. Cable forces on the load (load frame) `μ = P⁺W + N(P)λ`, with `P = wrench_map(ρ)`.
   The internal-force policy picks `N(P)λ`: `"min-norm"` (λ = 0, the paper's) or
   `"pretension"` (`pretension · E`, the pairwise outward squeeze pattern
   `E_i = 1/(n−1) Σ_{j≠i} (ρ_i − ρ_j)/|ρ_i − ρ_j|`, which is exactly internal:
   zero net force and moment). `generate(..., internal_force="min-tension")`
   chooses the smallest constant pretension keeping every cable at or above a
   minimum tension.
3. World cable force on the load `F_i = R_L μ_i`, tension `T_i = |F_i|`, drone
   position `x_i = x_L + R_L ρ_i + l_i F_i / T_i` (the drone sits along the force).
4. Quadrotor flatness: thrust vector `u_i = m_i(ẍ_i + g e₃) + c_i ẋ_i + F_i`
   (the cable pulls the drone with `−F_i`), `b₃ = u_i/|u_i|`, `f_i = |u_i|`,
   `R_i = [b₁ b₂ b₃]` from the yaw ψ_i (`b₂ ∝ b₃ × (cos ψ, sin ψ, 0)`),
   `Ω̂_i = R_iᵀṘ_i`, `Ω̂̇_i = skew(R_iᵀR̈_i)`, `M_i = J_i Ω̇_i + Ω_i × J_i Ω_i`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.experimental import jet
from jaxtyping import Array, Float

from ..errors import ConfigError
from ..system.inputs import FunctionInputs
from ..system.params import SystemParams, _concrete, wrench_map
from ..system.rotations import rot_to_quat, vee
from ..system.state import BodyState, SystemState
from .trajectories import AbstractTrajectory

__all__ = ["DroneReference", "E3", "FlatSample", "FlatnessMap", "POLICIES", "generate_dataset",
           "internal_force_pattern", "min_tension_pretension", "quadrotor_reference", "sample",
           "thrust_attitude"]

POLICIES = ("min-norm", "pretension", "min-tension")
"""Internal-force policies. `FlatnessMap` takes the first two; `generate` also
takes `"min-tension"` (which picks the pretension)."""

E3 = np.array([0.0, 0.0, 1.0])  # world z (up); NumPy, so that importing starts no JAX backend


class DroneReference(eqx.Module):
    """Exact reference of every drone at one time (world frame unless stated).

    - `pos`, `vel`, `acc`, `jerk`: (n, 3) m, m/s, m/s², m/s³, world.
    - `rot`: (n, 3, 3) attitude, body→world.
    - `omega`: (n, 3) rad/s, **drone body** frame. `alpha`: (n, 3) rad/s², body frame.
    - `thrust`: (n,) N, collective thrust along body z.
    - `moment`: (n, 3) N m, drone body frame.
    """

    pos: Float[Array, "n 3"]
    vel: Float[Array, "n 3"]
    acc: Float[Array, "n 3"]
    jerk: Float[Array, "n 3"]
    rot: Float[Array, "n 3 3"]
    omega: Float[Array, "n 3"]
    alpha: Float[Array, "n 3"]
    thrust: Float[Array, " n"]
    moment: Float[Array, "n 3"]

    def drone_reference(self, t) -> "DroneReference":
        """Used as a constant (hover) reference: itself at every time `t`."""
        del t
        return self


class FlatSample(eqx.Module):
    """Everything the flatness map gives at one time.

    - `drones`: `DroneReference`; `snap` (n, 3) m/s⁴, world.
    - `load`: `BodyState` of the load (pos/vel world, quat body→world, omega body).
    - `load_acc` (3,) m/s² world; `load_alpha` (3,) rad/s² load body frame.
    - `on_load`: (n, 3) N, world: force cable i applies to the load at ρ_i.
      `on_drone = −on_load` (massless cables). `tension`: (n,) N, `|on_load|`.
    - `rel_pos`, `rel_vel`, `rel_acc`: (n, 3) the paper's network inputs, drone i
      relative to its attachment point p_i: `R_Lᵀ(x_i − p_i)`, `R_Lᵀ(ẋ_i − ṗ_i)`,
      `R_Lᵀ(ẍ_i − p̈_i)` (world-frame differences expressed in load-frame axes).
    """

    drones: DroneReference
    snap: Float[Array, "n 3"]
    load: BodyState
    load_acc: Float[Array, " 3"]
    load_alpha: Float[Array, " 3"]
    on_load: Float[Array, "n 3"]
    on_drone: Float[Array, "n 3"]
    tension: Float[Array, " n"]
    rel_pos: Float[Array, "n 3"]
    rel_vel: Float[Array, "n 3"]
    rel_acc: Float[Array, "n 3"]


def internal_force_pattern(attach: Float[Array, "n 3"]) -> Float[Array, "n 3"]:
    """`E_i = 1/(n−1) Σ_{j≠i} (ρ_i − ρ_j)/|ρ_i − ρ_j|` (n, 3), load frame: pairwise
    outward squeeze of unit strength; `P @ E.ravel() = 0` exactly."""
    n = attach.shape[0]
    d = attach[:, None, :] - attach[None, :, :]
    dist = jnp.linalg.norm(d + jnp.eye(n)[..., None], axis=-1)  # eye avoids 0/0 on the diagonal
    unit = d / dist[..., None] * (1.0 - jnp.eye(n))[..., None]
    return jnp.sum(unit, axis=1) / (n - 1)


def thrust_attitude(u: Float[Array, "n 3"], yaw: Float[Array, " n"]) -> Float[Array, "n 3 3"]:
    """Rotation (body→world) with body z along `u` (n,3, world) and heading `yaw` (rad)."""
    b3 = u / jnp.linalg.norm(u, axis=-1, keepdims=True)
    xc = jnp.stack([jnp.cos(yaw), jnp.sin(yaw), jnp.zeros_like(yaw)], axis=-1)
    b2 = jnp.cross(b3, xc)
    b2 = b2 / jnp.linalg.norm(b2, axis=-1, keepdims=True)
    b1 = jnp.cross(b2, b3)
    return jnp.stack([b1, b2, b3], axis=-1)


def quadrotor_reference(p: SystemParams, yaw, x, on_drone) -> DroneReference:
    """The quadrotors' flatness: the `DroneReference` of drones whose positions have the
    derivatives `x = (pos, vel, acc, jerk, snap)` ((n, 3) each, world) under the cable
    forces `on_drone = (F, Ḟ, F̈)` ((n, 3) each, N, world: the cable's pull on each drone),
    with headings `yaw` (n,) rad: thrust vector `u = m(ẍ + g e₃) + c ẋ − F`, attitude
    from `u` and the yaw, body rates and moments from its first two derivatives."""
    pos, vel, acc, jerk, snap = x
    m, c = p.drone_mass[:, None], p.drone_drag[:, None]
    u = m * (acc + p.g * E3[None]) + c * vel - on_drone[0]
    u1 = m * jerk + c * acc - on_drone[1]
    u2 = m * snap + c * jerk - on_drone[2]
    r, (rd, rdd) = jet.jet(lambda u: thrust_attitude(u, yaw), (u,), ((u1, u2),))
    rt = jnp.swapaxes(r, -1, -2)
    omega = vee(rt @ rd)
    alpha = vee(rt @ rdd)
    jw = jnp.einsum("nij,nj->ni", p.drone_inertia, omega)
    moment = jnp.einsum("nij,nj->ni", p.drone_inertia, alpha) + jnp.cross(omega, jw)
    return DroneReference(pos=pos, vel=vel, acc=acc, jerk=jerk, rot=r, omega=omega, alpha=alpha,
                          thrust=jnp.linalg.norm(u, axis=-1), moment=moment)


class FlatnessMap(eqx.Module):
    """Flat outputs → full state and exact inputs, for massless rigid cables.

    **Arguments:**

    - `params`: `SystemParams` with n ≥ 3 drones.
    - `trajectory`: the load pose reference (`udeslung.control.trajectories`).
    - `internal_force`: `"min-norm"` (default) or `"pretension"`.
    - `pretension`: N, ≥ 0: strength of the pairwise outward squeeze (used by
      `"pretension"` only).
    - `drone_yaw`: (n,) or () rad, constant heading of each drone.

    Methods of time `t` (s): `sample(t) -> FlatSample`,
    `drone_reference(t) -> DroneReference`, `state(t) -> SystemState`,
    `thrust_moment(t) -> (thrust (n,), moment (n,3))`; `inputs() -> FunctionInputs`
    of the exact thrusts and moments. All jittable and vmappable over `t`; they do
    not check for slack cables: use `check(ts)` (or `generate`, which does).

    Example: `fm = FlatnessMap(udeslung.system.presets.seed(), Circle(radius=2, speed=5))`,
    `fm.drone_reference(0.3).thrust`.
    """

    params: SystemParams
    trajectory: AbstractTrajectory
    internal_force: str = eqx.field(static=True)
    pretension: Float[Array, ""]
    drone_yaw: Float[Array, " n"]

    def __init__(self, params: SystemParams, trajectory: AbstractTrajectory,
                 internal_force: str = "min-norm", pretension=0.0, drone_yaw=0.0):
        if not isinstance(params, SystemParams):
            raise ConfigError(f"FlatnessMap.params: expected SystemParams, got {type(params).__name__}")
        if not isinstance(trajectory, AbstractTrajectory):
            raise ConfigError("FlatnessMap.trajectory: expected a udeslung.control.trajectories trajectory, "
                             f"got {type(trajectory).__name__}")
        if params.n < 3:
            raise ConfigError(f"FlatnessMap.params: the flatness map needs n >= 3 drones, got n = {params.n}")
        if internal_force not in ("min-norm", "pretension"):
            raise ConfigError(f"FlatnessMap.internal_force: expected 'min-norm' or 'pretension', got "
                             f"{internal_force!r} ('min-tension' is chosen by generate())")
        self.params = params
        self.trajectory = trajectory
        self.internal_force = internal_force
        self.pretension = jnp.asarray(pretension, dtype=float)
        if self.pretension.shape != ():
            raise ConfigError(f"FlatnessMap.pretension: expected a scalar, got shape {self.pretension.shape}")
        v = _concrete(self.pretension)
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise ConfigError(f"FlatnessMap.pretension: must be finite and >= 0 N, got {v}")
        yaw = jnp.asarray(drone_yaw, dtype=float)
        if yaw.shape == ():
            yaw = jnp.broadcast_to(yaw, (params.n,))
        if yaw.shape != (params.n,):
            raise ConfigError(f"FlatnessMap.drone_yaw: expected shape () or ({params.n},), got {yaw.shape}")
        v = _concrete(yaw)
        if v is not None and not np.all(np.isfinite(v)):
            raise ConfigError(f"FlatnessMap.drone_yaw: must be finite, got {v}")
        self.drone_yaw = yaw

    # Derivatives are taken by Taylor-mode autodiff (`jax.experimental.jet`) in two
    # stages: the load's derivatives up to order 6 from the trajectory (`load_series`),
    # then everything else from those numbers alone (`_flat_from_series`), so that the
    # second stage is shared by every trajectory (and compiled once in `sample`).

    def load_series(self, t):
        """Derivatives at `t` of the load position, `[x_L, ẋ_L, …, x_L⁽⁶⁾]` (7 × (3,),
        world), and attitude, `[R_L, Ṙ_L, …, R_L⁽⁶⁾]` (7 × (3,3), body→world)."""
        t = jnp.asarray(t, dtype=float)
        return jnp.stack(_jet(self.trajectory.position, t, 6)), self.trajectory.rot_series(t, 6)

    def load_wrench(self, t) -> Float[Array, " 6"]:
        """(6,) `W` = (force N, moment N m) the cables must apply, load frame."""
        t = jnp.asarray(t, dtype=float)
        xs = _jet(self.trajectory.position, t, 2)
        rs = self.trajectory.rot_series(t, 2)
        return _wrench(self.params, xs[1], xs[2], rs[0], rs[1], rs[2])

    def cable_forces_load_frame(self, t) -> Float[Array, "n 3"]:
        """(n, 3) N: `μ_i`, the force of cable i on the load, load frame."""
        return _mu(self._static(), self.load_wrench(t))

    def _static(self):
        used = self.internal_force == "pretension"
        return _Static(self.params, self.pretension if used else jnp.zeros_like(self.pretension),
                       self.drone_yaw)

    def sample(self, t) -> FlatSample:
        """Every flat quantity at time `t` (s); see `FlatSample`. Jitted (eagerly,
        Taylor mode op by op would take tens of seconds); `t` is traced, so new times
        do not recompile."""
        return _sample_jit(self, jnp.asarray(t, dtype=float))

    def drone_reference(self, t) -> DroneReference:
        """The exact `DroneReference` of every drone at time `t` (s)."""
        return self.sample(t).drones

    def state(self, t) -> SystemState:
        """The exact `SystemState` at time `t` (s) (no cable state: massless cables)."""
        return _state_jit(self, jnp.asarray(t, dtype=float))

    def thrust_moment(self, t):
        """Exact inputs at time `t`: thrust (n,) N and moment (n, 3) N m, drone body frames."""
        d = self.drone_reference(t)
        return d.thrust, d.moment

    def inputs(self) -> FunctionInputs:
        """`FunctionInputs` of the exact thrusts and moments (for `SlungLoadSystem`)."""
        return FunctionInputs(self.thrust_moment)

    def tensions(self, ts) -> Float[Array, "T n"]:
        """(T, n) N: cable tensions at times `ts` (cheap: no drone derivatives)."""
        return jnp.linalg.norm(_cable_forces(self, jnp.asarray(ts, dtype=float)), axis=-1)

    def check(self, ts, min_tension: float = 0.0) -> None:
        """Raise `ConfigError` naming the time and cable where a cable would go slack:
        its tension is not above `min_tension` (N) at one of the times `ts`, or its
        force reverses direction (> 90°) between two consecutive times, which means
        the tension passed through zero between them. Use a fine grid of `ts`."""
        ts = np.asarray(ts, dtype=float)
        mu = np.asarray(_cable_forces(self, jnp.asarray(ts)))
        tens = np.linalg.norm(mu, axis=-1)
        where = f"({type(self.trajectory).__name__}, internal force {self.internal_force!r})"
        hint = "use a gentler trajectory or internal_force='min-tension'"
        bad = ~(np.isfinite(tens) & (tens > min_tension))
        if np.any(bad):
            k, i = np.argwhere(bad)[0]
            raise ConfigError(
                f"flatness: cable {i} would go slack at t = {ts[k]:.6g} s: tension {tens[k, i]:.4g} N "
                f"is not above the minimum {min_tension:.4g} N {where}; {hint}"
            )
        flip = np.sum(mu[1:] * mu[:-1], axis=-1) <= 0.0
        if np.any(flip):
            k, i = np.argwhere(flip)[0]
            raise ConfigError(
                f"flatness: cable {i} would go slack between t = {ts[k]:.6g} s and {ts[k + 1]:.6g} s: "
                f"its force reverses direction, so its tension passes through zero {where}; {hint}"
            )


@eqx.filter_jit
def _sample_jit(fm: FlatnessMap, t) -> FlatSample:
    xs, rs = fm.load_series(t)
    return _flat_from_series(fm._static(), xs, rs)


@eqx.filter_jit
def _state_jit(fm: FlatnessMap, t) -> SystemState:
    d = _sample_jit(fm, t)
    drones = BodyState(pos=d.drones.pos, vel=d.drones.vel, quat=rot_to_quat(d.drones.rot),
                       omega=d.drones.omega)
    return SystemState(drones=drones, load=d.load)


@eqx.filter_jit
def _cable_forces(fm: FlatnessMap, ts):
    return jax.vmap(fm.cable_forces_load_frame)(ts)


class _Static(eqx.Module):
    """What the second stage needs; no static fields, so one compilation serves every
    policy (min-norm is pretension 0)."""

    params: SystemParams
    pretension: Float[Array, ""]
    drone_yaw: Float[Array, " n"]


def _wrench(p: SystemParams, v, a, r, rd, rdd):
    w, wd = vee(r.T @ rd), vee(r.T @ rdd)
    force = r.T @ (p.load_mass * (a + p.g * E3) + p.load_drag * v)
    jw = p.load_inertia @ w
    return jnp.concatenate([force, p.load_inertia @ wd + jnp.cross(w, jw)])


def _mu(s: _Static, wrench):
    p = s.params
    mu = (jnp.linalg.pinv(wrench_map(p.attach)) @ wrench).reshape(p.n, 3)
    return mu + s.pretension * internal_force_pattern(p.attach)


def _flat_from_series(s: _Static, xs, rs) -> FlatSample:
    """`FlatSample` from the load's derivative series (`FlatnessMap.load_series`)."""
    p = s.params
    pinv = jnp.linalg.pinv(wrench_map(p.attach))
    pattern = internal_force_pattern(p.attach)

    def geometry(x, v, a, r, rd, rdd):
        mu = (pinv @ _wrench(p, v, a, r, rd, rdd)).reshape(p.n, 3) + s.pretension * pattern
        f = jnp.einsum("ij,nj->ni", r, mu)
        tension = jnp.linalg.norm(f, axis=-1)
        pos = x[None] + jnp.einsum("ij,nj->ni", r, p.attach) + p.cable_length[:, None] * f / tension[:, None]
        return f, pos

    # drone position needs derivatives up to the snap (order 4)
    primals = (xs[0], xs[1], xs[2], rs[0], rs[1], rs[2])
    series = tuple(tuple(q[k + 1:k + 5]) for q in (xs, rs) for k in range(3))
    (f, pos), (fser, ds) = jet.jet(geometry, primals, series)
    vel, acc, jerk, snap = ds
    drones = quadrotor_reference(p, s.drone_yaw, (pos, vel, acc, jerk, snap), (-f, -fser[0], -fser[1]))
    xl, vl, al = xs[0], xs[1], xs[2]
    rl = rs[0]
    wl, wdl = vee(rl.T @ rs[1]), vee(rl.T @ rs[2])
    rho_w = jnp.einsum("ij,nj->ni", rl, p.attach)
    av = vl[None] + jnp.cross((rl @ wl)[None], rho_w)
    local = jnp.cross(wdl[None], p.attach) + jnp.cross(wl[None], jnp.cross(wl[None], p.attach))
    aa = al[None] + jnp.einsum("ij,nj->ni", rl, local)
    to_load = lambda v: jnp.einsum("ji,nj->ni", rl, v)
    load = BodyState(pos=xl, vel=vl, quat=rot_to_quat(rl), omega=wl)
    return FlatSample(
        drones=drones, snap=snap, load=load, load_acc=al, load_alpha=wdl, on_load=f,
        on_drone=-f, tension=jnp.linalg.norm(f, axis=-1), rel_pos=to_load(pos - xl[None] - rho_w),
        rel_vel=to_load(vel - av), rel_acc=to_load(acc - aa),
    )


def _jet(fn, t, order):
    """`[fn(t), fn'(t), …, fn⁽ᵒʳᵈᵉʳ⁾(t)]` of a function of scalar time, by Taylor-mode
    autodiff (`jax.experimental.jet`, whose series hold derivatives)."""
    one, zero = jnp.ones_like(t), jnp.zeros_like(t)
    p, s = jet.jet(fn, (t,), ((one,) + (zero,) * (order - 1),))
    return [p, *s]


def sample(fm: FlatnessMap, ts) -> FlatSample:
    """`FlatSample` with a leading time axis, at times `ts` (T,) s.

    Two jitted, vmapped stages: the load's derivatives (per trajectory), then the
    rest (compiled once per parameter shape and policy, whatever the trajectory).
    """
    ts = jnp.asarray(ts, dtype=float)
    size = ts.shape[0]
    bucket = max(32, 1 << (size - 1).bit_length())  # pad: one compilation for many lengths
    padded = jnp.concatenate([ts, jnp.broadcast_to(ts[-1], (bucket - size,))])
    xs, rs = _load_series(fm, padded)
    out = _from_series(fm._static(), xs, rs)
    return jax.tree_util.tree_map(lambda x: x[:size], out)


@eqx.filter_jit
def _load_series(fm, ts):
    return jax.vmap(fm.load_series)(ts)


@eqx.filter_jit
def _from_series(s, xs, rs):
    return jax.vmap(_flat_from_series, in_axes=(None, 0, 0))(s, xs, rs)


def min_tension_pretension(params: SystemParams, trajectory: AbstractTrajectory, ts,
                           min_tension: float) -> float:
    """The smallest pretension (N) whose tensions at times `ts` all reach `min_tension`
    (N, > 0): found on `|μ⁰_i(t) + s E_i| ≥ min_tension` by doubling and bisection."""
    if not min_tension > 0:
        raise ConfigError(f"min_tension: must be > 0 N for the 'min-tension' policy, got {min_tension}")
    fm = FlatnessMap(params, trajectory)
    ts = jnp.asarray(ts, dtype=float)
    mu0 = np.asarray(_cable_forces(fm, ts))  # (T, n, 3)
    e = np.asarray(internal_force_pattern(params.attach))
    if np.min(np.linalg.norm(e, axis=-1)) < 1e-6:
        raise ConfigError("internal_force 'min-tension': an attachment point has no outward squeeze "
                         "direction (it lies inside the others' hull)")

    def ok(s):
        return np.min(np.linalg.norm(mu0 + s * e, axis=-1)) >= min_tension

    if ok(0.0):
        return 0.0
    hi = min_tension
    while not ok(hi):
        hi *= 2
        if hi > 1e9:
            raise ConfigError("internal_force 'min-tension': no pretension up to 1e9 N reaches "
                             f"the minimum tension {min_tension} N")
    lo = 0.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if ok(mid) else (mid, hi)
    return float(hi) * (1 + 1e-9)  # strictly above min_tension, as `check` requires


def _settings_of(module: eqx.Module) -> dict:
    """JSON-ready dict of a trajectory's fields (nested modules as dicts)."""
    out = {"type": type(module).__name__}
    for k, v in vars(module).items():
        out[k] = _settings_of(v) if isinstance(v, eqx.Module) else np.asarray(v).tolist()
    return out


def generate_dataset(params: SystemParams, trajectory: AbstractTrajectory, ts, *,
                     internal_force: str = "min-norm", pretension: float = 0.0,
                     min_tension: float = 1e-3, drone_yaw=0.0, settings: dict | None = None):
    """A `Dataset` sampled at times `ts` (T,) s from the exact flatness map.

    **Arguments:**

    - `params`: `SystemParams`, n ≥ 3. `trajectory`: the load pose reference.
    - `internal_force`: `"min-norm"`, `"pretension"` (with `pretension` N) or
      `"min-tension"` (the smallest pretension keeping every cable at or above
      `min_tension` at the sampled times and on a 10× finer grid).
    - `min_tension`: N; every tension must be above it (checked at `ts` and on a
      10× finer grid), otherwise `ValueError` naming the time and cable.
    - `drone_yaw`: () or (n,) rad. `settings`: extra entries for `meta["settings"]`.

    Besides the format's arrays (both tension arrays included) the dataset holds the
    extras `rel_pos`, `rel_vel`, `rel_acc` (T, n, 3, load-frame axes; the paper's
    network inputs), `tension` (T, n) N, `drone_acc`, `drone_jerk`, `drone_snap`
    (T, n, 3) world, `drone_alpha` (T, n, 3) body, `load_acc` (T, 3) world and
    `load_alpha` (T, 3) load body frame.
    """
    from ..data.dataset import Dataset, make_meta

    ts_np = np.asarray(ts, dtype=float)
    if ts_np.ndim != 1 or ts_np.shape[0] < 2 or np.any(np.diff(ts_np) <= 0):
        raise ConfigError("generate_dataset.ts: expected strictly increasing times of shape (T,), T >= 2")
    if internal_force not in POLICIES:
        raise ConfigError(f"generate_dataset.internal_force: expected one of {POLICIES}, "
                         f"got {internal_force!r}")
    if internal_force == "min-tension":
        fine = np.linspace(ts_np[0], ts_np[-1], 10 * (ts_np.shape[0] - 1) + 1)
        pretension = min_tension_pretension(params, trajectory, np.union1d(ts_np, fine), min_tension)
        policy = "pretension"
    else:
        policy = internal_force
        if internal_force == "min-norm":
            pretension = 0.0
    fm = FlatnessMap(params, trajectory, policy, pretension=pretension, drone_yaw=drone_yaw)
    fm.check(np.union1d(ts_np, np.linspace(ts_np[0], ts_np[-1], 10 * (ts_np.shape[0] - 1) + 1)),
             min_tension)
    s = sample(fm, ts_np)
    f = lambda x: np.asarray(x, dtype=np.float64)
    d = s.drones
    drone_quat = f(rot_to_quat(d.rot))
    info = {
        "trajectory": _settings_of(trajectory),
        "internal_force": internal_force,
        "pretension": float(pretension),
        "min_tension": float(min_tension),
        "drone_yaw": np.asarray(fm.drone_yaw).tolist(),
        "derivatives": "exact (Taylor-mode autodiff, jax.experimental.jet)",
        **(settings or {}),
    }
    extras = {
        "rel_pos": f(s.rel_pos), "rel_vel": f(s.rel_vel), "rel_acc": f(s.rel_acc),
        "tension": f(s.tension), "drone_acc": f(d.acc), "drone_jerk": f(d.jerk),
        "drone_snap": f(s.snap), "drone_alpha": f(d.alpha), "load_acc": f(s.load_acc),
        "load_alpha": f(s.load_alpha),
    }
    return Dataset(
        t=ts_np, drone_pos=f(d.pos), drone_vel=f(d.vel), drone_quat=drone_quat, drone_omega=f(d.omega),
        load_pos=f(s.load.pos), load_vel=f(s.load.vel), load_quat=f(s.load.quat),
        load_omega=f(s.load.omega), thrust=f(d.thrust), moment=f(d.moment),
        tension_drone=f(s.on_drone), tension_load=f(s.on_load),
        meta=make_meta(params, "udeslung.control.flatness.generate_dataset", info), extras=extras,
    )
