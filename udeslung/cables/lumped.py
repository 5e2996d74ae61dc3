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

Fixed-step RK4 (`axial_eigenvalues`, `rk4_bead_mass_floor`, `rk4_step_and_floor`):
the axial modes are those of the chains linearised about the hover, drones and load
free (the load's six degrees of freedom couple the cables' load-end segments), so the
half-length, twice-as-stiff end segments and the light load are included. A step h
resolves the chain when every mode's z = λh has |z| ≤ `RK4_MAX_Z` and RK4's
amplification damps it at least half as fast as the exact solution does,
|R(z)| ≤ exp(Re z / 2), R(z) = 1 + z + z²/2 + z³/6 + z⁴/24. The load-end mode
(≈ −c_end (1/m_b + n/m_L)) does not slow down as the beads get heavier, so past some
step no floor helps (`rk4_bead_mass_floor` raises). `end_force_balance` checks a
record afterwards: the end forces must balance the cable's weight and momentum change.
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

__all__ = ["CHAIN_FIELDS", "ChainForces", "LumpedCable", "LumpedCableState", "RK4_MAX_Z", "axial_eigenvalues",
           "bead_loads", "bead_mass", "bead_nodes", "chain_forces", "check_chain_fields", "end_force_balance",
           "rk4_amplification", "rk4_bead_mass_floor", "rk4_damps", "rk4_max_step", "rk4_resolves",
           "rk4_step_and_floor", "segment_rest", "static_chain", "straight_chain"]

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

    def state_from_nodes(self, params: SystemParams, drones: BodyState, load: BodyState, node_pos,
                         node_vel) -> LumpedCableState:
        """The beads on a measured cable shape: `node_pos`, `node_vel` (n, K, 3) m, m/s,
        world, K interior nodes at arc fractions k/(K + 1) (the dataset format's
        `cable_pos`/`cable_vel`), resampled to the beads' stations by linear
        interpolation along the arc (`udeslung.cables.chain.resample_nodes`)."""
        from .chain import resample_nodes

        return resample_nodes(params, drones, load, node_pos, node_vel, self.beads)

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


RK4_MAX_Z = 2.5
"""Largest |λ h| allowed for a mode under fixed-step RK4 (its stability region reaches
2.785 on the negative real axis and 2√2 ≈ 2.83 on the imaginary axis)."""


def rk4_amplification(z):
    """RK4's amplification factor R(z) = 1 + z + z²/2 + z³/6 + z⁴/24 of one step of
    y' = λy, z = λh (NumPy, complex)."""
    z = np.asarray(z)
    return 1 + z * (1 + z * (1 / 2 + z * (1 / 6 + z / 24)))


def rk4_damps(z, max_abs: float = RK4_MAX_Z) -> np.ndarray:
    """Whether one RK4 step resolves each mode z = λh (NumPy bools): |z| ≤ `max_abs`
    and |R(z)| ≤ exp(Re z / 2), i.e. stable with margin, and a decaying mode decays at
    least half as fast (per step, in log) as the exact solution. An undamped mode
    (Re z = 0) must stay on or inside the unit circle."""
    z = np.asarray(z, dtype=complex)
    return (np.abs(z) <= max_abs) & (np.abs(rk4_amplification(z)) <= np.exp(0.5 * z.real) * (1 + 1e-12))


