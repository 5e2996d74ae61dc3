"""Cables with mass that do not stretch: a chain of beads joined by rigid links.

Cable i is the same chain of nodes as `LumpedCable`'s (drone i = node 0, N beads,
attachment point ρ_i = node N + 1, midpoint stations, segment rest lengths l_j from
`segment_rest`), but every segment is an inextensible link: the holonomic constraints

    φ_j = ½ (|x_{j+1} − x_j|² − l_j²) = 0,        j = 0 … N

hold, and the segment forces f_j (N, along u_j = unit(x_{j+1} − x_j), positive when
pulling) are their Lagrange multipliers. At every evaluation the n(N + 1) × n(N + 1)
linear system

    φ̈_j + 2α φ̇_j + α² φ_j = 0          (Baumgarte stabilisation, rate α in 1/s)

is solved exactly for all f_j together (the chains couple through the load), as
`RigidCable` does for massless cables, and through the same structure: each chain's
links couple only to their neighbours (a tridiagonal block) and the chains' last links
to each other through the load's six degrees of freedom (rank 6), so the solve is
O(n N), two tridiagonal solves per chain and one 6×6 solve (`docs/cables.md`). Bead b
then moves by

    m_b ẍ_b = f_b u_b − f_{b−1} u_{b−1} − m_b g e₃ − (c_lin v_b + c_quad |v_b| v_b)/N

(world frame, the same law as `LumpedCable` without the axial springs; c_lin, c_quad the
whole cable's drag split over the N beads), the force on
the drone is `f_0 u_0` and the force on the load `−f_N u_N`; they differ by the
cable's weight and the rate of change of its momentum.

Why: the axial modes of a real cable are hundreds of times faster than its swing
(pendulum) modes; a spring chain must resolve them (RK4 at ~1 ms for the seed preset,
or an inertia floor), while the link chain keeps the cable's mass, sag and swing and
integrates with the rigid bodies' step (10 ms). It is the physics prior of the UDE's
`physics="chain"` hybrid (`udeslung.ude.models`). Limits: the links never stretch
and never go slack — negative f_j (a link would have to push) is returned as such,
as by `RigidCable`.

**Initial cable state** (`start`): `"straight"` puts the beads on the straight line
drone → attachment point; `"static"` on the chain's own static shape between the two
ends (`static_links`: the discrete chain's equilibrium under gravity, links at their
lengths), which is where a heavy cable hangs when the bodies move slowly. Where a
record carries the cable's shape, `state_from_nodes` resamples it to the beads.

Frames: bead positions and velocities are in the **world** frame (m, m/s); the state
is a `LumpedCableState`.
"""

from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp

from ..errors import ConfigError
from ..system.kinematics import (
    Wrenches,
    add_cable_forces,
    attachment_acceleration,
    attachment_points,
    body_accelerations,
)
from ..system.params import SystemParams
from ..system.state import BodyState, SystemState
from ._base import AbstractCableModel, CableForces, Correction
from .lumped import (
    LumpedCableState,
    bead_loads,
    bead_mass,
    check_chain_fields,
    segment_rest,
    straight_chain,
)
from .rigid import through_load

__all__ = ["ChainSolution", "RigidChainCable", "STARTS", "resample_nodes", "static_chain_state",
           "static_links"]

STARTS = ("straight", "static")


class ChainSolution(eqx.Module):
    """The solved link forces and what follows from them (world frame).

    - `segment` (n, N + 1): link force f_j, N (index 0 at the drone; negative = push).
    - `on_drone`, `on_load` (n, 3): the chain's force on drone i and on the load at ρ_i.
    - `bead_acc` (n, N, 3): bead accelerations, m/s².
    """

    segment: jax.Array
    on_drone: jax.Array
    on_load: jax.Array
    bead_acc: jax.Array


