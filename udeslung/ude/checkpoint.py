"""Training checkpoints: one file, written atomically.

Layout: the 8 bytes `b"UDSLCKP1"`, an 8-byte little-endian length, a UTF-8 JSON
header (format version, iteration counters, curriculum stage, loss history, and a
SHA-256 of the payload), then the payload: `equinox.tree_serialise_leaves` of
`(model, optimiser state, PRNG key, best model so far)`. It is written atomically and durably
(`udeslung.files.atomic_write`: a temporary file fsynced, renamed over `PATH`, the folder
fsynced), so a run killed at any moment leaves either the previous
or the new checkpoint, never a torn one.
"""

import hashlib
import io
import json
import os
import struct

import equinox as eqx

from ..errors import DataError
from ..files import atomic_write

__all__ = ["CHECKPOINT_VERSION", "CheckpointError", "MAGIC", "load_checkpoint", "read_header",
           "save_checkpoint"]

MAGIC = b"UDSLCKP1"
CHECKPOINT_VERSION = 2


class CheckpointError(DataError):
    pass


def save_checkpoint(path: str, tree, header: dict) -> None:
    buf = io.BytesIO()
    eqx.tree_serialise_leaves(buf, tree)
    payload = buf.getvalue()
    head = json.dumps({**header, "version": CHECKPOINT_VERSION,
                       "sha256": hashlib.sha256(payload).hexdigest()}).encode()
    atomic_write(path, MAGIC + struct.pack("<Q", len(head)) + head + payload)


def read_header(path: str) -> tuple[dict, bytes]:
    if not os.path.exists(path):
        raise CheckpointError(f"checkpoint {path}: file not found (nothing to resume)")
    with open(path, "rb") as f:
        raw = f.read()
    if raw[:8] != MAGIC or len(raw) < 16:
        raise CheckpointError(f"checkpoint {path}: not a udeslung checkpoint")
    (k,) = struct.unpack("<Q", raw[8:16])
    try:
        header = json.loads(raw[16:16 + k].decode())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CheckpointError(f"checkpoint {path}: corrupted header ({e})") from None
    if header.get("version") != CHECKPOINT_VERSION:
        raise CheckpointError(f"checkpoint {path}: version {header.get('version')!r}, expected "
                              f"{CHECKPOINT_VERSION}")
    payload = raw[16 + k:]
    if hashlib.sha256(payload).hexdigest() != header.get("sha256"):
        raise CheckpointError(f"checkpoint {path}: checksum mismatch (corrupted)")
    return header, payload


def load_checkpoint(path: str, like) -> tuple[dict, object]:
    """`(header, tree)`; `like` is a PyTree of the same structure (the skeleton)."""
    header, payload = read_header(path)
    try:
        tree = eqx.tree_deserialise_leaves(io.BytesIO(payload), like)
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint {path}: does not match this configuration ({e})") from None
    return header, tree
