"""Differential flatness through cables with mass: the drone references and feed-forward
that make a chain of beads on rigid links (`udeslung.cables.RigidChainCable`) deliver
the load's required cable forces.

The load's equations are those of the massless map (`udeslung.control.flatness`): a
load trajectory fixes the wrench the cables must apply and, with the internal-force
policy, the force `F_i` (world) each cable applies to the load at its attachment point
p_i. A chain of N beads (node N + 1 = p_i, bead N next to the load, …, node 0 = the
drone; link j joins node j and j + 1, length l_j from `segment_rest`, force f_j along
u_j = unit(x_{j+1} − x_j)) is then solved **from the load up**, bead by bead, with
h_j = f_j u_j the force link j applies to node j:

    h_N     = −F_i,                    x_N     = p_i − l_N h_N / |h_N|
    h_{b−1} = h_b + q_b − m_b ẍ_b,      x_{b−1} = x_b − l_{b−1} h_{b−1} / |h_{b−1}|

(world frame; q_b the bead's non-link forces: gravity −m_g g e₃, the cable's drag
split over its beads, and an optional known force such as a learned correction; m_b
the bead's inertial mass). Node 0 is the drone, and h_0 the cable's force on it. The
drone's thrust vector is `u = m(ẍ_0 + g e₃) + c ẋ_0 − h_0` and its attitude, rates
and moments follow as in the massless map. Each bead needs two more time derivatives
of the one below it, so the load trajectory is differentiated to order 6 + 2N, by
Taylor-mode autodiff (`jax.experimental.jet`).

With N → 0 this is the massless map (the drone along `F_i` at distance L), and a cable
at rest hangs on the chain's static shape: its drone-end force exceeds the load-end
force by the cable's weight. On the model it describes the feed-forward is exact: a
`RigidChainCable` of the same beads, started on `ChainFlatnessMap.state(t0)` and driven
by the reference's inputs, follows the trajectory (`tests/test_control_through_cables.py`).

A learned force on the beads that depends on the cable's state (a trained chain
hybrid's bead correction, `bead_force`) makes the recursion implicit: the force on
bead b depends on the beads above it. It is solved by fixed-point iteration on the
whole Taylor series: the correction evaluated along the previous iterate, the chain
recomputed, `iterations` times, from the uncorrected chain (terms of the correction
past the drone's order, which the previous iterate does not know, taken as zero). It
contracts where the learned force is small and smooth: for a network whose bead forces
are 0.2 % of the cable's weight, 4 iterations bring the simulator's accelerations on the
reference to 1e-8 m/s² from 2e-3 without the correction; for one whose forces are 2 % of
it, with large weights, it stalls near 1e-3 m/s² (`ChainSample.residual` says how far
the last iteration moved; tests/test_control_through_cables.py).
"""

import math
from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax.experimental import jet
from jaxtyping import Array, Float

from ..cables.chain import RigidChainCable
from ..cables.lumped import LumpedCableState, segment_rest
from ..errors import ConfigError
from ..system.params import SystemParams, _concrete, wrench_map
from ..system.rotations import quat_branch, rot_to_quat, rot_to_quat_branch, vee
from ..system.state import BodyState, SystemState
from .flatness import E3, DroneReference, FlatnessMap, _jet, internal_force_pattern, quadrotor_reference
from .trajectories import AbstractTrajectory, _leibniz

__all__ = ["BeadForce", "ChainFlatnessMap", "ChainSample"]

BeadForce = Callable
"""`bead_force(state: SystemState) -> (n, N, 3)` N, world: a known force on every bead
(a learned correction), smooth in the state; it may use the drones' and beads' positions
and velocities and the load's pose and velocities (not the drones' attitudes)."""


class ChainSample(eqx.Module):
    """What the chain map gives at one time (world frame unless stated).

    - `drones`: `DroneReference` (as the massless map's, `udeslung.control.flatness`).
    - `beads`: `LumpedCableState`, bead positions and velocities (n, N, 3) m, m/s,
      bead 0 next to the drone.
    - `load`: `BodyState` of the load.
    - `on_drone`, `on_load`: (n, 3) N, the cable's force on drone i and on the load at ρ_i.
    - `segment`: (n, N + 1) N, link forces f_j, drone end first.
    - `residual`: () N, how much the last fixed-point iteration of a `bead_force`
      changed the drone-end forces (0 without one): the iteration has converged where
      it is small against them.
    """

    drones: DroneReference
    beads: LumpedCableState
    load: BodyState
    on_drone: Float[Array, "n 3"]
    on_load: Float[Array, "n 3"]
    segment: Float[Array, "n N+1"]
    residual: Float[Array, ""]


