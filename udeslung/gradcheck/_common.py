"""What every part of the gradient check shares: the dtypes and schemes, flat parameter
vectors in a chosen dtype, the error measures of a gradient against a reference."""

import math
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import ConfigError

FD_SCHEMES = ("forward", "central", "five_point")


AD_MODES = ("reverse", "forward")


DTYPES = {"float64": jnp.float64, "float32": jnp.float32}


DEFAULT_STEPS = tuple(float(10.0**-k) for k in range(1, 13))  # 1e-1 … 1e-12


def cast_floating(tree, dtype):
    """Cast every floating-point array leaf of `tree` to `dtype` (others untouched).

    `eqx.Module`s are rebuilt without running `__init__`, so validated parameter
    objects (e.g. `SystemParams`, which stores float64) can be cast to float32.
    """

    def cast(x):
        if isinstance(x, jax.Array | np.ndarray) and jnp.issubdtype(x.dtype, jnp.floating):
            return jnp.asarray(x, dtype=dtype)
        return x

    return jax.tree_util.tree_map(cast, tree)


class FlatParams:
    """Flatten a PyTree of float arrays to one vector and back, keeping the dtype of
    the vector (unlike `jax.flatten_util.ravel_pytree`, whose inverse casts back to
    the original leaf dtypes and would silently turn a float32 run into float64)."""

    def __init__(self, theta):
        leaves, self.treedef = jax.tree_util.tree_flatten(theta)
        for x in leaves:
            if not jnp.issubdtype(jnp.asarray(x).dtype, jnp.floating):
                raise ConfigError("theta: every leaf must be a float array, got dtype "
                                  f"{jnp.asarray(x).dtype}")
        self.shapes = [jnp.shape(x) for x in leaves]
        self.sizes = [math.prod(s) for s in self.shapes]
        self.size = sum(self.sizes)
        if self.size == 0:
            raise ConfigError("theta: has no parameters")
        self.x0 = jnp.concatenate([jnp.ravel(jnp.asarray(x, dtype=jnp.float64)) for x in leaves])

    def unravel(self, x):
        parts = jnp.split(x, np.cumsum(self.sizes)[:-1]) if len(self.sizes) > 1 else [x]
        return jax.tree_util.tree_unflatten(self.treedef,
                                            [p.reshape(s) for p, s in zip(parts, self.shapes, strict=True)])


def flat_loss(loss: Callable, flat: FlatParams) -> Callable:
    """`x (p,) -> loss(unravel(x))`, computing in the dtype of `x`."""

    def f(x):
        y = jnp.asarray(loss(flat.unravel(x)))
        if y.shape != ():
            raise ConfigError(f"loss: must return a scalar, got shape {y.shape}")
        if y.dtype != x.dtype:
            raise ConfigError(f"loss: returned {y.dtype} for {x.dtype} parameters; it must compute in "
                             "the parameters' dtype (cast its data with cast_floating)")
        return y

    return f


def compare(g, ref) -> dict:
    """Relative L2 error, cosine similarity and worst-component error of `g` against
    `ref` (flat float64 NumPy; NaN components make every measure NaN)."""
    g = np.asarray(g, dtype=np.float64)
    r = np.asarray(ref, dtype=np.float64)
    if not np.all(np.isfinite(g)):
        return {"rel_l2": math.nan, "cosine": math.nan, "worst": math.nan}
    nr, ng = np.linalg.norm(r), np.linalg.norm(g)
    return {
        "rel_l2": float(np.linalg.norm(g - r) / nr),
        "cosine": float(g @ r / (ng * nr)) if ng > 0 else math.nan,
        "worst": float(np.max(np.abs(g - r)) / np.max(np.abs(r))),
    }


def _ad_grad(floss, mode):
    return jax.grad(floss) if mode == "reverse" else jax.jacfwd(floss)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj
