import abc

import equinox as eqx
from jaxtyping import Array, Float, PyTree

from ..system.kinematics import Wrenches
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


class AbstractCableModel(eqx.Module):
    """Interface of a cable model: a pure function of the state.

    `__call__(t, state, params, ext)` receives every non-cable force and moment on the
    bodies in `ext` (thrust, gravity, drag), which constraint models (rigid cables)
    need and learned models may use as a non-circular "acceleration without this
    cable" input.
    """

    def init_state(self, params: SystemParams, drones: BodyState, load: BodyState) -> PyTree:
        """Initial internal cable state for given body states (None if stateless)."""
        del params, drones, load
        return None

    @abc.abstractmethod
    def __call__(self, t, state: SystemState, params: SystemParams, ext: Wrenches) -> CableForces:
        raise NotImplementedError
