"""Learning on records udeslung did not make: a chain hybrid trained on MuJoCo records.

The records come from the MuJoCo scene (`udeslung.engines.mujoco_record`: the seed
system, each cable a chain of `--links` rigid rods on ball joints, flown by the
geometric controller): training on two circles at two cable masses and a hover, model
selection on the held-out last 20 % of each, testing on an unseen lemniscate and an
unseen cable mass. Judged in open-loop windows (recorded thrusts and moments) of 1 s
and 2.5 s, beside the model's own physics prior (the same chain, correction zero, the
same bead count and start), the massless rigid cables, and the physics chain with
`--reference-beads` beads started from the recorded cable shape (the expensive model).

    python experiments/external_ude.py --out runs/external [--beads 4] [--iterations 80]
        [--duration 6] [--links 15] [--doc docs/external.md]

Writes `records/*.npz`, the training run (`run/`), `results.json` and, with `--doc`,
the generated report (machine and date in it).
"""

import argparse
import datetime
import json
import os
import platform
import statistics
import time

import jax
import numpy as np

import udeslung as u
from udeslung.cables import RigidChainCable
from udeslung.control.trajectories import Figure8, Hover, HoverThenCircle
from udeslung.data.dataset import load_dataset, save_dataset
from udeslung.engines import mujoco_record
from udeslung.ude import compare_with_baselines, config_from_dict, save_model
from udeslung.ude.data import make_windows
from udeslung.ude.evaluation import rollout_windows
from udeslung.ude.losses import substeps_for
from udeslung.ude.training import Trainer

TRAIN = (("circle_m0.05", 0.05, lambda: HoverThenCircle(radius=1.0, speed=1.5, ramp=2.0)),
         ("circle_m0.2", 0.2, lambda: HoverThenCircle(radius=1.0, speed=1.5, ramp=2.0)),
         ("hover_m0.1", 0.1, lambda: Hover()))
WIDE_TRAIN = TRAIN[:2] + (
    ("circle_r1.5_v2.5_m0.05", 0.05, lambda: HoverThenCircle(radius=1.5, speed=2.5, ramp=2.0)),
    ("circle_r1.5_v2.5_m0.2", 0.2, lambda: HoverThenCircle(radius=1.5, speed=2.5, ramp=2.0)),
    ("circle_r0.7_v1.0_m0.05", 0.05, lambda: HoverThenCircle(radius=0.7, speed=1.0, ramp=1.5)),
    ("circle_r0.7_v1.0_m0.2", 0.2, lambda: HoverThenCircle(radius=0.7, speed=1.0, ramp=1.5))) + TRAIN[2:]
VALIDATE = (("circle_r1.2_v2.0_m0.05", 0.05, lambda: HoverThenCircle(radius=1.2, speed=2.0, ramp=2.0)),
            ("circle_r1.2_v2.0_m0.2", 0.2, lambda: HoverThenCircle(radius=1.2, speed=2.0, ramp=2.0)))
TEST = (("lemniscate_m0.1", 0.1, lambda: Figure8(amplitude=1.0, period=6.0)),
        ("circle_m0.15", 0.15, lambda: HoverThenCircle(radius=1.2, speed=1.8, ramp=2.0)))


def lumped_record(params, trajectory, duration, beads, source):
    """The project's own truth: a closed-loop record of `LumpedCable` spring beads (the
    geometric controller, RK4 at the step and bead floor of the chain's axial modes),
    with the beads' positions and velocities as the record's cable shape (bead k of N at
    k/(N+1)·L, the dataset's node convention)."""
    import dataclasses

    from udeslung.cables.lumped import rk4_step_and_floor
    from udeslung.studies.sweep import cable_mass_sweep

    mass = float(np.asarray(params.cable_mass)[0])
    step, floor = rk4_step_and_floor(params, beads, 0.01)
    res = cable_mass_sweep(params, trajectory, [mass], duration=duration, save_dt=0.01, beads=beads,
                           solver=u.SolverConfig(method="rk4", dt=step), batch=1, min_bead_mass=floor)
    ds = res.dataset(0, {"engine": f"udeslung LumpedCable, {beads} beads", "source": source})
    shape = {"cable_pos": ds.extras["cable_bead_pos"], "cable_vel": ds.extras["cable_bead_vel"]}
    return dataclasses.replace(ds, **shape, source=source)


