"""Two versions of udeslung timed in the same run, figure by figure:

    python -m benchmarks.ab REVISION [--rounds 15] [--out FILE.json]

The base is the git `REVISION` of this repository (checked out into a temporary
worktree, removed afterwards), the other the checkout this runs from. Each side is a
worker process (`benchmarks/ab_worker.py`) that has compiled every figure once and
warmed it up; then, round after round, every figure runs once on each side, in a
random order within the round, so that a change of the machine's load hits both
alike. Per figure: both medians, and the speed-up of this checkout over the base as
the median of the same-round ratios (base time / this time; > 1: this checkout is
faster) and as the ratio of the minima. Run it on an otherwise idle machine.
"""

import argparse
import json
import os
import random
import statistics
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "benchmarks", "ab_worker.py")


class _Side:
    def __init__(self, path: str):
        env = dict(os.environ, PYTHONPATH=path)
        self.proc = subprocess.Popen([sys.executable, WORKER], env=env, cwd=tempfile.gettempdir(),
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        head = self.proc.stdout.readline().strip()
        if not head.startswith("ready "):
            raise RuntimeError(f"the worker of {path} did not start (exit {self.proc.poll()})")
        self.names = head[len("ready "):].split("|")

    def run(self, name: str) -> float:
        self.proc.stdin.write(name + "\n")
        self.proc.stdin.flush()
        return float(self.proc.stdout.readline())

    def close(self):
        self.proc.stdin.close()
        self.proc.wait()


def compare(base: _Side, other: _Side, rounds: int, warmup: int = 2, seed: int = 0) -> dict:
    """`{figure: {base_median_s, other_median_s, speedup, speedup_of_minima}}` (module
    docstring) over the figures both sides have."""
    names = [n for n in other.names if n in base.names]
    for name in names:
        for _ in range(warmup):
            base.run(name)
            other.run(name)
    times = {n: ([], []) for n in names}
    rng = random.Random(seed)
    for _ in range(rounds):
        for name in names:
            order = [(base, 0), (other, 1)]
            rng.shuffle(order)
            for side, k in order:
                times[name][k].append(side.run(name))
    return {n: {"base_median_s": statistics.median(b), "other_median_s": statistics.median(o),
                "speedup": statistics.median([x / y for x, y in zip(b, o, strict=True)]),
                "speedup_of_minima": min(b) / min(o)}
            for n, (b, o) in times.items()}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.ab", description=__doc__.splitlines()[0])
    p.add_argument("revision", help="git revision of the base (e.g. a tag or a commit)")
    p.add_argument("--rounds", type=int, default=15, help="timed rounds after the warm-up (default 15)")
    p.add_argument("--out", help="results JSON (default: none; the table goes to standard output)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tree = os.path.join(tmp, "base")
        subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", "-q", tree, args.revision],
                       check=True)
        try:
            base, other = _Side(tree), _Side(ROOT)
            try:
                figures = compare(base, other, args.rounds)
            finally:
                base.close()
                other.close()
        finally:
            subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", tree], check=True)
    from ._timing import machine_info

    res = {"base": args.revision, "rounds": args.rounds, "machine": machine_info(), "figures": figures}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=1)
            f.write("\n")
    print("| figure | base median (ms) | this median (ms) | speed-up, same-round | speed-up, minima |")
    print("|---|---|---|---|---|")
    for name, v in figures.items():
        print(f"| {name} | {1e3 * v['base_median_s']:.3f} | {1e3 * v['other_median_s']:.3f} "
              f"| {v['speedup']:.3f} | {v['speedup_of_minima']:.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
