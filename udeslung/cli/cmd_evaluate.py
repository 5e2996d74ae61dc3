"""`udeslung evaluate RUN_DIR --data FILE.npz [--horizon S] [--baseline NAME ...] --out FILE.json`.

The model, and beside it on the same windows its physics prior alone (hybrids) and the
physics baselines asked for:

- `rigid`, `elastic`: massless cables (`RigidCable`, `ElasticCable`). A cable with mass
  sags, so its chord is shorter than its length L, where a massless elastic cable
  carries nothing; each window's massless cable length is therefore
  `min(L, chord / (1 + T/EA))` (elastic: the rest length that spans the chord with the
  tension T) or `min(L, chord)` (rigid), from the record's state at the window's first
  sample (T: the mean of the recorded end-force magnitudes there, 0 without labels).
  Records of massless elastic cables (chord L (1 + T/EA)) and the rigid baseline on
  rigid records keep L.
- `chain`: `RigidChainCable`, beads on inextensible links, with the record's cable
  mass and length, at the run's step.
- `lumped`: `LumpedCable`, spring beads (the truth simulator's model), with the
  record's cable mass and length; with RK4 at the step and bead inertia floor of its
  axial modes for that record (`udeslung.cables.lumped.rk4_step_and_floor`).

Rollouts that fail or go non-finite are counted and named, and left out of the
figures (never averaged in as NaN).

RUN_DIR may be an ensemble's folder (`udeslung train --seeds ...`, docs/scale.md): every
finished member is evaluated on the same windows, and the output holds each member's
figures and their spread over the members (`spread`: mean, standard deviation, min,
max), the model's uncertainty as the ensemble states it; the baselines, and a hybrid's
prior, are evaluated once, with the first member (they depend on no seed).
"""

import os

from ..data.dataset import load_dataset
from ..solve.solvers import METHODS
from ..ude.evaluation import BASELINE_MODELS, MASSLESS_BASELINES
from . import UserError
from ._common import positive_float, progress, whole_number, write_json

HELP = "roll a trained UDE out on datasets (whole record or every --horizon window) and report errors"

BASELINES = ("none", *BASELINE_MODELS)
MASSLESS = MASSLESS_BASELINES
DEFAULT_BEADS = 2
FIGURES = ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse", "tension_load_rel_rmse")


def add_arguments(p):
    p.add_argument("run_dir", help="a run directory written by `udeslung train` (or a model .json), or "
                                   "an ensemble's folder (`udeslung train --seeds`): every member evaluated, "
                                   "with the spread of their figures")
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
    p.add_argument("--baseline", action="append", choices=BASELINES,
                   help="also evaluate a physics cable model on the same windows (repeatable): rigid or "
                        "elastic (massless; each window's cable at most L long and no longer than spans "
                        "the recorded chord with the recorded tension at the window's start, so a sagging "
                        "cable is not slack), chain (beads on inextensible links) or lumped (spring beads, "
                        "the truth simulator's model, RK4 at the step its axial modes need), these two with "
                        "each record's cable mass and length. For cables with mass use chain or lumped")
    p.add_argument("--baseline-beads", type=int, metavar="N",
                   help="beads per cable of the chain and lumped baselines (default: the model's beads for "
                        f"a chain hybrid, else {DEFAULT_BEADS})")
    p.add_argument("--prior", action="store_true",
                   help="evaluate the hybrid's physics prior alone: the model with its learned correction "
                        "set to zero (models with model.physics other than 'none'); without it a hybrid's "
                        "prior is reported beside the model (key 'prior')")
    p.add_argument("--devices", type=whole_number("devices"),
                   help="devices the windows are spread over (default: all this process has); on a CPU, "
                        "that many host devices are made (docs/scale.md)")
    p.add_argument("--out", required=True, help="output JSON")


# --- the physics baselines --------------------------------------------------------------


def baseline_builder(name: str, solver, beads: int):
    """`build(ds) -> (cable model, solver)` of the baseline `name`
    (`udeslung.ude.evaluation.baseline_model`)."""
    from ..errors import ConfigError
    from ..ude.evaluation import baseline_model

    def build(ds):
        try:
            return baseline_model(name, ds, solver, beads)
        except ConfigError as e:
            raise UserError(f"--baseline {name} with --baseline-beads {beads} on {ds.source}: {e}") from None

    return build


