"""`udeslung train CONFIG.toml --out RUN_DIR`.

RUN_DIR receives: `config.json` (the resolved configuration), `checkpoint.ckpt`
(atomic; model, optimiser and PRNG state, counters, loss history), `model.json` +
`model.eqx` (the trained network), `history.json` (loss per iteration),
`metrics.json` and `loss.png`, `rollout.png`. SIGINT saves a checkpoint and stops
(exit 130); `--resume` continues from the checkpoint bit-identically.
"""

import json
import os
import signal

from ..data.dataset import load_dataset
from . import UserError
from ._common import add_format_argument, compile_cache, figure_formats, progress, write_json

HELP = "train a tension network (direct, UDE, or UDE warm-started from direct) from a TOML config"


def add_arguments(p):
    p.add_argument("config", help="training configuration (.toml)")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--resume", action="store_true", help="continue from RUN_DIR/checkpoint.ckpt")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set training.iterations=50 (repeatable)")
    p.add_argument("--iterations", type=int, help="= --set training.iterations=N")
    p.add_argument("--seed", type=int, help="= --set seed=S")
    p.add_argument("--progress-every", type=int, default=10, help="progress line every K iterations")
    add_format_argument(p)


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


def run(args) -> int:
    from ..ude.config import config_from_dict
    from ..ude.training import CHECKPOINT, Trainer

    cfg = _resolved(args)
    figure_formats(args)  # a bad --format fails before training, not after it
    if args.progress_every < 1:
        raise UserError(f"--progress-every: must be >= 1, got {args.progress_every}")
    run_dir = args.out
    cfg_path = os.path.join(run_dir, "config.json")
    ckpt = os.path.join(run_dir, CHECKPOINT)
    if args.resume:
        if not os.path.exists(ckpt):
            raise UserError(f"--resume: no checkpoint in {run_dir} ({ckpt} not found)")
        with open(cfg_path) as f:
            saved = _normalised(config_from_dict(json.load(f)))  # any version of the file's layout
        ours = _normalised(cfg)
        if saved != ours:
            diff = sorted(k for k in set(saved) | set(ours) if saved.get(k) != ours.get(k))
            raise UserError(f"--resume: the configuration differs from the run's {cfg_path} "
                            f"in section(s) {diff}")
    elif os.path.exists(ckpt):
        raise UserError(f"--out: {run_dir} already holds a run; use --resume to continue it "
                        "or choose another directory")
    os.makedirs(run_dir, exist_ok=True)
    write_json(cfg_path, cfg.to_dict())
    datasets = [load_dataset(p) for p in cfg.train]
    compile_cache(True)

    stop = {"flag": False}

    def on_sigint(signum, frame):
        if stop["flag"]:
            raise KeyboardInterrupt
        stop["flag"] = True
        progress(args, "SIGINT: stopping after this iteration (press again to abort) ...")

    old = signal.signal(signal.SIGINT, on_sigint)
    try:
        trainer = Trainer(cfg, datasets, run_dir=run_dir, progress=lambda m: progress(args, m),
                          should_stop=lambda: stop["flag"], progress_every=args.progress_every)
        progress(args, f"training ({cfg.training.mode}, {cfg.model.kind}/{cfg.model.output}/"
                       f"{cfg.model.physics}) on {len(datasets)} record(s), {trainer.total} iterations")
        result = trainer.run(resume=args.resume)
    finally:
        signal.signal(signal.SIGINT, old)
    write_json(os.path.join(run_dir, "history.json"), result.history)
    if result.interrupted:
        progress(args, f"continue with: udeslung train {args.config} --out {run_dir} --resume")
        return 130
    finish(cfg, result, datasets, run_dir, args)
    return 0


def finish(cfg, result, datasets, run_dir, args) -> dict:
    """Save the model, evaluate it on the training records, write metrics and plots."""
    from ..ude.evaluation import evaluate_model
    from ..ude.models import num_parameters
    from ..ude.serialization import save_model

    save_model(os.path.join(run_dir, "model"), result.model, result.n,
               extra={"trained_on": list(cfg.train), "seed": cfg.seed})
    progress(args, f"evaluating on the training records (whole-record rollouts, {cfg.inputs} inputs) ...")
    solver = cfg.solver
    ev = evaluate_model(result.model, datasets, solver, inputs=cfg.inputs)
    metrics = {
        "load_position_rmse_m": ev["load_position_rmse_m"],
        "drone_position_rmse_m": ev["drone_position_rmse_m"],
        "tension_drone_rel_rmse": ev["tension_drone_rel_rmse"],
        "tension_load_rel_rmse": ev["tension_load_rel_rmse"],
        "iterations": result.iterations, "wall_s": result.wall_s, "final_loss": result.final_loss,
        "seed": cfg.seed, "mode": cfg.training.mode, "model": cfg.model.to_dict(),
        "num_parameters": num_parameters(result.model), "evaluated_on": "training records",
        "records": ev["records"], "failed_windows": ev["failed_windows"],
    }
    write_json(os.path.join(run_dir, "metrics.json"), metrics)
    try:  # loss, and the first training record's figures (`udeslung plot RUN_DIR` draws them all)
        from ..plots import train_figures

        train_figures(run_dir, result.history, result.model, datasets[:1], solver,
                      inputs=getattr(cfg, "inputs", "recorded"), formats=figure_formats(args))
    except Exception as e:  # noqa: BLE001 - a figure must never lose a finished run
        progress(args, f"warning: plots not written ({type(e).__name__}: {e})")
    fmt = lambda v: "n/a" if v is None else f"{v:.4g}"
    progress(args, f"done: {result.iterations} iterations in {result.wall_s:.1f} s, final loss "
                   f"{result.final_loss:.3e}; load RMSE {fmt(metrics['load_position_rmse_m'])} m, drone RMSE "
                   f"{fmt(metrics['drone_position_rmse_m'])} m, tension rel RMSE drone "
                   f"{fmt(metrics['tension_drone_rel_rmse'])} load {fmt(metrics['tension_load_rel_rmse'])}"
                   f" -> {run_dir}/metrics.json")
    return metrics
