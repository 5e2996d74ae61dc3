"""`udeslung train CONFIG.toml --out RUN_DIR`.

RUN_DIR receives: `config.json` (the resolved configuration, and under `inputs` the
path, size and SHA-256 of every file read), `checkpoint.ckpt` (model, optimiser and PRNG
state, counters, loss history, the records' SHA-256), `model.json` + `model.eqx` (the
trained network), `history.json` and `history.csv` (loss per iteration), `metrics.json`
and `loss.png`, `rollout.png`, every one written atomically (`udeslung.files`); with
`--tensorboard` also TensorBoard event files in `tensorboard/`, appended as training
goes (a view of `history.csv` for TensorBoard, not a record to resume from). SIGINT
saves a checkpoint and stops (exit 130); `--resume` continues from the checkpoint
bit-identically.

`--seeds A-B` and/or `--grid KEY=V1,V2,...` train an ensemble instead: one such run
folder per member under RUN_DIR and one summary of their spread (`_ensemble`,
docs/scale.md).
"""

import json
import os
import signal

from ..data.dataset import load_dataset
from . import UserError
from ._common import add_format_argument, compile_cache, figure_formats, live_bar, progress, write_json

HELP = "train a tension network (direct, UDE, or UDE warm-started from direct) from a TOML config"


def add_arguments(p):
    p.add_argument("config", help="training configuration (.toml)")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.ckpt")
    p.add_argument("--allow-data-change", action="store_true",
                   help="with --resume: go on although a training record's content (SHA-256) differs from "
                        "what the run recorded in config.json (a warning names it)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set training.iterations=50 (repeatable)")
    p.add_argument("--iterations", type=int, help="= --set training.iterations=N")
    p.add_argument("--seed", type=int, help="= --set seed=S")
    p.add_argument("--progress-every", type=int, default=10, help="progress line every K iterations")
    p.add_argument("--tensorboard", action="store_true",
                   help="also log every iteration's loss (and selection score) as TensorBoard event files in "
                        "RUN_DIR/tensorboard/ (the optional extra tensorboard: pip install "
                        "'udeslung[tensorboard]'); the run's history.csv holds the same numbers")
    add_format_argument(p)
    from ._ensemble import add_ensemble_arguments

    add_ensemble_arguments(p)


def _resolved(args):
    from ..ude.config import load_config

    overrides = list(args.set)
    if args.iterations is not None:
        overrides.append(f"training.iterations={args.iterations}")
    if args.seed is not None:
        overrides.append(f"seed={args.seed}")
    return load_config(args.config, overrides)


def _normalised(cfg) -> dict:
    """`cfg.to_dict()` as it reads back from JSON (tuples as lists)."""
    return json.loads(json.dumps(cfg.to_dict()))


def write_history_csv(path: str, history: list[dict]) -> None:
    """The loss history as CSV, one row per iteration (columns: every key any row has,
    `iteration` first; empty where a row lacks one), for spreadsheets and plotting tools."""
    import csv

    from ..files import atomic_open

    keys = sorted({k for h in history for k in h}, key=lambda k: (k != "iteration", k))
    with atomic_open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, restval="")
        w.writeheader()
        w.writerows({k: ("" if v is None else v) for k, v in h.items()} for h in history)


def _identities(cfg, config_path) -> dict:
    """The identity (path, size, SHA-256) of every file the run reads."""
    from ..files import file_identity

    return {"config": file_identity(config_path), "train": [file_identity(p) for p in cfg.train],
            "validation": [file_identity(p) for p in cfg.validation_data]}


def _changed_inputs(saved: dict, ours: dict) -> list[str]:
    """The data files whose content differs from what the run recorded (by SHA-256)."""
    out = []
    for part in ("train", "validation"):
        was, now = saved.get(part, []), ours[part]
        if [w.get("sha256") for w in was] != [n["sha256"] for n in now]:
            if len(was) != len(now):
                out.append(f"{len(was)} {part} file(s) then, {len(now)} now")
                continue
            out += [f"{n['path']} (SHA-256 {n['sha256'][:12]}…, recorded {w.get('sha256', '?')[:12]}…)"
                    for w, n in zip(was, now, strict=True) if w.get("sha256") != n["sha256"]]
    return out


