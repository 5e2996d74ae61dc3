import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError
from ..system.kinematics import (
    Wrenches,
    add_cable_forces,
    attachment_acceleration,
    attachment_points,
    body_accelerations,
    solve_spd3,
)
from ..system.params import _concrete
from ..system.rotations import matvec, rmatvec
from ._base import AbstractCableModel, CableForces

__all__ = ["RigidCable", "cable_geometry", "constraint_residual", "rigid_tension_formula", "through_load"]


def cable_geometry(params, state):
    p, pdot = attachment_points(params, state.load)
    d = state.drones.pos - p  # attachment → drone, world
    ddot = state.drones.vel - pdot
    length = jnp.linalg.norm(d, axis=-1)
    q = -d / length[:, None]  # unit vector drone → attachment point
    return d, ddot, length, q


def constraint_residual(params, state, ext: Wrenches, alpha, tension):
    """Stabilised constraint acceleration `φ̈_i + 2α φ̇_i + α² φ_i` (n,) m²/s² of the
    rigid cables, for trial tensions `tension` (n,) N and non-cable wrenches `ext`.
    Affine in `tension`; `RigidCable` solves it for zero."""
    d, ddot, length, q = cable_geometry(params, state)
    phi = 0.5 * (length**2 - params.cable_length**2)
    phid = jnp.sum(d * ddot, axis=-1)
    on_drone = tension[:, None] * q
    w = add_cable_forces(params, state.load, ext, on_drone, -on_drone)
    acc = body_accelerations(params, state.drones, state.load, w)
    pdd = attachment_acceleration(params, state.load, acc.load_acc, acc.load_alpha)
    phidd = jnp.sum(d * (acc.drone_acc - pdd), axis=-1) + jnp.sum(ddot * ddot, axis=-1)
    return phidd + 2 * alpha * phid + alpha**2 * phi


class RigidCable(AbstractCableModel):
    """Massless, inextensible, taut cables (Sreenath & Kumar 2013).

    The tensions are the Lagrange multipliers of the holonomic constraints
    `φ_i = ½(|x_i − p_i|² − l_i²) = 0` (p_i the attachment point on the load, world).
    At every evaluation the n×n linear system
    `φ̈_i + 2α φ̇_i + α² φ_i = 0` (Baumgarte stabilisation, rate `alpha` in 1/s)
    is solved exactly for the tensions T_i, so cable-length drift decays instead of
    growing. Its matrix is `−diag(l_i) (diag(1/m_i) + Gᵀ M_L⁻¹ G)`: each drone's own
    mass plus a rank-6 term through the load's six degrees of freedom (`docs/theory.md`),
    so it is solved in O(n) by the Woodbury identity with one 6×6 solve, never
    assembled. Negative T_i (the cable would have to push) is returned as such:
    `simulate` reports it as slack rather than integrating on silently.

    **Fields:** `alpha`: Baumgarte rate, a finite scalar >= 0 1/s (0: no
    stabilisation; checked where built unless traced).
    """

    alpha: float = 10.0

    def __check_init__(self):
        v = _concrete(self.alpha)
        if v is None:  # traced
            return
        numeric = v.dtype.kind in "biuf"  # not a string, None, ...
        if not (numeric and v.shape == () and np.isfinite(v) and v >= 0):
            got = v if numeric else repr(self.alpha)
            msg = f"RigidCable.alpha: must be a finite scalar >= 0 1/s, got {got}"
            raise ConfigError(" ".join(msg.split()))  # one line (array reprs)

    def __call__(self, t, state, params, ext: Wrenches) -> CableForces:
        _, _, length, q = cable_geometry(params, state)
        r0 = constraint_residual(params, state, ext, self.alpha, jnp.zeros_like(length))
        tension = _solve_tensions(params, state.load, q, r0 / length)
        on_drone = tension[:, None] * q
        return CableForces(on_drone=on_drone, on_load=-on_drone, tension=tension)


def _solve_tensions(params, load, q, b):
    """T (n,) from `(diag(1/m) + Gᵀ M⁻¹ G) T = b`, with `g_i = (q_i, ρ_i × R_Lᵀ q_i)` the
    load wrench (force world, moment body) of a unit tension and `M = diag(m_L I, J_L)`.
    Woodbury: `T = m∘b − m∘(Gᵀ z)` with `z` from `through_load`."""
    m = params.drone_mass
    u = m * b
    return u - m * through_load(params, load, q, m, u)


def through_load(params, load, e, s, c):
    """`g_iᵀ z` (n,) for `K z = Σ_i c_i g_i`, `K = M + Σ_i s_i g_i g_iᵀ` (6×6, SPD for s ≥ 0).

    `g_i = (e_i, ρ_i × R_Lᵀ e_i)` is the load wrench (force world, moment load frame) of
    a unit pull along the unit vector `e_i` (n,3, world) at attachment point i, and
    `M = diag(m_L I₃, J_L)`: the Woodbury step that couples the cables through the
    load's six degrees of freedom. Solved by its 3×3 blocks (Schur complement, `solve_spd3`):
    elementwise arithmetic, no LAPACK call.
    """
    h = jnp.cross(params.attach, rmatvec(load.rot, e))  # body
    outer = lambda a, b: jnp.sum(s[:, None, None] * a[:, :, None] * b[:, None, :], axis=0)
    k11 = params.load_mass * jnp.eye(3, dtype=e.dtype) + outer(e, e)
    k12 = outer(e, h)
    k22 = params.load_inertia + outer(h, h)
    c1, c2 = jnp.sum(c[:, None] * e, axis=0), jnp.sum(c[:, None] * h, axis=0)
    k11_inv_k12 = solve_spd3(jnp.broadcast_to(k11, (3, 3, 3)), k12.T).T
    schur = k22 - jnp.sum(k12[:, :, None] * k11_inv_k12[:, None, :], axis=0)  # k12ᵀ k11⁻¹ k12
    z2 = solve_spd3(schur, c2 - rmatvec(k12, solve_spd3(k11, c1)))
    z1 = solve_spd3(k11, c1 - matvec(k12, z2))
    return jnp.sum(e * z1[None], axis=-1) + jnp.sum(h * z2[None], axis=-1)


def rigid_tension_formula(params, state, thrust_force, load_acc, load_alpha):
    """Direct formula `T_i = m_i l_i |ω_i|² − q_iᵀ(u_i − m_i a_i)` (Lee, Sreenath & Kumar,
    CDC 2013; `docs/theory.md`) on the
    constraint manifold, with `a_i = ẍ_L + g e₃ + R_L(Ω̇̂_L + Ω̂_L²)ρ_i`.

    `thrust_force` (n,3, world) is every non-cable, non-gravity force on drone i;
    `load_acc` (world) and `load_alpha` (body) the load's accelerations. An
    independent check of `RigidCable`.
    """
    d, ddot, length, q = cable_geometry(params, state)
    omega_sq = jnp.sum(ddot**2, axis=-1) / length**2  # |q̇|² = |ω_i|²
    pdd = attachment_acceleration(params, state.load, load_acc, load_alpha)
    e3 = jnp.array([0.0, 0.0, 1.0], dtype=d.dtype)
    a = pdd + params.g * e3[None, :]
    m = params.drone_mass
    return m * params.cable_length * omega_sq - jnp.sum(q * (thrust_force - m[:, None] * a), axis=-1)
