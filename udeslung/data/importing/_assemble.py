"""From arrays read out of a record (`Channel`s, each on its own timestamps) to a
validated `Dataset` on one time base."""

import bisect
import dataclasses

import numpy as np

from ...system.params import SystemParams
from ...system.rotations import quat_to_rot
from ..dataset import MAX_SAMPLES, OPTIONAL, REQUIRED, Dataset, DatasetError, make_meta
from ._conventions import convert_frames
from ._options import ImportOptions
from ._signal import omega_from_quats, resample_cubic, resample_linear, slerp, smooth_derivative


@dataclasses.dataclass(frozen=True)
class Channel:
    """One dataset array (or one drone's part of it) as read from a record, before
    conversion and resampling.

    - `name`: the dataset array it becomes (`load_pos`, `drone_quat`, `thrust`, ...).
    - `t`: (T,) s, its own timestamps.
    - `values`: (T, *shape) with the dataset array's per-sample shape (e.g. (T, n, 3) for
      `drone_pos`), or, when `drone` is set, that drone's part ((T, 3) for `drone_pos`,
      (T,) for `thrust`). Already in SI units with quaternions scalar-first, but still
      in the record's world/body frames (`ImportOptions.world_frame`, `.body`).
    - `origin`: where it came from (file and columns or keys), for error messages.
    - `drone`: 0-based drone index for a one-drone part; None for a whole array.
    - `omega_frame`: "body" or "world" (angular velocities only).
    - `lines`: (T,) int, the file line of each sample (CSV), for error messages.
    - `offset`: the index in the source of sample 0 here (a part of a large record read
      in slices), for error messages.

    `t` and `values` may be `LazyArray`s (a large source, read in slices by the
    streamed import); `assemble` then reads them a time span at a time.
    """

    name: str
    t: np.ndarray
    values: np.ndarray
    origin: str
    drone: int | None = None
    omega_frame: str = "body"
    lines: np.ndarray | None = None
    offset: int = 0

    def where(self, i: int) -> str:
        line = f" (line {int(self.lines[i])})" if self.lines is not None else ""
        return f"sample {i + self.offset}{line}"


class LazyArray:
    """A source array read in slices along its first (time) axis, never whole:
    `reader(lo, hi)` returns rows lo..hi-1 as stored, `transform` takes them to SI
    (units, quaternion order); `shape` is that of the transformed array."""

    def __init__(self, shape: tuple[int, ...], reader, transform=None):
        self.shape = tuple(int(s) for s in shape)
        self._reader = reader
        self._transform = transform

    @property
    def ndim(self) -> int:
        return len(self.shape)

    def __len__(self) -> int:
        return self.shape[0]

    def read(self, lo: int, hi: int) -> np.ndarray:
        lo, hi = max(0, lo), min(self.shape[0], hi)
        x = np.asarray(self._reader(lo, hi), dtype=np.float64)
        return x if self._transform is None else np.asarray(self._transform(x), dtype=np.float64)

    def __getitem__(self, i):
        if isinstance(i, slice):
            lo, hi, step = i.indices(self.shape[0])
            if step != 1:
                raise IndexError("a LazyArray is read in contiguous slices")
            return self.read(lo, hi)
        i = int(i) + (self.shape[0] if int(i) < 0 else 0)
        return self.read(i, i + 1)[0]


def trailing_shape(name: str, n: int) -> tuple[int, ...]:
    """The per-sample shape of dataset array `name` for n drones."""
    k = 4 if name.endswith("_quat") else 3
    if name == "thrust":
        return (n,)
    if name.startswith("load_"):
        return (k,)
    return (n, k)


_VEL_SOURCE = {"drone_vel": "drone_pos", "load_vel": "load_pos",
               "drone_omega": "drone_quat", "load_omega": "load_quat"}

Key = tuple[str, int | None]


def _label(key: Key) -> str:
    name, d = key
    return name if d is None else f"{name} (drone {d + 1})"


