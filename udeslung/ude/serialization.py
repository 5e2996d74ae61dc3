"""Saving and loading trained tension models.

A model is two files side by side: `NAME.json` (format name and version, the
`ModelSpec` hyper-parameters, the input normalisation, the number of drones it was
trained for, and the SHA-256 of the weights file) and `NAME.eqx` (the MLP weights,
`equinox.tree_serialise_leaves`). Both are written atomically (write, then rename).
Loading rejects another format version, a weights file whose checksum does not
match (corrupted or swapped) and malformed JSON with one `ModelFileError` naming
the file and the problem.
"""

import hashlib
import io
import json
import os

import equinox as eqx
import jax
import numpy as np

from ..errors import ConfigError, DataError
from ..files import atomic_write
from .features import Normalisation
from .models import ModelSpec, TensionNetwork

__all__ = ["MODEL_FORMAT", "MODEL_VERSION", "ModelFileError", "load_model", "model_to_bytes", "save_model",
           "skeleton"]

MODEL_FORMAT = "udeslung-tension-model"
MODEL_VERSION = 1


class ModelFileError(DataError):
    """A model file that is missing, corrupted or from another format version."""


def _paths(path) -> tuple[str, str]:
    path = os.fspath(path)
    if os.path.isdir(path):
        path = os.path.join(path, "model")
    stem = path[:-5] if path.endswith(".json") else path[:-4] if path.endswith(".eqx") else path
    return stem + ".json", stem + ".eqx"


def model_to_bytes(model: TensionNetwork) -> bytes:
    buf = io.BytesIO()
    eqx.tree_serialise_leaves(buf, model)
    return buf.getvalue()


def save_model(path, model, n: int | None = None, extra: dict | None = None) -> str:
    """Write `path.json` and `path.eqx` (`path` may be a directory: `path/model.*`).

    `model`: a `TensionNetwork`, with `n` the number of drones of its training data; or
    a `TrainResult` (`udeslung.ude.train`'s), which knows both (`n` then may be left
    out). Returns the JSON path."""
    if not isinstance(model, TensionNetwork) and hasattr(model, "model") and hasattr(model, "n"):
        if n is not None and int(n) != int(model.n):
            raise ConfigError(f"save_model: n = {n} given, the training result has n = {model.n}", field="n")
        model, n = model.model, model.n
    if n is None:
        raise ConfigError("save_model: n (the number of drones of the training data) is needed with a bare "
                          "TensionNetwork; pass the TrainResult instead, which knows it", field="n")
    jpath, wpath = _paths(path)
    os.makedirs(os.path.dirname(os.path.abspath(jpath)), exist_ok=True)
    weights = model_to_bytes(model)
    header = {"format": MODEL_FORMAT, "version": MODEL_VERSION, "spec": model.spec.to_dict(),
              "normalisation": model.norm.to_dict(), "n": int(n),
              "weights": os.path.basename(wpath), "sha256": hashlib.sha256(weights).hexdigest(),
              **(extra or {})}
    atomic_write(wpath, weights)
    atomic_write(jpath, (json.dumps(header, indent=2) + "\n").encode())
    return jpath


def skeleton(spec: ModelSpec, norm: Normalisation) -> TensionNetwork:
    return TensionNetwork(spec, norm, key=jax.random.PRNGKey(0))


def load_model(path) -> tuple[TensionNetwork, dict]:
    """`(model, header)` from `path.json`/`path.eqx` (or a directory holding `model.*`)."""
    jpath, wpath = _paths(path)
    if not os.path.exists(jpath):
        raise ModelFileError(f"model {jpath}: file not found")
    try:
        with open(jpath) as f:
            header = json.load(f)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ModelFileError(f"model {jpath}: not valid JSON ({e})") from None
    if not isinstance(header, dict) or header.get("format") != MODEL_FORMAT:
        raise ModelFileError(f"model {jpath}: not a udeslung tension model (format "
                             f"{header.get('format') if isinstance(header, dict) else None!r})")
    if header.get("version") != MODEL_VERSION:
        raise ModelFileError(f"model {jpath}: format version {header.get('version')!r}, this udeslung "
                             f"reads version {MODEL_VERSION}")
    try:
        spec = ModelSpec.from_dict(header["spec"])
        norm = Normalisation.from_dict(header["normalisation"])
        n = int(header["n"])
    except (KeyError, TypeError, ValueError) as e:
        raise ModelFileError(f"model {jpath}: malformed header ({e})") from None
    if not os.path.exists(wpath):
        raise ModelFileError(f"model {wpath}: weights file not found")
    with open(wpath, "rb") as f:
        weights = f.read()
    if hashlib.sha256(weights).hexdigest() != header.get("sha256"):
        raise ModelFileError(f"model {wpath}: checksum mismatch (corrupted or not the weights "
                             f"written with {os.path.basename(jpath)})")
    try:
        model = eqx.tree_deserialise_leaves(io.BytesIO(weights), skeleton(spec, norm))
    except Exception as e:  # noqa: BLE001 - any decoding failure is a bad file
        raise ModelFileError(f"model {wpath}: cannot decode the weights ({e})") from None
    for leaf in jax.tree_util.tree_leaves(eqx.filter(model, eqx.is_array)):
        if not np.all(np.isfinite(np.asarray(leaf))):
            raise ModelFileError(f"model {wpath}: weights contain NaN or inf")
    header["n"] = n
    return model, header