class RigidChainCable(AbstractCableModel):
    """Cables with mass, sag and swing, but no stretch: N beads on rigid links
    (module docstring).

    **Fields:**

    - `beads`: N ≥ 1 beads per cable (static).
    - `alpha`: > 0 1/s, Baumgarte rate of the link constraints.
    - `drag_linear`: ≥ 0 N s/m, `drag_quadratic`: ≥ 0 N s²/m², drag of a whole cable,
      split equally over its beads (as `LumpedCable`).
    - `min_bead_mass`: > 0 kg, floor of each bead's inertia (a massless bead would
      make the constraint system singular; gravity uses the true bead mass).

    `CableForces.tension` is the drone-end link force f_0.
    """

    beads: int = eqx.field(static=True, default=2)
    alpha: float = 10.0
    drag_linear: float = 0.0
    drag_quadratic: float = 0.0
    min_bead_mass: float = 1e-3
    start: str = eqx.field(static=True, default="straight")

    def __check_init__(self):
        check_chain_fields(self, extra=(("alpha", lambda v: v > 0, "> 0 1/s"),))
        if self.start not in STARTS:
            raise ConfigError(f"RigidChainCable.start: expected one of {STARTS}, got {self.start!r}")

    def segment_rest(self, params: SystemParams):
        """Link lengths (n, N + 1) m, drone end first."""
        return segment_rest(params.cable_length, self.beads)

    def bead_mass(self, params: SystemParams):
        """`(gravity mass, inertial mass)` of each bead, (n,) kg each."""
        return bead_mass(params, self.beads, self.min_bead_mass)

    def init_state(self, params: SystemParams, drones: BodyState, load: BodyState) -> LumpedCableState:
        """Beads on the straight line drone → attachment point (`straight_chain`,
        `start="straight"`) or on the chain's static shape between them
        (`static_chain_state`, `start="static"`); velocities interpolated linearly
        between the two ends along the cable."""
        if self.start == "static":
            return static_chain_state(params, drones, load, self.beads, self.bead_mass(params)[0])
        return straight_chain(params, drones, load, self.beads)

    def state_from_nodes(self, params: SystemParams, drones: BodyState, load: BodyState, node_pos,
                         node_vel) -> LumpedCableState:
        """The beads on a measured cable shape: `node_pos`, `node_vel` (n, K, 3) m, m/s,
        world, K interior nodes equally spaced along the cable (node k at arc length
        k/(K+1)·L from the drone, the dataset format's `cable_pos`/`cable_vel`),
        resampled to the beads' stations by linear interpolation along the arc
        (`resample_nodes`)."""
        return resample_nodes(params, drones, load, node_pos, node_vel, self.beads)

    def link_residual(self, state: SystemState, params: SystemParams, ext: Wrenches, f):
        """Stabilised link-constraint accelerations `φ̈_j + 2α φ̇_j + α² φ_j` (n, N + 1)
        m²/s² for trial link forces `f` (n, N + 1) N under the non-cable wrenches `ext`.
        Affine in `f`; `solve` solves it for zero."""
        ch = _chain(self, state, params)
        return _residual(ch, self.alpha, params, state, ext, f)

    def solve(self, state: SystemState, params: SystemParams, ext: Wrenches,
              bead_forces=None) -> ChainSolution:
        """Link forces of every chain under the non-cable wrenches `ext`, in O(n N)
        (`_solve_links`); `bead_forces` (n, N, 3) N world: extra known forces on the
        beads (a learned correction), or None."""
        ch = _chain(self, state, params, bead_forces)
        r0 = _residual(ch, self.alpha, params, state, ext, jnp.zeros_like(ch.rest))
        f = _solve_links(params, state.load, ch, r0 / ch.length)
        on_drone, _, on_load = _forces(ch, f)
        _, bead_acc, _ = _accelerations(ch, params, state, ext, f)
        return ChainSolution(segment=f, on_drone=on_drone, on_load=on_load, bead_acc=bead_acc)

    def __call__(self, t, state, params, ext) -> CableForces:
        return self._forces(state, params, ext, None)

    def _forces(self, state, params, ext, bead_forces) -> CableForces:
        sol = (self.solve(state, params, ext) if bead_forces is None
               else self.solve(state, params, ext, bead_forces=bead_forces))
        return CableForces(on_drone=sol.on_drone, on_load=sol.on_load, tension=sol.segment[:, 0],
                           state_dot=LumpedCableState(pos=state.cable.vel, vel=sol.bead_acc))

    def corrected(self, t, state, params, ext, correction: Correction) -> CableForces:
        """`AbstractCableModel.corrected`, and `correction.on_beads` (n, N, 3) N world
        acting on the beads while the link forces are solved (a learned force on the
        cable's own dynamics: drag, stiffness, the waves a few beads cannot hold)."""
        if correction.on_beads is None:
            return super().corrected(t, state, params, ext, correction)
        ext_c = add_cable_forces(params, state.load, ext, correction.on_drone, correction.on_load)
        cf = self._forces(state, params, ext_c, correction.on_beads)
        c = correction
        return CableForces(on_drone=cf.on_drone + c.on_drone, on_load=cf.on_load + c.on_load,
                           tension=cf.tension, state_dot=cf.state_dot)

    def kinetic_energy(self, params: SystemParams, state: SystemState):
        """Σ ½ m v² of the beads (inertial mass), J."""
        _, m_i = self.bead_mass(params)
        return 0.5 * jnp.sum(m_i[:, None] * jnp.sum(state.cable.vel**2, axis=-1))

    def potential_energy(self, params: SystemParams, state: SystemState):
        """Gravity energy of the beads, J (the links store none)."""
        m_g, _ = self.bead_mass(params)
        return params.g * jnp.sum(m_g[:, None] * state.cable.pos[..., 2])


