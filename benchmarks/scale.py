"""`python -m benchmarks.scale --out docs/data/scale.json --doc docs/scale-measured.md`: a
cable-mass sweep's throughput over devices and processes (docs/scale.md).

The sweep (`udeslung.studies.sweep.cable_mass_sweep`, the paper's circle, 2-bead
lumped cables, RK4 at 1 ms) runs in fresh processes, one configuration at a time:

- 1, 2, 4 devices of one process (on a CPU, forced host devices, `--devices`), the
  chunks spread over them by `udeslung.distributed.map_members` (mesh axis `"members"`);
- 1 device on 2 threads (the chunks on threads, `cable_mass_sweep(threads=2)`, the
  one-process default on a CPU), for comparison;
- 2 processes of one device each on 127.0.0.1 (`jax.distributed`, gloo collectives),
  each solving its share of the chunks (`udeslung.distributed.share`).

Each process runs on the CPU cores its configuration names (`os.sched_setaffinity`,
before XLA starts its threads): unpinned, a one-device process on a machine with idle
cores moves between two speeds as XLA hands its work between cores (the row "1 device,
not pinned" shows it). Each process compiles first (a warm-up sweep, timed apart), then runs the sweep
`repeats` times, every run between two barriers of all the processes; the figure is the
median wall time of a run, from the first barrier to the second, as members per second
(the whole sweep's members over that wall time), against the one-device, one-thread
figure. Every configuration's per-member results (SHA-256 of each member's saved states
and end forces) are compared with the one-device run's, and where they differ, the
largest difference relative to the largest value.
"""

import argparse
import hashlib
import json
import os
import socket
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CONFIGS = (  # (label, devices per process, processes, threads, each process's CPU cores; None: any)
    ("1 device", 1, 1, 1, [[0]]),
    ("1 device, not pinned", 1, 1, 1, None),
    ("2 devices", 2, 1, 1, [[0, 1]]),
    ("4 devices", 4, 1, 1, [[0, 1]]),
    ("1 device, 2 threads", 1, 1, 2, [[0, 1]]),
    ("2 processes", 1, 2, 1, [[0], [1]]),
)


def worker(devices: int, processes: int, process_id: int, port: int, members: int, batch: int,
           duration: float, repeats: int, threads: int, cores: list | None = None) -> dict:
    """One process of a configuration (run in a fresh interpreter), on the CPU cores
    `cores` (None: any): its timings and the SHA-256 of each member it solved."""
    if cores is not None:
        os.sched_setaffinity(0, cores)  # before XLA starts its threads: they inherit it
    import udeslung

    udeslung.configure()
    from udeslung import distributed

    distributed.use_devices(devices)
    if processes > 1:
        distributed.initialize(f"127.0.0.1:{port}", processes, process_id)
    import numpy as np

    from udeslung.control.trajectories import Circle
    from udeslung.studies.sweep import cable_mass_sweep, sweep_chunks
    from udeslung.system.presets import seed

    c = distributed.cluster()
    masses = np.linspace(0.0, 0.2, members)
    mine = distributed.share(range(len(sweep_chunks(members, batch))), c)

    def sweep():
        return cable_mass_sweep(seed(), Circle(radius=2.0, speed=5.0), masses, duration=duration,
                                save_dt=0.05, batch=batch, threads=threads, devices=c.devices, chunks=mine)

    t0 = time.perf_counter()
    res = sweep()  # compiles
    first_s = time.perf_counter() - t0
    walls = []
    for r in range(repeats):
        distributed.barrier(f"scale-start-{r}")
        t0 = time.perf_counter()
        res = sweep()
        distributed.barrier(f"scale-end-{r}")
        walls.append(time.perf_counter() - t0)
    keys = ("drone_pos", "load_pos", "on_drone", "on_load")
    digests = {str(res.member(b)): hashlib.sha256(b"".join(np.ascontiguousarray(res.arrays[k][b]).tobytes()
                                                          for k in keys)).hexdigest()
               for b in range(res.masses.size)}
    return {"walls_s": walls, "first_call_s": first_s, "members_here": int(res.masses.size),
            "digests": digests, "platform": c.platform, "devices": len(c.devices),
            "arrays": {k: {str(res.member(b)): res.arrays[k][b].tolist() for b in range(res.masses.size)}
                       for k in keys}}


