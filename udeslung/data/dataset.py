"""The udeslung dataset format: one `.npz` file per record (see `docs/dataset.md`).

SI units, world frame unless stated, time-major, n drones:

| array | shape | meaning |
|---|---|---|
| `t` | (T,) | time, s, strictly increasing |
| `drone_pos`, `drone_vel` | (T, n, 3) | drone CoM position (m) and velocity (m/s), world |
| `drone_quat` | (T, n, 4) | unit quaternion (w, x, y, z), body→world |
| `drone_omega` | (T, n, 3) | angular velocity, rad/s, drone body frame |
| `load_pos`, `load_vel` | (T, 3) | load CoM, world |
| `load_quat` | (T, 4) | unit quaternion (w, x, y, z), body→world |
| `load_omega` | (T, 3) | rad/s, load body frame |
| `thrust` | (T, n) | collective thrust, N, along drone body z |
| `moment` | (T, n, 3) | N m, drone body frame |
| `tension_drone` | (T, n, 3) | force cable i applies to drone i, N, world (optional) |
| `tension_load` | (T, n, 3) | force cable i applies to the load at ρ_i, N, world (optional) |
| `cable_pos`, `cable_vel` | (T, n, K, 3) | K ≥ 1 interior cable nodes (`CABLE_SHAPE`), world (optional) |
| `params` | () str | JSON: `format_version`, `params` (SystemParams fields), `generator`, `settings` |

Extra arrays (names not above) are kept in `Dataset.extras`.

**Checks.** A `Dataset` is validated on construction (`load_dataset`, the importer,
`Dataset(...)`): the format (arrays, shapes, dtypes, finite values, `params` JSON
whose fields are numbers or lists of numbers, never booleans or strings), then what
a unit mistake shows (`DatasetError`, one line naming the quantity, the value found
and the likely mistake):

- the chord of each cable, the distance from drone i to its attachment point
  `load_pos + R(load_quat) attach_i`, at every sample: at most
  `CHORD_MAX_FACTOR · L + CHORD_MAX_SLACK` (1.5 L + 0.05 m) and at least
  `CHORD_MIN_FACTOR · L` (0.05 L). A taut elastic cable is a little longer than L and a
  sagging cable with mass spans about half its length or more, far inside both; a
  length in mm or cm where metres are expected is a factor 100–1000 outside them;
- positions against velocities: where a body moves (its displacement over strides of
  about `VELOCITY_STRIDE_S`, 0.05 s, exceeds `MOVING_M`, 5 mm, rms), that displacement
  against the recorded velocity integrated over the same stride: their ratio must lie
  in `VELOCITY_RATIO` (0.1–10; a time-unit mistake gives about 1000 or 1/1000). A
  record sampled too coarsely to integrate its velocities (rms change of the velocity
  between samples over `RESOLVED` = 0.5 times its rms) is not checked;
- the parameters within wide physical bounds (`BOUNDS`): drone and load mass
  1e-6–1e4 kg, cable mass 0–1e4 kg, cable length 1e-3–1e3 m, |attach_i| ≤ 1e3 m,
  inertia eigenvalues 1e-12–1e6 kg m², EA 1e-3–1e12 N, damping ≤ 1e6 N s, drag
  ≤ 1e6 N s/m, g ≤ 100 m/s²;
- a sample rate (1 / the median step) outside `RATE_HZ` (1 Hz–100 kHz) is a
  `udeslung.errors.DataWarning`, not an error.

`Dataset.slice` skips the second group (a part of a checked record).

**Limits.** `load_dataset` reads the `.npy` headers inside the `.npz` before any
array data and refuses a record with more than `MAX_SAMPLES` (10^6) samples, or
whose arrays hold more than `MAX_BYTES` (2 GiB); `udeslung import npz` cuts
(`--t0/--t1`) or decimates (`--dt`) such a record into one that fits.
"""

import contextvars
import dataclasses
import json
import os
import struct
import warnings
import zipfile
from typing import Any

import numpy as np

from .._validate import describe, json_array
from ..errors import ConfigError, DataError, DataWarning
from ..files import atomic_open
from ..system.params import _FIELDS, SystemParams, thrust_from_json