def axial_eigenvalues(params: SystemParams, beads: int, inertia) -> np.ndarray:
    """Eigenvalues λ (1/s, complex) of the chains' axial dynamics linearised about the
    hover (cables vertical, load level), zero modes removed.

    Degrees of freedom: each drone and each bead along its cable (masses m_i and
    `inertia`, kg, scalar or (n,); `np.inf` holds the beads fixed), and the load's
    translation and rotation (m_L, J_L), which the load-end segments of all cables
    pull on at ρ_i. Segment j of cable i has k_j = EA_i / l_j and c_j = C_i / l_j
    (`segment_rest`: the end segments are half as long, so twice as stiff). With
    mass-normalised K̃ = M^{-1/2} K M^{-1/2} and C̃ alike, the modes are the
    eigenvalues of [[0, I], [−K̃, −C̃]] on the range of K̃ (the rigid-body modes
    of the free bodies, λ = 0, are projected out). Host-side NumPy; `params` concrete.
    """
    n, nb = params.n, int(beads)
    inner = np.ones(nb + 1)
    inner[[0, -1]] = 0.5
    rest = np.asarray(params.cable_length, float)[:, None] * inner[None, :] / nb  # as `segment_rest`
    ea, damp = np.asarray(params.cable_ea, float), np.asarray(params.cable_damping, float)
    inertia = np.broadcast_to(np.asarray(inertia, dtype=float), (n,))
    rho = np.asarray(params.attach, float)
    down = np.array([0.0, 0.0, -1.0])  # drone → attachment point at hover, world
    dof = n * (nb + 1) + 6
    inv_sqrt_m = np.zeros(dof)
    # segment j of cable i stretches by (displacement of its far node − of its near node)·u
    stretch = np.zeros((n * (nb + 1), dof))
    for i in range(n):
        base = i * (nb + 1)
        inv_sqrt_m[base] = 1.0 / np.sqrt(float(params.drone_mass[i]))
        inv_sqrt_m[base + 1:base + 1 + nb] = 0.0 if np.isinf(inertia[i]) else 1.0 / np.sqrt(inertia[i])
        for j in range(nb + 1):
            row = stretch[base + j]
            row[base + j] -= 1.0
            if j < nb:
                row[base + j + 1] += 1.0
            else:  # the attachment point moves with the load: x_L·u + θ·(ρ_i × u)
                row[-6:-3] += down
                row[-3:] += np.cross(rho[i], down)
    w, v = np.linalg.eigh(np.asarray(params.load_inertia, float))
    s = np.diag(inv_sqrt_m)
    s[-6:-3, -6:-3] = np.eye(3) / np.sqrt(float(params.load_mass))
    s[-3:, -3:] = v @ np.diag(w ** -0.5) @ v.T
    b = stretch @ s  # stretches per mass-normalised coordinate
    k = (ea[:, None] / rest).reshape(-1)
    c = (damp[:, None] / rest).reshape(-1)
    kt, ct = b.T @ (k[:, None] * b), b.T @ (c[:, None] * b)
    sigma, q = np.linalg.eigh(kt)
    q = q[:, sigma > 1e-12 * max(float(sigma.max()), 1e-300)]
    kr, cr = q.T @ kt @ q, q.T @ ct @ q
    m = kr.shape[0]
    return np.linalg.eigvals(np.block([[np.zeros((m, m)), np.eye(m)], [-kr, -cr]]))


def rk4_resolves(params: SystemParams, beads: int, inertia, step: float) -> bool:
    """Whether RK4 at `step` s resolves every axial mode (`rk4_damps`) of N = `beads`
    beads of inertia `inertia` kg per cable."""
    return bool(np.all(rk4_damps(axial_eigenvalues(params, beads, inertia) * step)))


def rk4_max_step(params: SystemParams, beads: int, inertia) -> float:
    """Largest RK4 step (s) that resolves every axial mode (`rk4_resolves`) for beads of
    inertia `inertia` kg (`np.inf`: the bound no inertia floor can lift, set by the
    drone-end and load-end segments)."""
    lam = axial_eigenvalues(params, beads, inertia)
    top = float(np.max(np.abs(lam)))
    lo, hi = 0.0, 2 * RK4_MAX_Z / top  # |z| ≤ RK4_MAX_Z fails beyond RK4_MAX_Z / top
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.all(rk4_damps(lam * mid)) else (lo, mid)
    return lo


def rk4_bead_mass_floor(params: SystemParams, beads: int, step: float) -> float:
    """Smallest bead inertia (kg, every cable) with which RK4 at `step` s resolves every
    axial mode of the chains (`rk4_resolves`; the drones and the load included). Raises
    a `ConfigError` (field `step`) when no inertia does: the end segments' modes then
    alone need a smaller step (`rk4_max_step(params, beads, np.inf)`)."""
    if not (np.isfinite(step) and step > 0):
        raise ConfigError(f"rk4_bead_mass_floor.step: must be a finite number > 0 s, got {step}",
                          field="step")
    if not rk4_resolves(params, beads, np.inf, step):
        bound = rk4_max_step(params, beads, np.inf)
        raise ConfigError(f"step: RK4 at {step:.4g} s cannot resolve a chain of {beads} beads per cable for "
                          f"any bead inertia (its end segments' axial modes need a step <= {bound:.3g} s)",
                          field="step")
    lo, hi = 1e-12, 1e6  # kg; the bound for np.inf holds, so it holds for a large enough finite inertia
    for _ in range(40):  # bisection in log: 18 decades to a relative 1e-10
        mid = np.sqrt(lo * hi)
        lo, hi = (lo, mid) if rk4_resolves(params, beads, mid, step) else (mid, hi)
    return float(hi)


