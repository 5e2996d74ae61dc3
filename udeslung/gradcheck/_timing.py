"""Compiled programs of a check and their wall times: compile once (a cache shared across
calls), warm up, then time with `block_until_ready`, round-robin where several are
compared."""

import statistics
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp

from ..errors import ConfigError
from ._common import AD_MODES, DTYPES, FlatParams, _ad_grad, _jsonable, flat_loss


def time_compiled(fn: Callable, *args, repeats: int = 5):
    """`(compiled, compile_s, (median_s, min_s))`: the compiled `jax.jit(fn)`, its
    lower+compile time and the median and fastest wall time of a call (after one
    warm-up), with `block_until_ready`. On a shared machine the minimum is the better
    estimate of the intrinsic cost; both are reported."""
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return compiled, compile_s, (statistics.median(times), min(times))


def time_python(fn: Callable, repeats: int = 3) -> tuple[float, float]:
    """`(median_s, min_s)` wall time of `fn()` (compiled inside; one warm-up call),
    with `block_until_ready`."""
    jax.block_until_ready(fn())
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return statistics.median(times), min(times)


def time_gradients(theta, losses: dict, *, baseline: str = "loss", repeats: int = 9,
                   dtype: str = "float64", cache: dict | None = None, compile_workers: int = 1,
                   progress: Callable[[str], None] | None = None) -> dict:
    """Wall time of several loss evaluations and gradients at `θ`, in one process.

    `losses`: `{name: (loss, mode)}` with mode `"value"` (the loss), `"reverse"`
    (`jax.grad`) or `"forward"` (`jax.jacfwd`). Everything is compiled first (compile
    time reported apart, `cache` as in `check_gradients`), warmed up once, then timed
    **round-robin**: each of `repeats` rounds calls every function once
    (`block_until_ready`), so a load change on a shared machine hits all of them
    alike. Per name: `median_s`, `min_s`, `compile_s`, and against `baseline`:
    `ratio` (median over rounds of the same-round ratio), `ratio_min` (ratio of the
    minima) and `ratio_median` (ratio of the medians); and the process CPU time
    (`time.process_time`, all threads of this process: on a machine shared with other
    jobs it counts only this process's work, so it is the load-insensitive cost)
    `cpu_median_s`, `cpu_min_s` and `ratio_cpu` (median of same-round CPU ratios).
    `compile_workers`: programs compiled at a time (`compile_programs`).
    """
    say = progress or (lambda msg: None)
    if baseline not in losses:
        raise ConfigError(f"baseline: {baseline!r} is not one of the losses {sorted(losses)}")
    if dtype not in DTYPES:
        raise ConfigError(f"dtype: expected one of {tuple(DTYPES)}, got {dtype!r}")
    flat = FlatParams(theta)
    x = flat.x0.astype(DTYPES[dtype])
    cache = {} if cache is None else cache
    fns, rows = {}, {}
    for name, (_, mode) in losses.items():
        if mode not in ("value", *AD_MODES):
            raise ConfigError(f"losses[{name!r}]: mode must be 'value', 'reverse' or 'forward', got {mode!r}")
    kinds = {name: "loss" if mode == "value" else mode for name, (_, mode) in losses.items()}
    compile_programs(cache, flat, [(kinds[name], loss, dtype) for name, (loss, _) in losses.items()],
                     workers=compile_workers, progress=say)
    for name, (loss, mode) in losses.items():
        build, _ = _program(kinds[name], loss, flat, dtype)
        fns[name], c = _compile_cached(cache, kinds[name], loss, flat, dtype, x, build)
        jax.block_until_ready(fns[name](x))
        rows[name] = {"mode": mode, "compile_s": c}
    times = {name: [] for name in fns}
    cpu = {name: [] for name in fns}
    say(f"timing {len(fns)} functions round-robin, {repeats} rounds")
    for _ in range(max(1, int(repeats))):
        for name, fn in fns.items():
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(fn(x))
            times[name].append(time.perf_counter() - t0)
            cpu[name].append(time.process_time() - c0)
    base, cbase = times[baseline], cpu[baseline]
    paired = lambda a, b: statistics.median([u / v for u, v in zip(a, b, strict=True)])
    for name, ts in times.items():
        rows[name].update(median_s=statistics.median(ts), min_s=min(ts),
                          ratio=paired(ts, base), ratio_min=min(ts) / min(base),
                          ratio_median=statistics.median(ts) / statistics.median(base),
                          cpu_median_s=statistics.median(cpu[name]), cpu_min_s=min(cpu[name]),
                          ratio_cpu=paired(cpu[name], cbase) if min(cbase) > 0 else None)
    return _jsonable({"dtype": dtype, "repeats": int(repeats), "baseline": baseline, "n_params": flat.size,
                      "functions": rows})


def _cache_key(kind, loss, flat: FlatParams, dname: str) -> tuple:
    return (kind, id(loss), dname, flat.treedef, tuple(flat.shapes))


def _compile_cached(cache, kind, loss, flat, dname, x, build):
    """`(compiled, compile_s)` of `build()` at `x`, compiled once per (function, dtype)
    across calls sharing `cache`; the compile time reported is the first one."""
    key = _cache_key(kind, loss, flat, dname)
    if key not in cache:
        t0 = time.perf_counter()
        fn = jax.jit(build()).lower(x).compile()
        cache[key] = (fn, time.perf_counter() - t0, loss)  # the loss is kept alive: its id stays unique
    return cache[key][0], cache[key][1]


def _program(kind, loss, flat: FlatParams, dname: str):
    """`(build, example argument)` of one program of a check: `kind` is `"loss"`,
    an AD mode (`"reverse"`, `"forward"`) or `("vmap", rows)` (the loss vmapped over
    chunks of `rows` points, for finite differences)."""
    x = flat.x0.astype(DTYPES[dname])
    if kind == "loss":
        return (lambda: flat_loss(loss, flat)), x
    if kind in AD_MODES:
        return (lambda: _ad_grad(flat_loss(loss, flat), kind)), x
    # a loss may carry the same function written for evaluation under vmap (`ude_loss`)
    batched = getattr(loss, "for_vmap", loss)
    return (lambda: jax.vmap(flat_loss(batched, flat))), jnp.zeros((kind[1], flat.size), x.dtype)


def compile_programs(cache: dict, flat: FlatParams, programs, *, workers: int = 1,
                     progress: Callable[[str], None] | None = None) -> None:
    """Compile every `(kind, loss, dtype)` of `programs` (see `_program`) not yet in
    `cache`, `workers` at a time on threads, before anything is timed.

    XLA releases the GIL while it compiles, so on a multi-core CPU one program
    compiles while the next is traced (tracing itself holds the GIL). Each program's
    `compile_s` is its own trace + lower + compile wall time, which is longer than
    alone when programs overlap; `workers=1` compiles them one after another."""
    todo, seen = [], set()
    for kind, loss, dname in programs:
        key = _cache_key(kind, loss, flat, dname)
        if key not in cache and key not in seen:
            seen.add(key)
            todo.append((kind, loss, dname))
    if not todo:
        return
    if progress is not None:
        progress(f"compiling {len(todo)} programs" + (f", {workers} at a time" if workers > 1 else ""))

    def one(item):
        kind, loss, dname = item
        build, x = _program(kind, loss, flat, dname)
        _compile_cached(cache, kind, loss, flat, dname, x, build)

    if workers <= 1 or len(todo) == 1:
        for item in todo:
            one(item)
        return
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(max_workers=int(workers)) as pool:
        for fut in [pool.submit(one, item) for item in todo]:
            fut.result()