def run(args) -> int:
    if args.seeds is not None or args.grid:
        from ._ensemble import run_ensemble

        return run_ensemble(args)
    given = [f"--{k.replace('_', '-')}" for k in ("devices", "coordinator", "num_processes", "process_id",
                                                  "distributed") if getattr(args, k) is not None]
    if given:
        raise UserError(f"{', '.join(given)}: apply to an ensemble (--seeds or --grid); one run trains in "
                        "one process on its default device")
    cfg = _resolved(args)
    check_run(args, cfg, args.out, args.resume)
    compile_cache(True)
    stop = {"flag": False}

    def on_sigint(signum, frame):
        if stop["flag"]:
            raise KeyboardInterrupt
        stop["flag"] = True
        progress(args, "SIGINT: stopping after this iteration (press again to abort) ...")

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        metrics = train_run(args, cfg, args.out, args.resume, lambda: stop["flag"],
                            lambda m: progress(args, m))
    finally:
        signal.signal(signal.SIGINT, old)
    if metrics is None:
        progress(args, f"continue with: udeslung train {args.config} --out {args.out} --resume")
        return 130
    return 0


def check_run(args, cfg, run_dir: str, resume: bool) -> None:
    """Everything checked before anything is written: the options, the output folder,
    every record, and against a run already in `run_dir` its configuration and data
    (`UserError`, one line). The run folder is made only when training starts."""
    from ..ude.config import load_run_config
    from ..ude.training import CHECKPOINT
    from ._common import prepare_output, warn

    figure_formats(args)  # a bad --format fails before training, not after it
    if args.tensorboard:
        import importlib.util

        if importlib.util.find_spec("tensorboardX") is None:
            raise UserError("--tensorboard: needs the optional extra tensorboard (pip install "
                            "'udeslung[tensorboard]', which brings tensorboardX)")
    if args.progress_every < 1:
        raise UserError(f"--progress-every: must be >= 1, got {args.progress_every}")
    inputs = ([("CONFIG", args.config)] + [("data.train", p) for p in cfg.train]
              + [("data.validation", p) for p in cfg.validation_data])
    prepare_output("--out", run_dir, folder=True, inputs=inputs)
    cfg_path = os.path.join(run_dir, "config.json")
    ckpt = os.path.join(run_dir, CHECKPOINT)
    for p in [*cfg.train, *cfg.validation_data]:
        load_dataset(p)
    identities = _identities(cfg, args.config)
    if resume:
        if not os.path.exists(ckpt):
            raise UserError(f"--resume: no checkpoint in {run_dir} ({ckpt} not found)")
        saved_cfg, saved_inputs = load_run_config(run_dir)
        saved, ours = _normalised(saved_cfg), _normalised(cfg)
        if saved != ours:
            diff = sorted(k for k in set(saved) | set(ours) if saved.get(k) != ours.get(k))
            raise UserError(f"--resume: the configuration differs from the run's {cfg_path} "
                            f"in section(s) {diff}")
        changed = _changed_inputs(saved_inputs, identities) if saved_inputs else []
        if changed and not args.allow_data_change:
            raise UserError(f"--resume: the training data changed since the run began: {'; '.join(changed)}; "
                            "resume on the same files, or pass --allow-data-change to go on anyway")
        if changed:
            warn(args, "warning: resuming on changed data (--allow-data-change): " + "; ".join(changed))
    elif os.path.exists(ckpt):
        raise UserError(f"--out: {run_dir} already holds a run; use --resume to continue it "
                        "or choose another directory")
    elif os.path.exists(cfg_path):
        try:  # a run stopped before its first checkpoint may start again; any other file is kept
            same = _normalised(load_run_config(run_dir)[0]) == _normalised(cfg)
        except Exception:  # noqa: BLE001 - not a run's config.json: the user's file, never overwritten
            same = False
        if not same:
            raise UserError(f"--out: {cfg_path} exists and is not this run's configuration; choose "
                            "another directory (udeslung never writes over it)")


_QUIET = type("Quiet", (), {"quiet": True})()  # no live bar


def train_run(args, cfg, run_dir: str, resume: bool, should_stop, say, bar: bool = True) -> dict | None:
    """Train the run `cfg` in `run_dir` (checked by `check_run`), `say` its progress (and
    with `bar`, a live bar on a terminal); its metrics, or None where `should_stop()`
    stopped it (a checkpoint saved)."""
    from ..ude.config import RUN_INPUTS
    from ..ude.training import Trainer

    datasets = [load_dataset(p) for p in cfg.train]
    validation = [load_dataset(p) for p in cfg.validation_data]
    if not resume:
        write_json(os.path.join(run_dir, "config.json"),
                   {**cfg.to_dict(), RUN_INPUTS: _identities(cfg, args.config)})
    log = None
    if args.tensorboard:
        from ..ude.tensorboard import TensorBoardLog

        log = TensorBoardLog(os.path.join(run_dir, "tensorboard"))
    hooks = [log] if log is not None else []
    trainer = Trainer(cfg, datasets, run_dir=run_dir, progress=say, should_stop=should_stop,
                      progress_every=args.progress_every, validation=validation,
                      on_iteration=lambda entry: [h(entry) for h in hooks])
    say(f"training ({cfg.training.mode}, {cfg.model.kind}/{cfg.model.output}/{cfg.model.physics}) on "
        f"{len(datasets)} record(s), {trainer.total} iterations")
    try:
        with live_bar(args if bar else _QUIET, trainer.total, "it", "training") as update:
            hooks.append(lambda e: update(e["iteration"] + 1, loss=f"{e['loss']:.3e}"))
            result = trainer.run(resume=resume, allow_data_change=args.allow_data_change)
    finally:
        if log is not None:
            log.close()
    write_json(os.path.join(run_dir, "history.json"), result.history)
    write_history_csv(os.path.join(run_dir, "history.csv"), result.history)
    if result.interrupted:
        return None
    return finish(cfg, result, trainer, run_dir, args, say)


