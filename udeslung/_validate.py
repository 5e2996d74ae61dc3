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