__all__ = ["BOUNDS", "CABLE_SHAPE", "CHORD_MAX_FACTOR", "CHORD_MAX_SLACK", "CHORD_MIN_FACTOR", "Dataset",
           "DatasetError", "FORMAT_VERSION", "MAX_BYTES", "MAX_SAMPLES", "MOVING_M", "NpyHeader", "OPTIONAL",
           "QUAT_NORM_TOL", "RATE_HZ", "REQUIRED", "RESOLVED", "VELOCITY_RATIO", "VELOCITY_STRIDE_S",
           "check_bounds", "check_plausible", "dataset_from_solution", "initial_state", "load_dataset",
           "make_meta", "npz_headers", "save_dataset", "too_large_hint"]

FORMAT_VERSION = 1

_BODY = ("pos", "vel", "quat", "omega")
REQUIRED = (
    "t", "drone_pos", "drone_vel", "drone_quat", "drone_omega",
    "load_pos", "load_vel", "load_quat", "load_omega", "thrust", "moment",
)
OPTIONAL = ("tension_drone", "tension_load")
CABLE_SHAPE = ("cable_pos", "cable_vel")
"""Optional arrays (T, n, K, 3) of the cable's shape: K ≥ 1 interior nodes of cable i,
ordered from the drone end to the load end, node k (1-based) at unstretched arc length
k/(K+1)·L from the drone (for a chain of K + 1 equal rigid links: its K joints);
positions m and velocities m/s, world frame. Both or neither."""

QUAT_NORM_TOL = 1e-6
"""How far a dataset's attitude quaternions may be from unit norm."""

MAX_SAMPLES = 10**6
"""The most samples the commands that make a dataset on a time grid (`generate`,
`simulate`, `import --dt`) accept, and the most `load_dataset` reads: a million
3-drone states are about 0.3 GB."""

MAX_BYTES = 2 * 2**30
"""The most bytes of array data `load_dataset` reads from one record (2 GiB: a
million samples of a 3-drone record with every extra `udeslung generate` writes fit)."""

CHORD_MAX_FACTOR = 1.5
CHORD_MAX_SLACK = 0.05  # m
CHORD_MIN_FACTOR = 0.05
VELOCITY_STRIDE_S = 0.05
MOVING_M = 5e-3
VELOCITY_RATIO = (0.1, 10.0)
RESOLVED = 0.5  # the velocity check needs rms |v_k+1 - v_k| <= RESOLVED rms |v|
RATE_HZ = (1.0, 1e5)

BOUNDS = {
    "drone_mass": (1e-6, 1e4, "kg"),
    "load_mass": (1e-6, 1e4, "kg"),
    "cable_mass": (0.0, 1e4, "kg"),
    "cable_length": (1e-3, 1e3, "m"),
    "attach": (0.0, 1e3, "m"),  # |attach_i|
    "drone_inertia": (1e-12, 1e6, "kg m^2"),  # eigenvalues
    "load_inertia": (1e-12, 1e6, "kg m^2"),
    "cable_ea": (1e-3, 1e12, "N"),
    "cable_damping": (0.0, 1e6, "N s"),
    "drone_drag": (0.0, 1e6, "N s/m"),
    "load_drag": (0.0, 1e6, "N s/m"),
    "g": (0.0, 100.0, "m/s^2"),
    "thrust_max": (1e-3, float("inf"), "N"),
}
"""Wide physical bounds (low, high, unit) of each `SystemParams` field, inclusive:
outside them a value is a unit mistake (grams for kilograms, millimetres for metres)."""

_PLAUSIBILITY = contextvars.ContextVar("udeslung_dataset_plausibility", default=True)


class DatasetError(DataError):
    """A dataset file or array that does not follow the format."""


