"""`python -m benchmarks.gpu_peers --out FILE.json [--tiny]`: the peers section at the
batch sizes a GPU is for, on JAX's default backend.

The `peers` section of the suite (`benchmarks/peers.py`: udeslung against torchdiffeq
and torchode on the paper's UDE) with batches B = 1, 64, 1024, 4096, 16384 and 65536
for the forward solves, gradients to B = 4096 (`--tiny`: B = 2, to check that it
runs), PyTorch on CUDA where it has a GPU and udeslung on JAX's default backend
(`simulate_batch` solves a batch whole there). The JSON names the backend, the devices
(`machine`) and PyTorch's device (`peers.torch_device`). `benchmarks/device_check.sh`
runs it on a GPU machine; on a CPU it runs as well, which the tests check at `--tiny`.
"""

import argparse
import dataclasses
import sys

BATCHES = (1, 64, 1024, 4096, 16384, 65536)
"""The batch sizes of a GPU run."""
GRADIENT_MAX_BATCH = 4096
"""The largest batch whose gradients are timed (the peers' backpropagation memory)."""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.gpu_peers", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, metavar="FILE.json", help="results file (.json)")
    p.add_argument("--tiny", action="store_true", help="B = 2 only: checks that it runs")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    args = p.parse_args(argv)
    if not args.out.endswith(".json"):
        print(f"{p.prog}: error: --out: expected a .json file, got {args.out!r}", file=sys.stderr)
        return 2

    import udeslung

    udeslung.configure()
    from udeslung.cli._common import compile_cache, make_parent, write_json

    from .config import FULL, TINY
    from .runner import run_benchmarks

    make_parent("--out", args.out)
    compile_cache(False)  # compile times are reported
    if args.tiny:
        cfg = dataclasses.replace(TINY, peer_batches=(2,), peer_cold_start=False)
    else:
        cfg = dataclasses.replace(FULL, peer_batches=BATCHES, peer_gradient_max_batch=GRADIENT_MAX_BATCH,
                                  peer_repeats=2, peer_cold_start=False)
    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr, flush=True))
    res = run_benchmarks(cfg, ("peers",), progress=say)
    res["command"] = " ".join(["python -m benchmarks.gpu_peers", *(["--tiny"] if args.tiny else []),
                               "--out", args.out])
    write_json(args.out, res)
    say(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
