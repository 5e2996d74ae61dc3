"""Devices and processes: a batch study's members spread over JAX's devices and processes.

udeslung schedules nothing itself. It uses JAX's own runtime: a `jax.sharding.Mesh`
with one axis, `MESH_AXIS` (`"members"`), over this process's devices, and
`jax.shard_map` to run one program per device on that device's slice of the members;
across processes and hosts, `jax.distributed` (the coordination service JAX starts,
which also detects SLURM, Open MPI and Cloud TPU launches) and its collectives for
the barriers and gathers.

The unit of work is a **chunk**: a fixed number of consecutive members, the same
chunks whatever runs them. Each device solves whole chunks with one compiled
per-device program, and each process its share of the chunks (`share`), so a
member's result does not depend on how many processes ran it (on several devices of
one process it agrees with one device's to rounding: XLA compiles the multi-device
program apart, docs/scale.md).

- `use_devices(n)`: this process's device count. On CPU it forces `n` host devices
  (`jax_num_cpu_devices`), which must happen before JAX starts its backend; on a GPU
  host it uses the first `n` local GPUs.
- `initialize(...)`: join a multi-process run (`jax.distributed.initialize`; on CPU
  with the gloo collectives). `cluster()`: where this process stands.
- `member_mesh(devices)`, `map_members(fn, mesh)`: one program per device.
- `share`, `barrier`, `allgather`: the pieces of a multi-process study.
"""

import dataclasses
import functools
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import numpy as np
from jax.sharding import PartitionSpec as P

from .errors import ClusterError, ConfigError

__all__ = ["Cluster", "MESH_AXIS", "allgather", "barrier", "cluster", "initialize", "map_members",
           "member_mesh", "share", "use_devices"]

MESH_AXIS = "members"


@dataclasses.dataclass(frozen=True)
class Cluster:
    """Where this process stands: `process_id` of `num_processes` (0 of 1 alone), the
    `devices` it runs its members on (its local devices, in order) and the platform
    (`"cpu"`, `"gpu"`, `"tpu"`)."""

    process_id: int
    num_processes: int
    devices: tuple
    platform: str

    @property
    def is_main(self) -> bool:
        """Process 0: the one that writes what is gathered."""
        return self.process_id == 0

    def describe(self) -> str:
        d = f"{len(self.devices)} {self.platform.upper()} device{'s' if len(self.devices) > 1 else ''}"
        if self.num_processes == 1:
            return d
        return f"process {self.process_id} of {self.num_processes}, {d}"


_DEVICES: int | None = None  # devices per process asked for by `use_devices`


def _backend_started() -> bool:
    from jax._src import xla_bridge

    return bool(xla_bridge.backends_are_initialized())


def use_devices(n: int | None) -> None:
    """Run on `n` devices of this process (None: all it has). On CPU, `n` host devices
    are forced (`jax.config.update("jax_num_cpu_devices", n)`), which only works before
    JAX starts its backend: a `ConfigError` names the option otherwise. On a GPU or TPU
    host, the first `n` local devices are used (`cluster().devices`); more than it has
    is a `ConfigError`."""
    global _DEVICES
    if n is None:
        return
    if not (isinstance(n, int) and n >= 1):
        raise ConfigError(f"--devices: expected a whole number >= 1, got {n!r}", field="devices")
    if jax.config.jax_num_cpu_devices != n:  # the CPU backend's count (GPUs are counted in `cluster`)
        if _backend_started():
            raise ConfigError(f"--devices: JAX's backend has started with {len(jax.local_devices())} "
                              f"devices; {n} must be asked for before it starts", field="devices")
        jax.config.update("jax_num_cpu_devices", n)
    _DEVICES = n


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, *, auto: bool = False,
               heartbeat_timeout_s: int = 100, initialization_timeout_s: int = 300,
               shutdown_timeout_s: int = 120) -> "Cluster":
    """Join a multi-process run on JAX's distributed runtime (`jax.distributed.initialize`).

    - `coordinator` `"HOST:PORT"` (process 0 serves it), `num_processes`, `process_id`:
      the three together, or none of them and `auto=True` for JAX's detection of the
      launcher (SLURM, Open MPI, Cloud TPU). Neither: a single process (nothing to do).
    - On CPU, the collectives are gloo's (`jax_cpu_collectives_implementation`), so the
      processes can meet at barriers and gather results.
    - `heartbeat_timeout_s`: how long a lost process goes unnoticed before the others
      fail, s; `initialization_timeout_s`: how long the processes wait for each other to
      join, s; `shutdown_timeout_s`: how long they wait for each other at exit, s.

    Must be called before JAX starts its backend. Returns `cluster()`."""
    given = [coordinator is not None, num_processes is not None, process_id is not None]
    if any(given) and not all(given):
        raise ConfigError("--coordinator, --num-processes and --process-id: give all three (or --distributed "
                          "auto where a cluster launcher sets them)", field="coordinator")
    if not (all(given) or auto):
        return cluster()
    if all(given):
        if not (isinstance(num_processes, int) and num_processes >= 1):
            raise ConfigError(f"--num-processes: expected a whole number >= 1, got {num_processes!r}",
                              field="num_processes")
        if not (isinstance(process_id, int) and 0 <= process_id < num_processes):
            raise ConfigError(f"--process-id: expected 0 .. {num_processes - 1}, got {process_id!r}",
                              field="process_id")
        host, _, port = str(coordinator).rpartition(":")
        if not host or not port.isdigit():
            raise ConfigError(f"--coordinator: expected HOST:PORT, got {coordinator!r}", field="coordinator")
    if _backend_started():
        raise ConfigError("--coordinator: JAX's backend has started; the distributed runtime must be joined "
                          "before", field="coordinator")
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kwargs = {"heartbeat_timeout_seconds": int(heartbeat_timeout_s),
              "initialization_timeout": int(initialization_timeout_s),
              "shutdown_timeout_seconds": int(shutdown_timeout_s)}
    if all(given):
        kwargs.update(coordinator_address=coordinator, num_processes=num_processes, process_id=process_id)
    jax.distributed.initialize(**kwargs)
    return cluster()


