"""The batch axis sharded across devices (part of section `sweep`).

The lumped sweep's `run_members` on one device against the batch axis sharded over
several (`jax.sharding.NamedSharding`), in a subprocess started with
`XLA_FLAGS=--xla_force_host_platform_device_count=N` (CPU devices); the same code runs
on GPUs and multi-host meshes.
"""

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np

from ._timing import time_call
from .config import BenchConfig
from .problems import lumped_setup, saved_times


def sharding_child(devices: int, batch: int, duration: float, repeats: int) -> dict:
    """Run in a process started with `XLA_FLAGS=--xla_force_host_platform_device_count=
    devices`: the lumped sweep's `run_members` on one device, then with the batch axis
    sharded over all devices (`jax.sharding.NamedSharding`); the same code runs on
    GPUs and multi-host meshes."""
    from jax.sharding import NamedSharding
    from jax.sharding import PartitionSpec as P

    from udeslung.studies.sweep import run_members

    devs = jax.devices()
    params, ref, cable, state0, solver = lumped_setup(duration)
    ts = saved_times(duration)
    masses = np.linspace(0.0, 0.2, batch)
    one = jax.device_put(jnp.asarray(masses), devs[0])
    tm1, _ = time_call(lambda: run_members(one, params, ref, cable, state0, ts, solver), repeats)
    mesh = jax.sharding.Mesh(np.asarray(devs), ("batch",))
    sharded = jax.device_put(jnp.asarray(masses), NamedSharding(mesh, P("batch")))
    tmn, sol = time_call(lambda: run_members(sharded, params, ref, cable, state0, ts, solver), repeats)
    return {
        "devices": len(devs),
        "batch": batch,
        "duration_s": duration,
        "one_device_s": tm1.median,
        "sharded_s": tmn.median,
        "speedup": tm1.median / tmn.median,
        "output_sharding": str(sol.success.sharding),
        "trajectories_per_s_sharded": batch / tmn.median,
    }


def bench_sharding(cfg: BenchConfig, progress=print) -> dict:
    """`sharding_child` in a subprocess with `cfg.shard_devices` forced host devices (a
    device count is fixed when JAX's backend starts, so it cannot change in this
    process), a batch of `cfg.shard_batch` members over `cfg.sweep_duration` s. The
    child inherits this process's `XLA_FLAGS` (the settings of `udeslung.configure()`)
    and finds this checkout on `PYTHONPATH`. `{"error": its last line of stderr}` if it
    fails."""
    env = dict(os.environ)
    env["XLA_FLAGS"] = (
        env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={cfg.shard_devices}"
    )
    env["JAX_PLATFORMS"] = env.get("JAX_PLATFORMS", "cpu")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    code = (
        "import json, udeslung; udeslung.configure(); from benchmarks.sharding import sharding_child; "
        f"print('RESULT' + json.dumps(sharding_child({cfg.shard_devices}, {cfg.shard_batch}, "
        f"{cfg.sweep_duration}, {max(1, cfg.repeats // 2)})))"
    )
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=3600)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT")]
    if p.returncode != 0 or not lines:
        return {"error": (p.stderr.strip().splitlines() or ["no output"])[-1]}
    out = json.loads(lines[-1][len("RESULT") :])
    progress(f"sweep: sharded over {out['devices']} CPU devices: {out['speedup']:.2f}x one device")
    return out
