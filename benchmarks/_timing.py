"""How the benchmarks measure: wall-time helpers, compile counting, the machine record.

The timing rule everywhere: one warm-up call (its time minus the median is reported as
the compile time), then the median (and the minimum) of `repeats` calls, each ended by
`jax.block_until_ready`. Costs that are compared are timed round-robin
(`time_interleaved`), so that a slow spell of a shared machine lands on all of them.
"""

import dataclasses
import math
import os
import platform
import statistics
import time
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import numpy as np


@dataclasses.dataclass(frozen=True)
class Timing:
    """Wall seconds: `first` (the warm-up call, compile included), `median`, `min` of
    the repeats; `compile = first − median` (≥ 0)."""

    first: float
    median: float
    min: float

    @property
    def compile(self) -> float:
        return max(self.first - self.median, 0.0)

    def as_dict(self, unit: str = "s") -> dict:
        """`{median_<unit>, min_<unit>, compile_s}`, `unit` one of `s`, `ms`, `us`."""
        k = {"s": 1.0, "ms": 1e3, "us": 1e6}[unit]
        return {f"median_{unit}": self.median * k, f"min_{unit}": self.min * k, "compile_s": self.compile}


def time_call(fn: Callable[[], object], repeats: int) -> tuple[Timing, object]:
    """Time `fn()` (which returns JAX arrays): a warm-up call, then `repeats` (≥ 1) calls.
    Returns the `Timing` and the warm-up call's result."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return Timing(first, statistics.median(times), min(times)), out


def time_interleaved(fns: list[Callable[[], object]], repeats: int,
                     burst: int = 1) -> tuple[list[Timing], list]:
    """`time_call` for several functions whose costs are compared, round-robin: each
    warmed up once, then `repeats` rounds of `burst` calls of each in a row, so that a
    slow spell of the machine lands on all of them rather than on a few. The median and
    min are over all `repeats × burst` calls. With `burst` ≥ 3 the median is a call that
    follows a call of the same function, as in `time_call`: the first call of a burst
    finds the processor's caches filled by the other functions, so with one call per
    round a small function's median comes out above its median alone. Returns the
    timings and the warm-up calls' results, in the order of `fns`."""
    firsts, outs = [], []
    for fn in fns:
        t0 = time.perf_counter()
        outs.append(jax.block_until_ready(fn()))
        firsts.append(time.perf_counter() - t0)
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(max(1, repeats)):
        for i, fn in enumerate(fns):
            for _ in range(max(1, burst)):
                t0 = time.perf_counter()
                jax.block_until_ready(fn())
                times[i].append(time.perf_counter() - t0)
    return [Timing(f, statistics.median(t), min(t)) for f, t in zip(firsts, times, strict=True)], outs


def feed_loop(fn, theta, y, ts):
    """`fn(theta, t, y)` evaluated once per time of `ts` in a `lax.scan`, each result
    feeding the next state (`y + 1e-6 fn`), at new times so that the input
    interpolation is not constant-folded: timed, the per-call cost of `fn` inside a
    compiled loop. Returns the last state (the shape of `y`)."""
    return jax.lax.scan(lambda c, t: (c + 1e-6 * fn(theta, t, c), None), y, ts)[0]


class CompileCounter:
    """Counts XLA backend compiles (via `jax.monitoring`) while active:
    `with CompileCounter() as c: ...; c.count`."""

    _EVENT = "backend_compile"

    def __init__(self):
        self.count = 0
        self._on = False

    def _listener(self, event, duration, **kw):
        if self._on and self._EVENT in event:
            self.count += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self._listener)
        self._on = True
        return self

    def __exit__(self, *exc):
        self._on = False
        jax.monitoring.unregister_event_duration_listener(self._listener)


def machine_info() -> dict:
    """Processor, cores, load average, Python/JAX/diffrax/equinox/NumPy/SciPy versions,
    backend and devices, float64, and the date and time of the call."""
    try:
        import scipy

        scipy_v = scipy.__version__
    except ImportError:
        scipy_v = None
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None) or _jaxlib_version(),
        "diffrax": diffrax.__version__,
        "equinox": eqx.__version__,
        "numpy": np.__version__,
        "scipy": scipy_v,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "x64": bool(jax.config.jax_enable_x64),
        "date": now(),
    }


def now() -> str:
    """The local date and time, as the JSON result records it."""
    return time.strftime("%Y-%m-%d %H:%M:%S %Z")


def _jaxlib_version():
    try:
        import jaxlib

        return jaxlib.__version__
    except ImportError:
        return None


def fit_exponent(xs, ys) -> float:
    """Least-squares slope of log y against log x (the scaling exponent k of y ∝ x^k)."""
    lx, ly = np.log(np.asarray(xs, float)), np.log(np.asarray(ys, float))
    return float(np.polyfit(lx, ly, 1)[0])


def jsonable(obj):
    """`obj` (dicts, lists, tuples, NumPy and Python scalars) as plain JSON types: keys as
    strings, tuples as lists, NumPy scalars as Python ones, non-finite floats as None."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [jsonable(v) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj
