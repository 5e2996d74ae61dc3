"""The CSV record layout (see `docs/import.md`).

One or more comma-separated UTF-8 files (a byte-order mark is skipped); in each, lines
starting with `#` and blank lines are ignored, the first other line is the header,
each header cell is `name[unit]`. A file holds at most `MAX_SAMPLES` data lines.
Every file has a time column `t` ([s], [ms] or [us]) giving the timestamps of the
columns beside it, so files may have different sample rates.

| columns (i = 1 … n) | array | units |
|---|---|---|
| `load_x, load_y, load_z` | `load_pos` | [m] [cm] [mm] |
| `load_vx, load_vy, load_vz` | `load_vel` | [m/s] [cm/s] [mm/s] |
| `load_qw, load_qx, load_qy, load_qz` | `load_quat` (body→world) | none |
| or `load_roll, load_pitch, load_yaw` | `load_quat` (R = Rz(yaw) Ry(pitch) Rx(roll)) | [rad] [deg] |
| `load_wx, load_wy, load_wz` | `load_omega` | [rad/s] [deg/s] |
| `drone{i}_x` … `drone{i}_wz` (same suffixes) | `drone_*` | as for the load |
| `drone{i}_thrust` | `thrust` | [N] |
| `drone{i}_mx, drone{i}_my, drone{i}_mz` | `moment` (body frame) | [N m] [N mm] |
| `cable{i}_drone_fx, _fy, _fz` | `tension_drone` (force on drone i, world) | [N] |
| `cable{i}_load_fx, _fy, _fz` | `tension_load` (force on the load at ρ_i, world) | [N] |

The columns of one array and one body (e.g. `drone2_qw … drone2_qz`) must be in the
same file; different bodies and arrays may be in different files.
"""

import os
import re

import numpy as np

from ...system.rotations import rpy_to_quat
from ..dataset import MAX_SAMPLES, DatasetError
from ._assemble import Channel
from ._conventions import ARRAY_KINDS, UNITS, unit_factor

_BODY_SUFFIXES = {
    "pos": ("x", "y", "z"),
    "vel": ("vx", "vy", "vz"),
    "quat": ("qw", "qx", "qy", "qz"),
    "omega": ("wx", "wy", "wz"),
    "rpy": ("roll", "pitch", "yaw"),  # alternative to quat: intrinsic Z-Y'-X'' angles
}
_DRONE_ONLY = {"thrust": ("thrust",), "moment": ("mx", "my", "mz")}
_CABLE = {"tension_drone": "drone", "tension_load": "load"}

_CELL = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_]*)\s*(?:\[([^\]]*)\])?\s*$")
_LOAD_COL = re.compile(r"^load_([a-z]+)$")
_DRONE_COL = re.compile(r"^drone([0-9]+)_([a-z]+)$")
_CABLE_COL = re.compile(r"^cable([0-9]+)_(drone|load)_f([xyz])$")


def _suffix_table() -> dict[str, tuple[str, int]]:
    table = {}
    for kind, sfx in _BODY_SUFFIXES.items():
        for j, s in enumerate(sfx):
            table[s] = (kind, j)
    return table


_SUFFIX = _suffix_table()


def column_names(n: int, attitude: str = "quat") -> list[str]:
    """Every column name of the layout for n drones (without units), in a natural order;
    attitudes as quaternions (`attitude="quat"`) or roll-pitch-yaw angles ("rpy")."""
    names = ["t"]
    skip = "rpy" if attitude == "quat" else "quat"
    for body in ["load"] + [f"drone{i}" for i in range(1, n + 1)]:
        for kind, sfx in _BODY_SUFFIXES.items():
            if kind != skip:
                names += [f"{body}_{s}" for s in sfx]
        if body != "load":
            names += [f"{body}_{s}" for sfx in _DRONE_ONLY.values() for s in sfx]
    for i in range(1, n + 1):
        for end in ("drone", "load"):
            names += [f"cable{i}_{end}_f{c}" for c in "xyz"]
    return names


def _classify(name: str) -> tuple[str, int | None, int] | None:
    """(dataset array, 0-based drone or None, component) of a column name, or None."""
    m = _LOAD_COL.match(name)
    if m and m.group(1) in _SUFFIX:
        kind, j = _SUFFIX[m.group(1)]
        return f"load_{kind}", None, j
    m = _DRONE_COL.match(name)
    if m and int(m.group(1)) >= 1:
        d, sfx = int(m.group(1)) - 1, m.group(2)
        if sfx in _SUFFIX:
            kind, j = _SUFFIX[sfx]
            return f"drone_{kind}", d, j
        for arr, comps in _DRONE_ONLY.items():
            if sfx in comps:
                return arr, d, comps.index(sfx)
    m = _CABLE_COL.match(name)
    if m and int(m.group(1)) >= 1:
        arr = "tension_drone" if m.group(2) == "drone" else "tension_load"
        return arr, int(m.group(1)) - 1, "xyz".index(m.group(3))
    return None


