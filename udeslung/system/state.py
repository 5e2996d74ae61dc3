"""State PyTrees.

Frames: positions and velocities in the **world** frame (z up, m and m/s); attitudes
as unit quaternions (scalar-first, body→world); angular velocities in the **body**
frame (rad/s).
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from .rotations import quat_to_rot

__all__ = ["BodyState", "SystemState"]


class BodyState(eqx.Module):
    """One rigid body, or a stack of them along leading axes.

    - `pos`: (*b, 3) m, world frame, centre of mass.
    - `vel`: (*b, 3) m/s, world frame.
    - `quat`: (*b, 4) unit quaternion (w, x, y, z), body→world.
    - `omega`: (*b, 3) rad/s, body frame.
    - `rotation`: (*b, 3, 3) the rotation matrix of `quat` when it has been computed
      once for every use in one evaluation (`posed`), else None (the default; every
      integrated or stored state has None). A posed state is read, not edited: a
      posed state given a new `quat` would keep the old matrix.
    """

    pos: Float[Array, "*b 3"]
    vel: Float[Array, "*b 3"]
    quat: Float[Array, "*b 4"]
    omega: Float[Array, "*b 3"]
    rotation: Float[Array, "*b 3 3"] | None = None

    @property
    def rot(self) -> Float[Array, "*b 3 3"]:
        """Rotation matrix body→world (`rotation` if the state is posed)."""
        return quat_to_rot(self.quat) if self.rotation is None else self.rotation

    def posed(self) -> "BodyState":
        """This state with `rotation` computed from `quat`.

        The same values; it matters for reverse mode. A right-hand side reads the
        load's rotation in several places (attachment points, features, cable
        wrench), and each `quat_to_rot` call is its own chain of operations in the
        transposed program, where XLA does not merge them as it does in the forward
        one: one matrix per evaluation makes the VJP of a UDE's vector field cheaper."""
        return BodyState(pos=self.pos, vel=self.vel, quat=self.quat, omega=self.omega,
                         rotation=quat_to_rot(self.quat))

    @classmethod
    def at_rest(cls, pos, quat=None) -> "BodyState":
        pos = jnp.asarray(pos, dtype=float)
        if quat is None:
            quat = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0, 0.0]), (*pos.shape[:-1], 4))
        return cls(pos=pos, vel=jnp.zeros_like(pos), quat=jnp.asarray(quat, dtype=float),
                   omega=jnp.zeros_like(pos))


class SystemState(eqx.Module):
    """The whole system.

    - `drones`: `BodyState` with a leading axis of n drones.
    - `load`: `BodyState` of the load.
    - `cable`: internal state of the cable model (None for massless cables; bead
      positions and velocities for cables with mass).
    """

    drones: BodyState
    load: BodyState
    cable: PyTree = None

    def posed(self) -> "SystemState":
        """Drones and load posed (`BodyState.posed`): for one evaluation of the dynamics."""
        return SystemState(drones=self.drones.posed(), load=self.load.posed(), cable=self.cable)
