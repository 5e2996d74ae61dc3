"""Cables with mass: a lumped-mass (bead) chain per cable.

Cable i is a chain of N point masses ("beads") joined by N + 1 tension-only
spring–dampers, from drone i's centre of mass (node 0) to the load's attachment point
ρ_i (node N + 1):

    nodes      x_0 = drone i,  x_1 … x_N = beads,  x_{N+1} = attachment point (world)
    segment j  joins x_j → x_{j+1},  rest length l_j = l_i / N inside, l_i / (2N) at the ends
    force      f_j = max(0, k_j s_j + c_j ṡ_j) while s_j = |x_{j+1} − x_j| − l_j > 0, else 0
               k_j = EA_i / l_j (N/m),  c_j = C_i / l_j (N s/m)   (axial force = EA ε + C ε̇)
    bead b     m_b ẍ_b = f_b u_b − f_{b−1} u_{b−1} − m_b g e₃ − (c_lin v_b + c_quad |v_b| v_b)/N

with u_j the unit vector along segment j, m_b = m_c,i / N (`SystemParams.cable_mass`
split over the beads) and c_lin, c_quad the whole cable's drag (`drag_linear`,
`drag_quadratic`), also split over the beads. Each bead sits at the middle of the cable element whose mass it
carries (unstretched arclength (b − ½) l_i / N from the drone, b = 1 … N): this
midpoint rule makes static end forces converge as 1/N² to the continuous cable's
(equal segments l_i/(N+1) would converge only as 1/N). The force on the drone is the
drone-end segment's `f_0 u_0`, the force on the load the load-end segment's `−f_N u_N`:
the two differ by the cable's
weight and the rate of change of its momentum. Slack happens by itself (f_j = 0).

Frames: bead positions and velocities are in the **world** frame (m, m/s).

Stiffness: the fastest axial mode has ω ≈ 2 √(k / m_b) and, with damping, a real
eigenvalue ≈ −4 c / m_b; explicit solvers need a step below ≈ 2.8 / |λ|. A cable
with zero mass would have infinitely fast modes, so the **inertia** of each bead is
floored at `min_bead_mass` (gravity always uses the true m_b). See `docs/cables.md`
for the solver choice.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError, SolverError
from ..system.kinematics import attachment_points
from ..system.params import SystemParams, _concrete
from ..system.state import BodyState, SystemState
from ._base import AbstractCableModel, CableForces
from ._spring import axial_force
from ._spring import tension_only as tension_only_force

_E3 = np.array([0.0, 0.0, 1.0])  # world z (up); NumPy, so that importing starts no JAX backend


def segment_rest(cable_length, beads: int):
    """Rest lengths (n, N + 1) m of the segments of cables of length `cable_length`
    (n,): l/(2N) at both ends, l/N between beads (they sum to l)."""
    inner = jnp.ones(beads + 1, dtype=float).at[0].set(0.5).at[-1].set(0.5)
    return cable_length[:, None] * (inner / beads)[None, :]


class LumpedCableState(eqx.Module):
    """Bead states of all n cables: `pos`, `vel` (n, N, 3), world frame (m, m/s).

    Bead 0 is next to the drone, bead N − 1 next to the load."""

    pos: Float[Array, "n N 3"]
    vel: Float[Array, "n N 3"]


CHAIN_FIELDS = (("drag_linear", lambda v: v >= 0, ">= 0 N s/m"),
                ("drag_quadratic", lambda v: v >= 0, ">= 0 N s^2/m^2"),
                ("min_bead_mass", lambda v: v > 0, "> 0 kg"))


def check_chain_fields(cable, extra=()) -> None:
    """Validate a bead-chain cable model's fields: `beads` an integer ≥ 1 (a bool is
    not one), and each `(name, ok, allowed)` of `CHAIN_FIELDS + extra` a finite scalar
    satisfying `ok` (skipped while traced). Errors name `ClassName.field` and the allowed range."""
    cls = type(cable).__name__
    b = cable.beads
    if isinstance(b, bool) or not isinstance(b, int | np.integer) or b < 1:
        raise ConfigError(f"{cls}.beads: must be an integer >= 1, got {b!r}")
    for name, ok, allowed in tuple(extra) + CHAIN_FIELDS:
        x = getattr(cable, name)
        v = _concrete(x)
        if v is None:
            continue
        numeric = v.dtype.kind in "biuf"  # not a string, None, ...
        if not (numeric and v.shape == () and np.isfinite(v) and ok(v)):
            got = v if numeric else repr(x)
            msg = f"{cls}.{name}: must be a finite scalar {allowed}, got {got}"
            raise ConfigError(" ".join(msg.split()))  # one line (array reprs)


def straight_chain(params: SystemParams, drones: BodyState, load: BodyState, beads: int) -> LumpedCableState:
    """N = `beads` beads per cable at their midpoint stations (b − ½)/N on the straight
    line from drone i to attachment point i, moving with the velocity interpolated
    linearly between the two ends (world frame). The initial cable state of the
    bead-chain models."""
    p, pdot = attachment_points(params, load)
    s = ((jnp.arange(beads, dtype=p.dtype) + 0.5) / beads)[None, :, None]
    pos = drones.pos[:, None, :] + s * (p - drones.pos)[:, None, :]
    vel = drones.vel[:, None, :] + s * (pdot - drones.vel)[:, None, :]
    return LumpedCableState(pos=pos, vel=vel)


def bead_mass(params: SystemParams, beads: int, min_bead_mass):
    """`(gravity mass, inertial mass)` (n,) kg of each of the N = `beads` beads of every
    cable: `cable_mass / N`, the inertia floored at `min_bead_mass`."""
    m = params.cable_mass / beads
    return m, jnp.maximum(m, min_bead_mass)


def bead_loads(params: SystemParams, beads: LumpedCableState, gravity_mass, drag_linear, drag_quadratic):
    """Gravity and aerodynamic drag on every bead, (n, N, 3) N world:
    `−m_g g e₃ − c_lin v − c_quad |v| v` with per-bead coefficients."""
    v = beads.vel
    speed = jnp.sqrt(jnp.sum(v * v, axis=-1, keepdims=True) + 1e-30)
    grav = -(gravity_mass * params.g)[:, None, None] * _E3[None, None, :]
    return grav - drag_linear * v - drag_quadratic * speed * v


class ChainForces(eqx.Module):
    """Segment forces of the chains (world frame).

    - `on_a` (n, 3): force on the first node (the drone).
    - `on_beads` (n, N, 3): spring–damper force on each bead (no gravity, no drag).
    - `on_b` (n, 3): force on the last node (the load's attachment point).
    - `segment` (n, N + 1): axial force f_j ≥ 0 of each segment, N (index 0 at the drone).
    - `stretch` (n, N + 1): s_j = length − rest length, m.
    """

    on_a: Float[Array, "n 3"]
    on_beads: Float[Array, "n N 3"]
    on_b: Float[Array, "n 3"]
    segment: Float[Array, "n N+1"]
    stretch: Float[Array, "n N+1"]


def chain_forces(a_pos, a_vel, beads: LumpedCableState, b_pos, b_vel, rest, stiffness, damping,
                 tension_only: bool = True) -> ChainForces:
    """Forces of n chains of tension-only spring–dampers between end nodes a and b.

    **Arguments** (world frame): `a_pos`, `a_vel`, `b_pos`, `b_vel` (n, 3) end nodes;
    `beads` the N inner nodes of each chain; `rest` (n, N + 1) m segment rest lengths;
    `stiffness` (n, N + 1) N/m, `damping` (n, N + 1) N s/m. `tension_only=False`
    makes the segments two-sided springs (used by `static_chain`'s Newton solve).
    """
    x = jnp.concatenate([a_pos[:, None, :], beads.pos, b_pos[:, None, :]], axis=1)
    v = jnp.concatenate([a_vel[:, None, :], beads.vel, b_vel[:, None, :]], axis=1)
    d = x[:, 1:] - x[:, :-1]
    dv = v[:, 1:] - v[:, :-1]
    length = jnp.sqrt(jnp.sum(d * d, axis=-1) + 1e-30)
    u = d / length[..., None]
    stretch = length - rest
    rate = jnp.sum(u * dv, axis=-1)
    force = axial_force(stretch, rate, stiffness, damping)
    f = tension_only_force(force, stretch) if tension_only else force
    seg = f[..., None] * u  # on node j from segment j, pointing to node j + 1
    zero = jnp.zeros_like(seg[:, :1])
    node = jnp.concatenate([seg, zero], axis=1) - jnp.concatenate([zero, seg], axis=1)
    return ChainForces(on_a=node[:, 0], on_beads=node[:, 1:-1], on_b=node[:, -1], segment=f,
                       stretch=stretch)


class LumpedCable(AbstractCableModel):
    """Cables with mass, stretch and slack: N beads per cable (module docstring).

    **Fields:**

    - `beads`: N ≥ 1 beads per cable (static).
    - `drag_linear`: ≥ 0, N s/m, linear aerodynamic drag of a whole cable, split
      equally over its beads (`−c v_b`).
    - `drag_quadratic`: ≥ 0, N s²/m², quadratic drag of a whole cable, split over
      the beads (`−c |v_b| v_b`).
    - `min_bead_mass`: > 0 kg, floor of each bead's inertia (regularises light and
      massless cables; gravity uses the true bead mass). Default 1e-3 kg.

    The state (`SystemState.cable`) is a `LumpedCableState`. `CableForces.tension`
    is the drone-end segment force (≥ 0); `|on_load|` is the load-end one.
    """

    beads: int = eqx.field(static=True, default=4)
    drag_linear: float = 0.0
    drag_quadratic: float = 0.0
    min_bead_mass: float = 1e-3

    def __check_init__(self):
        check_chain_fields(self)

    # --- per-cable constants ------------------------------------------------------
    def segment_rest(self, params: SystemParams):
        """Rest lengths (n, N + 1) m of the segments, drone end first."""
        return segment_rest(params.cable_length, self.beads)

    def segment_stiffness(self, params: SystemParams):
        """Axial stiffness k (n, N + 1) N/m and damping c (n, N + 1) N s/m of the segments."""
        rest = self.segment_rest(params)
        return params.cable_ea[:, None] / rest, params.cable_damping[:, None] / rest

    def bead_mass(self, params: SystemParams):
        """`(gravity mass, inertial mass)` of each bead, (n,) kg each."""
        return bead_mass(params, self.beads, self.min_bead_mass)

    # --- state --------------------------------------------------------------------
    def init_state(self, params: SystemParams, drones: BodyState, load: BodyState) -> LumpedCableState:
        """Beads at their midpoint stations on the straight line drone → attachment
        point (`straight_chain`)."""
        return straight_chain(params, drones, load, self.beads)

    def chain(self, params: SystemParams, state: SystemState) -> ChainForces:
        """Segment forces of every cable in `state`."""
        p, pdot = attachment_points(params, state.load)
        k, c = self.segment_stiffness(params)
        return chain_forces(state.drones.pos, state.drones.vel, state.cable, p, pdot,
                            self.segment_rest(params), k, c)

    def bead_accelerations(self, params: SystemParams, beads: LumpedCableState, on_beads):
        """World accelerations (n, N, 3) of the beads under the spring forces
        `on_beads`, gravity and drag."""
        m_g, m_i = self.bead_mass(params)
        loads = bead_loads(params, beads, m_g, self.drag_linear / self.beads,
                           self.drag_quadratic / self.beads)
        return (on_beads + loads) / m_i[:, None, None]

    def __call__(self, t, state, params, ext) -> CableForces:
        cf = self.chain(params, state)
        acc = self.bead_accelerations(params, state.cable, cf.on_beads)
        return CableForces(on_drone=cf.on_a, on_load=cf.on_b, tension=cf.segment[:, 0],
                           state_dot=LumpedCableState(pos=state.cable.vel, vel=acc))

    # --- energy -------------------------------------------------------------------
    def kinetic_energy(self, params: SystemParams, state: SystemState):
        """Σ ½ m v² of the beads (inertial mass), J."""
        _, m_i = self.bead_mass(params)
        return 0.5 * jnp.sum(m_i[:, None] * jnp.sum(state.cable.vel**2, axis=-1))

    def potential_energy(self, params: SystemParams, state: SystemState):
        """Gravity energy of the beads plus elastic energy Σ ½ k s₊² of the segments, J."""
        m_g, _ = self.bead_mass(params)
        grav = params.g * jnp.sum(m_g[:, None] * state.cable.pos[..., 2])
        k, _ = self.segment_stiffness(params)
        s = jnp.maximum(self.chain(params, state).stretch, 0.0)
        return grav + jnp.sum(0.5 * k * s**2)

def static_chain(a, b, length, mass, ea, beads: int, g=9.81, guess=None, iterations: int = 50):
    """Static equilibrium of one bead chain hung between fixed points `a`, `b` (3,) m.

    The same segment law as `LumpedCable` (N = `beads` beads of `mass / N` kg, N + 1
    segments with the rest lengths of `segment_rest` and stiffness `ea / rest`),
    solved for the bead positions by Newton's method on the force balance, from
    `guess` (N, 3) (default: the elastic catenary's points at the bead stations). The
    solve treats the segments as two-sided springs; a solution with every segment
    stretched is then also the tension-only chain's. Returns `(bead positions (N, 3),
    ChainForces)`: `on_a`, `on_b` (1, 3) are the forces the chain applies to the
    supports. Outside `jit`, raises `SolverError` if the force residual stays above
    1e-9 N and `ConfigError` if a segment ends up compressed (the chain would go slack).
    """
    a = jnp.asarray(a, dtype=float)
    b = jnp.asarray(b, dtype=float)
    rest = segment_rest(jnp.asarray([length], dtype=float), beads)
    k = ea / rest
    m_b = mass / beads
    if guess is None:
        s = (jnp.arange(beads, dtype=float) + 0.5) / beads
        if float(jnp.linalg.norm((b - a)[:2])) > 1e-9:
            from .catenary import solve_catenary

            guess = solve_catenary(a, b, length, mass, ea, g).points(s * length)
        else:  # one vertical: the straight line (taut only if |b - a| > length)
            guess = a[None, :] + s[:, None] * (b - a)[None, :]
    zero = jnp.zeros((1, 3))

    def forces(x):
        beads_state = LumpedCableState(pos=x.reshape(1, beads, 3), vel=jnp.zeros((1, beads, 3)))
        return chain_forces(a[None, :], zero, beads_state, b[None, :], zero, rest, k, jnp.zeros_like(k),
                            tension_only=False)

    def residual(x):
        return (forces(x).on_beads[0] - m_b * g * _E3[None, :]).reshape(-1)

    def step(_, x):
        return x - jnp.linalg.solve(jax.jacfwd(residual)(x), residual(x))

    x = jax.lax.fori_loop(0, iterations, step, jnp.asarray(guess, dtype=float).reshape(-1))
    res = jnp.max(jnp.abs(residual(x)))
    f = forces(x)
    if not isinstance(res, jax.core.Tracer):
        if not float(res) < 1e-9:
            raise SolverError("static_chain: Newton iteration did not converge "
                             f"(force residual {float(res):.3g} N)")
        if float(jnp.min(f.stretch)) <= 0:
            raise ConfigError("static_chain: a segment is compressed at equilibrium "
                             "(the chain would go slack)")
    return x.reshape(beads, 3), f
