"""The one reader of TOML configuration files and the one check of their tables.

Every configuration file of udeslung (a training config, a gradient-check config, a
study plan: `read_toml`; an import mapping, a parameters file, TOML or JSON:
`read_config_file`) is read here and its tables are checked by `table`, `check_keys`
and `section`, so that every mistake is
reported the same way: one `ConfigError` line that names the file or the field, what
was found and what is allowed.
"""

import dataclasses
import json
import os
import tomllib

from .errors import ConfigError


def _text(path: str, what: str) -> str:
    """The UTF-8 text of the file at `path`; a `ConfigError` naming `what` and the path
    if it is missing, unreadable or not text."""
    if not os.path.isfile(path):
        raise ConfigError(f"{what} {path}: file not found")
    try:
        with open(path, "rb") as f:
            return f.read().decode("utf-8")
    except OSError as e:
        raise ConfigError(f"{what} {path}: cannot read the file ({e.strerror})") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {path}: not a UTF-8 text file") from None


def read_toml(path: str | os.PathLike, what: str = "config") -> dict:
    """The TOML document at `path` as a dict. A missing file or invalid TOML is a
    `ConfigError` naming `what` and the path (`config PATH: file not found`)."""
    path = os.fspath(path)
    return parse_toml(_text(path, what), f"{what} {path}")


def read_config_file(path: str | os.PathLike, what: str) -> dict:
    """A JSON (`.json`) or TOML (`.toml`) file holding one table, as a dict (a
    parameters file, an import mapping). A missing, unreadable or malformed file is a
    `ConfigError` naming `what` and the path."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".json", ".toml"):
        raise ConfigError(f"{what} {path}: expected a .json or .toml file, got extension {ext!r}")
    text = _text(path, what)
    if ext == ".toml":
        data = parse_toml(text, f"{what} {path}")
    else:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as e:
            raise ConfigError(f"{what} {path}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {path}: the file must hold one object (key = value), "
                          f"got {type(data).__name__}")
    return data


def parse_toml(text: str, where: str) -> dict:
    """`text` as a TOML document; a `ConfigError` naming `where` if it is not valid."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{where}: not valid TOML ({e})") from None


def table(where: str, value) -> dict:
    """`value` (the value of `where`), which must be a table."""
    if not isinstance(value, dict):
        raise ConfigError(f"{where}: expected a table, got {value!r}")
    return value


def check_keys(where: str, value, allowed) -> dict:
    """`value`, which must be a table whose keys are all in `allowed`."""
    value = table(where, value)
    unknown = set(value) - set(allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed {sorted(allowed)}")
    return value


def section(cls, where: str, value):
    """`cls(**value)` for a frozen dataclass `cls` whose fields are the allowed keys
    (lists become tuples); `cls` validates its values in `__post_init__`."""
    fields = {f.name for f in dataclasses.fields(cls)}
    value = check_keys(where, value, fields)
    return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in value.items()})