@dataclasses.dataclass(frozen=True)
class Dataset:
    """One record in the dataset format (NumPy float64 arrays, shapes above).

    `meta` is the decoded `params` JSON; `meta["params"]` holds every `SystemParams`
    field. `cable_pos`, `cable_vel` (T, n, K, 3), world, m and m/s: the optional cable
    shape (`CABLE_SHAPE`), None when the record has none. Construct with
    `Dataset(...)`: it validates on construction (the module's **Checks**).
    """

    t: np.ndarray
    drone_pos: np.ndarray
    drone_vel: np.ndarray
    drone_quat: np.ndarray
    drone_omega: np.ndarray
    load_pos: np.ndarray
    load_vel: np.ndarray
    load_quat: np.ndarray
    load_omega: np.ndarray
    thrust: np.ndarray
    moment: np.ndarray
    tension_drone: np.ndarray | None
    tension_load: np.ndarray | None
    meta: dict
    extras: dict = dataclasses.field(default_factory=dict)
    source: str = "<memory>"
    cable_pos: np.ndarray | None = None
    cable_vel: np.ndarray | None = None

    def __post_init__(self):
        params = _validate(self)
        if _PLAUSIBILITY.get():
            check_plausible(self, params)

    @property
    def n(self) -> int:
        return self.drone_pos.shape[1]

    @property
    def has_tensions(self) -> bool:
        return self.tension_drone is not None and self.tension_load is not None

    @property
    def has_cable_shape(self) -> bool:
        return self.cable_pos is not None and self.cable_vel is not None

    def system_params(self) -> SystemParams:
        return SystemParams.from_dict(self.meta["params"])

    def slice(self, start: int, stop: int, step: int = 1) -> "Dataset":
        """Samples `start:stop:step` (same meta). The format is checked again, the
        plausibility checks are not (the record they held for is this one's whole)."""
        kw = {k: getattr(self, k) for k in REQUIRED + OPTIONAL + CABLE_SHAPE}
        kw = {k: (None if v is None else v[start:stop:step]) for k, v in kw.items()}
        extras = {k: v[start:stop:step] for k, v in self.extras.items()
                  if v.ndim and v.shape[0] == self.t.shape[0]}
        token = _PLAUSIBILITY.set(False)
        try:
            return Dataset(**kw, meta=self.meta, extras=extras, source=self.source)
        finally:
            _PLAUSIBILITY.reset(token)


def _err(source, msg):
    raise DatasetError(" ".join(f"dataset {source}: {msg}".split()))


def _params(src: str, meta) -> SystemParams:
    """The `SystemParams` of the `params` JSON `meta` (checked: an object, version 1,
    every field a number or a list of numbers)."""
    if not isinstance(meta, dict) or not isinstance(meta.get("params"), dict):
        _err(src, "'params' JSON must be an object with a 'params' entry (the SystemParams fields)")
    version = meta.get("format_version")
    if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:
        found = "None (missing)" if "format_version" not in meta else describe(version)
        _err(src, f"format_version is {found}; expected the integer {FORMAT_VERSION} (this udeslung reads "
                  f"version {FORMAT_VERSION})")
    fields = thrust_from_json(meta["params"])
    for k in _FIELDS:
        if k in fields:
            try:
                json_array(f"'params' field '{k}'", fields[k])
            except ConfigError as e:
                _err(src, str(e))
    try:
        return SystemParams.from_dict(fields)
    except (ValueError, TypeError) as e:
        _err(src, f"'params' are invalid: {e}")


def _n_source(p: SystemParams) -> str:
    return f"n={p.n} drones from the params (attach has {p.n} rows)"