def cluster() -> Cluster:
    """This process's `Cluster` (starts JAX's backend)."""
    devices = tuple(jax.local_devices())
    if _DEVICES is not None:
        if _DEVICES > len(devices):
            raise ConfigError(f"--devices: {_DEVICES} asked for, this process has {len(devices)} "
                              f"{devices[0].platform.upper()} device(s)", field="devices")
        devices = devices[:_DEVICES]
    return Cluster(process_id=jax.process_index(), num_processes=jax.process_count(), devices=devices,
                   platform=devices[0].platform)


def member_mesh(devices: Sequence | None = None) -> jax.sharding.Mesh:
    """A one-axis mesh (`MESH_AXIS`) over `devices` (default: `cluster().devices`)."""
    devices = cluster().devices if devices is None else tuple(devices)
    return jax.sharding.Mesh(np.asarray(devices, dtype=object), (MESH_AXIS,))


@functools.lru_cache(maxsize=32)
def map_members(fn: Callable, mesh: jax.sharding.Mesh) -> Callable:
    """`fn(members, *shared)` run once per device of `mesh`, on that device's slice.

    `members`: a PyTree of arrays whose leading axis (D · c, D = the mesh's devices) is
    split into D blocks of c; `shared`: anything (arrays replicated on every device, other
    leaves static). `fn` is called with one block and must return a PyTree whose array
    leaves have a leading axis of that block's length. The result: those leaves joined
    along the leading axis (sharded over `MESH_AXIS`), the other leaves as `fn` returned
    them. Compiled once per shape (`equinox.filter_jit`); each device runs the program
    `fn` gives for one block of c (with D > 1 one multi-device program, which XLA may
    compile differently from D = 1 in the last bits)."""
    statics = []

    @eqx.filter_jit
    def members_on_devices(members, *shared):
        dynamic, static = eqx.partition(shared, eqx.is_array)

        def body(block, dyn):
            out = fn(block, *eqx.combine(dyn, static))
            arrays, rest = eqx.partition(out, eqx.is_array)
            statics.append(rest)
            return arrays

        arrays = jax.shard_map(body, mesh=mesh, in_specs=(P(MESH_AXIS), P()), out_specs=P(MESH_AXIS),
                               check_vma=False)(members, dynamic)
        return eqx.combine(arrays, statics[-1])

    return members_on_devices


def share(items: Sequence, c: Cluster | None = None) -> list:
    """This process's share of `items`: every `num_processes`-th, from its `process_id`
    (round robin, so that shares differ by at most one)."""
    c = cluster() if c is None else c
    return list(items)[c.process_id::c.num_processes]


def _collective(fn, what: str):
    """`fn()`, a collective of every process; a `ClusterError` where a process is lost."""
    try:
        return fn()
    except jax.errors.JaxRuntimeError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ClusterError(f"{what}: a process of this run was lost or could not be reached ({first}); what "
                           "the processes finished is kept: run the same command again to go on") from None


def barrier(name: str) -> None:
    """Wait until every process has reached the barrier `name` (nothing alone). A
    `ClusterError` where a process is lost."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        _collective(lambda: multihost_utils.sync_global_devices(name), f"barrier {name!r}")


def allgather(x) -> np.ndarray:
    """`x` (a NumPy array, the same shape in every process) from every process, stacked
    along a new leading axis in process order (`x[None]` alone). A `ClusterError` where
    a process is lost."""
    x = np.asarray(x)
    if jax.process_count() == 1:
        return x[None]
    from jax.experimental import multihost_utils

    return np.asarray(_collective(lambda: multihost_utils.process_allgather(x, tiled=False), "gathering"))