def data_against_training(paths, header) -> list[dict]:
    """Each evaluated file's identity (path, size, SHA-256) and how it stands to the
    records the model was trained and selected on (`header`: the model file's, with
    `trained_on_files`/`validated_on_files` as `udeslung train` writes them): `role`
    "train", "validation" or None (unseen); `note`: a warning where a file has a training
    record's path but other content."""
    from ..files import file_identity

    known = [(role, f) for role, key in (("train", "trained_on_files"), ("validation", "validated_on_files"))
             for f in header.get(key) or [] if isinstance(f, dict)]
    out = []
    for p in paths:
        ident = file_identity(p)
        role = next((r for r, f in known if f.get("sha256") == ident["sha256"]), None)
        note = None
        same_path = next((f for _, f in known if f.get("path") == ident["path"]), None)
        if role is None and same_path is not None:
            now, then = ident["sha256"][:12], str(same_path.get("sha256"))[:12]
            note = (f"this file has changed since the model was trained on it (SHA-256 {now}…, at training "
                    f"{then}…): the figures are not those of the training data")
        out.append({**ident, "role": role, "note": note})
    return out


def _summary(name, fig) -> dict:
    return {"model": name, **{k: fig[k] for k in FIGURES},
            **{k: fig[k] for k in ("windows", "failed", "failed_windows", "tensions_along", "records")}}


def run(args) -> int:
    from ..distributed import use_devices
    from ._common import prepare_output, run_inputs
    from ._ensemble import SUMMARY

    use_devices(args.devices)  # before anything starts JAX's backend
    ensemble = os.path.isdir(args.run_dir) and os.path.exists(os.path.join(args.run_dir, SUMMARY))
    runs = ensemble_runs(args.run_dir) if ensemble else [args.run_dir]
    prepare_output("--out", args.out, suffix=".json",
                   inputs=[i for r in runs for i in run_inputs(r)] + [("--data", d) for d in args.data])
    if not os.path.exists(args.run_dir) and not os.path.exists(f"{args.run_dir}.json"):
        raise UserError(f"RUN_DIR {args.run_dir}: not found (expected a `udeslung train` run folder, an "
                        "ensemble's folder or a model .json)")
    if not ensemble:
        out = evaluate_run(args, args.run_dir)
        write_json(args.out, out)
        progress(args, f"{_line(out)} -> {args.out}")
        return 0
    from ..ude.ensemble import FIGURES as SPREAD_FIGURES
    from ..ude.ensemble import ensemble_spread

    members = []
    for k, r in enumerate(runs):
        progress(args, f"ensemble member {k + 1}/{len(runs)}: {r}")
        members.append(evaluate_run(args, r, baselines=k == 0))
    first = members[0]
    out = {"ensemble": os.path.abspath(args.run_dir), "members": [_summary(m["model"], m) for m in members],
           "spread": ensemble_spread(members, [f for f in SPREAD_FIGURES if f in FIGURES]),
           **{k: first[k] for k in ("prior_only", "solver", "data") if k in first}}
    for key in ("baseline", "baselines"):
        if key in first:
            out[key] = first[key]
    if "prior" in first:
        out["prior"] = first["prior"]
    write_json(args.out, out)
    fmt = lambda s: ("n/a" if s["mean"] is None
                     else f"{s['mean']:.4g} ± {s['std']:.2g} (min {s['min']:.4g}, max {s['max']:.4g})")
    for k, v in out["spread"].items():
        progress(args, f"  {k:>24}: {fmt(v)} over {v['n']} members")
    progress(args, f"ensemble of {len(runs)}: the spread of its members' figures -> {args.out}")
    return 0


def ensemble_runs(path: str) -> list[str]:
    """The finished members' run folders of the ensemble in `path` (its `ensemble.json`)."""
    import json

    from ._ensemble import SUMMARY

    where = os.path.join(path, SUMMARY)
    try:
        with open(where) as f:
            summary = json.load(f)
        runs = [os.path.join(path, m["run_dir"]) for m in summary.get("members", []) if m.get("finished")]
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as e:
        raise UserError(f"RUN_DIR: {where} is not an ensemble's summary ({type(e).__name__}: {e})") from None
    if not runs:
        raise UserError(f"{path}: its {SUMMARY} lists no finished member")
    return runs


def _line(f) -> str:
    fmt = lambda v: "n/a" if v is None else f"{v:.4g}"
    return (f"load RMSE {fmt(f['load_position_rmse_m'])} m, drone RMSE "
            f"{fmt(f['drone_position_rmse_m'])} m, tension rel RMSE drone "
            f"{fmt(f['tension_drone_rel_rmse'])} load {fmt(f['tension_load_rel_rmse'])}"
            + (f", {f['failed']} of {f['windows']} rollouts non-finite" if f["failed"] else ""))