def _validate(ds: Dataset) -> SystemParams:
    """The format checks; returns the record's `SystemParams`. The number of drones n
    comes from the params, T from `t`: an array of another shape is reported against
    them (never against a shape read from the bad array itself)."""
    src = ds.source
    p = _params(src, ds.meta)
    n = p.n
    t = ds.t
    if not isinstance(t, np.ndarray) or t.ndim != 1 or t.shape[0] < 2:
        _err(src, f"array 't' must have shape (T,) with T >= 2, got {getattr(t, 'shape', type(t).__name__)}")
    T = t.shape[0]
    dp = ds.drone_pos
    if (isinstance(dp, np.ndarray) and dp.ndim == 3 and dp.shape[0] == T and dp.shape[2] == 3
            and dp.shape[1] != n and getattr(ds.thrust, "shape", None) == dp.shape[:2]):
        _err(src, f"'params' describe n={n} drones but the arrays have n={dp.shape[1]}")
    shapes = {
        "t": (T,), "drone_pos": (T, n, 3), "drone_vel": (T, n, 3), "drone_quat": (T, n, 4),
        "drone_omega": (T, n, 3), "load_pos": (T, 3), "load_vel": (T, 3), "load_quat": (T, 4),
        "load_omega": (T, 3), "thrust": (T, n), "moment": (T, n, 3),
        "tension_drone": (T, n, 3), "tension_load": (T, n, 3),
    }
    for name, shape in shapes.items():
        a = getattr(ds, name)
        if a is None:
            if name in OPTIONAL:
                continue
            _err(src, f"missing array '{name}'")
        if not isinstance(a, np.ndarray) or a.dtype.kind != "f":
            _err(src, f"array '{name}' must be a floating-point array, got dtype "
                      f"{getattr(a, 'dtype', type(a))}")
        if a.shape != shape:
            hint = ""
            if sorted(a.shape) == sorted(shape):
                hint = "; transposed? (time is the first axis, then the drone)"
            _err(src, f"array '{name}' has shape {a.shape}, expected {shape} (T={T} samples from 't', "
                      f"{_n_source(p)}){hint}")
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            _err(src, f"array '{name}' has a non-finite value (NaN or inf) at index "
                      f"{tuple(int(i) for i in bad)}")
    if (ds.tension_drone is None) != (ds.tension_load is None):
        _err(src, "arrays 'tension_drone' and 'tension_load' must be given together or not at all")
    _validate_cable_shape(ds, T, n)
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        _err(src, f"array 't' must be strictly increasing; t[{i}]={t[i]} and t[{i + 1}]={t[i + 1]}")
    for name in ("drone_quat", "load_quat"):
        dev = np.abs(np.linalg.norm(getattr(ds, name), axis=-1) - 1.0)
        if np.max(dev) > QUAT_NORM_TOL:
            _err(src, f"array '{name}' must hold unit quaternions (|q| = 1 within {QUAT_NORM_TOL:g}), "
                      f"worst |q| - 1 = {np.max(dev):.3g}")
    return p


def _validate_cable_shape(ds: Dataset, T: int, n: int) -> None:
    """`cable_pos`, `cable_vel`: both or neither, floating, (T, n, K, 3) with the same
    K ≥ 1, finite."""
    src = ds.source
    if (ds.cable_pos is None) != (ds.cable_vel is None):
        _err(src, "arrays 'cable_pos' and 'cable_vel' must be given together or not at all")
    if ds.cable_pos is None:
        return
    k = ds.cable_pos.shape[2] if isinstance(ds.cable_pos, np.ndarray) and ds.cable_pos.ndim == 4 else None
    for name in CABLE_SHAPE:
        a = getattr(ds, name)
        if not isinstance(a, np.ndarray) or a.dtype.kind != "f":
            _err(src, f"array '{name}' must be a floating-point array, got dtype "
                      f"{getattr(a, 'dtype', type(a))}")
        if k is None or k < 1 or a.shape != (T, n, k, 3):
            want = f"({T}, {n}, {k}, 3)" if k is not None and k >= 1 else f"({T}, {n}, K, 3) with K >= 1"
            _err(src, f"array '{name}' has shape {a.shape}, expected {want} (T={T}, n={n})")
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            _err(src, f"array '{name}' has a non-finite value (NaN or inf) at index "
                      f"{tuple(int(i) for i in bad)}")


# --- plausibility: what a unit mistake shows --------------------------------------------