def _records(out, spec, duration, links, engine="mujoco", truth_beads=8):
    os.makedirs(out, exist_ok=True)
    got = []
    for name, mass, traj in spec:
        path = os.path.join(out, f"{name}.npz")
        if not os.path.exists(path):
            t0 = time.perf_counter()
            params = u.presets.seed(cable_mass=mass)
            if engine == "mujoco":
                ds = mujoco_record(params, traj(), duration=duration, links=links, source=name)
            else:
                ds = lumped_record(params, traj(), duration, truth_beads, name)
            save_dataset(path, ds)
            print(f"  {name}: {time.perf_counter() - t0:.1f} s of {engine}", flush=True)
        got.append(load_dataset(path))
    return got


def _config(beads, iterations, optimizer="adam", mode="ude", bead_correction=False, validation=0.2,
            penalty=0.0, at_rest="free", end_correction=True, inputs="recorded"):
    adam = optimizer == "adam"
    return config_from_dict({
        "seed": 0,
        "data": {"train": ["<memory>"], "inputs": inputs, "cable_shape": "auto"},
        "model": {"kind": "massive", "output": "structured", "physics": "chain", "beads": beads,
                  "width": 24, "depth": 1, "final_init": 0.0, "min_bead_mass": 1e-3,
                  "bead_correction": bead_correction, "at_rest": at_rest,
                  "end_correction": end_correction},
        "training": {"mode": mode, "iterations": iterations, "direct_iterations": iterations,
                     "horizons": [0.2, 0.5, 1.0] if adam else [0.5, 1.0],
                     "stride": 0.5, "batch_size": 24 if adam else 0,
                     "validation": validation, "validate_every": 5, "checkpoint_every": 10, "patience": 15,
                     "min_stage_iterations": 20},
        "optimizer": ({"name": "adam", "learning_rate": 3e-3, "schedule": "cosine", "clip_norm": 1.0} if adam
                      else {"name": "lbfgs"}),
        "loss": {"channels": ["load_pos", "load_vel", "drone_pos", "drone_vel"], "force_weight": 1.0,
                 "correction_weight": penalty},
        "solver": {"method": "rk4", "dt": 0.01},
    })


def _cost(model, ds, solver, horizon_s=1.0, repeats=5):
    """Median wall time (s) of one `horizon_s` open-loop rollout (compile apart)."""
    k = int(round(horizon_s / float(np.median(np.diff(ds.t)))))
    w = make_windows([ds], k, k, cable_shape="auto").take(np.array([0]))
    sub = substeps_for(solver, float(np.median(np.diff(ds.t))))
    jax.block_until_ready(rollout_windows(model, w, solver, sub))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(rollout_windows(model, w, solver, sub))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _mujoco_version():
    import mujoco

    return mujoco.__version__


