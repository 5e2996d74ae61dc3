"""Scenarios: exact equilibria and consistent starting states (world frame, z up).

- `hover_tensions`, `hover`: the static hover with vertical massless cables.
- `lumped_hover`: the static hover with spring-bead cables (`LumpedCable`).
- `hanging_chains`: the static hover with link chains (`RigidChainCable`).
- `prestretched_start`, `pretensioned_start`: a state whose elastic cables already
  carry the tension that inextensible ones would, instead of starting unstretched.

Each is an independent reference for the cable models' tests, built from statics
(no solve of the model it checks), or a start that keeps a simulation from ringing.
"""

import jax.numpy as jnp
import numpy as np

from .cables.chain import RigidChainCable
from .cables.lumped import LumpedCable, LumpedCableState, segment_rest
from .cables.rigid import RigidCable, cable_geometry
from .errors import ConfigError
from .system.inputs import ConstantInputs
from .system.kinematics import Wrenches, attachment_points
from .system.params import SystemParams
from .system.state import BodyState, SystemState

__all__ = ["hanging_chains", "hover", "hover_tensions", "lumped_hover", "prestretched_start",
           "pretensioned_start"]


def hover_tensions(params: SystemParams) -> np.ndarray:
    """Vertical cable tensions (n,) N holding the load level at rest.

    Solves `Σ T_i = m_L g` and `Σ ρ_i × (T_i e₃) = 0` (minimum-norm for n > 3).
    Raises `ConfigError` if no all-positive solution exists (load CoM outside the
    attachment polygon, or an n = 2 load whose CoM is off the line of attachments).
    """
    rho = np.asarray(params.attach)
    a = np.stack([np.ones(params.n), rho[:, 1], -rho[:, 0]])
    b = np.array([float(params.load_mass) * float(params.g), 0.0, 0.0])
    t, *_ = np.linalg.lstsq(a, b, rcond=None)
    if np.linalg.norm(a @ t - b) > 1e-9 * b[0] or np.any(t <= 0):
        raise ConfigError(
            "SystemParams.attach: no hover equilibrium with vertical taut cables "
            f"(tensions {t}); the load's centre of mass must lie inside the attachment polygon"
        )
    return t


def hover(params: SystemParams, *, elastic: bool = False, load_pos=(0.0, 0.0, 0.0)):
    """Hover state, constant inputs and tensions.

    Drones sit straight above their attachment points; with `elastic=True` the
    cables are stretched by `T l / EA`. Returns `(SystemState, ConstantInputs, T)`.
    """
    t = hover_tensions(params)
    length = np.asarray(params.cable_length)
    if elastic:
        length = length * (1 + t / np.asarray(params.cable_ea))
    load_pos = np.asarray(load_pos, dtype=float)
    drone_pos = load_pos + np.asarray(params.attach) + length[:, None] * np.array([0.0, 0.0, 1.0])
    state = SystemState(drones=BodyState.at_rest(drone_pos), load=BodyState.at_rest(load_pos))
    thrust = np.asarray(params.drone_mass) * float(params.g) + t
    inputs = ConstantInputs(thrust=jnp.asarray(thrust), moment=jnp.zeros((params.n, 3)))
    return state, inputs, t


def lumped_hover(params: SystemParams, cable: LumpedCable, *, load_pos=(0.0, 0.0, 0.0)):
    """Exact static hover with vertical cables that have mass.

    The load-end segment of cable i carries the massless hover tension T_i
    (`hover_tensions`); each bead above adds its weight, so segment j (counted from
    the drone) carries `T_i + (N − j) m_b g` and is stretched by that over k. The
    drone carries `m_i g + T_i + m_c,i g`. Returns `(SystemState, ConstantInputs,
    load_end_tension (n,), drone_end_tension (n,))`, NumPy tensions in N.
    """
    t_load = hover_tensions(params)
    n, nb = params.n, cable.beads
    m_b = np.asarray(params.cable_mass) / nb
    g = float(params.g)
    rest = np.asarray(cable.segment_rest(params))
    k = np.asarray(params.cable_ea)[:, None] / rest
    # segment j from the drone (j = 0 … N) carries T + (N − j) m_b g
    seg = t_load[:, None] + (nb - np.arange(nb + 1))[None, :] * (m_b * g)[:, None]
    lengths = rest + seg / k  # (n, N+1)
    load_pos = np.asarray(load_pos, dtype=float)
    attach_w = load_pos[None, :] + np.asarray(params.attach)  # level load, identity attitude
    heights = np.cumsum(lengths[:, ::-1], axis=1)[:, ::-1]  # height of node j above the attachment
    bead_z = attach_w[:, 2:3] + heights[:, 1:]
    bead_pos = np.concatenate([np.broadcast_to(attach_w[:, None, :2], (n, nb, 2)), bead_z[..., None]],
                              axis=-1)
    drone_pos = attach_w + heights[:, 0:1] * np.array([[0.0, 0.0, 1.0]])
    state = SystemState(
        drones=BodyState.at_rest(drone_pos),
        load=BodyState.at_rest(load_pos),
        cable=LumpedCableState(pos=jnp.asarray(bead_pos), vel=jnp.zeros((n, nb, 3))),
    )
    t_drone = seg[:, 0]
    thrust = np.asarray(params.drone_mass) * g + t_drone
    inputs = ConstantInputs(thrust=jnp.asarray(thrust), moment=jnp.zeros((n, 3)))
    return state, inputs, t_load, t_drone