def check_bounds(p: SystemParams, where: str) -> None:
    """Every field of `p` within `BOUNDS`; a `ConfigError` `WHERE: field 'F': ...` naming
    the value, the bounds and the likely unit mistake otherwise."""
    for name, (low, high, unit) in BOUNDS.items():
        v = np.asarray(getattr(p, name), dtype=np.float64)
        if name == "attach":
            v = np.linalg.norm(v, axis=-1)
            what = "|attach_i|"
        elif name.endswith("inertia"):
            v = np.linalg.eigvalsh(v)
            what = "an eigenvalue"
        else:
            what = "a value" if v.ndim else "the value"
        bad = (v < low) | (v > high)
        if np.any(bad):
            x = float(v[bad].flat[0])
            hint = ""
            if unit in ("kg", "m") and x > high:
                hint = f" (in {'g' if unit == 'kg' else 'mm'} where {unit} is expected?)"
            raise ConfigError(f"{where}: field '{name}': {what} is {x:.4g} {unit}, outside the physical "
                              f"bounds [{low:g}, {high:g}] {unit} udeslung accepts{hint}")


def _rotations(q: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4), (w, x, y, z)."""
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def _chords(drone_pos, load_pos, rot, attach) -> np.ndarray:
    """(T, n) distances from each drone to its attachment point."""
    points = load_pos[:, None, :] + np.einsum("tij,nj->tni", rot, attach)
    return np.linalg.norm(drone_pos - points, axis=-1)


def _chord_ok(chord, length) -> bool:
    """Every chord plausible, and typical of a cable (median chord / L in 0.5–1.6)."""
    typical = np.median(chord / length, axis=0)
    return bool(np.all(chord <= CHORD_MAX_FACTOR * length + CHORD_MAX_SLACK)
                and np.all(chord >= CHORD_MIN_FACTOR * length)
                and np.all((typical >= 0.5) & (typical <= 1.6)))


def _chord_hint(ds: Dataset, rot, attach, length) -> str:
    """The unit mistake that would make every chord plausible, if one does."""
    chord = _chords(ds.drone_pos, ds.load_pos, rot, attach)
    for factor, unit in ((1e-3, "mm"), (1e-2, "cm")):
        if _chord_ok(_chords(ds.drone_pos * factor, ds.load_pos * factor, rot, attach), length):
            return f"drone_pos and load_pos in {unit} where metres are expected?"
        if _chord_ok(_chords(ds.drone_pos, ds.load_pos, rot, attach * factor), length):
            return f"attach in {unit} where metres are expected?"
        if _chord_ok(chord, length * factor):
            return f"cable_length in {unit} where metres are expected?"
        if _chord_ok(chord, length / factor):
            return f"cable_length {1 / factor:g}x too short (in km, or a slip of the exponent?)"
    return "check the units of drone_pos, load_pos, attach and cable_length (metres)"


def _check_chords(ds: Dataset, p: SystemParams) -> None:
    length = np.asarray(p.cable_length, dtype=np.float64)
    attach = np.asarray(p.attach, dtype=np.float64)
    rot = _rotations(ds.load_quat)
    chord = _chords(ds.drone_pos, ds.load_pos, rot, attach)
    high = CHORD_MAX_FACTOR * length + CHORD_MAX_SLACK
    low = CHORD_MIN_FACTOR * length
    over, under = chord / high, low / np.maximum(chord, 1e-300)
    for excess, bound in ((over, f"at most {CHORD_MAX_FACTOR:g} L + {CHORD_MAX_SLACK:g} m"),
                          (under, f"at least {CHORD_MIN_FACTOR:g} L")):
        if np.max(excess) <= 1.0:
            continue
        k, i = np.unravel_index(int(np.argmax(excess)), excess.shape)
        c, L = float(chord[k, i]), float(length[i])
        _err(ds.source, f"cable {i + 1}: the distance from drone {i + 1} to its attachment point "
                        f"(load_pos + R(load_quat) attach[{i}]) is {c:.4g} m at sample {k} "
                        f"(t = {float(ds.t[k]):.6g} s), {c / L:.3g} times cable_length = {L:.4g} m; a cable "
                        f"spans {bound}: {_chord_hint(ds, rot, attach, length)}")


def _time_hint(ratio: float) -> str:
    if ratio == np.inf:
        return "the recorded velocities are zero while the positions move"
    big = ratio > 1
    r = ratio if big else 1 / ratio
    for factor, short, long_ in ((1e3, "ms", "mm/s"), (1e6, "us", "um/s")):
        if factor / 3 <= r <= factor * 3:
            if big:
                return (f"timestamps {factor:g}x too small (seconds labelled {short}, e.g. a CSV header "
                        f"t[{short}] on seconds?) or velocities {factor:g}x too small "
                        f"(m/s labelled {long_}?)")
            return (f"timestamps {factor:g}x too large ({short} labelled seconds, e.g. a CSV header t[s] on "
                    f"{short}?) or velocities {factor:g}x too large ({long_} labelled m/s?)")
    return f"the timestamps or the velocities {'too small' if big else 'too large'} by about {r:.3g}x?"


def _check_velocities(ds: Dataset) -> None:
    t = ds.t
    step = float(np.median(np.diff(t)))
    stride = int(min(max(1, round(VELOCITY_STRIDE_S / step)), t.shape[0] - 1))
    dt = np.diff(t)
    for pos, vel in (("drone_pos", "drone_vel"), ("load_pos", "load_vel")):
        x, v = getattr(ds, pos), getattr(ds, vel)
        w = dt.reshape((-1,) + (1,) * (v.ndim - 1))
        integral = np.concatenate([np.zeros_like(v[:1]), np.cumsum(0.5 * (v[1:] + v[:-1]) * w, axis=0)])
        moved = np.sqrt(np.mean(np.sum((x[stride:] - x[:-stride]) ** 2, axis=-1)))
        integrated = np.sqrt(np.mean(np.sum((integral[stride:] - integral[:-stride]) ** 2, axis=-1)))
        speed = np.sqrt(np.mean(np.sum(v**2, axis=-1)))
        change = np.sqrt(np.mean(np.sum(np.diff(v, axis=0) ** 2, axis=-1)))
        if max(moved, integrated) < MOVING_M or change > RESOLVED * speed:
            continue  # at rest, or sampled too coarsely for the trapezoid (the same in any time unit)
        ratio = moved / integrated if integrated > 0 else np.inf
        if not VELOCITY_RATIO[0] <= ratio <= VELOCITY_RATIO[1]:
            span = float(t[stride] - t[0])
            _err(ds.source, f"arrays '{pos}' and '{vel}' disagree: over steps of {stride} samples "
                            f"({span:.3g} s) the positions move {moved:.3g} m (rms) but the velocities "
                            f"integrate to {integrated:.3g} m, a ratio of {ratio:.3g} (expected about 1, "
                            f"allowed {VELOCITY_RATIO[0]:g}-{VELOCITY_RATIO[1]:g}): {_time_hint(ratio)}")


def _check_rate(ds: Dataset) -> None:
    step = float(np.median(np.diff(ds.t)))
    rate = 1.0 / step
    if RATE_HZ[0] <= rate <= RATE_HZ[1]:
        return
    hint = ("milliseconds labelled seconds?" if rate < RATE_HZ[0]
            else "seconds labelled milliseconds or microseconds?")
    warnings.warn(f"dataset {ds.source}: sample rate {rate:.3g} Hz (median step {step:.3g} s) is outside "
                  f"{RATE_HZ[0]:g} Hz - {RATE_HZ[1] / 1e3:g} kHz: timestamps in the wrong unit ({hint})",
                  DataWarning, stacklevel=4)


def check_plausible(ds: Dataset, params: SystemParams | None = None) -> None:
    """The module's second group of **Checks** (chords, positions against velocities,
    physical bounds: `DatasetError`; the sample rate: `DataWarning`)."""
    p = ds.system_params() if params is None else params
    with np.errstate(all="ignore"):
        _check_chords(ds, p)
        _check_velocities(ds)
    try:
        check_bounds(p, "'params'")
    except ConfigError as e:
        _err(ds.source, str(e))
    _check_rate(ds)


def save_dataset(path: str | os.PathLike, ds: Dataset) -> None:
    """Write `ds` to `path` (.npz, uncompressed; atomically and durably,
    `udeslung.files.atomic_open`); the parent folder is created if missing."""
    arrays = {k: getattr(ds, k) for k in REQUIRED + OPTIONAL + CABLE_SHAPE if getattr(ds, k) is not None}
    arrays.update(ds.extras)
    arrays["params"] = np.array(json.dumps(ds.meta))
    with atomic_open(path, "wb") as f:
        np.savez(f, **arrays)


@dataclasses.dataclass(frozen=True)
class NpyHeader:
    """What the `.npy` header of one `.npz` member says, read before its data.

    `offset`: where the array data start in the `.npz` file, for a member stored
    uncompressed (None for a compressed one)."""

    key: str
    shape: tuple[int, ...]
    dtype: np.dtype
    fortran_order: bool
    offset: int | None

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) * self.dtype.itemsize

    @property
    def samples(self) -> int | None:
        return self.shape[0] if self.shape else None


def _read_header(f, version):
    if version == (1, 0):
        return np.lib.format.read_array_header_1_0(f)
    if version == (2, 0):
        return np.lib.format.read_array_header_2_0(f)
    return np.lib.format._read_array_header(f, version)  # 3.0: the 2.0 layout with UTF-8 names


def npz_headers(path: str, label: str) -> dict[str, NpyHeader]:
    """The `.npy` headers of every member of the `.npz` at `path` (names without
    `.npy`), reading no array data. `DatasetError` `LABEL: ...` for a file that is not
    a readable zip or a member that is not a `.npy` array."""
    out = {}
    try:
        with zipfile.ZipFile(path) as zf, open(path, "rb") as raw:
            for info in zf.infolist():
                if info.is_dir():
                    continue
                key = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
                with zf.open(info) as f:
                    try:
                        shape, fortran, dtype = _read_header(f, np.lib.format.read_magic(f))
                    except ValueError as e:
                        raise DatasetError(" ".join(f"{label}: array '{key}' is not a .npy array ({e})"
                                                    .split())) from None
                    start = f.tell()
                offset = None
                if info.compress_type == zipfile.ZIP_STORED:
                    raw.seek(info.header_offset)
                    local = raw.read(30)
                    if local[:4] != b"PK\x03\x04":
                        raise zipfile.BadZipFile(f"bad local header of member {info.filename!r}")
                    name_len, extra_len = struct.unpack("<HH", local[26:30])
                    offset = info.header_offset + 30 + name_len + extra_len + start
                out[key] = NpyHeader(key, tuple(int(s) for s in shape), np.dtype(dtype), bool(fortran),
                                     offset)
    except (zipfile.BadZipFile, OSError, EOFError, struct.error, NotImplementedError) as e:
        raise DatasetError(" ".join(f"{label}: not a readable .npz file ({e})".split())) from None
    return out


def too_large_hint(path: str) -> str:
    """How to import a part of a record that is too large (one line)."""
    return (f"cut it into a record that fits, e.g. `udeslung import npz {path} --map MAP.toml --params "
            "PARAMS.json --t0 A --t1 B --out PART.npz` (a span of at most "
            f"{MAX_SAMPLES:,} samples), or decimate it with `--dt DT` (docs/import.md, 'Large records')")


def _check_size(path: str, headers: dict[str, NpyHeader]) -> None:
    """Refuse, from the headers alone, a record over `MAX_SAMPLES` or `MAX_BYTES`."""
    for h in sorted(headers.values(), key=lambda h: (h.key != "t", h.key)):
        if h.samples is not None and h.samples > MAX_SAMPLES:
            raise DatasetError(f"dataset {path}: array '{h.key}' has {h.samples:,} samples, more than "
                               f"udeslung reads ({MAX_SAMPLES:,}, MAX_SAMPLES); {too_large_hint(path)}")
    total = sum(h.nbytes for h in headers.values())
    if total > MAX_BYTES:
        raise DatasetError(f"dataset {path}: its arrays hold {total / 2**30:.3g} GiB, more than udeslung "
                           f"reads ({MAX_BYTES / 2**30:g} GiB, MAX_BYTES); {too_large_hint(path)}")


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Read and validate a dataset; raises `DatasetError` naming the problem.

    The `.npy` headers are read first: a record over `MAX_SAMPLES` samples or
    `MAX_BYTES` is refused before any array data is read."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise DatasetError(f"dataset {path}: file not found")
    if not zipfile.is_zipfile(path):
        raise DatasetError(f"dataset {path}: not a readable .npz file (not a zip archive)")
    headers = npz_headers(path, f"dataset {path}")
    for h in headers.values():
        if h.dtype.hasobject:
            raise DatasetError(f"dataset {path}: array '{h.key}' cannot be read without pickle (object dtype "
                               f"{h.dtype}); pickle is never allowed")
    _check_size(path, headers)
    data = {}
    try:
        with np.load(path, allow_pickle=False) as z:
            for k in z.files:
                try:
                    data[k] = z[k]
                except ValueError as e:  # object arrays need pickle, which is never allowed
                    raise DatasetError(f"dataset {path}: array '{k}' cannot be read without pickle "
                                       f"(object dtype?): {e}") from None
                if not isinstance(data[k], np.ndarray):  # a zip member that is not .npy
                    raise DatasetError(f"dataset {path}: array '{k}' is not a .npy array")
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise DatasetError(" ".join(f"dataset {path}: not a readable .npz file ({e})".split())) from None
    if "params" not in data:
        raise DatasetError(f"dataset {path}: missing array 'params'")
    raw = data.pop("params")
    if raw.shape != () or raw.dtype.kind not in "US":
        raise DatasetError(f"dataset {path}: array 'params' must be a 0-d string holding JSON, got dtype "
                           f"{raw.dtype} and shape {raw.shape}")
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as e:
        raise DatasetError(f"dataset {path}: 'params' is not valid JSON ({e})") from None
    for k, v in data.items():
        if k not in REQUIRED + OPTIONAL + CABLE_SHAPE and v.dtype.kind not in "fiub":
            raise DatasetError(f"dataset {path}: extra array '{k}' must be numeric, got dtype {v.dtype}")
    for k in REQUIRED:
        if k not in data:
            raise DatasetError(f"dataset {path}: missing array '{k}'")
    kw: dict[str, Any] = {k: data.pop(k) for k in REQUIRED}
    for k in OPTIONAL + CABLE_SHAPE:
        kw[k] = data.pop(k, None)
    return Dataset(**kw, meta=meta, extras=data, source=path)


def make_meta(params: SystemParams, generator: str, settings: dict | None = None, **more) -> dict:
    return {"format_version": FORMAT_VERSION, "params": params.to_dict(), "generator": generator,
            "settings": settings or {}, **more}


def dataset_from_solution(sol, params: SystemParams, generator: str, settings: dict | None = None,
                          **more) -> Dataset:
    """A `Dataset` from an (unbatched) `Solution` of `simulate`. The quaternions are
    written normalised: a solver's step leaves their norm off 1 by its truncation error
    (of order 1e-4 over a fast 10 s flight at a 2 ms RK4 step), while the attitude they
    stand for is that of the normalised quaternion (`quat_to_rot`)."""
    s = sol.states
    f = lambda x: np.asarray(x, dtype=np.float64)
    unit = lambda q: q / np.linalg.norm(q, axis=-1, keepdims=True)
    body = lambda b, k: unit(f(b.quat)) if k == "quat" else f(getattr(b, k))
    return Dataset(
        t=f(sol.ts),
        **{f"drone_{k}": body(s.drones, k) for k in _BODY},
        **{f"load_{k}": body(s.load, k) for k in _BODY},
        thrust=f(sol.thrust), moment=f(sol.moment),
        tension_drone=f(sol.cable.on_drone), tension_load=f(sol.cable.on_load),
        meta=make_meta(params, generator, settings, **more),
    )


def initial_state(ds: Dataset, index: int = 0):
    """The `SystemState` (massless cables: no cable state) at sample `index`."""
    import jax.numpy as jnp

    from ..system.state import BodyState, SystemState

    body = lambda pre: BodyState(**{k: jnp.asarray(getattr(ds, f"{pre}_{k}")[index]) for k in _BODY})
    return SystemState(drones=body("drone"), load=body("load"))
