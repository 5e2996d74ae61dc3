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
from ..dataset import MAX_SAMPLES, DatasetError, NpyHeader, npz_headers
from ._assemble import Channel, LazyArray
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


STREAM_BYTES = 256 * 2**20
"""Above this many bytes (as float64) of the source arrays a mapping names, or with a
source array of more than `MAX_SAMPLES` samples, the import is streamed: every array is
read a slice at a time (`LazyArray`), never whole."""

WHOLE_BYTES = 64 * 2**20
"""A compressed `.npz` member (which cannot be read in slices) of at most this many
bytes (as float64) is read whole by a streamed import; a larger one is refused."""


@dataclasses.dataclass(frozen=True)
class _Info:
    """A source array as its header describes it (no data read)."""

    path: str
    key: str
    shape: tuple[int, ...]
    dtype: np.dtype
    npy: NpyHeader | None = None  # NPZ members

    @property
    def nbytes(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64)) * 8


class _Store:
    """Named arrays of one or more NPZ/HDF5 files: their shapes and dtypes from the
    headers first, their data read on demand (whole, or in slices)."""

    def __init__(self, fmt: str):
        self.fmt = fmt
        self.files: dict[str, list[str]] = {}
        self.headers: dict[str, dict] = {}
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
            self.headers[path] = npz_headers(path, f"NPZ {path}")
            try:
                z = np.load(path, allow_pickle=False)
            except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
                raise DatasetError(f"NPZ {path}: not a readable .npz file ({e})") from None
            self.handles.append((path, z))
            return list(self.headers[path])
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

    def info(self, key: str, needed_for: str) -> _Info:
        """Where `key` is and its shape and dtype, from the header; the errors of a
        missing, ambiguous or non-numeric array."""
        k = key.lstrip("/") if self.fmt == "hdf5" else key
        where = self.files.get(k)
        if not where:
            srcs = ", ".join(p for p, _ in self.handles)
            raise DatasetError(f"{self.fmt.upper()} {srcs}: missing array '{key}' (needed for {needed_for})")
        if len(where) > 1:
            raise DatasetError(f"array '{key}' is in several sources ({', '.join(where)}); keys must be "
                               "unique across the sources")
        path = where[0]
        if self.fmt == "npz":
            h = self.headers[path][k]
            shape, dtype, npy = h.shape, h.dtype, h
        else:
            d = dict(self.handles)[path][k]
            shape, dtype, npy = tuple(int(s) for s in d.shape), d.dtype, None
        if dtype.kind not in "iuf":
            raise DatasetError(f"{self.fmt.upper()} {path}: array '{key}' has dtype {dtype}; expected a "
                               f"real numeric (float or integer) array (needed for {needed_for})")
        return _Info(path, k, shape, dtype, npy)

    def origin(self, info: _Info) -> str:
        return f"{self.fmt.upper()} {info.path} array '{info.key}'"

    def read(self, info: _Info) -> np.ndarray:
        """The whole array, as float64."""
        h = dict(self.handles)[info.path]
        try:
            a = np.asarray(h[info.key][()] if self.fmt == "hdf5" else h[info.key])
        except (ValueError, OSError, zipfile.BadZipFile) as e:
            raise DatasetError(f"{self.fmt.upper()} {info.path}: cannot read array '{info.key}' "
                               f"({e})") from None
        return a.astype(np.float64)

    def reader(self, info: _Info):
        """`reader(lo, hi)`: rows lo..hi-1 of the array, read from the file alone (an
        uncompressed NPZ member mapped at its data offset and unmapped after each read;
        an HDF5 dataset sliced); a small compressed NPZ member is read whole once."""
        path, key = info.path, info.key
        if self.fmt == "hdf5":
            import h5py

            def read_hdf5(lo, hi):
                try:
                    with h5py.File(path, "r") as f:
                        return f[key][lo:hi]
                except OSError as e:
                    raise DatasetError(f"HDF5 {path}: cannot read array '{key}' ({e})") from None

            return read_hdf5
        h = info.npy
        if h.offset is None:
            if info.nbytes > WHOLE_BYTES:
                raise DatasetError(
                    f"NPZ {path}: array '{key}' ({info.shape[0]:,} samples, {info.nbytes / 2**30:.3g} GiB) "
                    "is compressed, and a compressed array that large is not read; store it uncompressed "
                    "(np.savez, not np.savez_compressed) so that the span the import needs is read alone")
            whole = self.read(info)
            return lambda lo, hi: whole[lo:hi]

        def read_npz(lo, hi):
            if hi <= lo:
                return np.empty((0, *h.shape[1:]), dtype=h.dtype)
            try:
                m = np.memmap(path, dtype=h.dtype, mode="r", offset=h.offset, shape=h.shape,
                              order="F" if h.fortran_order else "C")
            except (ValueError, OSError) as e:  # e.g. a file shorter than its headers say
                raise DatasetError(f"NPZ {path}: cannot read array '{key}' ({e})") from None
            try:
                return np.array(m[lo:hi])
            finally:
                del m

        return read_npz


