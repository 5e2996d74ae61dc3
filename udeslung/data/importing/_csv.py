"""The CSV record layout (see `docs/import.md`).

One or more comma-separated files; in each, lines starting with `#` and blank lines
are ignored, the first other line is the header, each header cell is `name[unit]`.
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
from ..dataset import DatasetError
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


def _read_lines(path: str) -> list[str]:
    if not os.path.exists(path):
        raise DatasetError(f"CSV {path}: file not found")
    if os.path.isdir(path):
        raise DatasetError(f"CSV {path}: is a directory, not a file")
    try:
        with open(path, encoding="utf-8") as f:
            return f.read().splitlines()
    except UnicodeDecodeError:
        raise DatasetError(f"CSV {path}: not a UTF-8 text file (is it a CSV file?)") from None
    except OSError as e:
        raise DatasetError(f"CSV {path}: cannot read the file ({e.strerror})") from None


def _parse_numbers(path: str, header: list[str], rows: list[str], lines: np.ndarray) -> np.ndarray:
    try:
        return np.loadtxt(rows, delimiter=",", dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        pass
    for row, line in zip(rows, lines, strict=True):
        cells = row.split(",")
        if len(cells) != len(header):
            raise DatasetError(f"CSV {path}: line {line} has {len(cells)} fields, the header has "
                               f"{len(header)}")
        for cell, col in zip(cells, header, strict=True):
            try:
                float(cell)
            except ValueError:
                raise DatasetError(f"CSV {path}: line {line}, column '{col}': {cell.strip()!r} is not a "
                                   "number") from None
    raise DatasetError(f"CSV {path}: cannot parse the numbers")  # pragma: no cover


def read_csv(path: str | os.PathLike, n: int, ignore_unknown: bool = False,
             omega_frame: str = "body") -> list[Channel]:
    """The `Channel`s of one CSV file of the layout above (SI units, record's frames;
    angular velocities in `omega_frame`)."""
    path = os.fspath(path)
    text = _read_lines(path)
    numbered = [(i + 1, s) for i, s in enumerate(text) if s.strip() and not s.lstrip().startswith("#")]
    if not numbered:
        raise DatasetError(f"CSV {path}: the file is empty (no header line)")
    header_line, header_text = numbered[0]
    cells = header_text.split(",")
    names, units = [], []
    for j, cell in enumerate(cells):
        m = _CELL.match(cell)
        if not m:
            raise DatasetError(f"CSV {path}: header column {j + 1} {cell.strip()!r} is not of the form "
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
    rows = [s for _, s in numbered[1:]]
    lines = np.array([ln for ln, _ in numbered[1:]], dtype=int)
    if len(rows) < 2:
        raise DatasetError(f"CSV {path}: need at least 2 data lines, got {len(rows)}")
    data = _parse_numbers(path, names, rows, lines)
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
