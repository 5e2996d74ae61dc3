"""Files the user keeps: written atomically and durably, never over an input, and known by
their content.

- `atomic_open(path)`: a file written under a temporary name in the same folder,
  flushed and fsynced, renamed over `path`, and the folder fsynced after the rename.
  A process killed at any moment leaves the previous file or the new one under `path`,
  never a partial one; on an exception the temporary file is removed.
- `check_outputs(outputs, inputs)`: refuse (a `ConfigError` naming the option) an
  output that is one of the inputs (the same path, or the same file after resolving
  links), or a file of fixed meaning in a run folder (`RUN_FILES`).
- `file_identity(path)`: the size and SHA-256 of a file, as recorded by a run.
"""

import contextlib
import hashlib
import os
import tempfile
from collections.abc import Iterable, Mapping

from .errors import ConfigError, DataError

__all__ = ["RUN_FILES", "RUN_MARKERS", "atomic_open", "atomic_write", "check_outputs", "file_identity",
           "fsync_dir", "is_run_folder", "same_file"]

#: Files with a fixed meaning in a run folder (written by `udeslung train`): no other
#: command writes over them.
RUN_FILES = ("config.json", "checkpoint.ckpt", "model.json", "model.eqx", "history.json",
             "metrics.json", "history.csv")
#: A folder holding one of these is a run folder.
RUN_MARKERS = ("checkpoint.ckpt", "model.eqx")


def fsync_dir(folder: str) -> None:
    """fsync a folder, so that a rename inside it survives a power loss (no-op where
    the platform cannot open folders)."""
    try:
        fd = os.open(folder or ".", os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", **kwargs):
    """`open(path, mode)` written atomically (module docstring); `mode` is "w" or "wb".
    The parent folder is created if missing."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open: mode must be 'w' or 'wb', got {mode!r}")
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
    os.close(fd)  # reopened by name, so that the file object's `name` is its path
    try:
        with open(tmp, mode, **kwargs) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(folder)


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write `data` (bytes, or text as UTF-8) to `path` atomically."""
    with atomic_open(path, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def same_file(a: str | os.PathLike, b: str | os.PathLike) -> bool:
    """True if `a` and `b` name one file: the same path after resolving links, or (both
    existing) the same inode."""
    a, b = os.fspath(a), os.fspath(b)
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def is_run_folder(folder: str | os.PathLike) -> bool:
    return any(os.path.exists(os.path.join(folder, m)) for m in RUN_MARKERS)


def check_outputs(outputs: Mapping[str, str | os.PathLike | None],
                  inputs: Iterable[tuple[str, str | os.PathLike | None]] | Mapping, *,
                  run_folder_ok: Iterable[str] = ()) -> None:
    """Refuse to write where a command must not (module docstring).

    `outputs`: option name → the file a command will write (None: not given);
    `inputs`: option name → a file it reads (a mapping, or pairs where one option names
    several files). `run_folder_ok`: output options allowed to write a run folder's own
    files (only `train --out`). Raises `ConfigError` with one line."""
    pairs = list(inputs.items()) if isinstance(inputs, Mapping) else list(inputs)
    for flag, out in outputs.items():
        if out is None:
            continue
        for src_flag, src in pairs:
            if src is not None and same_file(out, src):
                raise ConfigError(f"{flag}: {os.fspath(out)} is also an input ({src_flag} {os.fspath(src)}); "
                                  "udeslung never writes over its inputs: choose another output path")
        name, folder = os.path.basename(os.fspath(out)), os.path.dirname(os.path.abspath(out))
        if flag not in run_folder_ok and name in RUN_FILES and is_run_folder(folder):
            raise ConfigError(f"{flag}: {os.fspath(out)} is a file of the run folder {folder} "
                              f"({', '.join(RUN_FILES)} are the run's own); choose another output path")


def file_identity(path: str | os.PathLike) -> dict:
    """`{"path", "size", "sha256"}` of a file (`path` absolute, `size` in bytes)."""
    path = os.fspath(path)
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as e:
        raise DataError(f"{path}: cannot read ({e.strerror})") from None
    return {"path": os.path.abspath(path), "size": os.path.getsize(path), "sha256": h.hexdigest()}
