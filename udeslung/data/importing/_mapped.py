"""NPZ and HDF5 records read through a key mapping (see `docs/import.md`).

A mapping (a `.toml`/`.json` file, or a dict) has one table per dataset array:

```toml
[load_pos]
key = "mocap/load_position"   # source array (T, 3); HDF5: a dataset path
time = "mocap/t"              # its timestamps (T,)
unit = "mm"                   # optional, default SI; allowed units depend on the array
time_unit = "s"               # optional: s, ms, us

[drone_quat]
keys = ["uav1/q", "uav2/q", "uav3/q"]   # one (T_i, 4) source array per drone ...
time = ["uav1/t", "uav2/t", "uav3/t"]   # ... each with its own timestamps (or one key)
order = "xyzw"                          # quaternions only: wxyz (default), xyzw, or rpy

[drone_omega]
key = "imu/gyro"              # (T, n, 3) for all drones at once
time = "imu/t"
unit = "deg/s"
frame = "world"               # angular velocities only: body (default) or world
```
"""

import dataclasses
import os
import zipfile

import numpy as np

from ..._toml import read_config_file
from ...errors import ConfigError
from ..dataset import DatasetError
from ._assemble import Channel
from ._conventions import ARRAY_KINDS, OMEGA_FRAMES, QUAT_ORDERS, UNITS, reorder_quat, unit_factor

_ENTRY_KEYS = ("key", "keys", "time", "unit", "time_unit", "order", "frame")


@dataclasses.dataclass(frozen=True)
class MappingEntry:
    """Where one dataset array comes from (validated by `parse_mapping`)."""

    array: str
    keys: tuple[str, ...]  # one key (whole array), or one per drone
    per_drone: bool
    time: tuple[str, ...]  # one key, or one per drone
    unit: str
    time_unit: str
    order: str | None
    frame: str | None


def _entry(array: str, spec, where: str) -> MappingEntry:
    w = f"{where} [{array}]"
    if not isinstance(spec, dict):
        raise ConfigError(f"{w}: expected a table (key = ..., time = ...), got {spec!r}")
    unknown = sorted(set(spec) - set(_ENTRY_KEYS))
    if unknown:
        raise ConfigError(f"{w}: unknown key(s) {unknown}; allowed {list(_ENTRY_KEYS)}")
    if ("key" in spec) == ("keys" in spec):
        raise ConfigError(f"{w}: give exactly one of 'key' (one source array) or 'keys' (one per drone)")

    def strings(name, v):
        if isinstance(v, str) and v:
            return (v,)
        if isinstance(v, list) and v and all(isinstance(s, str) and s for s in v):
            return tuple(v)
        raise ConfigError(f"{w}: '{name}' must be a source key (a non-empty string) or a list of them, "
                         f"got {v!r}")

    per_drone = "keys" in spec
    keys = strings("keys" if per_drone else "key", spec["keys" if per_drone else "key"])
    if not per_drone and len(keys) != 1:
        raise ConfigError(f"{w}: 'key' must be one string; use 'keys' for one source array per drone")
    if per_drone and array.startswith("load_"):
        raise ConfigError(f"{w}: 'keys' (one per drone) is for drone arrays; use 'key' for '{array}'")
    if "time" not in spec:
        raise ConfigError(f"{w}: missing 'time' (the source key of the timestamps)")
    time = strings("time", spec["time"])
    if len(time) != 1 and (not per_drone or len(time) != len(keys)):
        raise ConfigError(f"{w}: 'time' must be one key, or one per entry of 'keys' ({len(keys)})")
    order = spec.get("order")
    if order is not None:
        if not array.endswith("_quat"):
            raise ConfigError(f"{w}: 'order' applies to quaternion arrays only")
        if order not in QUAT_ORDERS:
            raise ConfigError(f"{w}: 'order' must be one of {list(QUAT_ORDERS)}, got {order!r}")
    quantity = "angle" if order == "rpy" else ARRAY_KINDS[array]
    unit = spec.get("unit", next(iter(UNITS[quantity])))
    if not isinstance(unit, str):
        raise ConfigError(f"{w}: 'unit' must be a string, got {unit!r}")
    unit_factor(quantity, unit, f"{w} unit")
    time_unit = spec.get("time_unit", "s")
    if not isinstance(time_unit, str):
        raise ConfigError(f"{w}: 'time_unit' must be a string, got {time_unit!r}")
    unit_factor("time", time_unit, f"{w} time_unit")
    frame = spec.get("frame")
    if frame is not None:
        if not array.endswith("_omega"):
            raise ConfigError(f"{w}: 'frame' applies to angular velocities only")
        if frame not in OMEGA_FRAMES:
            raise ConfigError(f"{w}: 'frame' must be one of {list(OMEGA_FRAMES)}, got {frame!r}")
    return MappingEntry(array, keys, per_drone, time, unit, time_unit, order, frame)


def parse_mapping(mapping: dict | str | os.PathLike) -> tuple[MappingEntry, ...]:
    """Validate a key mapping (a dict, or a `.toml`/`.json` file). Raises ValueError naming
    the table and key for unknown arrays or keys and for bad values."""
    where = "mapping"
    if not isinstance(mapping, dict):
        where = f"mapping {os.fspath(mapping)}"
        mapping = read_config_file(mapping, "mapping")
    unknown = sorted(set(mapping) - set(ARRAY_KINDS))
    if unknown:
        raise ConfigError(f"{where}: unknown array(s) {unknown}; allowed {sorted(ARRAY_KINDS)}")
    if not mapping:
        raise ConfigError(f"{where}: maps no arrays; allowed {sorted(ARRAY_KINDS)}")
    return tuple(_entry(a, spec, where) for a, spec in mapping.items())


