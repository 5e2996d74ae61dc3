"""Units, quaternion orders and frames of external records, and their conversion to
udeslung's conventions (SI; world frame z up; body frame x forward, y left, z up;
quaternions scalar-first, body→world; angular velocity in the body frame).

**World frames.** `enu` (x east, y north, z up) is udeslung's world frame as is.
`ned` (x north, y east, z down) is converted by `M = [[0,1,0],[1,0,0],[0,0,-1]]`
(a proper rotation: 180° about (1, 1, 0)/√2): `v_enu = M v_ned` for positions,
velocities and world-frame forces.

**Body frames.** `flu` (x forward, y left, z up) is udeslung's body frame as is.
`frd` (x forward, y right, z down; PX4/aerospace) is converted by `B = diag(1,-1,-1)`
(180° about x): `v_flu = B v_frd` for body-frame angular velocities and moments.
An attitude R (body→world) becomes `R_udeslung = M R B` (M = I for enu, B = I for flu).
Thrust magnitudes are unchanged (thrust along body +z in flu, along body −z in frd).
"""

import numpy as np

from ...errors import DataError
from ...system.rotations import quat_mul, rpy_to_quat

UNITS = {
    "time": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "velocity": {"m/s": 1.0, "cm/s": 1e-2, "mm/s": 1e-3},
    "rate": {"rad/s": 1.0, "deg/s": np.pi / 180.0},
    "angle": {"rad": 1.0, "deg": np.pi / 180.0},
    "force": {"N": 1.0},
    "moment": {"N m": 1.0, "Nm": 1.0, "N mm": 1e-3, "Nmm": 1e-3},
    "none": {"": 1.0, "-": 1.0, "1": 1.0},
}
"""Allowed units by quantity, with their factor to SI."""

ARRAY_KINDS = {
    "drone_pos": "length", "drone_vel": "velocity", "drone_quat": "none", "drone_omega": "rate",
    "load_pos": "length", "load_vel": "velocity", "load_quat": "none", "load_omega": "rate",
    "thrust": "force", "moment": "moment", "tension_drone": "force", "tension_load": "force",
}
"""The quantity of each dataset array (which units it accepts)."""

WORLD_FRAMES = ("enu", "ned")
BODY_FRAMES = ("flu", "frd")
QUAT_ORDERS = ("wxyz", "xyzw", "rpy")
OMEGA_FRAMES = ("body", "world")

_M = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
_B = np.diag([1.0, -1.0, -1.0])
_Q_M = np.array([0.0, 1.0, 1.0, 0.0]) / np.sqrt(2.0)  # quaternion of M
_Q_B = np.array([0.0, 1.0, 0.0, 0.0])  # quaternion of B


def unit_factor(quantity: str, unit: str, where: str) -> float:
    """SI factor of `unit` for `quantity`; ValueError naming `where` and the allowed units."""
    table = UNITS[quantity]
    key = unit.strip()
    if key not in table:
        allowed = ", ".join(f"[{u}]" for u in table if u) or "none"
        raise DataError(f"{where}: unit [{unit}] is not a unit of {quantity}; allowed {allowed}")
    return table[key]


def reorder_quat(q: np.ndarray, order: str) -> np.ndarray:
    """Attitudes in `order` → scalar-first quaternions (..., 4): "wxyz" (as is), "xyzw"
    (scalar-last), or "rpy": (..., 3) roll, pitch, yaw in radians, R = Rz(yaw) Ry(pitch) Rx(roll)."""
    if order == "rpy":
        return np.asarray(rpy_to_quat(q))
    return q if order == "wxyz" else q[..., [3, 0, 1, 2]]


_I = np.eye(3)


def world_matrix(world_frame: str) -> np.ndarray:
    return _M if world_frame == "ned" else _I


def body_matrix(body_frame: str) -> np.ndarray:
    return _B if body_frame == "frd" else _I


def convert_frames(name: str, x: np.ndarray, world_frame: str, body_frame: str,
                   omega_frame: str = "body") -> np.ndarray:
    """Array `name` (values in SI, quaternions scalar-first) from the record's frames to
    udeslung's. A world-frame angular velocity (`omega_frame="world"`) stays a world
    vector here (rotated by M); it is taken to the body frame later, with the attitude."""
    M, B = world_matrix(world_frame), body_matrix(body_frame)
    if name.endswith("_quat"):
        q = x
        if world_frame == "ned":
            q = np.asarray(quat_mul(np.broadcast_to(_Q_M, q.shape), q))
        if body_frame == "frd":
            q = np.asarray(quat_mul(q, np.broadcast_to(_Q_B, q.shape)))
        return q
    if name.endswith("_omega"):
        A = M if omega_frame == "world" else B
    elif name == "moment":
        A = B
    elif name == "thrust":
        return x
    else:
        A = M
    return x if A is _I else x @ A.T
