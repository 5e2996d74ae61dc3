"""The vector field of the n-drone slung-load system (paper eqs. 3a–3d, generalised).

    m_i ẍ_i = f_i R_i e₃ − m_i g e₃ − c_i ẋ_i + F_i^cable          (world)
    J_i Ω̇_i + Ω_i × J_i Ω_i = M_i                                    (drone body)
    m_L ẍ_L = −m_L g e₃ − c_L ẋ_L + Σ_i F_{L,i}^cable                 (world)
    J_L Ω̇_L + Ω_L × J_L Ω_L = Σ_i ρ_i × (R_Lᵀ F_{L,i}^cable)          (load body)

with the cable forces `F^cable` from a pluggable cable model. For massless cables
`F_{L,i} = −F_i = −T_i q_i`, which is the paper's form.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .cables._base import AbstractCableModel, CableForces
from .system.inputs import AbstractInputs
from .system.kinematics import Wrenches, add_cable_forces, body_accelerations
from .system.params import SystemParams
from .system.rotations import quat_derivative
from .system.state import BodyState, SystemState

__all__ = ["E3", "SlungLoadSystem", "external_wrenches", "forces_and_accelerations", "gravity_energy",
           "kinetic_energy", "momenta", "total_energy", "vector_field"]

E3 = np.array([0.0, 0.0, 1.0])  # world z (up); NumPy, so that importing starts no JAX backend


class SlungLoadSystem(eqx.Module):
    """Everything the vector field needs besides the state: the `args` PyTree."""

    params: SystemParams
    cable: AbstractCableModel
    inputs: AbstractInputs
    quat_gain: float = eqx.field(static=True, default=1.0)


def external_wrenches(params: SystemParams, state: SystemState, thrust, moment) -> Wrenches:
    """Every non-cable force and moment on the bodies: thrust along body z, gravity,
    linear drag (world frame, N), and the drones' moments.

    `thrust` (n,) N along each drone's body z; `moment` (n, 3) N m, drone body frame
    (passed through as `drone_moment`). The load's moment is zero."""
    rot = state.drones.rot
    e3 = E3.astype(state.load.pos.dtype)  # keep float32 states float32
    f_thrust = thrust[:, None] * rot[..., :, 2]
    f_drone = (f_thrust - params.drone_mass[:, None] * params.g * e3[None, :]
               - params.drone_drag[:, None] * state.drones.vel)
    f_load = -params.load_mass * params.g * e3 - params.load_drag * state.load.vel
    return Wrenches(drone_force=f_drone, drone_moment=moment, load_force=f_load,
                    load_moment=jnp.zeros(3, dtype=f_load.dtype))


def forces_and_accelerations(t, state: SystemState, system: SlungLoadSystem):
    """Inputs, cable forces and body accelerations at one state.

    Returns `(thrust (n,) N, moment (n, 3) N m in each drone's body frame,
    CableForces (world), Accelerations)`.
    """
    params = system.params
    state = state.posed()
    thrust, moment = system.inputs(t, state, params)
    ext = external_wrenches(params, state, thrust, moment)
    cf: CableForces = system.cable(t, state, params, ext)
    total = add_cable_forces(params, state.load, ext, cf.on_drone, cf.on_load)
    acc = body_accelerations(params, state.drones, state.load, total)
    return thrust, moment, cf, acc


def vector_field(t, state: SystemState, system: SlungLoadSystem) -> SystemState:
    """Pure right-hand side `ẏ = f(t, y, args)` for diffrax."""
    _, _, cf, acc = forces_and_accelerations(t, state, system)

    def body_dot(b: BodyState, a, alpha):
        return BodyState(pos=b.vel, vel=a, quat=quat_derivative(b.quat, b.omega, system.quat_gain),
                         omega=alpha)

    return SystemState(
        drones=body_dot(state.drones, acc.drone_acc, acc.drone_alpha),
        load=body_dot(state.load, acc.load_acc, acc.load_alpha),
        cable=cf.state_dot,
    )


def kinetic_energy(params: SystemParams, state: SystemState) -> Float[Array, ""]:
    """Kinetic energy of drones and load (J); cable beads are the cable model's."""
    d, ld = state.drones, state.load
    jw = jnp.einsum("nij,nj->ni", params.drone_inertia, d.omega)
    ke = 0.5 * jnp.sum(params.drone_mass * jnp.sum(d.vel**2, -1)) + 0.5 * jnp.sum(d.omega * jw)
    ke += 0.5 * params.load_mass * jnp.sum(ld.vel**2) + 0.5 * ld.omega @ params.load_inertia @ ld.omega
    return ke


def gravity_energy(params: SystemParams, state: SystemState) -> Float[Array, ""]:
    """Gravity energy of drones and load (J), zero at z = 0 (world frame, z up)."""
    return params.g * (jnp.sum(params.drone_mass * state.drones.pos[:, 2])
                       + params.load_mass * state.load.pos[2])


def total_energy(params: SystemParams, cable: AbstractCableModel, state: SystemState) -> Float[Array, ""]:
    """The whole system's mechanical energy (J): the bodies' kinetic and gravity
    energy and what the cable model stores (`cable.kinetic_energy`,
    `cable.potential_energy`). Conserved without inputs, drag and damping."""
    return (kinetic_energy(params, state) + gravity_energy(params, state)
            + cable.kinetic_energy(params, state) + cable.potential_energy(params, state))


def momenta(params: SystemParams, state: SystemState):
    """Total linear momentum (3, kg m/s) and angular momentum about the world origin
    (3, kg m²/s), world frame, of drones and load."""
    d, ld = state.drones, state.load
    p = jnp.sum(params.drone_mass[:, None] * d.vel, 0) + params.load_mass * ld.vel
    spin_d = jnp.einsum("nij,njk,nk->ni", d.rot, params.drone_inertia, d.omega)
    spin_l = ld.rot @ (params.load_inertia @ ld.omega)
    orbital = (jnp.sum(params.drone_mass[:, None] * jnp.cross(d.pos, d.vel), 0)
               + params.load_mass * jnp.cross(ld.pos, ld.vel))
    return p, orbital + jnp.sum(spin_d, 0) + spin_l