def evaluate_run(args, run_dir: str, baselines: bool = True) -> dict:
    """The figures of the model in `run_dir` (and, with `baselines`, of its prior and
    the baselines asked for) on `args.data`: the JSON-ready result."""
    from ..distributed import cluster
    from ..solve.solvers import SolverConfig
    from ..ude.config import RUN_CONFIG, load_run_config
    from ..ude.data import check_compatible
    from ..ude.evaluation import evaluate_model
    from ..ude.models import zero_correction
    from ..ude.serialization import load_model
    from ._common import compile_cache, warn

    model, header = load_model(run_dir)
    physics = getattr(getattr(model, "spec", None), "physics", "none")
    if args.prior:
        if physics == "none":
            raise UserError(f"--prior: {run_dir} has no physics prior (model.physics = 'none')")
        model = zero_correction(model)
    names = [b for b in dict.fromkeys(args.baseline or []) if b != "none"] if baselines else []
    beads = args.baseline_beads
    if beads is not None:
        if not {"chain", "lumped"} & set(args.baseline or []):
            raise UserError("--baseline-beads applies to --baseline chain or lumped only")
        if beads < 1:
            raise UserError(f"--baseline-beads: must be an integer >= 1, got {beads}")
    else:
        beads = model.spec.beads if physics == "chain" else DEFAULT_BEADS
    solver_kw = {"method": "rk4", "dt": 0.01}
    inputs = "recorded"
    if os.path.isdir(run_dir) and os.path.exists(os.path.join(run_dir, RUN_CONFIG)):
        cfg, _ = load_run_config(run_dir)
        solver_kw.update(cfg.solver.to_dict())
        inputs = cfg.inputs
    inputs = args.inputs or inputs
    if args.solver:
        solver_kw["method"] = args.solver
        if args.solver != "rk4" and not args.dt:
            solver_kw.pop("dt", None)
    if args.dt:
        solver_kw["dt"] = args.dt
    solver = SolverConfig(**solver_kw)
    datasets = [load_dataset(p) for p in args.data]
    data = data_against_training(args.data, header)
    for d in data:
        if d["note"]:
            warn(args, f"warning: --data {d['path']}: {d['note']}")
    try:
        check_compatible(datasets, header["n"])
    except ValueError as e:
        raise UserError(str(e)) from None
    compile_cache(True)
    what = "whole records" if args.horizon is None else f"every {args.horizon:g} s window"
    devices = cluster().devices
    progress(args, f"evaluating {run_dir} on {len(datasets)} record(s), {what}, {solver.method}, "
                   f"{inputs} inputs, {len(devices)} device(s) ...")

    def figures(build, label, massless=None):
        try:
            fig = evaluate_model(None, datasets, None, args.horizon, inputs, massless=massless, build=build,
                                 devices=devices)
        except ValueError as e:
            raise UserError(str(e)) from None
        if fig["failed"]:
            progress(args, f"{label}: {fig['failed']} of {fig['windows']} rollouts failed or went non-finite "
                           f"(left out of its figures): {'; '.join(fig['failed_windows'][:3])}"
                           + (" …" if fig["failed"] > 3 else ""))
        return fig

    out = figures(lambda ds: (model, solver), "the model")
    out["model"] = os.path.abspath(run_dir)
    out["prior_only"] = bool(args.prior)
    out["solver"] = solver_kw
    out["data"] = data
    out["trained_on"] = header.get("trained_on_files") or header.get("trained_on", [])
    if physics != "none" and not args.prior and baselines:
        progress(args, f"evaluating the model's physics prior alone ({physics}) ...")
        out["prior"] = _summary(physics, figures(lambda ds: (zero_correction(model), solver), "the prior"))
    summaries = {}
    for name in names:
        extra = f", {beads} beads per cable" if name in ("chain", "lumped") else ""
        progress(args, f"evaluating the physics baseline ({name}{extra}) ...")
        fig = figures(baseline_builder(name, solver, beads), f"baseline {name}",
                      massless=name if name in MASSLESS else None)
        summaries[name] = _summary(name, fig)
        if name in ("chain", "lumped"):
            summaries[name]["beads"] = int(beads)
        if name in MASSLESS:
            summaries[name]["cable_length"] = "min(L, the chord at each window's start)"
    if summaries:
        out["baseline"] = summaries[names[0]]
        out["baselines"] = summaries
    for label, f in [("prior", out.get("prior"))] + [(f"baseline {k}", v) for k, v in summaries.items()]:
        if f is not None:
            progress(args, f"{label}: {_line(f)}")
    return out
