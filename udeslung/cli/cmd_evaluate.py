"""`udeslung evaluate RUN_DIR --data FILE.npz [--horizon S] --out FILE.json`."""

import json
import os

from ..data.dataset import load_dataset
from ..solve.solvers import METHODS
from . import UserError
from ._common import positive_float, progress, write_json

HELP = "roll a trained UDE out on datasets (whole record or every --horizon window) and report errors"

BASELINES = ("none", "elastic", "rigid")


def add_arguments(p):
    p.add_argument("run_dir", help="a run directory written by `udeslung train` (or a model .json)")
    p.add_argument("--data", action="append", required=True, metavar="FILE.npz",
                   help="dataset(s) in the udeslung format (repeatable)")
    p.add_argument("--horizon", type=positive_float("horizon"),
                   help="roll out over every back-to-back window of S seconds (default: whole record)")
    p.add_argument("--solver", choices=METHODS, help="integrator (default: the run's [solver])")
    p.add_argument("--dt", type=positive_float("dt"), help="RK4 step (s) (default: the run's)")
    p.add_argument("--inputs", choices=("recorded", "controller"),
                   help="drone inputs of the rollouts: the recorded thrust and moment (open loop) or the "
                        "record's controller on the predicted state (closed loop) (default: the run's "
                        "data.inputs)")
    p.add_argument("--baseline", choices=BASELINES, default="none",
                   help="also evaluate a physics cable model (massless elastic or rigid) for comparison")
    p.add_argument("--prior", action="store_true",
                   help="evaluate the hybrid's physics prior alone: the model with its learned correction "
                        "set to zero (models with model.physics other than 'none')")
    p.add_argument("--out", required=True, help="output JSON")


def run(args) -> int:
    from ..cables import ElasticCable, RigidCable
    from ..solve.solvers import SolverConfig
    from ..ude.data import check_compatible
    from ..ude.evaluation import evaluate_model
    from ..ude.models import zero_correction
    from ..ude.serialization import load_model
    from ._common import compile_cache, make_parent

    make_parent("--out", args.out)
    model, header = load_model(args.run_dir)
    if args.prior:
        if model.spec.physics == "none":
            raise UserError(f"--prior: {args.run_dir} has no physics prior (model.physics = 'none')")
        model = zero_correction(model)
    solver_kw = {"method": "rk4", "dt": 0.01}
    inputs = "recorded"
    cfg_path = os.path.join(args.run_dir, "config.json")
    if os.path.isdir(args.run_dir) and os.path.exists(cfg_path):
        with open(cfg_path) as f:
            cfg = json.load(f)
        solver_kw.update(cfg.get("solver", {}))
        inputs = cfg.get("data", {}).get("inputs", inputs)
    inputs = args.inputs or inputs
    if args.solver:
        solver_kw["method"] = args.solver
        if args.solver != "rk4" and not args.dt:
            solver_kw.pop("dt", None)
    if args.dt:
        solver_kw["dt"] = args.dt
    solver = SolverConfig(**solver_kw)
    datasets = [load_dataset(p) for p in args.data]
    try:
        check_compatible(datasets, header["n"])
    except ValueError as e:
        raise UserError(str(e)) from None
    compile_cache(True)
    what = "whole records" if args.horizon is None else f"every {args.horizon:g} s window"
    progress(args, f"evaluating {args.run_dir} on {len(datasets)} record(s), {what}, {solver.method}, "
                   f"{inputs} inputs ...")
    try:
        out = evaluate_model(model, datasets, solver, args.horizon, inputs)
    except ValueError as e:
        raise UserError(str(e)) from None
    out["model"] = os.path.abspath(args.run_dir)
    out["prior_only"] = bool(args.prior)
    out["solver"] = solver_kw
    if args.baseline != "none":
        cable = ElasticCable() if args.baseline == "elastic" else RigidCable()
        progress(args, f"evaluating the physics baseline ({args.baseline} massless cables) ...")
        base = evaluate_model(cable, datasets, solver, args.horizon, inputs)
        out["baseline"] = {"model": args.baseline, **{k: base[k] for k in (
            "load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
            "tension_load_rel_rmse", "failed_windows")}}
    write_json(args.out, out)
    fmt = lambda v: "n/a" if v is None else f"{v:.4g}"
    progress(args, f"load RMSE {fmt(out['load_position_rmse_m'])} m, drone RMSE "
                   f"{fmt(out['drone_position_rmse_m'])} m, tension rel RMSE drone "
                   f"{fmt(out['tension_drone_rel_rmse'])} load {fmt(out['tension_load_rel_rmse'])}"
                   f" -> {args.out}")
    return 0
