"""Static hover equilibrium with vertical cables (an exact, independent reference)."""

import jax.numpy as jnp
import numpy as np

from .inputs import ConstantInputs
from .params import SystemParams
from .state import BodyState, SystemState


def hover_tensions(params: SystemParams) -> np.ndarray:
    """Vertical cable tensions (n,) N holding the load level at rest.

    Solves `Σ T_i = m_L g` and `Σ ρ_i × (T_i e₃) = 0` (minimum-norm for n > 3).
    Raises `ValueError` if no all-positive solution exists (load CoM outside the
    attachment polygon, or an n = 2 load whose CoM is off the line of attachments).
    """
    rho = np.asarray(params.attach)
    a = np.stack([np.ones(params.n), rho[:, 1], -rho[:, 0]])
    b = np.array([float(params.load_mass) * float(params.g), 0.0, 0.0])
    t, *_ = np.linalg.lstsq(a, b, rcond=None)
    if np.linalg.norm(a @ t - b) > 1e-9 * b[0] or np.any(t <= 0):
        raise ValueError(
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