class ChainFlatnessMap(eqx.Module):
    """Load trajectory → drone references and inputs through chains of beads.

    **Arguments:**

    - `params`: `SystemParams`, n ≥ 3 drones (cable masses, lengths: per drone).
    - `trajectory`: the load pose reference (`udeslung.control.trajectories`).
    - `cable`: a `RigidChainCable` (its `beads`, `min_bead_mass`, `drag_linear`,
      `drag_quadratic` are used; `alpha` is not: on the reference every link is
      exactly at its length).
    - `internal_force`, `pretension`, `drone_yaw`: as for `FlatnessMap`.
    - `bead_force`: optional `BeadForce`, a known extra force on the beads.
    - `iterations`: fixed-point iterations for `bead_force` (≥ 1; static).

    Methods of time `t` (s): `sample(t) -> ChainSample`, `drone_reference(t) ->
    DroneReference`, `state(t) -> SystemState` (with the beads). Jittable and
    vmappable over `t`; use `udeslung.control.SampledReference.tabulate` to tabulate
    `drone_reference` for a controller (with `cable_weight_feedforward=False`: the
    reference's thrust already carries the cable's weight and inertia).
    """

    params: SystemParams
    trajectory: AbstractTrajectory
    cable: RigidChainCable
    internal_force: str = eqx.field(static=True)
    pretension: Float[Array, ""]
    drone_yaw: Float[Array, " n"]
    bead_force: BeadForce | None
    iterations: int = eqx.field(static=True)

    def __init__(self, params: SystemParams, trajectory: AbstractTrajectory, cable: RigidChainCable,
                 internal_force: str = "min-norm", pretension=0.0, drone_yaw=0.0,
                 bead_force: BeadForce | None = None, iterations: int = 3):
        if not isinstance(cable, RigidChainCable):
            raise ConfigError("ChainFlatnessMap.cable: expected a RigidChainCable, got "
                              f"{type(cable).__name__}")
        q = _concrete(jnp.asarray(cable.drag_quadratic))
        if q is not None and q != 0:
            raise ConfigError(f"ChainFlatnessMap.cable.drag_quadratic: expected 0 (a drag |v| v is not "
                              f"smooth where a bead is at rest), got {q}; use drag_linear")
        if isinstance(iterations, bool) or not isinstance(iterations, int | np.integer) or iterations < 1:
            raise ConfigError(f"ChainFlatnessMap.iterations: expected an integer >= 1, got {iterations!r}")
        fm = FlatnessMap(params, trajectory, internal_force, pretension=pretension, drone_yaw=drone_yaw)
        self.params = fm.params
        self.trajectory = fm.trajectory
        self.cable = cable
        self.internal_force = fm.internal_force
        self.pretension = fm.pretension
        self.drone_yaw = fm.drone_yaw
        self.bead_force = bead_force
        self.iterations = int(iterations)

    @property
    def order(self) -> int:
        """Order of the load derivatives the map uses: 6 + 2N, and 5 + 4N with a
        `bead_force` (evaluated on every node, the drone's included, whose series is
        2N orders shorter than the load's; `_drone_terms`)."""
        return _drone_terms(self) + 2 * self.cable.beads + 1

    def sample(self, t) -> ChainSample:
        """Every quantity at time `t` (s); see `ChainSample`. Jitted; `t` traced."""
        return _sample_jit(self, jnp.asarray(t, dtype=float))

    def drone_reference(self, t) -> DroneReference:
        """The `DroneReference` of every drone at time `t` (s)."""
        return self._sample(t).drones

    def state(self, t) -> SystemState:
        """The `SystemState` on the reference at time `t` (s), beads included."""
        s = self.sample(t)
        d = s.drones
        drones = BodyState(pos=d.pos, vel=d.vel, quat=rot_to_quat(d.rot), omega=d.omega)
        return SystemState(drones=drones, load=s.load, cable=s.beads)

    def _sample(self, t) -> ChainSample:
        t = jnp.asarray(t, dtype=float)
        k = self.order
        xs = jnp.stack(_jet(self.trajectory.position, t, k))
        rs = self.trajectory.rot_series(t, k)
        return _chain_from_series(self, xs, rs)


@eqx.filter_jit
def _sample_jit(cm: ChainFlatnessMap, t) -> ChainSample:
    return cm._sample(t)


# Series arithmetic. A quantity is carried as its derivatives at one time, stacked on a
# leading axis: `q[k] = q⁽ᵏ⁾(t)`. Products use the Leibniz rule as one contraction with
# a constant tensor (`_leibniz`), and powers a recurrence, so the compiled program grows
# linearly with the order, where Taylor-mode autodiff of the whole chain grows with its
# square (and compiles for minutes at 8 beads).

