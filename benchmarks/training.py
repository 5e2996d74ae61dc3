"""Section `training`: the paper's two experiments trained through `udeslung.ude.Trainer`.

`paper_direct` (direct training on tension labels) and `paper_ude` (trajectories only)
on the paper's circle (exact flatness data every 0.02 s, as `udeslung records` writes
it), each then judged by `evaluate_model` over the whole 2.5 s record against the
experiment's targets. The configurations are the repository's
`experiments/paper_direct.toml` and `experiments/paper_ude.toml`, read from the checkout.
Wall time is reported with compile included and excluded: the first iteration of each
newly compiled step is replaced by the median iteration of its stage.
"""

import os
import time
import tomllib

import numpy as np

from .config import BenchConfig
from .problems import paper_training_data

EXPERIMENTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "experiments")
"""The checkout's `experiments/` folder, whose configurations the section trains."""

RUNS = (
    ("paper_direct", "train_direct_iterations", {"tension_drone_rel_rmse": 0.01}),
    ("paper_ude", "train_ude_iterations",
     {"load_position_rmse_m": 0.01, "drone_position_rmse_m": 0.01, "tension_drone_rel_rmse": 0.03}),
)
"""(experiment, the `BenchConfig` field of its iteration count, its targets: figure → bound)."""


def experiment_config(name: str, iterations: int | None = None) -> tuple[dict, str]:
    """The training config of experiment `name` as a dict, from `experiments/<name>.toml`
    of the checkout, its `data` replaced by the in-memory record and its checkpoints
    off; `iterations` overrides `training.iterations`. Returns the dict and the file's
    path relative to the repository root. `FileNotFoundError` naming the file if it is
    missing."""
    path = os.path.join(EXPERIMENTS, f"{name}.toml")
    where = os.path.relpath(path, os.path.dirname(EXPERIMENTS))
    if not os.path.isfile(path):
        raise FileNotFoundError(f"the training section reads the experiment configuration {path}, "
                                "which is missing: run the benchmarks from a full checkout")
    with open(path, "rb") as f:
        d = tomllib.load(f)
    d["data"] = {"train": ["paper_circle (in memory)"]}
    d["training"] = dict(d.get("training", {}), checkpoint_every=10**6)
    if iterations is not None:
        d["training"]["iterations"] = int(iterations)
    return d, where


def check_configs(cfg: BenchConfig) -> None:
    """Read the configurations of the runs `cfg` trains, so that a missing file fails
    before any section runs (`experiment_config`'s `FileNotFoundError`)."""
    for name, field, _ in RUNS:
        if getattr(cfg, field):
            experiment_config(name)


def iteration_times(stamps: list[tuple[float, str]], t_start: float) -> tuple[np.ndarray, list[int]]:
    """Per-iteration wall times (s) from the trainer's progress messages, timestamped
    (`progress_every=1`), and the indices of the iterations that began a newly compiled
    step (the first of each stage)."""
    durs, firsts, prev, new_stage = [], [], t_start, True
    for t, msg in stamps:
        if msg.startswith("UDE stage"):
            new_stage = True
            continue
        if msg.startswith("iteration "):
            if new_stage:
                firsts.append(len(durs))
                new_stage = False
            durs.append(t - prev)
            prev = t
    return np.asarray(durs), firsts


def excluding_compile(durs: np.ndarray, firsts: list[int]) -> float:
    """Total of the iteration times `durs` (s) with the first iteration of each stage
    (indices `firsts`) replaced by the median of the stage's other iterations."""
    total = float(np.sum(durs))
    bounds = firsts + [len(durs)]
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        rest = durs[a + 1 : b]
        if rest.size:
            total += float(np.median(rest)) - float(durs[a])
    return total


def bench_training(cfg: BenchConfig, progress=print) -> dict:
    """The section's JSON-ready dict: `data` (the record's samples) and `runs`, one row per
    experiment trained (wall times, iterations, final loss, figures against targets).
    Iterations: the experiment's own count unless `cfg` sets one (0 skips the run)."""
    from udeslung.ude import Trainer, config_from_dict, evaluate_model

    ds = paper_training_data(sample_dt=0.02)
    out: dict = {"data": {"samples": int(ds.t.shape[0]), "sample_dt_s": 0.02, "duration_s": 2.5}, "runs": []}
    for name, field, targets in RUNS:
        iters = getattr(cfg, field)
        if not iters:
            continue
        d, where = experiment_config(name, None if iters < 0 else iters)
        tc = config_from_dict(d)
        stamps: list = []
        t_start = time.perf_counter()
        tr = Trainer(
            tc, [ds], progress=lambda m, st=stamps: st.append((time.perf_counter(), m)), progress_every=1
        )
        res = tr.run()
        wall = time.perf_counter() - t_start
        durs, firsts = iteration_times(stamps, t_start)
        excl = excluding_compile(durs, firsts)
        metrics = evaluate_model(res.model, [ds], tc.solver)
        got = {k: metrics.get(k) for k in targets}
        met = all(v is not None and v < targets[k] for k, v in got.items())
        out["runs"].append(
            {
                "name": name,
                "config": where,
                "mode": tc.training.mode,
                "optimizer": tc.optimizer.name,
                "iterations": res.iterations,
                "wall_incl_compile_s": wall,
                "wall_excl_compile_s": excl,
                "compile_and_setup_s": wall - excl,
                "median_iteration_ms": 1e3 * float(np.median(durs)) if durs.size else None,
                "final_loss": res.final_loss,
                "metrics": got,
                "targets": targets,
                "targets_met": met,
            }
        )
        progress(
            f"training: {name}: {res.iterations} iterations, {wall:.1f} s with compile, "
            f"{excl:.1f} s without; {got}; targets {'met' if met else 'NOT met'}"
        )
    return out
