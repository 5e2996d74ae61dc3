"""The sizes of a benchmark run: `BenchConfig` and its three presets, and the section names.

`FULL` is the run whose figures `docs/benchmarks.md` reports, `QUICK` a few minutes on
a laptop, `TINY` a smoke test (every section runs; the figures mean nothing). This
module imports no JAX, so that the command line can check its arguments first.
"""

import dataclasses

SECTIONS = ("forward", "gradient", "training", "sweep", "scaling", "compile", "peers")
"""The sections in the order they run and appear in the JSON result and the report."""


@dataclasses.dataclass(frozen=True)
class BenchConfig:
    """Sizes and repeat counts of a benchmark run (validated on construction).

    - `repeats`: timed calls per figure (median reported), ≥ 1.
    - `direct_iterations`: direct-training iterations of the forward problem's network.
    - `scipy_repeats`: timed `solve_ivp` runs (each is slow).
    - `fd_sequential`: also time central differences as 2p separate compiled calls.
    - `pullback_loops`: loop length of `gradient.pullback_costs` (≥ 1).
    - `train_direct_iterations`, `train_ude_iterations`: training runs (0: skip, −1:
      the experiment config's own count).
    - `sweep_batches`: batch sizes of the throughput tables; `sweep_members`: size of
      the cable-mass sweep (0: skip); `sweep_chunk`: its vmap chunk.
    - `sweep_duration`: s simulated per member in the throughput tables.
    - `shard_devices`: CPU devices of the sharding subprocess (0: skip); `shard_batch`.
    - `straggler_members`, `straggler_duration`: the adaptive wait-for-the-slowest test.
    - `drones`, `beads`: scaling grids; `scaling_duration`: s simulated per point.
    - `peer_batches`: batch sizes of the PyTorch peers' table; `peer_repeats`: timed
      calls of each peer (each is slow); `peer_gradient_max_batch`: the largest batch
      whose gradients are timed (PyTorch's backpropagation through the RK4 solve holds
      every stage: about 4 GB at B = 1024, four times that at 4096); `peer_cold_start`:
      also time fresh processes to their first gradient and `udeslung train
      experiments/paper_ude.toml` (a few minutes).
    """

    repeats: int = 7
    direct_iterations: int = 300
    scipy_repeats: int = 3
    fd_sequential: bool = True
    pullback_loops: int = 400
    train_direct_iterations: int = -1
    train_ude_iterations: int = -1
    sweep_batches: tuple = (1, 4, 16, 64, 256, 1024, 4096)
    sweep_members: int = 1024
    sweep_chunk: int = 64
    sweep_duration: float = 0.5
    shard_devices: int = 2
    shard_batch: int = 256
    straggler_members: int = 64
    straggler_duration: float = 0.5
    drones: tuple = (2, 4, 8, 16, 32)
    beads: tuple = (0, 1, 2, 4, 8, 16, 32, 64)
    scaling_duration: float = 0.25
    peer_batches: tuple = (1, 16, 64, 256, 1024, 4096)
    peer_repeats: int = 2
    peer_gradient_max_batch: int = 1024
    peer_cold_start: bool = True

    def __post_init__(self):
        for name in ("repeats", "scipy_repeats", "direct_iterations", "pullback_loops", "peer_repeats",
                     "peer_gradient_max_batch"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= 1, got {getattr(self, name)!r}")
        for name in ("train_direct_iterations", "train_ude_iterations"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= -1):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= -1, got {getattr(self, name)!r}")
        for name in ("sweep_members", "shard_devices", "straggler_members"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= 0, got {getattr(self, name)!r}")
        for name in ("sweep_chunk", "shard_batch"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"BenchConfig.{name}: must be an integer >= 1, got {getattr(self, name)!r}")
        for name in ("sweep_duration", "straggler_duration", "scaling_duration"):
            if not getattr(self, name) > 0:
                raise ValueError(f"BenchConfig.{name}: must be > 0 s, got {getattr(self, name)!r}")
        if not self.sweep_batches or any(int(b) < 1 for b in self.sweep_batches):
            raise ValueError(f"BenchConfig.sweep_batches: batch sizes >= 1, got {self.sweep_batches!r}")
        if not self.peer_batches or any(int(b) < 1 for b in self.peer_batches):
            raise ValueError(f"BenchConfig.peer_batches: batch sizes >= 1, got {self.peer_batches!r}")
        if not self.drones or any(int(n) < 2 for n in self.drones):
            raise ValueError(f"BenchConfig.drones: drone counts >= 2, got {self.drones!r}")
        if not self.beads or any(int(b) < 0 for b in self.beads):
            raise ValueError(f"BenchConfig.beads: bead counts >= 0, got {self.beads!r}")


FULL = BenchConfig()
"""The full run (the figures of `docs/benchmarks.md`)."""

QUICK = BenchConfig(
    repeats=3,
    scipy_repeats=1,
    fd_sequential=False,
    train_direct_iterations=100,
    train_ude_iterations=60,
    sweep_batches=(1, 8, 64),
    sweep_members=128,
    sweep_chunk=32,
    sweep_duration=1.0,
    shard_batch=64,
    straggler_members=16,
    straggler_duration=0.25,
    drones=(2, 4, 8, 16),
    beads=(0, 1, 4, 16),
    scaling_duration=0.1,
    peer_batches=(1, 16, 64),
    peer_repeats=1,
    peer_cold_start=False,
)
"""Smaller batches, grids, repeats and training runs."""

TINY = BenchConfig(
    repeats=1,
    direct_iterations=20,
    scipy_repeats=1,
    fd_sequential=False,
    pullback_loops=4,
    train_direct_iterations=3,
    train_ude_iterations=3,
    sweep_batches=(1, 2),
    sweep_members=4,
    sweep_chunk=2,
    sweep_duration=0.05,
    shard_batch=4,
    straggler_members=4,
    straggler_duration=0.05,
    drones=(2, 3),
    beads=(0, 1),
    scaling_duration=0.02,
    peer_batches=(2,),
    peer_repeats=1,
    peer_cold_start=False,
)
"""Smoke-test sizes (seconds of compute, figures meaningless)."""


def parse_sections(spec: str) -> tuple[str, ...]:
    """The sections of a `--sections` value: `all`, or a comma list of `SECTIONS` (in
    the order given, spaces ignored). `ValueError` naming the known ones otherwise."""
    if spec.strip() == "all":
        return SECTIONS
    names = tuple(s.strip() for s in spec.split(",") if s.strip())
    bad = [s for s in names if s not in SECTIONS]
    if bad or not names:
        raise ValueError(f"--sections: expected 'all' or a comma list of {', '.join(SECTIONS)}, got {spec!r}")
    return names
