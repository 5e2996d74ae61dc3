"""Peak memory of the commands that read a record larger than a dataset holds.

    python -m benchmarks.memory [--samples 2000000] [--dir FOLDER] [--keep] [--out FILE.json]

Writes one record in the dataset format with `--samples` samples (default 2·10^6, over
`udeslung.data.dataset.MAX_SAMPLES` = 10^6; 10^7 is about 5.2 GB), three drones hovering
above a load that circles at 0.5 m/s, 1 kHz. The `.npz` is written member by member and
each member chunk by chunk (uncompressed), so the writer never holds a whole array.

Then each command runs in its own child process (`python -m udeslung`), started by a
small launcher process that reads the child's peak resident memory (`ru_maxrss` of
`resource.RUSAGE_CHILDREN`):

- `simulate --data BIG`: `load_dataset` refuses the record from its `.npy` headers;
- `evaluate MODEL --data BIG` (a tiny untrained model): refused the same way;
- `import npz BIG --map M` without a time selection: refused from the headers (the
  first source's timestamps as the time base would exceed `MAX_SAMPLES`);
- `import npz BIG --map M --dt 0.1`: streamed, read a slice at a time;
- `import npz BIG --map M --t0 A --t1 B` (the middle 10^5 samples): only that span
  (and a margin) is read.

`python -c "import udeslung.cli"` is measured too, as the floor every command starts
from. Printed as a table and, with `--out`, written as JSON (peak MiB, exit status,
wall seconds and the last line of stderr per command). The target: every peak under
2 GiB. The record is deleted afterwards unless `--keep`.
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile

import numpy as np

DT = 1e-3  # s: the record's sample step
OMEGA = 0.5  # rad/s: the load circles at radius 1 m
CHUNK = 1 << 18  # samples written at once
TARGET_MIB = 2048.0


def _record_arrays(params):
    """(name, per-sample shape, fill(lo, hi) -> (hi-lo, *shape) float64) of every array."""
    n = params.n
    attach = np.asarray(params.attach)
    L = float(np.asarray(params.cable_length)[0])
    g = float(params.g)
    m = np.asarray(params.drone_mass)

    def t(lo, hi):
        return DT * np.arange(lo, hi, dtype=np.float64)

    def load_pos(lo, hi):
        a = OMEGA * t(lo, hi)
        return np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], -1)

    def load_vel(lo, hi):
        a = OMEGA * t(lo, hi)
        return np.stack([-OMEGA * np.sin(a), OMEGA * np.cos(a), np.zeros_like(a)], -1)

    def unit(lo, hi, *shape):
        q = np.zeros((hi - lo, *shape, 4))
        q[..., 0] = 1.0
        return q

    def zeros(*shape):
        return lambda lo, hi: np.zeros((hi - lo, *shape))

    return [
        ("t", (), t),
        ("drone_pos", (n, 3), lambda lo, hi: load_pos(lo, hi)[:, None] + attach + [0.0, 0.0, L]),
        ("drone_vel", (n, 3), lambda lo, hi: np.repeat(load_vel(lo, hi)[:, None], n, 1)),
        ("drone_quat", (n, 4), lambda lo, hi: unit(lo, hi, n)),
        ("drone_omega", (n, 3), zeros(n, 3)),
        ("load_pos", (3,), load_pos),
        ("load_vel", (3,), load_vel),
        ("load_quat", (4,), lambda lo, hi: unit(lo, hi)),
        ("load_omega", (3,), zeros(3)),
        ("thrust", (n,), lambda lo, hi: np.broadcast_to(m * g * 1.2, (hi - lo, n))),
        ("moment", (n, 3), zeros(n, 3)),
    ]


def write_record(path: str, samples: int, params) -> int:
    """The record (module docstring) at `path`, streamed; returns its size in bytes."""
    from udeslung.data.dataset import make_meta

    meta = make_meta(params, "benchmarks.memory", {"samples": samples, "dt": DT})
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, shape, fill in _record_arrays(params):
            with zf.open(name + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array_header_1_0(
                    f, {"descr": "<f8", "fortran_order": False, "shape": (samples, *shape)})
                for lo in range(0, samples, CHUNK):
                    hi = min(samples, lo + CHUNK)
                    f.write(np.ascontiguousarray(fill(lo, hi), dtype="<f8").tobytes())
        with zf.open("params.npy", "w") as f:
            np.lib.format.write_array(f, np.array(json.dumps(meta)), allow_pickle=False)
    return os.path.getsize(path)


def write_inputs(folder: str, params) -> dict:
    """The mapping (every dataset array from its own key, timestamps `t`), the params
    file and a tiny untrained model the commands read."""
    import jax

    from udeslung.ude import ModelSpec, Normalisation, TensionNetwork, save_model

    mapping = os.path.join(folder, "identity.toml")
    with open(mapping, "w") as f:
        for name, _, _ in _record_arrays(params)[1:]:
            f.write(f'[{name}]\nkey = "{name}"\ntime = "t"\n\n')
    params_file = os.path.join(folder, "params.json")
    with open(params_file, "w") as f:
        json.dump(params.to_dict(), f)
    spec = ModelSpec()
    net = TensionNetwork(spec, Normalisation.identity(spec.in_size), key=jax.random.PRNGKey(0))
    model = save_model(os.path.join(folder, "model"), net, n=params.n)
    return {"mapping": mapping, "params": params_file, "model": model}


_LAUNCHER = ("import json, resource, subprocess, sys; "
             "rc = subprocess.call(sys.argv[2:], stdout=subprocess.DEVNULL); "
             "ru = resource.getrusage(resource.RUSAGE_CHILDREN); "
             "open(sys.argv[1], 'w').write(json.dumps({'rc': rc, 'maxrss_kib': ru.ru_maxrss}))")
"""Starts the command and reads its peak RSS (`RUSAGE_CHILDREN`). A small process of its
own: a child started by (v)fork counts its parent's resident memory in its peak, and this
benchmark's own process holds JAX and the model."""


