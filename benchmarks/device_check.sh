#!/usr/bin/env bash
# The benchmark suite on a machine with a GPU, as one short script, from the repository root:
#
#     bash benchmarks/device_check.sh OUT_DIR [--quick | --tiny]
#
# The suite's sweep and training sections (`python -m benchmarks`) and the peers at GPU batch
# sizes (`python -m benchmarks.gpu_peers`) on JAX's default backend
# (the GPU there), each section's JSON written as soon as it ends, then their speed-up
# over the CPU run merged in docs/data/bench.json (`benchmarks/speedup.py`: only figures
# measured at the same size in both, so a --quick run compares few).
# Nothing is installed: the checkout goes on PYTHONPATH, and jax, diffrax, equinox,
# optax, numpy, scipy and matplotlib must be importable. The code is the CPU's: no
# change for the GPU. The suite turns the compile cache off, so compile times are a fresh
# machine's.
set -euo pipefail
out=${1:?usage: bash benchmarks/device_check.sh OUT_DIR [--quick | --tiny]}
shift
mkdir -p "$out"
export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1 UDESLUNG_CACHE=off
python -c 'import jax, udeslung; print("jax", jax.__version__, "devices", jax.devices())' | tee "$out/devices.txt"
for section in sweep training; do
    python -m benchmarks --sections "$section" --out "$out/bench_$section.json" "$@" \
        2>&1 | tee "$out/bench_$section.log"
done
# udeslung against the PyTorch peers to B = 65536 (where torch and the peers are importable;
# else the JSON says they were not), the device named in the JSON
tiny=""; for a in "$@"; do [ "$a" = "--tiny" ] && tiny="--tiny"; done
python -m benchmarks.gpu_peers --out "$out/bench_peers.json" $tiny 2>&1 | tee "$out/bench_peers.log"
python -m benchmarks.speedup docs/data/bench.json "$out/bench_sweep.json" "$out/bench_training.json" \
    --out "$out/speedup.md"
cat "$out/speedup.md"