class _Chain(NamedTuple):
    """Geometry of every chain at one state (world frame; node 0 the drone, node N + 1
    the attachment point): link vectors `d` and their rates `dv` (n, N+1, 3), lengths
    (n, N+1), unit vectors `u`, rest lengths, `phi`, `phid`, node masses `mu` (n, N+1:
    drone, then the beads' inertial masses) and the beads' non-link forces (n, N, 3)."""

    d: jax.Array
    dv: jax.Array
    length: jax.Array
    u: jax.Array
    rest: jax.Array
    phi: jax.Array
    phid: jax.Array
    mu: jax.Array
    loads: jax.Array


def _chain(cable: RigidChainCable, state: SystemState, params: SystemParams, bead_forces=None) -> _Chain:
    drones, load, beads = state.drones, state.load, state.cable
    p, pdot = attachment_points(params, load)
    x = jnp.concatenate([drones.pos[:, None], beads.pos, p[:, None]], axis=1)  # (n, N+2, 3)
    v = jnp.concatenate([drones.vel[:, None], beads.vel, pdot[:, None]], axis=1)
    d = x[:, 1:] - x[:, :-1]  # (n, N+1, 3)
    dv = v[:, 1:] - v[:, :-1]
    length = jnp.sqrt(jnp.sum(d * d, axis=-1))
    rest = cable.segment_rest(params)
    m_g, m_i = cable.bead_mass(params)
    loads = bead_loads(params, beads, m_g, cable.drag_linear / cable.beads,
                       cable.drag_quadratic / cable.beads)
    if bead_forces is not None:
        loads = loads + bead_forces
    mu = jnp.concatenate([params.drone_mass[:, None],
                          jnp.broadcast_to(m_i[:, None], (m_i.shape[0], cable.beads))], axis=1)
    return _Chain(d=d, dv=dv, length=length, u=d / length[..., None], rest=rest,
                  phi=0.5 * (length**2 - rest**2), phid=jnp.sum(d * dv, axis=-1), mu=mu, loads=loads)


def _forces(ch: _Chain, f):
    """(on drone (n,3), on beads (n,N,3), on load at ρ_i (n,3)) of link forces f (n, N+1)."""
    seg = f[..., None] * ch.u  # on node j from link j, towards node j + 1
    zero = jnp.zeros_like(seg[:, :1])
    node = jnp.concatenate([seg, zero], axis=1) - jnp.concatenate([zero, seg], axis=1)
    return node[:, 0], node[:, 1:-1], node[:, -1]


def _accelerations(ch: _Chain, params, state, ext, f):
    """(drone (n,3), beads (n,N,3), attachment points (n,3)) accelerations, world."""
    on_drone, on_beads, on_load = _forces(ch, f)
    w = add_cable_forces(params, state.load, ext, on_drone, on_load)
    acc = body_accelerations(params, state.drones, state.load, w)
    pdd = attachment_acceleration(params, state.load, acc.load_acc, acc.load_alpha)
    bead_acc = (on_beads + ch.loads) / ch.mu[:, 1:, None]
    return acc.drone_acc, bead_acc, pdd