def _check_times(ch: Channel) -> None:
    t = ch.t
    if t.ndim != 1 or t.shape[0] < 2:
        raise DatasetError(f"{ch.origin}: timestamps must have shape (T,) with T >= 2, got {t.shape}")
    if not np.all(np.isfinite(t)):
        i = int(np.argmax(~np.isfinite(t)))
        raise DatasetError(f"{ch.origin}: timestamp at {ch.where(i)} is {t[i]}; timestamps must be finite")
    dt = np.diff(t)
    if np.any(dt <= 0):
        i = int(np.argmax(dt <= 0))
        what = "a duplicate" if dt[i] == 0 else "a decreasing"
        raise DatasetError(
            f"{ch.origin}: timestamps must be strictly increasing, got {what} timestamp: "
            f"t = {t[i]:.9g} s at {ch.where(i)}, then t = {t[i + 1]:.9g} s at {ch.where(i + 1)}"
        )


def _split(ch: Channel, n: int, quat_tol: float) -> dict[Key, Channel]:
    """Check `ch` and split a whole drone array into one part per drone."""
    _check_times(ch)
    full = trailing_shape(ch.name, n)
    if ch.drone is not None and not 0 <= ch.drone < n:
        raise DatasetError(f"{ch.origin}: drone {ch.drone + 1} does not exist; the params have n={n} drones")
    shape = full if ch.drone is None or ch.name.startswith("load_") else full[1:]
    expected = (ch.t.shape[0], *shape)
    x = ch.values
    if x.shape != expected:
        raise DatasetError(f"{ch.origin}: array '{ch.name}' has shape {x.shape}, expected {expected} "
                           f"(T={ch.t.shape[0]} timestamps, n={n} drones from the params)")
    if not np.all(np.isfinite(x)):
        bad = np.argwhere(~np.isfinite(x))[0]
        raise DatasetError(f"{ch.origin}: array '{ch.name}' has a non-finite value (NaN or inf) at "
                           f"{ch.where(int(bad[0]))}, index {tuple(int(b) for b in bad)}")
    if ch.name.endswith("_quat"):
        norm = np.linalg.norm(x, axis=-1)
        dev = np.abs(norm - 1.0)
        if np.max(dev) > quat_tol:
            bad = np.unravel_index(int(np.argmax(dev)), dev.shape)
            raise DatasetError(
                f"{ch.origin}: array '{ch.name}' must hold unit quaternions (| |q| - 1 | <= quat_tol = "
                f"{quat_tol:g}), got |q| = {norm[bad]:.6g} at {ch.where(int(bad[0]))}"
            )
        x = x / norm[..., None]
    if ch.name.startswith("load_"):
        return {(ch.name, None): dataclasses.replace(ch, values=x)}
    if ch.drone is not None:
        return {(ch.name, ch.drone): dataclasses.replace(ch, values=x)}
    return {(ch.name, i): dataclasses.replace(ch, values=x[:, i], drone=i,
                                              origin=f"{ch.origin} (drone {i + 1})")
            for i in range(n)}


def _describe_differentiator(src: str, opts: ImportOptions) -> str:
    return (f"local-polynomial least-squares derivative of '{src}' (Savitzky-Golay on uniform "
            f"timestamps): window {opts.window} samples, degree {opts.order}")


