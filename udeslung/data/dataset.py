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
"""

import dataclasses
import json
import os
import zipfile
from typing import Any

import numpy as np

from ..errors import DataError
from ..system.params import SystemParams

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
`simulate`, `import --dt`) accept: a million 3-drone states are about 0.3 GB."""


class DatasetError(DataError):
    """A dataset file or array that does not follow the format."""


@dataclasses.dataclass(frozen=True)
class Dataset:
    """One record in the dataset format (NumPy float64 arrays, shapes above).

    `meta` is the decoded `params` JSON; `meta["params"]` holds every `SystemParams`
    field. `cable_pos`, `cable_vel` (T, n, K, 3), world, m and m/s: the optional cable
    shape (`CABLE_SHAPE`), None when the record has none. Construct with
    `Dataset(...)`: it validates on construction.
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
        _validate(self)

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
        """Samples `start:stop:step` (same meta)."""
        kw = {k: getattr(self, k) for k in REQUIRED + OPTIONAL + CABLE_SHAPE}
        kw = {k: (None if v is None else v[start:stop:step]) for k, v in kw.items()}
        extras = {k: v[start:stop:step] for k, v in self.extras.items()
                  if v.ndim and v.shape[0] == self.t.shape[0]}
        return Dataset(**kw, meta=self.meta, extras=extras, source=self.source)


def _err(source, msg):
    raise DatasetError(" ".join(f"dataset {source}: {msg}".split()))


def _validate(ds: Dataset) -> None:
    src = ds.source
    t = ds.t
    if t.ndim != 1 or t.shape[0] < 2:
        _err(src, f"array 't' must have shape (T,) with T >= 2, got {t.shape}")
    T = t.shape[0]
    n = ds.drone_pos.shape[1] if ds.drone_pos.ndim == 3 else -1
    if n < 2:
        _err(src, f"array 'drone_pos' must have shape (T, n, 3) with n >= 2, got {ds.drone_pos.shape}")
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
            _err(src, f"array '{name}' has shape {a.shape}, expected {shape} (T={T}, n={n})")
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
    if not isinstance(ds.meta, dict) or not isinstance(ds.meta.get("params"), dict):
        _err(src, "'params' JSON must be an object with a 'params' entry (the SystemParams fields)")
    version = ds.meta.get("format_version")
    if version != FORMAT_VERSION:
        _err(src, f"format_version is {version!r}, this udeslung reads version {FORMAT_VERSION}")
    try:
        p = SystemParams.from_dict(ds.meta["params"])
    except (ValueError, TypeError) as e:
        _err(src, f"'params' are invalid: {e}")
    if p.n != n:
        _err(src, f"'params' describe n={p.n} drones but the arrays have n={n}")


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


def save_dataset(path: str | os.PathLike, ds: Dataset) -> None:
    """Write `ds` to `path` (.npz, uncompressed, atomically: write then rename); the
    parent folder is created if missing."""
    arrays = {k: getattr(ds, k) for k in REQUIRED + OPTIONAL + CABLE_SHAPE if getattr(ds, k) is not None}
    arrays.update(ds.extras)
    arrays["params"] = np.array(json.dumps(ds.meta))
    path = os.fspath(path)
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = path + ".tmp.npz"
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Read and validate a dataset; raises `DatasetError` naming the problem."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise DatasetError(f"dataset {path}: file not found")
    if not zipfile.is_zipfile(path):
        raise DatasetError(f"dataset {path}: not a readable .npz file (not a zip archive)")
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
        raise DatasetError(f"dataset {path}: not a readable .npz file ({e})") from None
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
    """A `Dataset` from an (unbatched) `Solution` of `simulate`."""
    s = sol.states
    f = lambda x: np.asarray(x, dtype=np.float64)
    return Dataset(
        t=f(sol.ts),
        **{f"drone_{k}": f(getattr(s.drones, k)) for k in _BODY},
        **{f"load_{k}": f(getattr(s.load, k)) for k in _BODY},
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