def _mul(spec: str, f, g):
    """Derivatives of the bilinear product `einsum(spec, f, g)` (spec without the
    derivative axis; letters other than `k`, `i`, `j`), to the shorter order."""
    k = min(f.shape[0], g.shape[0])
    lhs, out = spec.split("->")
    a, b = lhs.split(",")
    return jnp.einsum(f"kij,i{a},j{b}->k{out}", jnp.asarray(_leibniz(k - 1)), f[:k], g[:k])


def _power(s, exponent: float):
    """Derivatives of `s ** exponent` (s > 0, any shape after the derivative axis), from
    `s y' = p s' y` differentiated k times."""
    k = s.shape[0]
    y = [s[0] ** exponent]
    for m in range(k - 1):  # y⁽ᵐ⁺¹⁾
        c = np.array([math.comb(m, j) for j in range(m + 1)], dtype=float)
        lead = (slice(None),) + (None,) * (s.ndim - 1)
        ys = jnp.stack(y[::-1])  # y⁽ᵐ⁾ … y⁽⁰⁾
        term = exponent * jnp.sum(c[lead] * s[1:m + 2] * ys, axis=0)
        if m > 0:
            term = term - jnp.sum(c[1:][lead] * s[1:m + 1] * ys[:-1], axis=0)
        y.append(term / s[0])
    return jnp.stack(y)


def _unit_step(x, h, length):
    """Derivatives of the node below `x` along `−h`: `x − l h / |h|` ((K, n, 3) each;
    `length` (n,) m)."""
    inv = _power(_mul("na,na->n", h, h), -0.5)
    return x[:inv.shape[0]] - length[None, :, None] * _mul("n,na->na", inv, h)


def _chain_from_series(cm: ChainFlatnessMap, xs, rs) -> ChainSample:
    p, cable = cm.params, cm.cable
    nb = cable.beads
    base = _drone_terms(cm)
    rest = segment_rest(p.cable_length, nb)  # (n, N + 1), drone end first
    m_g, m_i = cable.bead_mass(p)
    pinv = jnp.linalg.pinv(wrench_map(p.attach))
    pre = cm.pretension if cm.internal_force == "pretension" else jnp.zeros_like(cm.pretension)

    # the load: cable forces F_i = R_L μ_i (world) and attachment points, to order K = 4 + 2N
    k = xs.shape[0] - 1
    r, rd, rdd = rs[:k - 1], rs[1:k], rs[2:k + 1]
    rt = jnp.swapaxes(r, -1, -2)
    w = vee(_mul("ab,bc->ac", rt, rd))  # Ω_L (body)
    wd = vee(_mul("ab,bc->ac", rt, rdd))  # Ω̇_L (body)
    lin = p.load_mass * (xs[2:k + 1] + p.g * jnp.asarray(_unit(k - 1))[:, None] * E3[None]) \
        + p.load_drag * xs[1:k]
    force = _mul("ba,b->a", r, lin)  # R_Lᵀ(m(a + g e₃) + c v)
    jw = jnp.einsum("ab,kb->ka", p.load_inertia, w)
    moment = jnp.einsum("ab,kb->ka", p.load_inertia, wd) + _cross(w, jw)
    mu = jnp.einsum("cw,kw->kc", pinv, jnp.concatenate([force, moment], axis=-1)).reshape(k - 1, p.n, 3)
    mu = mu + pre * jnp.asarray(_unit(k - 1))[:, None, None] * internal_force_pattern(p.attach)[None]
    f_load = _mul("ab,nb->na", r, mu)  # (K+1, n, 3) world
    attach = xs[:k - 1, None, :] + jnp.einsum("kab,nb->kna", r, p.attach)

    grav = -(m_g * p.g)[:, None] * E3[None, :]

    def chain(extra):
        """Derivatives of every node (drone first) and of h_j, given the extra bead
        forces `extra[b]` ((K', n, 3) each, or None)."""
        h = [None] * (nb + 1)
        x = [None] * (nb + 2)
        x[nb + 1] = attach
        h[nb] = -f_load
        for b in range(nb, 0, -1):  # node b = bead b, from the load up
            x[b] = _unit_step(x[b + 1], h[b], rest[:, b])
            size = base + 2 * (b - 1)  # the terms node b − 1 needs
            acc = x[b][2:size + 2]
            q = -(cable.drag_linear / nb) * x[b][1:size + 1]
            q = q.at[0].add(grav)
            hb = h[b][:size] + q - m_i[None, :, None] * acc
            if extra is not None:  # its terms past the drone's order are not known: taken as 0
                e = extra[b - 1][:size]
                hb = hb + jnp.concatenate([e, jnp.zeros((size - e.shape[0],) + e.shape[1:], e.dtype)])
            h[b - 1] = hb
        x[0] = _unit_step(x[1], h[0], rest[:, 0])
        return x, h

    x, h = chain(None)
    residual = jnp.zeros(())
    if cm.bead_force is not None:
        for _ in range(cm.iterations):
            previous = h[0][0]
            x, h = chain(_bead_force_series(cm, x, xs, rs))
        residual = jnp.max(jnp.linalg.norm(h[0][0] - previous, axis=-1))

    xd, h0 = x[0], h[0]
    drones = quadrotor_reference(p, cm.drone_yaw, tuple(xd[:5]), tuple(h0[:3]))
    beads = LumpedCableState(pos=jnp.stack([x[b][0] for b in range(1, nb + 1)], axis=1),
                             vel=jnp.stack([x[b][1] for b in range(1, nb + 1)], axis=1))
    rl = rs[0]
    load = BodyState(pos=xs[0], vel=xs[1], quat=rot_to_quat(rl), omega=vee(rl.T @ rs[1]))
    segment = jnp.stack([jnp.linalg.norm(h[j][0], axis=-1) for j in range(nb + 1)], axis=1)
    return ChainSample(drones=drones, beads=beads, load=load, on_drone=h0[0], on_load=f_load[0],
                       segment=segment, residual=residual)