def _residual(ch: _Chain, alpha, params, state, ext, f):
    a_d, a_b, a_p = _accelerations(ch, params, state, ext, f)
    a = jnp.concatenate([a_d[:, None], a_b, a_p[:, None]], axis=1)
    phidd = jnp.sum(ch.d * (a[:, 1:] - a[:, :-1]), axis=-1) + jnp.sum(ch.dv * ch.dv, axis=-1)
    return phidd + 2 * alpha * ch.phid + alpha**2 * ch.phi


def _solve_links(params, load, ch: _Chain, b):
    """f (n, N+1) from `(P + E Gᵀ M⁻¹ G Eᵀ) f = b` (`docs/cables.md`).

    `P` is block diagonal, one symmetric positive definite tridiagonal block per chain
    (its nodes' masses: diagonal `1/μ_j + 1/μ_{j+1}`, `1/μ_N` for the last link;
    off-diagonal `−u_j·u_{j+1}/μ_{j+1}`); the last links couple through the load
    (`G`, `M` as in `rigid.through_load`). Woodbury: two tridiagonal solves per chain
    (`b_i` and the last unit vector), then one 6×6 solve.
    """
    inv = 1.0 / ch.mu
    diag = inv + jnp.concatenate([inv[:, 1:], jnp.zeros_like(inv[:, :1])], axis=1)
    off = -jnp.sum(ch.u[:, :-1] * ch.u[:, 1:], axis=-1) * inv[:, 1:]
    last = jnp.zeros_like(b).at[:, -1].set(1.0)
    x = _tridiagonal_spd(diag, off, jnp.stack([b, last], axis=-1))  # (n, N+1, 2)
    base, w = x[..., 0], x[..., 1]
    gz = through_load(params, load, ch.u[:, -1], w[:, -1], base[:, -1])
    return base - w * gz[:, None]


def _tridiagonal_spd(diag, off, rhs):
    """x (b, K, r) from symmetric positive definite tridiagonal systems, `diag` (b, K),
    `off` (b, K − 1), `rhs` (b, K, r): the Thomas algorithm (stable without pivoting for
    SPD matrices), unrolled over the K links, elementwise over the rest."""
    k = diag.shape[1]
    cp, dp = [], []
    for j in range(k):
        denom = diag[:, j] if j == 0 else diag[:, j] - off[:, j - 1] * cp[j - 1]
        if j < k - 1:
            cp.append(off[:, j] / denom)
        prev = 0.0 if j == 0 else off[:, j - 1, None] * dp[j - 1]
        dp.append((rhs[:, j] - prev) / denom[:, None])
    x = [dp[-1]]
    for j in range(k - 2, -1, -1):
        x.append(dp[j] - cp[j][:, None] * x[-1])
    return jnp.stack(x[::-1], axis=1)


def _stations(beads: int, dtype=float):
    """Arc-length fractions (N,) of the beads' midpoint stations, (b + ½)/N."""
    return (jnp.arange(beads, dtype=dtype) + 0.5) / beads


