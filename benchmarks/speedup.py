"""Speed-up of one `python -m benchmarks` run over another, figure by figure: e.g. the
sweep and training sections on a GPU against the CPU run of `docs/data/bench.json`, or
one version of udeslung against another on the same machine.

    python -m benchmarks.speedup BASE.json OTHER.json [OTHER2.json ...] [--out FILE.md]

Several OTHER files (one per section, as `benchmarks/device_check.sh` writes them) are
merged, section by section, into one run.

A figure is compared only where both runs measured it at the same size: the
lumped-cable and UDE throughput rows at the same batch (and, for the lumped rows,
the same simulated duration), the cable-mass sweep at the same member count and
duration, a training run of the same name and iteration count, and the forward
solves and gradients of the same solver configuration. Speed-up is
BASE time / OTHER time (> 1: OTHER is faster). Each run's machine and devices head
the table; the two runs are separate processes on separate machines, so the
ratios carry both machines' run-to-run variation.
"""

import argparse
import json
import sys

# a figure that an earlier version of the suite named otherwise
FORMER_NAMES = {"rk4 dt=1e-3, simulate_fixed (lax.scan)": "rk4 dt=1e-3, scan RK4 (lax.scan)"}


def _by_solver(cases: list) -> dict:
    return {FORMER_NAMES.get(c["solver"], c["solver"]): c for c in cases}


def _rows(section: dict, key: str) -> dict:
    return {int(r["batch"]): r for r in section.get(key, {}).get("rows", [])}


def compare(base: dict, other: dict) -> list[dict]:
    """`[{figure, base_s, other_s, speedup}]` for every figure both runs hold at the
    same size (seconds; see the module docstring)."""
    out = []

    def add(figure, b, o):
        if b is not None and o is not None and b > 0 and o > 0:
            out.append({"figure": figure, "base_s": float(b), "other_s": float(o),
                        "speedup": float(b) / float(o)})

    bs, os_ = base.get("sweep", {}), other.get("sweep", {})
    duration = base.get("config", {}).get("sweep_duration")
    same_duration = duration is not None and duration == other.get("config", {}).get("sweep_duration")
    for key, label, ok in (("lumped", "lumped-cable sweep", same_duration), ("ude", "UDE under vmap", True)):
        b_rows, o_rows = _rows(bs, key), _rows(os_, key)
        for batch in sorted(set(b_rows) & set(o_rows)) if ok else []:
            add(f"{label}, batch {batch}", b_rows[batch]["median_s"], o_rows[batch]["median_s"])
    bc, oc = bs.get("cable_mass_sweep"), os_.get("cable_mass_sweep")
    if bc and oc and (bc["members"], bc["duration_s"]) == (oc["members"], oc["duration_s"]):
        add(f"cable-mass sweep of {bc['members']}, wall incl. compile", bc["wall_s"], oc["wall_s"])
        bt, ot = bc.get("threads_ab"), oc.get("threads_ab")
        add(f"cable-mass sweep of {bc['members']}, compiled",
            bt["threads_s"] if bt else None, ot["threads_s"] if ot else None)
    b_runs = {r["name"]: r for r in base.get("training", {}).get("runs", [])}
    for r in other.get("training", {}).get("runs", []):
        b = b_runs.get(r["name"])
        if b and b["iterations"] == r["iterations"]:
            add(f"{r['name']} ({r['iterations']} it), wall incl. compile", b["wall_incl_compile_s"],
                r["wall_incl_compile_s"])
            add(f"{r['name']} ({r['iterations']} it), wall excl. compile", b["wall_excl_compile_s"],
                r["wall_excl_compile_s"])
    bf, of = (_by_solver(r.get("forward", {}).get("cases", [])) for r in (base, other))
    for name in [n for n in of if n in bf]:
        add(f"forward solve, {name}", 1e-3 * bf[name]["median_ms"], 1e-3 * of[name]["median_ms"])
    bg, og = (_by_solver(r.get("gradient", {}).get("cases", [])) for r in (base, other))
    for name in [n for n in og if n in bg]:
        for part in ("forward", "reverse"):
            add(f"gradient section, {name}, {part}", 1e-3 * bg[name][part]["median_ms"],
                1e-3 * og[name][part]["median_ms"])
    return out


def merge(runs: list[dict]) -> dict:
    """Several results of one machine as one: each section from the last run holding it;
    `machine` and `config` from the first."""
    out = dict(runs[0])
    for r in runs[1:]:
        out.update({k: v for k, v in r.items() if k not in ("machine", "config", "machine_after", "command")})
    return out


def _machine(res: dict) -> str:
    m = res.get("machine", {})
    return f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores, devices {', '.join(m.get('devices', []))}"


def markdown(base: dict, other: dict, rows: list[dict]) -> str:
    """The comparison as a markdown table headed by both machines."""
    lines = [f"- base: {_machine(base)} ({base.get('machine', {}).get('date', '?')})",
             f"- other: {_machine(other)} ({other.get('machine', {}).get('date', '?')})", "",
             "| figure | base (s) | other (s) | speed-up |", "|---|---|---|---|"]
    lines += [f"| {r['figure']} | {r['base_s']:.4g} | {r['other_s']:.4g} | {r['speedup']:.2f}× |"
              for r in rows]
    if not rows:
        lines.append("| (no figure measured at the same size in both runs) | | | |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.speedup", description=__doc__.splitlines()[0])
    p.add_argument("base", help="results JSON of the reference run (e.g. docs/data/bench.json)")
    p.add_argument("other", nargs="+", help="results JSON of the compared run (several: merged by section)")
    p.add_argument("--out", help="markdown file (default: standard output)")
    args = p.parse_args(argv)
    runs = []
    for path in (args.base, *args.other):
        try:
            with open(path) as f:
                runs.append(json.load(f))
        except (OSError, json.JSONDecodeError) as e:
            print(f"benchmarks.speedup: error: {path}: {e}", file=sys.stderr)
            return 2
    base, other = runs[0], merge(runs[1:])
    text = markdown(base, other, compare(base, other))
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