def _group_columns(array: str, drone: int | None) -> list[str]:
    if array.startswith("load_"):
        return [f"load_{s}" for s in _BODY_SUFFIXES[array[5:]]]
    if array in _CABLE:
        return [f"cable{drone + 1}_{_CABLE[array]}_f{c}" for c in "xyz"]
    sfx = _DRONE_ONLY.get(array) or _BODY_SUFFIXES[array[6:]]
    return [f"drone{drone + 1}_{s}" for s in sfx]


_SNIFF_BYTES = 1 << 16
_DELIMITERS = {",": "commas (',')", ";": "semicolons (';')", "\t": "tabs"}


def _check_file(path: str) -> None:
    """A readable file of a plausible size: refused before it is read if its size implies
    far more data lines (over 2 `MAX_SAMPLES`) than one import reads."""
    if not os.path.exists(path):
        raise DatasetError(f"CSV {path}: file not found")
    if os.path.isdir(path):
        raise DatasetError(f"CSV {path}: is a directory, not a file")
    try:
        size = os.path.getsize(path)
        with open(path, "rb") as f:
            head = f.read(_SNIFF_BYTES)
    except OSError as e:
        raise DatasetError(f"CSV {path}: cannot read the file ({e.strerror})") from None
    if size > len(head) and head.count(b"\n"):
        lines = head.count(b"\n") * size / len(head)
        if lines > 2 * MAX_SAMPLES:
            raise DatasetError(
                f"CSV {path}: {size / 1e9:.3g} GB, about {lines:.2g} lines, far more than one import reads "
                f"from a CSV file ({MAX_SAMPLES:,} data lines, MAX_SAMPLES); split it by time into files of "
                f"at most {MAX_SAMPLES:,} lines and import each part")


def _too_many(path: str) -> str:
    return (f"CSV {path}: more than {MAX_SAMPLES:,} data lines, more than one import reads from a CSV file "
            "(MAX_SAMPLES); split it by time into files of at most that many lines and import each part")


class _Rows:
    """The data lines of a CSV file, streamed: comment and blank lines skipped, the
    file line of each kept (`lines`), at most `MAX_SAMPLES` of them."""

    def __init__(self, path: str):
        self.path = path
        self.lines: list[int] = []

    def __iter__(self):
        self.lines = []
        try:
            with open(self.path, encoding="utf-8-sig") as f:
                header = False
                for i, s in enumerate(f, start=1):
                    if not s.strip() or s.lstrip().startswith("#"):
                        continue
                    if not header:
                        header = True
                        continue
                    if len(self.lines) == MAX_SAMPLES:
                        raise DatasetError(_too_many(self.path))
                    self.lines.append(i)
                    yield s.rstrip("\r\n")
        except UnicodeDecodeError:
            raise DatasetError(f"CSV {self.path}: not a UTF-8 text file (is it a CSV file?)") from None
        except OSError as e:
            raise DatasetError(f"CSV {self.path}: cannot read the file ({e.strerror})") from None


def _header(path: str) -> tuple[int, str]:
    """(line number, text) of the header: the first line that is neither blank nor a
    comment. A UTF-8 byte-order mark is skipped."""
    try:
        with open(path, encoding="utf-8-sig") as f:
            for i, s in enumerate(f, start=1):
                if s.strip() and not s.lstrip().startswith("#"):
                    return i, s.rstrip("\r\n")
    except UnicodeDecodeError:
        raise DatasetError(f"CSV {path}: not a UTF-8 text file (is it a CSV file?)") from None
    except OSError as e:
        raise DatasetError(f"CSV {path}: cannot read the file ({e.strerror})") from None
    raise DatasetError(f"CSV {path}: the file is empty (no header line)")


def _delimiter_hint(text: str) -> str | None:
    """The delimiter a line seems to use where it is not the comma: a description."""
    counts = {d: text.count(d) for d in _DELIMITERS}
    best = max(counts, key=counts.get)
    if best != "," and counts[best] > counts[","]:
        return _DELIMITERS[best]
    return None


def _short(cell: str) -> str:
    cell = cell.strip()
    return repr(cell if len(cell) <= 40 else cell[:37] + "...")


