"""What a record is, by content: the SHA-256 of a `Dataset`'s arrays and metadata.

A training run records it for every record it trains and selects on, so that a record
replaced between an interruption and a resume is noticed whether the data came from a
file or from memory (a file's own SHA-256 and size, `udeslung.files.file_identity`,
are recorded beside it by the command line).
"""

import hashlib
import json

import numpy as np

from .dataset import CABLE_SHAPE, OPTIONAL, REQUIRED, Dataset

__all__ = ["dataset_sha256"]


def dataset_sha256(ds: Dataset) -> str:
    """Hex SHA-256 of every array of `ds` (name, dtype, shape and little-endian bytes,
    in name order, extras included) and of its metadata (`meta`, as sorted JSON). The
    `source` label is not part of it: the same record under another name hashes alike."""
    h = hashlib.sha256()
    arrays = {k: getattr(ds, k) for k in REQUIRED + OPTIONAL + CABLE_SHAPE if getattr(ds, k) is not None}
    arrays.update({f"extras/{k}": v for k, v in ds.extras.items()})
    for name in sorted(arrays):
        a = np.asarray(arrays[name])
        a = np.ascontiguousarray(a.astype(a.dtype.newbyteorder("<")) if a.dtype.byteorder == ">" else a)
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    h.update(json.dumps(ds.meta, sort_keys=True, default=str).encode())
    return h.hexdigest()