def hanging_chains(params: SystemParams, beads: int) -> tuple[SystemState, ConstantInputs]:
    """A level load at rest at the origin, every chain of `beads` beads hanging straight
    up from its attachment point at its link lengths (world frame, z up), and the
    constant inputs that hold it: thrust `(m_i + cable mass_i) g + T_i` with `T_i` the
    massless hover tensions (`equilibrium.hover_tensions`), no moments. An exact
    equilibrium of `RigidChainCable(beads=beads)`, built without its solve."""
    rest = np.asarray(segment_rest(params.cable_length, beads))
    attach = np.asarray(params.attach)
    heights = np.cumsum(rest[:, ::-1], axis=1)[:, ::-1]  # node j above its attachment point
    up = np.array([0.0, 0.0, 1.0])
    bead_pos = attach[:, None, :] + heights[:, 1:, None] * up
    state = SystemState(drones=BodyState.at_rest(attach + heights[:, :1] * up[None]),
                        load=BodyState.at_rest(np.zeros(3)),
                        cable=LumpedCableState(pos=jnp.asarray(bead_pos), vel=jnp.zeros_like(bead_pos)))
    g = float(params.g)
    thrust = (np.asarray(params.drone_mass) + np.asarray(params.cable_mass)) * g + hover_tensions(params)
    return state, ConstantInputs(thrust=jnp.asarray(thrust), moment=jnp.zeros((params.n, 3)))



def prestretched_start(params, state: SystemState, ext) -> SystemState:
    """`state` with every elastic cable already stretched to carry the tension a rigid
    cable would carry (`RigidCable` at `state` under the non-cable wrenches `ext`).

    A cable at exactly its rest length carries nothing, so a simulation started there
    drops the load at t = 0 and rings the axial mode. Here drone i moves outwards
    along its cable by `max(T_i, 0) l_i / EA_i` (≈ 1 mm for the seed preset);
    velocities are kept. Traceable.
    """
    tension = RigidCable()(0.0, state, params, ext).tension
    d, _, length, _ = cable_geometry(params, state)
    e = d / length[:, None]  # attachment point → drone, world
    p = state.drones.pos - d
    target = params.cable_length * (1.0 + jnp.maximum(tension, 0.0) / params.cable_ea)
    drones = BodyState(pos=p + target[:, None] * e, vel=state.drones.vel, quat=state.drones.quat,
                       omega=state.drones.omega)
    return SystemState(drones=drones, load=state.load, cable=state.cable)



def pretensioned_start(params: SystemParams, cable, state: SystemState, ext: Wrenches) -> SystemState:
    """A spring-bead (`LumpedCable`) state whose segments already carry the forces
    that inextensible links would carry, instead of starting unstretched.

    Beads on the straight line at their rest lengths carry no force at all, so a
    simulation started there has the load in free fall at t = 0 and rings the
    cables' axial modes for the first ~0.2 s. Here the link forces f_j of the
    `RigidChainCable` with the same beads, masses and drag are solved at `state`
    under the non-cable wrenches `ext` (thrust at t = 0), each segment is stretched
    by `max(f_j, 0) / k_j`, and the chain is laid out again along the same straight
    line from the attachment point; the drone moves outwards by the total stretch
    (≈ 1 mm for the seed preset). Velocities are kept. Traceable (use under `vmap`).
    """
    link = RigidChainCable(beads=cable.beads, drag_linear=cable.drag_linear,
                           drag_quadratic=cable.drag_quadratic, min_bead_mass=cable.min_bead_mass)
    f = link.solve(state, params, ext).segment
    k, _ = cable.segment_stiffness(params)
    lengths = cable.segment_rest(params) + jnp.maximum(f, 0.0) / k  # (n, N+1), drone end first
    p, _ = attachment_points(params, state.load)
    d = state.drones.pos - p
    e = d / jnp.linalg.norm(d, axis=-1, keepdims=True)  # attachment → drone
    from_attach = jnp.cumsum(lengths[:, ::-1], axis=1)[:, ::-1]  # node j's distance from p, j = 0 … N
    drone_pos = p + from_attach[:, 0:1] * e
    bead_pos = p[:, None, :] + from_attach[:, 1:, None] * e[:, None, :]
    drones = BodyState(pos=drone_pos, vel=state.drones.vel, quat=state.drones.quat, omega=state.drones.omega)
    return SystemState(drones=drones, load=state.load,
                       cable=LumpedCableState(pos=bead_pos, vel=state.cable.vel))