def _drone_terms(cm: ChainFlatnessMap) -> int:
    """Derivatives of the drone's position the map computes (orders 0 … k − 1): 5 for
    the references (to the snap), and 4 + 2N with a `bead_force`, whose value on bead
    N must be known to order 2 + 2N (`_chain_from_series`), from the positions and
    velocities of every node."""
    return 5 if cm.bead_force is None else max(5, 4 + 2 * cm.cable.beads)


def _unit(k):
    """Derivatives of the constant 1: (k,) [1, 0, …]."""
    return np.eye(1, k)[0]


def _cross(a, b):
    """Derivatives of `a × b` ((K, …, 3) each)."""
    eps = np.zeros((3, 3, 3))
    eps[0, 1, 2] = eps[1, 2, 0] = eps[2, 0, 1] = 1.0
    eps[0, 2, 1] = eps[2, 1, 0] = eps[1, 0, 2] = -1.0
    return jnp.einsum("abc,k...bc->k...a", eps, _mul("...b,...c->...bc", a, b))


def _bead_force_series(cm: ChainFlatnessMap, x, xs, rs):
    """Derivative lists, per bead, of `cm.bead_force` along the chain of the previous
    iterate: `[(n, 3) …]` for beads 1 … N (node indices)."""
    nb = cm.cable.beads
    k = min(len(x[b]) for b in range(nb + 2)) - 1  # shortest list: the drone's
    x = [q[:k + 1] for q in x]

    x = [list(q) for q in x]
    xs, rs = list(xs), list(rs)

    branch = quat_branch(rs[0])  # constant near t: the quaternion is smooth in R_L

    def force(*args):
        pos, vel = args[:nb + 2], args[nb + 2:2 * nb + 4]
        lx, lv, r, rd = args[2 * nb + 4:]
        quat = rot_to_quat_branch(r, branch)
        load = BodyState(pos=lx, vel=lv, quat=quat, omega=vee(r.T @ rd))
        drones = BodyState(pos=pos[0], vel=vel[0], quat=jnp.broadcast_to(quat, (cm.params.n, 4)),
                           omega=jnp.zeros_like(pos[0]))
        beads = LumpedCableState(pos=jnp.stack(pos[1:nb + 1], axis=1), vel=jnp.stack(vel[1:nb + 1], axis=1))
        return cm.bead_force(SystemState(drones=drones, load=load, cable=beads))

    series = ([s[:k] for s in x] + [s[1:k + 1] for s in x]
              + [xs[:k], xs[1:k + 1], rs[:k], rs[1:k + 1]])
    f = _lift1(force, *series)  # list of (n, N, 3)
    f = jnp.stack(f)
    return [f[:, :, b] for b in range(nb)]


def _lift1(fn, *series):
    """Derivatives of `fn(*q)` (one array output) from the derivative lists of its
    arguments, truncated to the shortest, by Taylor-mode autodiff."""
    k = min(len(s) for s in series)
    primals = tuple(s[0] for s in series)
    if k == 1:
        return [fn(*primals)]
    p, ts = jet.jet(fn, primals, tuple(tuple(s[1:k]) for s in series))
    return [p, *ts]
