"""Checks of configuration values, each raising a one-line `ConfigError` that names
the field and the allowed range (`name: must be …, got …`)."""

import math

import numpy as np

from .errors import ConfigError


def number(name: str, value, *, above=None, at_least=None, at_most=None, unit: str = "") -> float:
    """`value` as a float: a finite real number (not a bool, not a string) with
    `value > above`, `value >= at_least` and `value <= at_most` where given."""
    lower = f"({above}" if above is not None else f"[{at_least}" if at_least is not None else None
    if lower is not None and at_most is not None:
        allowed = f"a finite number in {lower}, {at_most}]"
    elif lower is not None:
        allowed = f"a finite number {'>' if above is not None else '>='} {lower[1:]}"
    else:
        allowed = "a finite number" + (f" <= {at_most}" if at_most is not None else "")
    ok = (not isinstance(value, bool) and isinstance(value, int | float | np.integer | np.floating)
          and math.isfinite(value)
          and (above is None or value > above) and (at_least is None or value >= at_least)
          and (at_most is None or value <= at_most))
    if not ok:
        raise ConfigError(f"{name}: must be {allowed}{unit}, got {value!r}")
    return float(value)


def integer(name: str, value, at_least: int, at_most: int | None = None) -> int:
    """`value` as an int: a whole number (not a bool, not a float) >= `at_least` and,
    where given, <= `at_most`."""
    if (isinstance(value, bool) or not isinstance(value, int | np.integer) or value < at_least
            or (at_most is not None and value > at_most)):
        bound = f">= {at_least}" + (f" and <= {at_most}" if at_most is not None else "")
        raise ConfigError(f"{name}: must be an integer {bound}, got {value!r}")
    return int(value)


def flag(name: str, value) -> bool:
    """`value`, which must be a bool (`true`/`false` in TOML)."""
    if not isinstance(value, bool | np.bool_):
        raise ConfigError(f"{name}: must be true or false, got {value!r}")
    return bool(value)


def describe(value) -> str:
    """How a JSON/TOML value is named in a message: `the boolean true`, `the string '1'`,
    `null`, `a table`, or the value itself (a number, a short list)."""
    if isinstance(value, bool | np.bool_):
        return f"the boolean {'true' if value else 'false'}"
    if isinstance(value, str):
        return f"the string {value[:40] + '...' if len(value) > 40 else value!r}"
    if value is None:
        return "null"
    if isinstance(value, dict):
        return "a table (an object)"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _real(v) -> bool:
    return not isinstance(v, bool | np.bool_) and isinstance(v, int | float | np.integer | np.floating)


def json_array(name: str, value) -> np.ndarray:
    """`value` (read from a JSON or TOML file) as a float64 array: a number, or a list
    (nested to any depth) of numbers with a regular shape. Booleans, strings, null,
    tables and ragged lists are not numbers: a `ConfigError` naming `name`, what was
    found and what was expected (`json.loads` gives Python numbers, lists and dicts)."""
    expected = "a number or a (nested) list of numbers"

    def shape_of(v, path):
        if _real(v):
            return ()
        if isinstance(v, np.ndarray) and v.dtype.kind in "iuf":
            return v.shape
        if isinstance(v, list | tuple):
            if not v:
                return (0,)
            shapes = [shape_of(x, f"{path}[{i}]") for i, x in enumerate(v)]
            if any(s != shapes[0] for s in shapes):
                i = next(i for i, s in enumerate(shapes) if s != shapes[0])
                raise ConfigError(f"{name}: expected {expected} of a regular shape, got a ragged list "
                                  f"({path}[0] has shape {shapes[0]}, {path}[{i}] has shape {shapes[i]})")
            return (len(v), *shapes[0])
        where = f" at {path}" if path else ""
        raise ConfigError(f"{name}: expected {expected}, got {describe(v)}{where}")

    shape_of(value, "")
    return np.asarray(value, dtype=np.float64)