def _trained_horizons(cfg, history) -> list:
    """The curriculum's horizons that training reached (s, or "full"), in order."""
    stages = sorted({h["stage"] for h in history if h.get("phase") == "ude"})
    return [cfg.training.horizons[k] for k in stages] or [cfg.training.horizons[-1]]


def finish(cfg, result, trainer, run_dir, args, say=None) -> dict:
    """Save the model; score it, its physics prior alone and the massless cables on the
    selection records at the horizons trained; write metrics and plots."""
    from ..ude.config import load_run_config
    from ..ude.evaluation import compare_with_baselines
    from ..ude.models import num_parameters
    from ..ude.serialization import save_model
    from ._common import warn

    say = say or (lambda m: progress(args, m))
    recorded = load_run_config(run_dir)[1]
    save_model(os.path.join(run_dir, "model"), result.model, result.n,
               extra={"trained_on": list(cfg.train), "seed": cfg.seed,
                      "trained_on_files": recorded.get("train", []),
                      "validated_on_files": recorded.get("validation", [])})
    held_out = trainer.validation is not None
    data = trainer.validation if held_out else trainer.datasets
    horizons = _trained_horizons(cfg, result.history)
    where = trainer.selection_on if held_out else "the training records"
    say(f"evaluating the model, its physics prior and massless cables on {where} at "
                   f"horizon(s) {horizons} ({cfg.inputs} inputs) ...")
    solver = cfg.solver
    table = compare_with_baselines(result.model, data, solver, horizons, inputs=cfg.inputs,
                                   cable_shape=cfg.cable_shape)
    ev = table[list(table)[-1]]["model"]
    keys = ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
            "tension_load_rel_rmse")
    metrics = {
        **{k: ev[k] for k in keys},
        "horizon_s": ev["horizon_s"], "horizons_trained": list(horizons),
        "comparison": {h: {name: {k: e[k] for k in keys + ("failed_windows",)} for name, e in row.items()}
                       for h, row in table.items()},
        "selection": result.selection,
        "iterations": result.iterations, "wall_s": result.wall_s, "final_loss": result.final_loss,
        "seed": cfg.seed, "mode": cfg.training.mode, "model": cfg.model.to_dict(),
        "num_parameters": num_parameters(result.model), "evaluated_on": where,
        "records": ev["records"], "failed_windows": ev["failed_windows"],
    }
    write_json(os.path.join(run_dir, "metrics.json"), metrics)
    try:  # loss, and the first training record's figures (`udeslung plot RUN_DIR` draws them all)
        from ..plots import train_figures

        train_figures(run_dir, result.history, result.model, data[:1], solver,
                      inputs=getattr(cfg, "inputs", "recorded"), formats=figure_formats(args))
    except Exception as e:  # noqa: BLE001 - a figure must never lose a finished run
        warn(args, f"warning: plots not written ({type(e).__name__}: {e})")
    fmt = lambda v: "n/a" if v is None else f"{v:.4g}"
    for h, row in table.items():
        for name, e in row.items():
            say(f"  {h:>6} {name:>9}: load {fmt(e['load_position_rmse_m'])} m, drone "
                           f"{fmt(e['drone_position_rmse_m'])} m, end forces "
                           f"{fmt(e['tension_drone_rel_rmse'])} / {fmt(e['tension_load_rel_rmse'])}")
    say(f"done: {result.iterations} iterations in {result.wall_s:.1f} s, final loss "
                   f"{result.final_loss:.3e}; load RMSE {fmt(metrics['load_position_rmse_m'])} m, drone RMSE "
                   f"{fmt(metrics['drone_position_rmse_m'])} m, tension rel RMSE drone "
                   f"{fmt(metrics['tension_drone_rel_rmse'])} load {fmt(metrics['tension_load_rel_rmse'])}"
                   f" -> {run_dir}/metrics.json")
    return metrics