def _max_rel_difference(a: dict, b: dict) -> float:
    """max over the keys of max|a - b| / max|a| over every member (0.0: the same numbers)."""
    import numpy as np

    out = 0.0
    for k in a:
        x = np.asarray([a[k][m] for m in sorted(a[k], key=int)])
        y = np.asarray([b[k][m] for m in sorted(a[k], key=int)])
        out = max(out, float(np.max(np.abs(x - y)) / np.max(np.abs(x))))
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run_config(devices, processes, threads, cores, members, batch, duration, repeats) -> list[dict]:
    """The processes of one configuration, started together; each one's `worker` dict
    (written to a file: a process blocked on a full pipe would hold the others at JAX's
    shutdown barrier)."""
    import tempfile

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH", ""))
                                                       if p)}
    env.setdefault("JAX_PLATFORMS", "cpu")
    port = _free_port()
    with tempfile.TemporaryDirectory(prefix="udeslung-scale-") as tmp:
        files = [os.path.join(tmp, f"worker_{i}.json") for i in range(processes)]
        logs = [open(os.path.join(tmp, f"worker_{i}.log"), "w+") for i in range(processes)]
        procs = [subprocess.Popen([sys.executable, "-c",
                                   "import json; from benchmarks.scale import worker; "
                                   f"out = worker({devices}, {processes}, {i}, {port}, {members}, "
                                   f"{batch}, {duration}, {repeats}, {threads}, "
                                   f"{None if cores is None else cores[i]}); "
                                   f"open({files[i]!r}, 'w').write(json.dumps(out))"],
                                  env=env, stdout=logs[i], stderr=subprocess.STDOUT)
                 for i in range(processes)]
        outs = []
        for p, f, log in zip(procs, files, logs, strict=True):
            p.wait(timeout=3600)
            log.seek(0)
            said = [ln for ln in log.read().splitlines() if ln.strip() and not ln.lstrip().startswith("@")]
            log.close()
            if p.returncode != 0 or not os.path.exists(f):
                raise RuntimeError(f"a scale worker failed (status {p.returncode}): "
                                   f"{(said or ['no output'])[-1]}")
            with open(f) as fh:
                outs.append(json.load(fh))
    return outs


def measure(members: int = 64, batch: int = 8, duration: float = 2.5, repeats: int = 5,
            progress=print) -> dict:
    """Every configuration of `CONFIGS`: the JSON-ready result."""
    import numpy as np

    sys.path.insert(0, ROOT)
    from benchmarks._timing import machine_info, now

    rows, reference, ref_arrays = [], None, None
    for label, devices, processes, threads, cores in CONFIGS:
        if cores is not None and not set().union(*map(set, cores)) <= os.sched_getaffinity(0):
            progress(f"scale: {label}: skipped (needs CPU cores {cores}; this process may use "
                     f"{sorted(os.sched_getaffinity(0))})")
            continue
        outs = run_config(devices, processes, threads, cores, members, batch, duration, repeats)
        walls = np.max([o["walls_s"] for o in outs], axis=0)  # the slowest process of each run
        digests = {k: v for o in outs for k, v in o["digests"].items()}
        arrays = {k: {m: v for o in outs for m, v in o["arrays"][k].items()} for k in outs[0]["arrays"]}
        reference = digests if reference is None else reference
        ref_arrays = arrays if ref_arrays is None else ref_arrays
        row = {"label": label, "devices_per_process": devices, "processes": processes, "threads": threads,
               "cores": cores,
               "platform": outs[0]["platform"], "median_s": float(np.median(walls)),
               "walls_s": walls.tolist(), "first_call_s": max(o["first_call_s"] for o in outs),
               "members_per_s": members / float(np.median(walls)),
               "members_per_process": [o["members_here"] for o in outs],
               "identical_to_one_device": digests == reference,
               "max_rel_difference_to_one_device": _max_rel_difference(ref_arrays, arrays)}
        rows.append(row)
        progress(f"scale: {label}: {row['members_per_s']:.1f} members/s "
                 f"(median of {repeats}, {row['median_s']:.2f} s per sweep)")
    base = rows[0]["members_per_s"]
    for r in rows:
        r["speedup"] = r["members_per_s"] / base
        r["per_worker"] = r["speedup"] / (r["devices_per_process"] * r["processes"] * r["threads"])
        r["per_core"] = (r["speedup"] / sum(len(c) for c in r["cores"])) if r["cores"] else None
    return {"machine": machine_info(), "date": now(), "command": None,
            "sweep": {"members": members, "batch": batch, "duration_s": duration, "repeats": repeats,
                      "problem": "paper circle (seed preset, r = 2 m at 5 m/s), 2-bead lumped cables, "
                                 "cable mass 0-0.2 kg, RK4 at 1 ms, geometric controller"},
            "rows": rows}