def static_links(a, b, rest, bead_weight, *, iterations: int = 40):
    """Static shape of one chain of rigid links hung between fixed points under gravity.

    `a`, `b` (3,) m, world (z up): the chain's ends (drone, attachment point); `rest`
    (N + 1,) m the link lengths, drone end first; `bead_weight` (N,) N the beads'
    weights. At equilibrium the link forces t_j (force of link j on node j, towards
    node j + 1) satisfy t_j = t_0 + Σ_{b ≤ j} w_b e₃ and lie in the vertical plane
    through a and b: t_0 = H e_h + V_0 e₃. The two unknowns (H > 0, V_0) solve
    Σ_j l_j t_j / |t_j| = b − a (a damped Newton iteration on (log H, V_0)).

    Returns `(bead positions (N, 3), t (N + 1, 3) N, ok)`; `ok` is False where no
    such shape exists or the iteration did not converge (the chord |b − a| at or
    beyond the cable's length, or the ends on one vertical line), and the caller
    should then use the straight line. Traceable; elementwise under `vmap`.
    """
    d = b - a
    span = jnp.sqrt(d[0] ** 2 + d[1] ** 2)
    safe_span = jnp.maximum(span, 1e-12)
    e_h = jnp.stack([d[0] / safe_span, d[1] / safe_span, 0.0 * d[0]])
    dz = d[2]
    cum = jnp.concatenate([jnp.zeros(1, dtype=d.dtype), jnp.cumsum(bead_weight)])  # (N + 1,)
    weight = jnp.maximum(cum[-1], 1e-12)
    length = jnp.sum(rest)

    def residual(y):
        h = jnp.exp(y[0])
        v = y[1] * weight + cum
        norm = jnp.sqrt(h**2 + v**2)
        return jnp.stack([jnp.sum(rest * h / norm) - span, jnp.sum(rest * v / norm) - dz]) / length

    chord = jnp.sqrt(span**2 + dz**2)
    y0 = jnp.stack([jnp.log(weight * jnp.maximum(span, 1e-3 * length) / jnp.maximum(chord, 1e-9)),
                    dz / jnp.maximum(chord, 1e-9) - 0.5])

    def step(_, y):
        r = residual(y)
        dy = jnp.linalg.solve(jax.jacfwd(residual)(y), -r)
        scale = jnp.minimum(1.0, 0.5 / jnp.maximum(jnp.max(jnp.abs(dy)), 1e-300))
        return y + scale * dy

    y = jax.lax.fori_loop(0, iterations, step, y0)
    ok = (jnp.all(jnp.isfinite(y)) & (jnp.max(jnp.abs(residual(y))) < 1e-9) & (span > 1e-6 * length)
          & (chord < length))
    h = jnp.exp(y[0])
    v = y[1] * weight + cum
    t = h * e_h[None, :] + v[:, None] * jnp.array([[0.0, 0.0, 1.0]])
    u = t / jnp.linalg.norm(t, axis=-1, keepdims=True)
    nodes = a[None, :] + jnp.cumsum(rest[:, None] * u, axis=0)  # node j + 1 at the end of link j
    return nodes[:-1], t, ok


def _interpolated_velocity(drones: BodyState, pdot, beads: int):
    s = _stations(beads, pdot.dtype)[None, :, None]
    return drones.vel[:, None, :] + s * (pdot - drones.vel)[:, None, :]


def static_chain_state(params: SystemParams, drones: BodyState, load: BodyState, beads: int,
                       bead_gravity_mass) -> LumpedCableState:
    """Every cable's N = `beads` beads on its static shape (`static_links`) between
    drone i and attachment point ρ_i (world frame), with the rest lengths of
    `segment_rest` and bead weights `bead_gravity_mass` (n,) kg · g; the straight line
    where no static shape exists. Velocities interpolated linearly between the two
    ends. Traceable."""
    p, pdot = attachment_points(params, load)
    rest = segment_rest(params.cable_length, beads)
    w = jnp.broadcast_to((bead_gravity_mass * params.g)[:, None], (p.shape[0], beads))
    pos, _, ok = jax.vmap(static_links)(drones.pos, p, rest, w)
    straight = straight_chain(params, drones, load, beads)
    pos = jnp.where(ok[:, None, None], pos, straight.pos)
    return LumpedCableState(pos=pos, vel=_interpolated_velocity(drones, pdot, beads))


def resample_nodes(params: SystemParams, drones: BodyState, load: BodyState, node_pos, node_vel,
                   beads: int) -> LumpedCableState:
    """N = `beads` beads at their stations (b + ½)/N on a measured cable shape:
    `node_pos`, `node_vel` (n, K, 3) m, m/s, world, the K interior nodes at arc
    fractions k/(K + 1), between drone i (fraction 0) and attachment point ρ_i
    (fraction 1). Linear interpolation along the arc, per coordinate. Traceable."""
    p, pdot = attachment_points(params, load)
    k = node_pos.shape[1]
    frac = jnp.arange(k + 2, dtype=p.dtype) / (k + 1)
    s = _stations(beads, p.dtype)
    poly = lambda ends0, nodes, ends1: jnp.concatenate([ends0[:, None], nodes, ends1[:, None]], axis=1)
    interp = jax.vmap(jax.vmap(lambda y: jnp.interp(s, frac, y), in_axes=-1, out_axes=-1))
    return LumpedCableState(pos=interp(poly(drones.pos, node_pos, p)),
                            vel=interp(poly(drones.vel, node_vel, pdot)))