def rk4_step_and_floor(params: SystemParams, beads: int, save_dt: float, *, step: float | None = None,
                       max_step: float = 1e-3, min_step: float = 1e-5) -> tuple[float, float]:
    """The RK4 step (s, `save_dt / k` for a whole number k, so that samples fall on
    step ends) and bead inertia floor (kg) of a truth simulation saved every `save_dt`.

    Default (`step` None): the largest such step ≤ `max_step` at which the chain with
    its **true** bead mass is resolved (`rk4_max_step`), so the floor does not bind;
    if that step would be below `min_step` (massless or very light cables), the
    largest step ≤ `max_step` and the floor it needs (`rk4_bead_mass_floor`), which
    then overestimates the cables' momentum. A given `step` is an upper bound; its
    floor is `rk4_bead_mass_floor` (a `ConfigError` naming `step` if none exists)."""
    def on_grid(h):
        return save_dt / max(1, int(np.ceil(save_dt / h - 1e-9)))

    if step is None:
        m = float(np.min(np.asarray(params.cable_mass, float))) / beads
        h = rk4_max_step(params, beads, m) if m > 0 else 0.0
        step = min(h, max_step) if h >= min_step else max_step
    h = on_grid(step)
    return h, rk4_bead_mass_floor(params, beads, h)


def end_force_balance(t, on_drone, on_load, bead_vel, params: SystemParams, inertia) -> np.ndarray:
    """Relative momentum balance (n,) of each cable of a lumped-cable record.

    For beads without drag, `Σ_b m_b,inertial a_b = −F_drone − F_load − m_c g e₃`
    (world frame): over the record, the mean end-force sum must equal `−m_c g e₃ −
    ΔP / (t_T − t_0)`, P = Σ_b m_b,inertial v_b the cable's momentum. Returns
    `|trapz(F_drone + F_load) / (t_T − t_0) + m_c g e₃ + ΔP / (t_T − t_0)|`, divided
    by the cable's weight `m_c g` (by the mean drone-end force for massless cables).
    A step-frequency oscillation of an unresolved chain, sampled at the record's
    times, shows up here as an offset. `t` (T,) s; `on_drone`, `on_load` (T, n, 3) N;
    `bead_vel` (T, n, N, 3) m/s; `inertia` (n,) or scalar kg per bead."""
    t = np.asarray(t, float)
    span = t[-1] - t[0]
    total = np.asarray(on_drone, float) + np.asarray(on_load, float)
    mean = np.sum(0.5 * (total[1:] + total[:-1]) * np.diff(t)[:, None, None], axis=0) / span
    inertia = np.broadcast_to(np.asarray(inertia, float), (params.n,))
    momentum = inertia[None, :, None] * np.sum(np.asarray(bead_vel, float), axis=2)  # (T, n, 3)
    weight = np.asarray(params.cable_mass, float) * float(params.g)
    residual = mean + weight[:, None] * _E3[None, :] + (momentum[-1] - momentum[0]) / span
    tension = np.mean(np.linalg.norm(np.asarray(on_drone, float), axis=-1), axis=0)
    scale = np.where(weight > 0, weight, tension)
    return np.linalg.norm(residual, axis=-1) / np.maximum(scale, 1e-300)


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


def bead_nodes(params: SystemParams, drones, load, state: LumpedCableState, nodes: int | None = None):
    """The cable shape of a bead state in the dataset's node convention
    (`udeslung.data.dataset.CABLE_SHAPE`): `(pos, vel)`, each (n, K, 3) m and m/s,
    world, the K = `nodes` (default N) interior nodes at unstretched arc fractions
    k/(K + 1), interpolated linearly along the arc through drone i (fraction 0), the
    beads at their stations (b − ½)/N and attachment point ρ_i (fraction 1).
    `drones`, `load`: `BodyState`s. Traceable; `jax.vmap` it over time."""
    p, pdot = attachment_points(params, load)
    n_beads = state.pos.shape[1]
    k = n_beads if nodes is None else nodes
    stations = jnp.concatenate([jnp.zeros(1), (jnp.arange(n_beads) + 0.5) / n_beads, jnp.ones(1)])
    frac = jnp.arange(1, k + 1, dtype=float) / (k + 1)
    poly = lambda a, beads, b: jnp.concatenate([a[:, None], beads, b[:, None]], axis=1)
    interp = jax.vmap(jax.vmap(lambda y: jnp.interp(frac, stations, y), in_axes=-1, out_axes=-1))
    return interp(poly(drones.pos, state.pos, p)), interp(poly(drones.vel, state.vel, pdot))