def read_mapped(paths, mapping, fmt: str, quat_order: str = "wxyz",
                omega_frame: str = "body") -> list[Channel]:
    """The `Channel`s that `mapping` picks out of the NPZ (`fmt="npz"`) or HDF5
    (`fmt="hdf5"`) files `paths`, in SI units (record's frames). `quat_order` and
    `omega_frame` are the defaults for entries that set no `order` / `frame`.

    Every array's shape and dtype is checked from the file headers before any data is
    read. A large record (`STREAM_BYTES`, `MAX_SAMPLES`) gives channels of `LazyArray`s,
    which `assemble` reads a span at a time."""
    entries = parse_mapping(mapping)
    store = _Store(fmt)
    try:
        store.open_all(paths)
        plan = []
        for e in entries:
            rpy = e.order == "rpy" or (e.order is None and quat_order == "rpy")
            quantity = "angle" if rpy and e.array.endswith("_quat") else ARRAY_KINDS[e.array]
            factor = unit_factor(quantity, e.unit, e.array)
            tfactor = unit_factor("time", e.time_unit, e.array)
            for i, key in enumerate(e.keys):
                label = f"{e.array} (drone {i + 1})" if e.per_drone else e.array
                x = store.info(key, label)
                origin = store.origin(x)
                tkey = e.time[i] if len(e.time) > 1 else e.time[0]
                t = store.info(tkey, f"the timestamps of {label}")
                if len(t.shape) != 1:
                    raise DatasetError(f"{store.origin(t)}: timestamps must have shape (T,), got {t.shape}")
                if not x.shape or x.shape[0] != t.shape[0]:
                    raise DatasetError(f"{origin}: has shape {x.shape}, but its timestamps '{tkey}' have "
                                       f"T={t.shape[0]} samples (the first axis must be time)")
                order = None
                if e.array.endswith("_quat"):
                    k = 3 if rpy else 4
                    if x.shape[-1] != k:
                        what = "roll-pitch-yaw angles" if rpy else "quaternions"
                        raise DatasetError(f"{origin}: {what} need a last axis of {k}, got shape {x.shape}")
                    order = e.order or quat_order
                plan.append((e, i, x, t, factor, tfactor, order, origin))
        needed = {(i.path, i.key): i for _, _, x, t, *_ in plan for i in (x, t)}
        streamed = (sum(i.nbytes for i in needed.values()) > STREAM_BYTES
                    or any(i.shape[0] > MAX_SAMPLES for i in needed.values()))
        channels = []
        for e, i, x, t, factor, tfactor, order, origin in plan:
            def convert(a, factor=factor, order=order):
                a = a * factor
                return a if order is None else reorder_quat(a, order)

            if streamed:
                shape = x.shape if order != "rpy" else (*x.shape[:-1], 4)
                values = LazyArray(shape, store.reader(x), convert)
                times = LazyArray(t.shape, store.reader(t), lambda a, f=tfactor: a * f)
            else:
                values, times = convert(store.read(x)), store.read(t) * tfactor
            channels.append(Channel(e.array, times, values, origin, drone=i if e.per_drone else None,
                                    omega_frame=e.frame or omega_frame))
        return channels
    finally:
        store.close()
