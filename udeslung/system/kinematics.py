"""Attachment-point kinematics and Newton–Euler accelerations of the rigid bodies."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

from .params import SystemParams
from .rotations import matvec, rmatvec
from .state import BodyState

__all__ = ["Accelerations", "Wrenches", "add_cable_forces", "attachment_acceleration", "attachment_points",
           "body_accelerations", "cable_wrench_on_load", "solve_spd3"]


class Wrenches(eqx.Module):
    """Forces on the bodies, all in the **world** frame except moments (body frames).

    - `drone_force`: (n, 3) N, world.  `drone_moment`: (n, 3) N m, drone body frames.
    - `load_force`: (3,) N, world, through the load's centre of mass.
    - `load_moment`: (3,) N m, load body frame.
    """

    drone_force: Float[Array, "n 3"]
    drone_moment: Float[Array, "n 3"]
    load_force: Float[Array, " 3"]
    load_moment: Float[Array, " 3"]


class Accelerations(eqx.Module):
    """`drone_acc` (n,3) and `load_acc` (3,) m/s² world; `drone_alpha` (n,3) and
    `load_alpha` (3,) rad/s² body frames."""

    drone_acc: Float[Array, "n 3"]
    drone_alpha: Float[Array, "n 3"]
    load_acc: Float[Array, " 3"]
    load_alpha: Float[Array, " 3"]


def attachment_points(params: SystemParams, load: BodyState):
    """World position (n,3) and velocity (n,3) of the load's attachment points."""
    r = load.rot
    rho_w = matvec(r, params.attach)
    omega_w = jnp.broadcast_to(matvec(r, load.omega), rho_w.shape)
    return load.pos[None, :] + rho_w, load.vel[None, :] + jnp.cross(omega_w, rho_w)


def attachment_acceleration(params: SystemParams, load: BodyState, load_acc, load_alpha):
    """World acceleration (n,3) of the attachment points, given the load's
    acceleration (world) and angular acceleration (body)."""
    r = load.rot
    rho = params.attach
    w = jnp.broadcast_to(load.omega, rho.shape)
    local = jnp.cross(jnp.broadcast_to(load_alpha, rho.shape), rho) + jnp.cross(w, jnp.cross(w, rho))
    return load_acc[None, :] + matvec(r, local)


def cable_wrench_on_load(params: SystemParams, load: BodyState, on_load):
    """Net force (3, world) and moment about the CoM (3, load frame) of cable forces
    `on_load` (n,3, world) applied at the attachment points."""
    f_body = rmatvec(load.rot, on_load)  # R_Lᵀ f
    return jnp.sum(on_load, axis=0), jnp.sum(jnp.cross(params.attach, f_body), axis=0)


def add_cable_forces(params: SystemParams, load: BodyState, ext: Wrenches, on_drone, on_load) -> Wrenches:
    """The wrenches `ext` with cable forces added: `on_drone` (n, 3, world) at each
    drone's centre of mass, `on_load` (n, 3, world) at the load's attachment points
    (their net force, world, and moment about the load's centre, load frame). The one
    place where cable forces join the other forces on the bodies."""
    f_l, m_l = cable_wrench_on_load(params, load, on_load)
    return Wrenches(drone_force=ext.drone_force + on_drone, drone_moment=ext.drone_moment,
                    load_force=ext.load_force + f_l, load_moment=ext.load_moment + m_l)


def solve_spd3(j: Float[Array, "*b 3 3"], v: Float[Array, "*b 3"]) -> Float[Array, "*b 3"]:
    """`j⁻¹ v` for (batches of) 3×3 inertia matrices by the adjugate formula: plain
    elementwise arithmetic, much cheaper on CPU than a LAPACK call per evaluation."""
    c0 = jnp.cross(j[..., 1, :], j[..., 2, :])
    c1 = jnp.cross(j[..., 2, :], j[..., 0, :])
    c2 = jnp.cross(j[..., 0, :], j[..., 1, :])
    det = jnp.sum(j[..., 0, :] * c0, axis=-1, keepdims=True)
    adj_t = jnp.stack([c0, c1, c2], axis=-1)  # inverse = adj_t / det (columns are cofactors)
    return matvec(adj_t, v) / det


def body_accelerations(params: SystemParams, drones: BodyState, load: BodyState,
                       wrenches: Wrenches) -> Accelerations:
    """Newton–Euler: `m a = F`, `J Ω̇ + Ω × J Ω = M` for every body."""
    drone_acc = wrenches.drone_force / params.drone_mass[:, None]
    jw = matvec(params.drone_inertia, drones.omega)
    drone_alpha = solve_spd3(params.drone_inertia, wrenches.drone_moment - jnp.cross(drones.omega, jw))
    load_acc = wrenches.load_force / params.load_mass
    jwl = matvec(params.load_inertia, load.omega)
    load_alpha = solve_spd3(params.load_inertia, wrenches.load_moment - jnp.cross(load.omega, jwl))
    return Accelerations(drone_acc=drone_acc, drone_alpha=drone_alpha, load_acc=load_acc,
                         load_alpha=load_alpha)