class _Store:
    """Named arrays of one or more NPZ/HDF5 files, read on demand."""

    def __init__(self, fmt: str):
        self.fmt = fmt
        self.files: dict[str, list[str]] = {}
        self.handles = []

    def open_all(self, paths) -> None:
        for p in paths:
            p = os.fspath(p)
            for k in self._open(p):
                self.files.setdefault(k, []).append(p)

    def _open(self, path: str) -> list[str]:
        what = "NPZ" if self.fmt == "npz" else "HDF5"
        if not os.path.exists(path):
            raise DatasetError(f"{what} {path}: file not found")
        if os.path.isdir(path):
            raise DatasetError(f"{what} {path}: is a directory, not a file")
        if self.fmt == "npz":
            if not zipfile.is_zipfile(path):
                with open(path, "rb") as f:
                    single = f.read(6) == b"\x93NUMPY"
                raise DatasetError(f"NPZ {path}: " + ("is a single .npy array, not an .npz archive of named "
                                   "arrays" if single else "not a readable .npz file (not a zip archive)"))
            try:
                z = np.load(path, allow_pickle=False)
            except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
                raise DatasetError(f"NPZ {path}: not a readable .npz file ({e})") from None
            self.handles.append((path, z))
            return list(z.files)
        try:
            import h5py
        except ImportError:
            raise ConfigError("format hdf5 needs the h5py package: pip install 'udeslung[hdf5]'") from None
        try:
            f = h5py.File(path, "r")
        except OSError as e:
            raise DatasetError(f"HDF5 {path}: not a readable HDF5 file ({e})") from None
        names = []
        f.visititems(lambda name, obj: names.append(name) if isinstance(obj, h5py.Dataset) else None)
        self.handles.append((path, f))
        return names

    def close(self):
        for _, h in self.handles:
            h.close()

    def get(self, key: str, needed_for: str) -> tuple[np.ndarray, str]:
        k = key.lstrip("/") if self.fmt == "hdf5" else key
        where = self.files.get(k)
        if not where:
            srcs = ", ".join(p for p, _ in self.handles)
            raise DatasetError(f"{self.fmt.upper()} {srcs}: missing array '{key}' (needed for {needed_for})")
        if len(where) > 1:
            raise DatasetError(f"array '{key}' is in several sources ({', '.join(where)}); keys must be "
                               "unique across the sources")
        path = where[0]
        h = dict(self.handles)[path]
        try:
            a = np.asarray(h[k][()] if self.fmt == "hdf5" else h[k])
        except (ValueError, OSError, zipfile.BadZipFile) as e:
            raise DatasetError(f"{self.fmt.upper()} {path}: cannot read array '{key}' ({e})") from None
        if a.dtype.kind not in "iuf":
            raise DatasetError(f"{self.fmt.upper()} {path}: array '{key}' has dtype {a.dtype}; expected a "
                               f"real numeric (float or integer) array (needed for {needed_for})")
        return a.astype(np.float64), f"{self.fmt.upper()} {path} array '{key}'"


def read_mapped(paths, mapping, fmt: str, quat_order: str = "wxyz",
                omega_frame: str = "body") -> list[Channel]:
    """The `Channel`s that `mapping` picks out of the NPZ (`fmt="npz"`) or HDF5
    (`fmt="hdf5"`) files `paths`, in SI units (record's frames). `quat_order` and
    `omega_frame` are the defaults for entries that set no `order` / `frame`."""
    entries = parse_mapping(mapping)
    store = _Store(fmt)
    try:
        store.open_all(paths)
        channels = []
        for e in entries:
            rpy = e.order == "rpy" or (e.order is None and quat_order == "rpy")
            quantity = "angle" if rpy and e.array.endswith("_quat") else ARRAY_KINDS[e.array]
            factor = unit_factor(quantity, e.unit, e.array)
            tfactor = unit_factor("time", e.time_unit, e.array)
            for i, key in enumerate(e.keys):
                label = f"{e.array} (drone {i + 1})" if e.per_drone else e.array
                x, origin = store.get(key, label)
                tkey = e.time[i] if len(e.time) > 1 else e.time[0]
                t, torigin = store.get(tkey, f"the timestamps of {label}")
                if t.ndim != 1:
                    raise DatasetError(f"{torigin}: timestamps must have shape (T,), got {t.shape}")
                if x.ndim == 0 or x.shape[0] != t.shape[0]:
                    raise DatasetError(f"{origin}: has shape {x.shape}, but its timestamps '{tkey}' have "
                                       f"T={t.shape[0]} samples (the first axis must be time)")
                x = x * factor
                if e.array.endswith("_quat"):
                    k = 3 if rpy else 4
                    if x.shape[-1] != k:
                        what = "roll-pitch-yaw angles" if rpy else "quaternions"
                        raise DatasetError(f"{origin}: {what} need a last axis of {k}, got shape {x.shape}")
                    x = reorder_quat(x, e.order or quat_order)
                channels.append(Channel(e.array, t * tfactor, x, origin, drone=i if e.per_drone else None,
                                        omega_frame=e.frame or omega_frame))
        return channels
    finally:
        store.close()
