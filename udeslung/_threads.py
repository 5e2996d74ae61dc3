"""Independent compiled calls run on several threads at once.

XLA releases the GIL while a compiled program runs, and XLA:CPU runs one small
vmapped solve on about one core, so calls on `threads` threads use that many
cores. A jitted function called for the first time from two threads at once is
traced and compiled by each of them (JAX 0.10 does not share a compile in
progress), so the first call runs alone.
"""

import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor


def usable_cpus(at_most: int, cpus: int | None = None) -> int:
    """`cpus` (default: the CPUs this process may run on, `os.sched_getaffinity` where
    the platform has it, else `os.cpu_count()`), at least 1 and at most `at_most`: what
    `auto` means for `reproduce --jobs`, gradcheck's `fd_threads` and `sweep --threads`."""
    if cpus is None:
        cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(int(cpus or 1), at_most))


def map_in_order(fn: Callable, items: Iterable, threads: int = 1, name: str = "udeslung") -> Iterator:
    """`fn(item)` for every item, yielded in the items' order.

    The first item runs alone on the calling thread (a jitted `fn` then compiles
    once); with `threads` > 1 the rest run on at most that many threads at once,
    named `name`. An exception in `fn` is raised here, in order.
    """
    items = list(items)
    if not items:
        return
    yield fn(items[0])
    rest = items[1:]
    if threads > 1 and len(rest) > 1:
        with ThreadPoolExecutor(min(threads, len(rest)), thread_name_prefix=name) as pool:
            yield from pool.map(fn, rest)
    else:
        for item in rest:
            yield fn(item)