def _time_base(parts: dict[Key, Channel], first: Channel, opts: ImportOptions) -> np.ndarray:
    t0 = max(c.t[0] for c in parts.values())
    t1 = min(c.t[-1] for c in parts.values())
    if t1 <= t0:
        spans = ", ".join(f"{_label(k)} [{c.t[0]:.6g}, {c.t[-1]:.6g}] s" for k, c in parts.items())
        raise DatasetError(f"import: the arrays share no common time span ({spans})")
    common = (t0, t1)
    if opts.t0 is not None or opts.t1 is not None:  # the requested span, inside the common one
        t0 = t0 if opts.t0 is None else max(t0, opts.t0)
        t1 = t1 if opts.t1 is None else min(t1, opts.t1)
        if not t1 > t0:
            raise DatasetError(f"import: the time span t0..t1 = [{_bound(opts.t0)}, {_bound(opts.t1)}] s "
                               "lies outside the span every array covers, "
                               f"[{common[0]:.9g}, {common[1]:.9g}] s",
                               field="t0")
    if opts.dt is not None:
        count = int(np.floor((t1 - t0) / opts.dt * (1 + 1e-12))) + 1
        if count > MAX_SAMPLES:
            raise DatasetError(f"import: dt = {opts.dt:g} s over the common time span [{t0:.9g}, {t1:.9g}] s "
                               f"is {count:.3g} samples, more than a dataset holds ({MAX_SAMPLES:g}); "
                               "choose a larger dt")
        base = t0 + opts.dt * np.arange(count)
    else:
        tol = 1e-9 * max(abs(t1), 1.0)
        i0, i1 = _index(first.t, t0 - tol, "left"), _index(first.t, t1 + tol, "right")
        if i1 - i0 > MAX_SAMPLES:
            raise DatasetError(f"import: the time base, the timestamps of {first.origin} over "
                               f"[{t0:.9g}, {t1:.9g}] s, holds {i1 - i0:,} samples, more than a dataset "
                               f"holds ({MAX_SAMPLES:,}, MAX_SAMPLES); import a shorter span with 't0' and "
                               "'t1', or decimate it onto a uniform grid with 'dt'", field="t0")
        base = np.asarray(first.t[i0:i1])
    if base.shape[0] < 2:
        raise DatasetError(f"import: the {'common ' if (t0, t1) == common else ''}time span [{t0:.9g}, "
                           f"{t1:.9g}] s holds fewer than 2 samples of the time base (dt = {opts.dt})",
                           field=None if (t0, t1) == common else "t0")
    return base


def _index(t, x: float, side: str) -> int:
    """`np.searchsorted(t, x, side)` of increasing timestamps `t`, an array or a
    `LazyArray` (bisected: a few single reads)."""
    if isinstance(t, LazyArray):
        return (bisect.bisect_left if side == "left" else bisect.bisect_right)(t, x)
    return int(np.searchsorted(t, x, side=side))


def _bound(t: float | None) -> str:
    return "-" if t is None else f"{t:.9g}"


def _resample(ch: Channel, base: np.ndarray, interp: str) -> np.ndarray:
    if ch.t.shape == base.shape and np.array_equal(ch.t, base):
        return ch.values
    if ch.name.endswith("_quat"):
        return slerp(ch.t, ch.values, base)
    if interp == "cubic":
        return resample_cubic(ch.t, ch.values, base)
    return resample_linear(ch.t, ch.values, base)


def _to_body_omega(parts: dict[Key, Channel]) -> None:
    for key, om in list(parts.items()):
        if not key[0].endswith("_omega") or om.omega_frame != "world":
            continue
        qkey = (key[0].replace("_omega", "_quat"), key[1])
        qch = parts.get(qkey)
        if qch is None:
            raise DatasetError(f"{om.origin}: a world-frame '{key[0]}' needs '{qkey[0]}' to be taken to "
                               "the body frame")
        keep = (om.t >= qch.t[0]) & (om.t <= qch.t[-1])
        if keep.sum() < 2:
            raise DatasetError(f"{om.origin}: '{_label(key)}' and '{_label(qkey)}' share no time span")
        rot = np.asarray(quat_to_rot(slerp(qch.t, qch.values, om.t[keep])))
        w_body = np.einsum("...ji,...j->...i", rot, om.values[keep])
        lines = None if om.lines is None else om.lines[keep]
        parts[key] = dataclasses.replace(om, t=om.t[keep], values=w_body, omega_frame="body", lines=lines)


def _prepare(channels: list[Channel], n: int, opts: ImportOptions, source: str):
    """Check, convert frames, take world angular velocities to the body frame and derive
    missing velocities: `(parts, derived, given tensions, first part)`."""
    parts: dict[Key, Channel] = {}
    for ch in channels:
        for key, part in _split(ch, n, opts.quat_tol).items():
            if key in parts:
                raise DatasetError(f"import: '{_label(key)}' is given twice ({parts[key].origin} and "
                                   f"{part.origin})")
            parts[key] = part
    first = next(iter(parts.values()))
    for key, ch in parts.items():
        parts[key] = dataclasses.replace(
            ch, values=convert_frames(key[0], ch.values, opts.world_frame, opts.body, ch.omega_frame))
    _to_body_omega(parts)

    derived = {}
    missing = []
    for name in REQUIRED[1:]:
        for key in _keys_of(name, n):
            if key in parts:
                continue
            src = (_VEL_SOURCE.get(name), key[1])
            if not opts.derive_velocities or src not in parts:
                missing.append(_label(key))
                continue
            sch = parts[src]
            try:
                if name.endswith("_vel"):
                    values = smooth_derivative(sch.t, sch.values, opts.window, opts.order)
                else:
                    values = omega_from_quats(sch.t, sch.values, opts.window, opts.order)
            except ValueError as e:
                raise DatasetError(f"{sch.origin}: cannot derive '{_label(key)}': {e}") from None
            parts[key] = Channel(name, sch.t, values, f"{_label(key)} derived from {sch.origin}",
                                 drone=key[1], lines=sch.lines, offset=sch.offset)
            derived[name] = _describe_differentiator(src[0], opts)
    if missing:
        hint = ""
        if any(m.split()[0] in _VEL_SOURCE for m in missing) and not opts.derive_velocities:
            hint = ("; missing velocities can be derived from positions and quaternions (import option "
                    "'derive_velocities')")
        raise DatasetError(f"import {source}: missing required array(s) {missing}{hint}",
                           field="derive_velocities" if hint else None)
    tension_keys = [k for name in OPTIONAL for k in _keys_of(name, n)]
    given = [k for k in tension_keys if k in parts]
    if given and len(given) != len(tension_keys):
        absent = [_label(k) for k in tension_keys if k not in parts]
        raise DatasetError(f"import {source}: tensions are incomplete, missing {absent}; give "
                           "'tension_drone' and 'tension_load' (world frame, N) for every drone, or none")
    return parts, derived, given, first


def _keys_of(name: str, n: int) -> list[Key]:
    return [(name, None)] if name.startswith("load_") else [(name, i) for i in range(n)]


def _output(parts: dict[Key, Channel], base: np.ndarray, interp: str, n: int) -> dict[str, np.ndarray | None]:
    """Every dataset array (None for absent tensions) resampled onto `base`."""
    out = {}
    for key, ch in parts.items():
        try:
            out[key] = _resample(ch, base, interp)
        except ValueError as e:
            raise DatasetError(f"{ch.origin}: cannot resample '{_label(key)}': {e}") from None

    def array(name):
        keys = _keys_of(name, n)
        if keys[0] not in out:
            return None
        if name.startswith("load_"):
            return out[keys[0]]
        return np.stack([out[k] for k in keys], axis=1)

    return {k: array(k) for k in REQUIRED[1:] + OPTIONAL}


def _dataset(arrays: dict, base: np.ndarray, params: SystemParams, opts: ImportOptions, settings: dict,
             source: str, first: Channel, derived: dict, given: list) -> Dataset:
    meta_settings = {
        **settings,
        "time_base": (f"uniform, dt = {opts.dt} s" if opts.dt is not None
                      else f"timestamps of {first.origin}"),
        **({"time_span": [opts.t0, opts.t1]} if opts.t0 is not None or opts.t1 is not None else {}),
        "interpolation": {"vectors": "not-a-knot cubic spline" if opts.interp == "cubic" else "linear",
                          "quaternions": "slerp"},
        "world_frame": opts.world_frame,
        "body_frame": opts.body,
        "derived": derived,
        "has_tensions": bool(given),
    }
    return Dataset(t=base, **arrays, meta=make_meta(params, "udeslung import", meta_settings), source=source)


def assemble(channels: list[Channel], params: SystemParams, opts: ImportOptions, settings: dict,
             source: str) -> Dataset:
    """Check, convert (frames, world→body angular velocity), derive missing velocities,
    resample onto one time base, and build the validated `Dataset`.

    The time base is `opts.dt`'s uniform grid, or the timestamps of `channels[0]`,
    restricted to the span every array covers (no extrapolation). `settings` go into
    the dataset's `params` JSON with the conversion settings added. Channels of
    `LazyArray`s are streamed (`_assemble_streamed`).
    """
    if not channels:
        raise DatasetError(f"import {source}: the sources hold no arrays of the dataset format")
    if any(isinstance(c.t, LazyArray) or isinstance(c.values, LazyArray) for c in channels):
        return _assemble_streamed(channels, params, opts, settings, source)
    n = params.n
    parts, derived, given, first = _prepare(channels, n, opts, source)
    base = _time_base(parts, first, opts)
    return _dataset(_output(parts, base, opts.interp, n), base, params, opts, settings, source, first,
                    derived, given)


