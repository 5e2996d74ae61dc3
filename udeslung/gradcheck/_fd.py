"""Finite-difference gradients of a flat loss, vmapped in chunks: forward, central and
five-point schemes over a sweep of steps, and Richardson extrapolation."""

from collections.abc import Callable, Sequence

import jax
import numpy as np

from .._threads import map_in_order
from ..errors import ConfigError
from ._common import FD_SCHEMES


def _steps(x, h):
    """Per-component step actually representable in x's dtype (NumPy, x's dtype)."""
    x = np.asarray(x)
    return (x + np.asarray(h, x.dtype)) - x


def _batched_eval(floss, batch: int, compiled: Callable | None = None, threads: int = 1):
    """`points (m, p) -> f (m,)` (NumPy), vmapped in chunks of `batch` rows (one
    compile per dtype: the last chunk is padded). Points, chunks and values stay on
    the host as NumPy arrays, so no small eager JAX operation is compiled besides.
    `compiled`: the vmapped loss already compiled for chunks of `batch` rows (every
    chunk is then padded to `batch` rows). `threads` > 1: the chunks after the first
    run on that many threads at once (XLA releases the GIL while it runs, so they use
    that many cores; each chunk's values are the same as on one thread)."""
    f = compiled if compiled is not None else jax.jit(jax.vmap(floss))

    def run(points):
        points = np.asarray(points)
        m = points.shape[0]
        size = batch if compiled is not None else min(batch, m)
        chunks = []
        for start in range(0, m, size):
            chunk = points[start:start + size]
            k = chunk.shape[0]
            if k < size:
                chunk = np.concatenate([chunk, np.broadcast_to(chunk[:1], (size - k, chunk.shape[1]))])
            chunks.append(chunk)
        # the first chunk alone compiles `f`, if it is not compiled yet, before any thread starts
        out = map_in_order(lambda c: np.asarray(f(c)), chunks, threads, "udeslung-fd")
        return np.concatenate(list(out))[:m]

    return run


def fd_points(x, h, scheme: str):
    """Evaluation points (m, p) and the step vector (p,) of one FD gradient (NumPy,
    in the dtype of `x`)."""
    x = np.asarray(x)
    hv = _steps(x, h)
    e = np.diag(hv)
    xx = np.broadcast_to(x[None, :], e.shape)
    if scheme == "forward":
        return np.concatenate([x[None, :], xx + e]), hv
    if scheme == "central":
        return np.concatenate([xx + e, xx - e]), hv
    if scheme == "five_point":
        return np.concatenate([xx + e, xx - e, xx + 2 * e, xx - 2 * e]), hv
    raise ConfigError(f"scheme: expected one of {FD_SCHEMES}, got {scheme!r}")


def fd_combine(f, hv, scheme: str):
    """FD gradient (p,) from the loss values `f` at `fd_points` (NumPy, in their dtype)."""
    f, hv = np.asarray(f), np.asarray(hv)
    p = hv.shape[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        if scheme == "forward":
            g = (f[1:] - f[0]) / hv
        elif scheme == "central":
            g = (f[:p] - f[p:]) / (2 * hv)
        else:
            fp, fm, f2p, f2m = f[:p], f[p:2 * p], f[2 * p:3 * p], f[3 * p:]
            g = (f2m - 8 * fm + 8 * fp - f2p) / (12 * hv)
    return np.where(hv != 0, g, np.nan).astype(np.result_type(f, hv))


def fd_gradient(floss: Callable, x, h: float, scheme: str = "central", *, batch: int = 64, threads: int = 1):
    """Finite-difference gradient of the flat loss `floss` at `x` (dtype of `x`);
    `batch` evaluations per vmapped call, `threads` calls at once (`_batched_eval`)."""
    pts, hv = fd_points(x, h, scheme)
    return fd_combine(_batched_eval(floss, batch, threads=threads)(pts), hv, scheme)


def fd_sweep(floss: Callable, x, steps: Sequence[float], *, batch: int = 64, threads: int = 1) -> dict:
    """All three FD schemes at every step, sharing loss evaluations: per step the
    loss is evaluated at `x`, `x ± h e_i`, `x ± 2h e_i` (4p + 1 points), `batch` per
    vmapped call, `threads` calls at once.

    Returns `{scheme: array (len(steps), p)}` in the dtype of `x`.
    """
    return _sweep(_batched_eval(floss, batch, threads=threads), jax.jit(floss)(x), x, steps)


def _sweep(ev, f0, x, steps):
    out = {s: [] for s in FD_SCHEMES}
    p = x.shape[0]
    for h in steps:
        pts, hv = fd_points(x, h, "five_point")
        f = ev(pts)
        out["five_point"].append(fd_combine(f, hv, "five_point"))
        out["central"].append(fd_combine(f[:2 * p], hv, "central"))
        out["forward"].append(fd_combine(np.concatenate([np.asarray(f0)[None], f[:p]]), hv, "forward"))
    return {s: np.stack(v) for s, v in out.items()}


def richardson_gradient(floss: Callable, x, h0: float = 1e-2, levels: int = 4, *, batch: int = 64,
                        threads: int = 1):
    """Richardson-extrapolated central differences: `D(h0/2^k)`, k < levels, combined
    in a Neville tableau (eliminating h², h⁴, …). Returns `(gradient, error_estimate)`
    where the error estimate is the difference of the last two diagonal entries."""
    if levels < 2:
        raise ConfigError(f"levels: must be >= 2, got {levels}")
    return _richardson(_batched_eval(floss, batch, threads=threads), x, h0, levels)


def _richardson(ev, x, h0, levels):
    rows = []
    for k in range(levels):
        pts, hv = fd_points(x, h0 / 2**k, "central")
        d = [np.asarray(fd_combine(ev(pts), hv, "central"), dtype=np.float64)]
        for j in range(1, k + 1):
            d.append(d[j - 1] + (d[j - 1] - rows[k - 1][j - 1]) / (4**j - 1))
        rows.append(d)
    return rows[-1][-1], np.abs(rows[-1][-1] - rows[-2][-1])