def measure(argv: list[str], folder: str) -> dict:
    """Run `argv` as a child process; its exit status, wall time, peak RSS (MiB, from
    `ru_maxrss` of `RUSAGE_CHILDREN` in a small launcher process) and the last line of
    its stderr."""
    err_path, usage_path = os.path.join(folder, "stderr.txt"), os.path.join(folder, "usage.json")
    with open(err_path, "wb") as err:
        start = time.perf_counter()
        subprocess.run([sys.executable, "-c", _LAUNCHER, usage_path, *argv], stderr=err, check=True)
        wall = time.perf_counter() - start
    with open(usage_path) as f:
        usage = json.load(f)
    with open(err_path, errors="replace") as f:
        lines = [s.strip() for s in f if s.strip()]
    return {"argv": argv[2:] if argv[1] == "-m" else argv[1:], "exit_status": usage["rc"],
            "wall_s": round(wall, 2), "peak_rss_mib": round(usage["maxrss_kib"] / 1024, 1),
            "stderr_last_line": lines[-1] if lines else ""}


def run(samples: int, folder: str, keep: bool) -> dict:
    import udeslung as u

    params = u.get_preset("seed")
    big = os.path.join(folder, "big.npz")
    t0 = time.perf_counter()
    size = write_record(big, samples, params)
    written = time.perf_counter() - t0
    print(f"wrote {big}: {samples:,} samples, {size / 2**30:.2f} GiB in {written:.0f} s", flush=True)
    inputs = write_inputs(folder, params)
    out = os.path.join(folder, "out.npz")
    imp = [sys.executable, "-m", "udeslung", "--quiet", "import", "npz", big, "--map", inputs["mapping"],
           "--params", inputs["params"], "--out", out]
    mid = DT * (samples // 2)
    commands = {
        "import udeslung.cli (the floor)": [sys.executable, "-c", "import udeslung.cli"],
        "simulate --data": [sys.executable, "-m", "udeslung", "--quiet", "simulate", "--data", big,
                            "--out", out],
        "evaluate --data": [sys.executable, "-m", "udeslung", "--quiet", "evaluate", inputs["model"],
                            "--data", big, "--out", os.path.join(folder, "eval.json")],
        "import npz": imp,
        "import npz --dt 0.1": [*imp, "--dt", "0.1"],
        "import npz --t0 --t1 (1e5 samples)": [*imp, "--t0", f"{mid:.6f}",
                                               "--t1", f"{mid + DT * 99_999:.6f}"],
    }
    results = {}
    try:
        for label, argv in commands.items():
            if os.path.exists(out):
                os.remove(out)
            r = measure(argv, folder)
            if r["exit_status"] == 0 and os.path.exists(out):
                with np.load(out) as z:
                    r["output_samples"] = int(z["t"].shape[0])
            results[label] = r
            print(f"{label:40s} exit {r['exit_status']}  peak {r['peak_rss_mib']:8.1f} MiB  "
                  f"{r['wall_s']:7.1f} s  {r['stderr_last_line'][:150]}", flush=True)
    finally:
        if not keep:
            os.remove(big)
    worst = max(r["peak_rss_mib"] for r in results.values())
    return {"samples": samples, "record_bytes": size, "record_write_s": round(written, 1),
            "target_peak_mib": TARGET_MIB, "worst_peak_mib": worst, "within_target": worst < TARGET_MIB,
            "commands": results}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=2 * 10**6,
                    help="samples of the record (default 2000000; 10000000 is about 5.2 GB)")
    ap.add_argument("--dir", default=None, help="folder for the record (default: a temporary folder)")
    ap.add_argument("--keep", action="store_true", help="keep the record and the folder")
    ap.add_argument("--out", help="JSON results file")
    a = ap.parse_args(argv)
    import udeslung

    udeslung.configure()
    if a.samples < 2:
        raise SystemExit(f"--samples: >= 2, got {a.samples}")
    folder = a.dir or tempfile.mkdtemp(prefix="udeslung-memory-")
    os.makedirs(folder, exist_ok=True)
    free = shutil.disk_usage(folder).free
    need = a.samples * 65 * 8 * 1.05
    if free < need:
        raise SystemExit(f"--samples {a.samples}: the record needs about {need / 2**30:.1f} GiB, "
                         f"{folder} has {free / 2**30:.1f} GiB free")
    try:
        res = run(a.samples, folder, a.keep)
    finally:
        if not a.keep and a.dir is None:
            shutil.rmtree(folder, ignore_errors=True)
    print(f"worst peak {res['worst_peak_mib']:.1f} MiB (target < {TARGET_MIB:g} MiB): "
          f"{'within' if res['within_target'] else 'OVER'}")
    if a.out:
        with open(a.out, "w") as f:
            json.dump(res, f, indent=1)
        print("wrote", a.out)


if __name__ == "__main__":
    main()