CHUNK = 1 << 16
"""Source samples per channel that a streamed import reads at once (about)."""


def _margin(opts: ImportOptions) -> int:
    """Source samples read beyond each end of a chunk: the differentiator's window and
    enough knots that the not-a-knot spline of the slice equals the whole record's
    (its end effects decay by about 0.27 per knot: 0.27^64 ≈ 1e-36)."""
    return 64 + opts.window


def _check_ends(ch: Channel) -> None:
    """What a streamed channel's first and last timestamps must be (its other
    timestamps are checked slice by slice as they are read)."""
    T = len(ch.t)
    if ch.t.ndim != 1 or T < 2:
        raise DatasetError(f"{ch.origin}: timestamps must have shape (T,) with T >= 2, got {ch.t.shape}")
    for i in (0, T - 1):
        if not np.isfinite(ch.t[i]):
            raise DatasetError(f"{ch.origin}: timestamp at {ch.where(i)} is {ch.t[i]}; timestamps must be "
                               "finite")
    if not ch.t[T - 1] > ch.t[0]:
        raise DatasetError(f"{ch.origin}: timestamps must be strictly increasing, got t = {ch.t[0]:.9g} s at "
                           f"{ch.where(0)} and t = {ch.t[T - 1]:.9g} s at {ch.where(T - 1)}")


def _align_signs(q: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """`q` (k, ..., 4) with each quaternion track's sign flipped where its first sample
    is in the other hemisphere from `previous` (..., 4): the same rotations, continuous
    across a chunk boundary."""
    s = np.where(np.sum(q[0] * previous, axis=-1) < 0, -1.0, 1.0)
    return q * s[None, ..., None]


def _assemble_streamed(channels: list[Channel], params: SystemParams, opts: ImportOptions, settings: dict,
                       source: str) -> Dataset:
    """`assemble` of a record too large to hold: the time base from the timestamps'
    ends (and, without `dt`, the first channel's timestamps in the span), then one
    chunk of about `CHUNK` source samples at a time: every channel's slice over the
    chunk's span with `_margin` samples either side, checked, converted and resampled
    as `assemble` does the whole, into the output arrays (at most `MAX_SAMPLES`)."""
    n = params.n
    keyed: dict[Key, Channel] = {}
    for ch in channels:
        _check_ends(ch)
        keyed.setdefault((ch.name, ch.drone), ch)
    first = channels[0]
    base = _time_base(keyed, first, opts)
    margin = _margin(opts)
    step = min((float(c.t[len(c.t) - 1]) - float(c.t[0])) / (len(c.t) - 1) for c in channels)
    span = CHUNK * step
    out: dict[str, np.ndarray | None] | None = None
    j = 0
    while j < base.shape[0]:
        k = max(int(np.searchsorted(base, base[j] + span, side="left")), j + 1)
        cut = []
        for ch in channels:
            lo = max(0, _index(ch.t, float(base[j]), "left") - margin)
            hi = min(len(ch.t), _index(ch.t, float(base[k - 1]), "right") + margin)
            cut.append(dataclasses.replace(ch, t=np.asarray(ch.t[lo:hi]), values=np.asarray(ch.values[lo:hi]),
                                           offset=ch.offset + lo))
        parts, derived, given, first_part = _prepare(cut, n, opts, source)
        arrays = _output(parts, base[j:k], opts.interp, n)
        if out is None:
            out = {name: None if a is None else np.empty((base.shape[0], *a.shape[1:]))
                   for name, a in arrays.items()}
        for name, a in arrays.items():
            if a is None:
                continue
            if name.endswith("_quat") and j > 0:
                a = _align_signs(a, out[name][j - 1])
            out[name][j:k] = a
        j = k
    return _dataset(out, base, params, opts, settings, source, first_part, derived, given)