def _parse_numbers(path: str, header: list[str], rows: _Rows) -> tuple[np.ndarray, np.ndarray]:
    """The numbers of the data lines (rows, columns) and each one's file line."""
    try:
        data = np.loadtxt(iter(rows), delimiter=",", dtype=np.float64, ndmin=2, comments=None)
        return data, np.array(rows.lines, dtype=int)
    except ValueError:
        pass
    for row in rows:
        line = rows.lines[-1]
        cells = row.split(",")
        if len(cells) != len(header):
            seems = _delimiter_hint(row)
            hint = f"; it seems to use {seems} where udeslung expects commas (',')" if seems else ""
            raise DatasetError(f"CSV {path}: line {line} has {len(cells)} fields, the header has "
                               f"{len(header)}{hint}")
        for cell, col in zip(cells, header, strict=True):
            try:
                float(cell)
            except ValueError:
                raise DatasetError(f"CSV {path}: line {line}, column '{col}': {_short(cell)} is not a "
                                   "number") from None
    raise DatasetError(f"CSV {path}: cannot parse the numbers")  # pragma: no cover


def read_csv(path: str | os.PathLike, n: int, ignore_unknown: bool = False,
             omega_frame: str = "body") -> list[Channel]:
    """The `Channel`s of one CSV file of the layout above (SI units, record's frames;
    angular velocities in `omega_frame`). The file is read as UTF-8 (a byte-order mark
    is skipped) and streamed: at most `MAX_SAMPLES` data lines, a larger file is refused
    (early, from its size, when it is far larger)."""
    path = os.fspath(path)
    _check_file(path)
    header_line, header_text = _header(path)
    seems = _delimiter_hint(header_text)
    if seems:
        raise DatasetError(f"CSV {path}: the header (line {header_line}) seems to use {seems} between its "
                           "columns; udeslung reads comma-separated values (',', and '.' as the decimal "
                           "point): write the file with commas")
    cells = header_text.split(",")
    names, units = [], []
    for j, cell in enumerate(cells):
        m = _CELL.match(cell)
        if not m:
            raise DatasetError(f"CSV {path}: header column {j + 1} {_short(cell)} is not of the form "
                               f"name[unit] (line {header_line})")
        names.append(m.group(1))
        units.append(m.group(2))
    seen = set()
    for nm in names:
        if nm in seen:
            raise DatasetError(f"CSV {path}: column '{nm}' appears twice in the header")
        seen.add(nm)
    if "t" not in names:
        raise DatasetError(f"CSV {path}: missing the time column 't' (give it a unit: t[s], t[ms] or t[us])")
    rows = _Rows(path)
    count = sum(1 for _ in rows)
    if count < 2:
        raise DatasetError(f"CSV {path}: need at least 2 data lines, got {count}")
    data, lines = _parse_numbers(path, names, rows)
    if data.shape[1] != len(names):
        raise DatasetError(f"CSV {path}: the data lines have {data.shape[1]} fields, the header has "
                           f"{len(names)}")

    def factor(j, quantity):
        unit = units[j]
        if unit is None:
            if quantity == "none":
                return 1.0
            allowed = ", ".join(f"[{u}]" for u in UNITS[quantity])
            raise DatasetError(f"CSV {path}: column '{names[j]}' needs a unit in its header, one of "
                               f"{allowed}")
        try:
            return unit_factor(quantity, unit, f"CSV {path}: column '{names[j]}'")
        except ValueError as e:
            raise DatasetError(str(e)) from None

    jt = names.index("t")
    t = data[:, jt] * factor(jt, "time")
    groups: dict[tuple[str, int | None], dict[int, int]] = {}
    for j, nm in enumerate(names):
        if j == jt:
            continue
        c = _classify(nm)
        if c is None:
            if ignore_unknown:
                continue
            raise DatasetError(f"CSV {path}: unknown column '{nm}' (the layout's columns are t, load_x, "
                               "load_qw, drone1_x, drone1_thrust, drone1_mx, cable1_drone_fx, ...; see "
                               "docs/import.md, or set the import option 'ignore_unknown')",
                               field="ignore_unknown")
        array, d, comp = c
        if d is not None and d >= n:
            raise DatasetError(f"CSV {path}: column '{nm}' is for drone {d + 1}, but the params have "
                               f"n={n} drones (1 … {n})")
        groups.setdefault((array, d), {})[comp] = j
    channels = []
    for (array, d), comps in groups.items():
        cols = _group_columns(array, d)
        absent = [c for k, c in enumerate(cols) if k not in comps]
        if absent:
            raise DatasetError(f"CSV {path}: columns {absent} are missing (the columns of "
                               f"'{array}' must all be in the same file)")
        quantity = "angle" if array.endswith("_rpy") else ARRAY_KINDS[array]
        vals = np.stack([data[:, comps[k]] * factor(comps[k], quantity) for k in range(len(cols))], -1)
        if array == "thrust":
            vals = vals[:, 0]
        if array.endswith("_rpy"):
            array, vals = array.replace("_rpy", "_quat"), np.asarray(rpy_to_quat(vals))
        label = f"{cols[0]}…{cols[-1]}" if len(cols) > 1 else cols[0]
        channels.append(Channel(array, t, vals, f"CSV {path} columns {label}", drone=d,
                                omega_frame=omega_frame, lines=lines))
    return channels