def measure_ensemble(config: str = "experiments/paper_ude.toml", seeds: int = 8, jobs: str = "auto",
                     progress=print) -> dict:
    """`udeslung train CONFIG --seeds 0-(seeds-1)` against `seeds` separate `udeslung
    train CONFIG --seed S` commands run one after the other, each arm with a fresh
    persistent compilation cache (the separate commands share theirs, as a user's
    would: the first compiles, the others read it), on the study's records (`udeslung
    records`), and the ensemble again one member at a time (`--jobs 1`). Wall times of
    the whole arms, the member models compared byte for byte
    with the separate runs', and the ensemble's spread."""
    import tempfile

    work = tempfile.mkdtemp(prefix="udeslung-scale-ensemble-")
    env = {**os.environ, "JAX_PLATFORMS": os.environ.get("JAX_PLATFORMS", "cpu")}
    cli = [sys.executable, "-m", "udeslung", "--quiet"]
    data = os.path.join(work, "data")
    subprocess.run([*cli, "records", "--out", data], env=env, check=True, timeout=3600)
    over = ["--set", f"data.train=[{json.dumps(os.path.join(data, 'paper_circle.npz'))}]", "--format", "png"]
    cfg = os.path.join(ROOT, config)

    def timed(argv, cache):
        t0 = time.perf_counter()
        subprocess.run(argv, env={**env, "UDESLUNG_CACHE": os.path.join(work, cache)}, check=True,
                       timeout=3600)
        return time.perf_counter() - t0

    separate = [timed([*cli, "train", cfg, "--seed", str(s), "--out", os.path.join(work, f"seed_{s}"), *over],
                      "cache_separate") for s in range(seeds)]
    progress(f"scale: {seeds} separate trainings: {sum(separate):.1f} s")
    ens_wall = timed([*cli, "train", cfg, "--seeds", f"0-{seeds - 1}", "--jobs", jobs, "--out",
                      os.path.join(work, "ensemble"), *over], "cache_ensemble")
    progress(f"scale: one ensemble of {seeds}: {ens_wall:.1f} s")
    one_job = timed([*cli, "train", cfg, "--seeds", f"0-{seeds - 1}", "--jobs", "1", "--out",
                     os.path.join(work, "ensemble_one_job"), *over], "cache_one_job")
    progress(f"scale: one ensemble of {seeds}, one member at a time: {one_job:.1f} s")
    with open(os.path.join(work, "ensemble", "ensemble.json")) as f:
        summary = json.load(f)
    same = []
    for m in summary["members"]:
        with open(os.path.join(work, "ensemble", m["run_dir"], "model.eqx"), "rb") as f:
            a = f.read()
        with open(os.path.join(work, f"seed_{m['seed']}", "model.eqx"), "rb") as f:
            same.append(a == f.read())
    return {"config": config, "seeds": seeds, "jobs": summary["run"]["jobs"],
            "separate_wall_s": separate, "separate_total_s": sum(separate), "ensemble_wall_s": ens_wall,
            "speedup": sum(separate) / ens_wall, "ensemble_one_job_wall_s": one_job,
            "speedup_one_job": sum(separate) / one_job, "models_identical_to_separate_runs": same,
            "spread": summary["spread"], "members": summary["members"]}


def markdown(res: dict) -> str:
    """The generated page of `measure`'s result."""
    m, s = res["machine"], res.get("sweep")
    L = ["# Scaling over devices and processes (generated)", "",
         f"Produced by `{res['command']}` on {res['date']}; machine: {m['cpu']}, {m['cores']} cores, "
         f"JAX {m['jax']}. How it runs: [docs/scale.md](scale.md).", ""]
    if s:
        L += [
             f"A sweep of {s['members']} members ({s['problem']}; {s['duration_s']:g} s each, chunks of "
             f"{s['batch']}). Each configuration ran in fresh processes, compiled first (apart), then "
             f"{s['repeats']} sweeps, each between two barriers of all its processes; the figure is the "
             "median. "
             "Speed-up: against one device on one thread; per worker: the speed-up over the devices × "
             "processes × threads that ran it.", "",
             "| configuration | CPU cores | wall per sweep (s) | members/s | speed-up | per worker | "
             "per core | first call, compile included (s) | members per process | bit-identical to 1 device "
             "(else: the largest difference, relative) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
        for r in res["rows"]:
            cores = " + ".join(",".join(map(str, c)) for c in r["cores"]) if r["cores"] else "any"
            per_core = f"{r['per_core']:.2f}" if r["per_core"] is not None else "–"
            L.append(f"| {r['label']} | {cores} | {r['median_s']:.3f} | {r['members_per_s']:.1f} | "
                     f"{r['speedup']:.2f}× | "
                     f"{r['per_worker']:.2f} | {per_core} | {r['first_call_s']:.1f} | "
                     f"{', '.join(map(str, r['members_per_process']))} | "
                     + ("yes |" if r["identical_to_one_device"] else
                        f"to rounding: {r['max_rel_difference_to_one_device']:.1e} |"))
    L.append("")
    e = res.get("ensemble")
    if e:
        L += ["## An ensemble of trainings", "",
              f"`udeslung train {e['config']} --seeds 0-{e['seeds'] - 1}` ({e['jobs']} members at a time) "
              f"against {e['seeds']} separate `udeslung train {e['config']} --seed S` commands one after the "
              "other, each arm from a fresh persistent compilation cache, wall time of the whole arm "
              "(process start, compile, training, evaluation, figures):", "",
              "| | wall (s) |", "|---|---|",
              f"| {e['seeds']} separate commands | {e['separate_total_s']:.1f} |",
              f"| one ensemble command, {e['jobs']} members at a time | {e['ensemble_wall_s']:.1f} "
              f"({e['speedup']:.2f}× faster) |",
              "| one ensemble command, one member at a time (`--jobs 1`) | "
              f"{e['ensemble_one_job_wall_s']:.1f} ({e['speedup_one_job']:.2f}× faster) |", "",
              "One member at a time isolates what sharing one process gives (one start, the compiled "
              "programs shared); the rest is the members trained side by side on the cores.", "",
              f"Member models byte-identical to the separate runs': "
              f"{sum(e['models_identical_to_separate_runs'])}/{len(e['models_identical_to_separate_runs'])}. "
              "The ensemble's spread (its `ensemble.json`), whole record:", "",
              "| figure | mean | std | min | max |", "|---|---|---|---|---|"]
        for k, v in e["spread"].items():
            if v["n"]:
                L.append(f"| {k} | {v['mean']:.4g} | {v['std']:.2g} | {v['min']:.4g} | {v['max']:.4g} |")
        L.append("")
    return "\n".join(L)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.scale", description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="results file (.json)")
    p.add_argument("--doc", help="also write the generated page here (e.g. docs/scale-measured.md)")
    p.add_argument("--members", type=int, default=64)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--duration", type=float, default=2.5)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--parts", default="sweep,ensemble", help="sweep, ensemble or both (default)")
    p.add_argument("--seeds", type=int, default=8, help="ensemble members (default 8)")
    args = p.parse_args(argv)
    parts = set(args.parts.split(","))
    if "sweep" in parts:
        res = measure(args.members, args.batch, args.duration, args.repeats)
    else:
        from benchmarks._timing import machine_info, now

        res = {"machine": machine_info(), "date": now(), "command": None, "rows": []}
    if "ensemble" in parts:
        res["ensemble"] = measure_ensemble(seeds=args.seeds)
    res["command"] = " ".join(["python -m benchmarks.scale", *(argv if argv is not None else sys.argv[1:])])
    with open(args.out, "w") as f:
        json.dump(res, f, indent=1)
        f.write("\n")
    if args.doc:
        with open(args.doc, "w") as f:
            f.write(markdown(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