def _doc(res, path):
    rows = ["| test records, open loop | model | load / drone position RMSE (cm) | drone-end / load-end "
            "force (%) |", "|---|---|---|---|"]
    for h, table in res["comparison"].items():
        for name, e in table.items():
            f = lambda v, s: "n/a" if v is None else f"{s * v:.2f}"
            rows.append(f"| {h} windows | {res['labels'][name]} | {f(e['load_position_rmse_m'], 100)} / "
                        f"{f(e['drone_position_rmse_m'], 100)} | {f(e['tension_drone_rel_rmse'], 100)} / "
                        f"{f(e['tension_load_rel_rmse'], 100)} |")
    rows += ["", "Per test record (model / its prior):", "",
             "| windows | record | load position RMSE (cm) | drone position RMSE (cm) | drone-end force (%) "
             "| load-end force (%) |", "|---|---|---|---|---|---|"]
    for h, table in res["comparison"].items():
        pairs = zip(table["model"].get("records", []), table["prior"].get("records", []), strict=False)
        for m, p in pairs:
            def cell(k, s, m=m, p=p):
                return f"{s * m[k]:.2f} / {s * p[k]:.2f}" if None not in (m.get(k), p.get(k)) else "n/a"

            rows.append(f"| {h} | {os.path.basename(m['source'])} | {cell('load_position_rmse_m', 100)} | "
                        f"{cell('drone_position_rmse_m', 100)} | {cell('tension_drone_rel_rmse', 100)} | "
                        f"{cell('tension_load_rel_rmse', 100)} |")
    cost = res["cost_s_per_1s_rollout"]
    sel = res["selection"]
    if sel["best_iteration"] == 0:
        verdict = ("No trained iterate scored better than the physics prior on the selection set, so the "
                   "model returned is the prior itself (correction zero): training did not beat the "
                   "physics on these records.")
    else:
        verdict = (f"Selection kept iteration {sel['best_iteration']} of {res['iterations']} (score "
                   f"{sel['best']:.4g} against the prior's {sel['prior']:.4g}).")
    text = "\n".join([
        ("# Learning on records from another engine" if res.get("engine", "mujoco") == "mujoco"
         else "# Learning on the project's own truth simulator"), "",
        f"Generated by `python experiments/external_ude.py --out {res['out']} --beads {res['beads']} "
        f"--iterations {res['iterations']} --optimizer {res['optimizer']} --mode {res.get('mode', 'ude')} "
        + ("--bead-correction " if res.get("bead_correction") else "")
        + ("--wide " if res.get("wide") else "")
        + (f"--penalty {res['penalty']:g} " if res.get("penalty") else "")
        + (f"--at-rest {res['at_rest']} " if res.get("at_rest", "free") != "free" else "")
        + ("--no-end-correction " if not res.get("end_correction", True) else "")
        + (f"--engine lumped --truth-beads {res['truth_beads']} " if res.get("engine") == "lumped" else "")
        + (f"--inputs {res['inputs']} " if res.get("inputs", "recorded") != "recorded" else "")
        + f"--doc {path}` on {res['machine']}, {res['date']} (JAX {res['jax']}; "
        + (f"records from MuJoCo {res.get('mujoco', '')}, {res['links']} rigid links per cable)."
           if res.get("engine", "mujoco") == "mujoco" else
           f"records from udeslung's own truth, closed-loop LumpedCable with {res['truth_beads']} spring "
           "beads per cable)."), "",
        f"Training records: {', '.join(res['train'])}; model selection on "
        + (f"the held-out records {', '.join(res['validation'])}" if res.get("wide")
           else "the last 20 % of each (held out)")
        + f". Test records: {', '.join(res['test'])} (an unseen trajectory and an unseen cable mass)."
        f" The model is a chain hybrid with {res['beads']} beads per cable; its prior is "
        "the same chain with the correction zero, started the same way (the recorded cable shape, "
        "resampled to the beads). "
        + ("Open-loop windows replay the recorded thrusts and moments."
           if res.get("inputs", "recorded") == "recorded"
           else "Closed-loop windows fly the records' own controller on the predicted state."), "",
        verdict, "", *rows, "",
        f"Cost of one 1 s open-loop rollout (median of 5, compile apart): the trained model "
        f"{1000 * cost['model']:.1f} ms, the {res['reference_beads']}-bead physics chain "
        f"{1000 * cost['reference']:.1f} ms.", ""])
    with open(path, "w") as fh:
        fh.write(text)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--beads", type=int, default=4)
    ap.add_argument("--reference-beads", type=int, default=15)
    ap.add_argument("--iterations", type=int, default=80)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--links", type=int, default=15)
    ap.add_argument("--engine", choices=("mujoco", "lumped"), default="mujoco",
                    help="the records' engine: MuJoCo (--links rigid links per cable) or the project's own "
                         "truth, closed-loop LumpedCable spring beads (--truth-beads per cable)")
    ap.add_argument("--truth-beads", type=int, default=8)
    ap.add_argument("--inputs", choices=("recorded", "controller"), default="recorded",
                    help="data.inputs of training and testing: the recorded thrusts and moments (open loop) "
                         "or the records' controller on the predicted state (closed loop)")
    ap.add_argument("--optimizer", choices=("adam", "lbfgs"), default="adam")
    ap.add_argument("--mode", choices=("ude", "direct", "direct+ude"), default="ude",
                    help="training.mode (direct: the end forces at the recorded states and cable shapes)")
    ap.add_argument("--bead-correction", action="store_true",
                    help="model.bead_correction: a learned force on every bead (the cable's own dynamics)")
    ap.add_argument("--wide", action="store_true",
                    help="train on circles of three sizes at the two masses and the hover, select on two "
                         "held-out circles (records, not the records' tails)")
    ap.add_argument("--penalty", type=float, default=0.0, help="loss.correction_weight")
    ap.add_argument("--at-rest", choices=("free", "zero"), default="free",
                    help="model.at_rest (zero: the corrections vanish at rest relative to the ends)")
    ap.add_argument("--no-end-correction", action="store_true",
                    help="model.end_correction = false: corrections on the beads only")
    ap.add_argument("--doc")
    args = ap.parse_args(argv)
    u.configure()
    print(f"records ({args.engine}):", flush=True)
    train_spec = WIDE_TRAIN if args.wide else TRAIN
    rec = lambda spec: _records(os.path.join(args.out, "records"), spec, args.duration, args.links,
                                args.engine, args.truth_beads)
    train = rec(train_spec)
    held = rec(VALIDATE) if args.wide else None
    test = rec(TEST)
    cfg = _config(args.beads, args.iterations, args.optimizer, args.mode, args.bead_correction,
                  0.0 if args.wide else 0.2, args.penalty, args.at_rest, not args.no_end_correction,
                  args.inputs)
    t0 = time.perf_counter()
    result = Trainer(cfg, train, run_dir=os.path.join(args.out, "run"),
                     progress=lambda m: print(m, flush=True), progress_every=10, validation=held).run()
    wall = time.perf_counter() - t0
    reference = RigidChainCable(beads=args.reference_beads, min_bead_mass=1e-4)
    table = compare_with_baselines(result.model, test, cfg.solver, [1.0, 2.5], inputs=args.inputs,
                                   cable_shape="auto", baselines={"reference": reference})
    save_model(os.path.join(args.out, "run", "model"), result.model, result.n)
    keys = ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
            "tension_load_rel_rmse", "failed_windows", "records")
    res = {
        "out": args.out, "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
        "date": datetime.date.today().isoformat(), "jax": jax.__version__,
        "train": [n for n, _, _ in train_spec],
        "validation": [n for n, _, _ in VALIDATE] if args.wide else [],
        "wide": args.wide, "penalty": args.penalty, "test": [n for n, _, _ in TEST], "beads": args.beads,
        "reference_beads": args.reference_beads, "links": args.links, "optimizer": args.optimizer,
        "mode": args.mode, "bead_correction": args.bead_correction, "mujoco": _mujoco_version(),
        "at_rest": args.at_rest, "end_correction": not args.no_end_correction,
        "engine": args.engine, "truth_beads": args.truth_beads, "inputs": args.inputs,
        "iterations": result.iterations, "train_wall_s": wall,
        "selection": result.selection,
        "labels": {"model": "trained chain hybrid",
                   "prior": f"its prior ({args.beads}-bead chain, correction zero)",
                   "massless": "massless rigid cables",
                   "reference": f"{args.reference_beads}-bead physics chain from the recorded shape"},
        "comparison": {h: {n: {k: e[k] for k in keys} for n, e in row.items()} for h, row in table.items()},
        "cost_s_per_1s_rollout": {"model": _cost(result.model, test[0], cfg.solver),
                                  "reference": _cost(reference, test[0], cfg.solver)},
    }
    with open(os.path.join(args.out, "results.json"), "w") as fh:
        json.dump(res, fh, indent=2)
    if args.doc:
        stem = os.path.splitext(os.path.basename(args.doc))[0]
        with open(os.path.join(os.path.dirname(args.doc), "data", f"{stem}.json"), "w") as fh:
            json.dump(res, fh, indent=2)
    for h, row in res["comparison"].items():
        for n, e in row.items():
            print(f"{h:>6} {n:>10}: load {e['load_position_rmse_m']} drone {e['drone_position_rmse_m']} "
                  f"forces {e['tension_drone_rel_rmse']} / {e['tension_load_rel_rmse']}")
    if args.doc:
        _doc(res, args.doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
