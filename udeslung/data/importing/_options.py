"""Import options, and reading config files (JSON or TOML) such as the params file."""

import dataclasses
import math
import os

import numpy as np

from ..._toml import read_config_file
from ..._validate import describe, json_array
from ...errors import ConfigError
from ...system.params import _FIELDS, SystemParams
from ...system.presets import get_preset
from ._conventions import BODY_FRAMES, OMEGA_FRAMES, QUAT_ORDERS, WORLD_FRAMES

INTERPOLATIONS = ("cubic", "linear")
_REAL = int | float | np.integer | np.floating


def _opt_fail(name: str, msg: str):
    raise ConfigError(f"import option '{name}': {msg}", field=name)


@dataclasses.dataclass(frozen=True)
class ImportOptions:
    """How an external record is converted (validated on construction).

    - `dt`: s, > 0, or None. Time base: a uniform grid of step `dt` over the time span
      every array covers; None: the timestamps of the first source's time column that
      lie in that span.
    - `interp`: "cubic" (not-a-knot cubic spline) or "linear" for vector arrays.
      Quaternions are always interpolated by SLERP.
    - `derive_velocities`: derive missing `*_vel` from positions and missing `*_omega`
      from quaternions with the smoothing differentiator (flagged in the dataset's
      `params` JSON, `settings.derived`); False: missing velocities are an error.
    - `window` (odd, 3…201 samples), `order` (1 ≤ order < window): the differentiator's
      local-polynomial window and degree.
    - `world_frame`: "enu" or "ned"; `body_frame`: "flu", "frd", or None for the usual
      pairing (flu with enu, frd with ned).
    - `omega_frame`: "body" or "world", the frame of angular velocities (default for
      every record; a mapping file may set it per array).
    - `quat_order`: "wxyz" (scalar-first), "xyzw" (scalar-last) or "rpy" (roll, pitch,
      yaw angles, R = Rz(yaw) Ry(pitch) Rx(roll)) for NPZ/HDF5 attitude arrays (default;
      a mapping file may set it per array). CSV columns are named, so CSV needs no order.
    - `quat_tol`: source quaternions must have |‖q‖ − 1| ≤ quat_tol (0 < quat_tol ≤ 0.1);
      they are then normalised.
    - `ignore_unknown`: ignore CSV columns that are not in the layout (otherwise an error).
    - `t0`, `t1`: s on the record's own clock, or None: keep only the samples of the time
      base in [t0, t1] (inclusive), e.g. to drop a recorded ramp-up; t0 < t1. Velocities
      are derived and arrays interpolated on the whole record first, so the cut has no
      end effects of its own.
    """

    dt: float | None = None
    interp: str = "cubic"
    derive_velocities: bool = False
    window: int = 11
    order: int = 3
    world_frame: str = "enu"
    body_frame: str | None = None
    omega_frame: str = "body"
    quat_order: str = "wxyz"
    quat_tol: float = 1e-3
    ignore_unknown: bool = False
    t0: float | None = None
    t1: float | None = None

    def __post_init__(self):
        if self.dt is not None:
            if isinstance(self.dt, bool) or not isinstance(self.dt, _REAL):
                _opt_fail("dt", f"expected a number of seconds > 0, got {self.dt!r}")
            if not (math.isfinite(self.dt) and self.dt > 0):
                _opt_fail("dt", f"must be a finite number of seconds > 0, got {self.dt}")
        for name, allowed in (("interp", INTERPOLATIONS), ("world_frame", WORLD_FRAMES),
                              ("omega_frame", OMEGA_FRAMES), ("quat_order", QUAT_ORDERS)):
            if getattr(self, name) not in allowed:
                _opt_fail(name, f"must be one of {list(allowed)}, got {getattr(self, name)!r}")
        if self.body_frame is not None and self.body_frame not in BODY_FRAMES:
            _opt_fail("body_frame", f"must be one of {list(BODY_FRAMES)}, got {self.body_frame!r}")
        for name in ("window", "order"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                _opt_fail(name, f"expected an integer, got {v!r}")
        if not (3 <= self.window <= 201 and self.window % 2 == 1):
            _opt_fail("window", f"must be an odd number of samples in [3, 201], got {self.window}")
        if not 1 <= self.order < self.window:
            _opt_fail("order", f"must be in [1, window - 1] = [1, {self.window - 1}], got {self.order}")
        if isinstance(self.quat_tol, bool) or not isinstance(self.quat_tol, _REAL) or not (
            0 < self.quat_tol <= 0.1
        ):
            _opt_fail("quat_tol", f"must be in (0, 0.1], got {self.quat_tol!r}")
        for name in ("derive_velocities", "ignore_unknown"):
            if not isinstance(getattr(self, name), bool):
                _opt_fail(name, f"expected true or false, got {getattr(self, name)!r}")
        for name in ("t0", "t1"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, _REAL) or not math.isfinite(v)):
                _opt_fail(name, f"expected a finite number of seconds, got {v!r}")
            if v is not None:
                object.__setattr__(self, name, float(v))
        if self.t0 is not None and self.t1 is not None and not self.t0 < self.t1:
            _opt_fail("t1", f"must be after t0 = {self.t0:.9g} s, got {self.t1:.9g} s (an empty time span)")
        # plain Python numbers (NumPy scalars would not serialise to the dataset's JSON)
        object.__setattr__(self, "dt", None if self.dt is None else float(self.dt))
        object.__setattr__(self, "quat_tol", float(self.quat_tol))
        object.__setattr__(self, "window", int(self.window))
        object.__setattr__(self, "order", int(self.order))

    @property
    def body(self) -> str:
        """The body frame in effect ("flu" or "frd")."""
        if self.body_frame is not None:
            return self.body_frame
        return "frd" if self.world_frame == "ned" else "flu"


def params_from_config(d: dict, where: str = "params") -> SystemParams:
    """`SystemParams` from a config dict: the SystemParams fields (SI units, udeslung
    frames: `attach` in the load body frame, x forward, z up), optionally with
    `preset = "<name>"`, whose fields the others then override.

    Every field is a number or a (nested) list of numbers: a boolean (`true`), a string
    (`"0.225"`), null or a table is an error naming the field, never converted. The
    result must lie within the wide physical bounds of `udeslung.data.dataset.BOUNDS`
    (a unit mistake otherwise)."""
    from ..dataset import check_bounds

    d = dict(d)
    preset = d.pop("preset", None)
    unknown = sorted(set(d) - set(_FIELDS))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: preset, {', '.join(_FIELDS)}")
    values = {k: json_array(f"{where}: field '{k}'", v) for k, v in d.items()}
    try:
        if preset is not None:
            if not isinstance(preset, str):
                raise ConfigError(f"preset must be a preset name (a string), got {describe(preset)}")
            p = get_preset(preset, **values)
        else:
            missing = [k for k in ("drone_mass", "drone_inertia", "load_mass", "load_inertia", "attach",
                                   "cable_length") if k not in values]
            if missing:
                raise ConfigError(f"missing field(s) {missing} (or give preset = \"<name>\")")
            p = SystemParams(**values)
    except ValueError as e:
        raise ConfigError(f"{where}: {e}") from None
    check_bounds(p, where)
    return p


def load_params_file(path: str | os.PathLike) -> SystemParams:
    """`SystemParams` from a `.json` or `.toml` file (see `params_from_config`)."""
    return params_from_config(read_config_file(path, "params file"), f"params file {os.fspath(path)}")
