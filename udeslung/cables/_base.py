"""The cable protocol: what every cable model is and returns.

A cable model is an equinox Module, a pure function of the state. `__call__` gives the
forces of all n cables on the drones and on the load (`CableForces`, world frame);
`init_state` the model's own state (bead positions and velocities for cables with
mass, None for massless ones); `kinetic_energy` and `potential_energy` what the cables
store, so that conservation can be checked for every model alike (`dynamics.total_energy`);
`corrected` the forces when learned corrections act at the cables' ends, which is how a
hybrid (`udeslung.ude.TensionNetwork`) composes with its physics prior.
"""

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, PyTree

from ..errors import ConfigError
from ..system.kinematics import Wrenches, add_cable_forces
from ..system.params import SystemParams
from ..system.state import BodyState, SystemState


class CableForces(eqx.Module):
    """What a cable model returns.

    - `on_drone`: (n, 3) N, world frame: force cable i applies to drone i (at its CoM).
    - `on_load`: (n, 3) N, world frame: force cable i applies to the load at ρ_i.
      Massless models return `on_load == -on_drone`; models with mass do not.
    - `tension`: (n,) N, signed scalar tension at the drone end (negative means the
      rigid constraint would have to push: the cable would go slack).
    - `state_dot`: time derivative of the cable model's own state (None if it has none).
    """

    on_drone: Float[Array, "n 3"]
    on_load: Float[Array, "n 3"]
    tension: Float[Array, " n"]
    state_dot: PyTree = None


class Correction(eqx.Module):
    """Learned corrections a hybrid applies to its physics prior.

    - `on_drone`, `on_load`: (n, 3) N, world frame: extra forces at the drone end and at
      the attachment point of each cable.
    - `tension`: (n,) N, a correction of the tension along the cable, for priors with
      a tension law (`ElasticCable`); constraint priors solve their tension instead.
    - `smoothing`: N, the width ε of the soft clamp `soft_plus` that keeps a corrected
      tension ≥ 0.
    - `on_beads`: (n, N, 3) N, world frame, or None: extra forces on the beads of a
      model with beads (`RigidChainCable`), acting on the cable's own dynamics; models
      without beads must be given None.
    """

    on_drone: Float[Array, "n 3"]
    on_load: Float[Array, "n 3"]
    tension: Float[Array, " n"]
    smoothing: Float[Array, ""]
    on_beads: Float[Array, "n N 3"] | None = None


def soft_plus(x, eps):
    """`ε·log(1 + e^{x/ε})`: ≥ 0, smooth, and within ε·log(1 + e^{−|x|/ε}) of max(0, x)."""
    return eps * jax.nn.softplus(x / eps)


class AbstractCableModel(eqx.Module):
    """Interface of a cable model: a pure function of the state.

    `__call__(t, state, params, ext)` receives every non-cable force and moment on the
    bodies in `ext` (thrust, gravity, drag), which constraint models (rigid cables)
    need and learned models may use as a non-circular "acceleration without this
    cable" input. The energies take `(params, state)`, like every function of the
    toolkit, and are zero unless a model stores energy.
    """

    def init_state(self, params: SystemParams, drones: BodyState, load: BodyState) -> PyTree:
        """Initial internal cable state for given body states (None if stateless)."""
        del params, drones, load
        return None

    def state_from_nodes(self, params: SystemParams, drones: BodyState, load: BodyState, node_pos,
                         node_vel) -> PyTree:
        """Internal cable state from a measured cable shape: `node_pos`, `node_vel`
        (n, K, 3) m, m/s, world, K interior nodes equally spaced along each cable (the
        dataset format's `cable_pos`, `cable_vel`). Models that cannot use a shape
        return `init_state` (None for stateless models)."""
        del node_pos, node_vel
        return self.init_state(params, drones, load)

    @abc.abstractmethod
    def __call__(self, t, state: SystemState, params: SystemParams, ext: Wrenches) -> CableForces:
        raise NotImplementedError

    def kinetic_energy(self, params: SystemParams, state: SystemState) -> Float[Array, ""]:
        """Kinetic energy of the cables themselves, J (zero for massless cables)."""
        del params
        return jnp.zeros((), dtype=state.load.pos.dtype)

    def potential_energy(self, params: SystemParams, state: SystemState) -> Float[Array, ""]:
        """Energy stored in the cables, J: their gravity energy and elastic energy
        (zero for massless, inextensible cables)."""
        del params
        return jnp.zeros((), dtype=state.load.pos.dtype)

    def corrected(self, t, state: SystemState, params: SystemParams, ext: Wrenches,
                  correction: Correction) -> CableForces:
        """The cable forces with learned corrections at the cables' ends: the model
        evaluated with `correction.on_drone` and `correction.on_load` acting as known
        extra forces (a constraint model solves its tensions with them, so the cables
        keep their length), then those forces added. `correction.tension` is not
        used here (models with a tension law override this), nor `correction.on_beads`
        (models with beads override this)."""
        if correction.on_beads is not None:
            raise ConfigError(f"{type(self).__name__}.corrected: Correction.on_beads given, but the model "
                              "has no beads; expected None")
        ext_c = add_cable_forces(params, state.load, ext, correction.on_drone, correction.on_load)
        cf = self(t, state, params, ext_c)
        return CableForces(on_drone=cf.on_drone + correction.on_drone,
                           on_load=cf.on_load + correction.on_load,
                           tension=cf.tension, state_dot=cf.state_dot)
