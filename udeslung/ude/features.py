"""Network inputs of the tension models, and their normalisation.

Per cable i, all three vectors are expressed in the **load body frame** (R_Lᵀ · world):

- `r_i = R_Lᵀ (x_i − p_i)`: drone CoM relative to its attachment point p_i on the load
  (m). For a taut massless cable `r_i = −l_i R_Lᵀ q_i` (q_i the world unit vector from
  the drone to p_i; the paper's `x_{i/L_i}`).
- `v_i = R_Lᵀ (ẋ_i − ṗ_i)`: relative velocity (world-frame derivative, then rotated), m/s.
- `a_i = R_Lᵀ (ẍ_i^free − p̈_i^free)`: relative acceleration the drone and the
  attachment point **would have without any cable force** (m/s²), from the
  non-cable wrenches `ext` (thrust, gravity, drag) through Newton–Euler. It is known
  before the tensions are, so the network's output never feeds its own input: no
  circularity, no cached previous-step acceleration (the paper's defect).

Models with cable mass also see the cable's mass (kg) and unstretched length (m).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError, DataError
from ..system.kinematics import Wrenches, attachment_acceleration, attachment_points, solve_spd3
from ..system.params import SystemParams
from ..system.rotations import matvec, rmatvec
from ..system.state import SystemState

__all__ = ["GROUPS", "Normalisation", "cable_features", "feature_names", "fit_normalisation",
           "free_load_accelerations", "relative_motion"]

GROUPS = ("r", "v", "a")


def free_load_accelerations(params: SystemParams, state: SystemState, ext: Wrenches):
    """Load acceleration (3, world) and angular acceleration (3, load body) under the
    non-cable wrenches `ext` alone."""
    load = state.load
    acc = ext.load_force / params.load_mass
    jw = matvec(params.load_inertia, load.omega)
    alpha = solve_spd3(params.load_inertia, ext.load_moment - jnp.cross(load.omega, jw))
    return acc, alpha


def relative_motion(params: SystemParams, state: SystemState, ext: Wrenches):
    """`(r, v, a)`, each (n, 3), in the load body frame (see the module docstring)."""
    rot = state.load.rot
    p, pdot = attachment_points(params, state.load)
    acc_l, alpha_l = free_load_accelerations(params, state, ext)
    pdd = attachment_acceleration(params, state.load, acc_l, alpha_l)
    drone_acc = ext.drone_force / params.drone_mass[:, None]
    to_load = lambda w: rmatvec(rot, w)  # R_Lᵀ w
    return (to_load(state.drones.pos - p), to_load(state.drones.vel - pdot),
            to_load(drone_acc - pdd))


def cable_features(params: SystemParams, state: SystemState, ext: Wrenches, *, use_accel: bool,
                   cable_inputs: bool) -> Float[Array, "n k"]:
    """Raw (unnormalised) feature matrix, one row per cable: `[r, v, (a), (m_c, l_c)]`."""
    r, v, a = relative_motion(params, state, ext)
    cols = [r, v] + ([a] if use_accel else [])
    if cable_inputs:
        cols += [params.cable_mass[:, None], params.cable_length[:, None]]
    return jnp.concatenate(cols, axis=-1)


def feature_names(use_accel: bool, cable_inputs: bool) -> list[str]:
    names = [f"{g}_{c}" for g in GROUPS[: 3 if use_accel else 2] for c in "xyz"]
    return names + (["cable_mass", "cable_length"] if cable_inputs else [])


class Normalisation(eqx.Module):
    """Affine input normalisation and the output force scale (not trained).

    - `mean`, `scale`: (k,) feature offsets and scales: `z = (x − mean) / scale`.
    - `force_scale`: () N, the unit of the network's force outputs.
    """

    mean: Float[Array, " k"]
    scale: Float[Array, " k"]
    force_scale: Float[Array, ""]

    def __call__(self, x):
        """`x` (..., k) → normalised (..., k)."""
        shape = (1,) * (x.ndim - 1) + self.mean.shape
        return (x - self.mean.reshape(shape)) / self.scale.reshape(shape)

    def to_dict(self) -> dict:
        return {k: np.asarray(getattr(self, k)).tolist() for k in ("mean", "scale", "force_scale")}

    @classmethod
    def from_dict(cls, d: dict) -> "Normalisation":
        return cls(mean=jnp.asarray(d["mean"], float), scale=jnp.asarray(d["scale"], float),
                   force_scale=jnp.asarray(d["force_scale"], float))

    @classmethod
    def identity(cls, k: int, force_scale: float = 1.0) -> "Normalisation":
        return cls(mean=jnp.zeros(k), scale=jnp.ones(k), force_scale=jnp.asarray(float(force_scale)))


def fit_normalisation(features: np.ndarray, force_scale: float, use_accel: bool,
                      cable_inputs: bool) -> Normalisation:
    """Normalisation from training features (N, k) (all samples, all cables).

    Each component is centred on its mean and divided by its standard deviation,
    floored at 10 % of the RMS magnitude of its 3-vector group (so a component that is
    constant on the training data, e.g. the vertical relative position on a level
    circle, is not blown up when it varies later). Cable mass and length are floored
    at 10 % of their mean magnitude (or 1e-3 when zero).
    """
    x = np.asarray(features, dtype=float)
    mean = x.mean(axis=0)
    std = x.std(axis=0)
    scale = np.empty_like(std)
    ng = 3 if use_accel else 2
    for g in range(ng):
        sl = slice(3 * g, 3 * g + 3)
        rms = np.sqrt(np.mean(np.sum(x[:, sl] ** 2, axis=-1)) / 3)
        scale[sl] = np.maximum(std[sl], max(0.1 * rms, 1e-9))
    if cable_inputs:
        for j in (3 * ng, 3 * ng + 1):
            scale[j] = max(std[j], 0.1 * abs(mean[j]), 1e-3)
    if not np.all(np.isfinite(scale)) or not np.all(np.isfinite(mean)):
        raise DataError("normalisation: training features are not finite")
    if not force_scale > 0:
        raise ConfigError(f"normalisation.force_scale: must be > 0 N, got {force_scale}")
    return Normalisation(mean=jnp.asarray(mean), scale=jnp.asarray(scale),
                         force_scale=jnp.asarray(float(force_scale), dtype=float))  # strong type, as loaded
