"""Flying with what was learned: a chain hybrid trained on truth-simulator flights, used
as the feed-forward of the drones' controller on trajectories and cable masses it was
not trained on, beside the massless, the physics-chain and the oracle feed-forward.

The truth is a link chain of `--truth-beads` beads per cable (`RigidChainCable`), or
with `--truth lumped` spring beads (`LumpedCable`, the seed's axial stiffness and
damping; the oracle is then the link chain of the same beads, which does not know the
stretch). Its training records are flights of the truth with the physics feed-forward (circles of
two sizes at two cable masses outside the test range, a Lissajous figure and a hover;
10 s each at 100 Hz, the cables' shape recorded). The model is a chain hybrid of
`--beads` beads with a learned force on each bead (`model.bead_correction`, no end
correction, corrections that vanish at rest), trained by L-BFGS on 0.5 s and 1 s
open-loop windows, the best iterate on the held-out last 20 % of each record kept.
The test flights: the paper's circle (r = 2 m, 5 m/s) at 0.15, 0.225 and 0.3 kg, the
figure-8 at 0.1 and 0.3 kg, and the circle with four drones (`presets.ring(4)`, 0.2 kg
cables; the model was trained on three), each with the massless, physics, learned and oracle
feed-forward and the receding-horizon correction of the physics and learned ones.

    python experiments/fly_learned.py --out runs/fly_learned [--truth chain|lumped]
        [--truth-beads 8] [--beads 2] [--iterations 60] [--duration 10] [--doc docs/flight.md]

Writes `records/*.npz`, the training run (`run/`), one `udeslung fly`-style folder
per test flight (`flights/<case>/`), `results.json` and, with `--doc`, the generated
report (machine and date in it) and its JSON in `docs/data/`.
"""

import argparse
import dataclasses
import datetime
import json
import os
import platform
import time

import equinox as eqx
import jax
import jax.numpy as jnp

import udeslung as u
from udeslung.cables import LumpedCable, RigidChainCable
from udeslung.control.flight import flight_dataset, flight_metrics, fly, tracking_error
from udeslung.control.mpc import MPCSettings
from udeslung.control.trajectories import Circle, Figure8, Hover, Lissajous
from udeslung.data.dataset import DatasetError, load_dataset, save_dataset
from udeslung.errors import SolverError
from udeslung.plots import plot_tracking_errors
from udeslung.ude import config_from_dict, save_model
from udeslung.ude.training import Trainer

TRAIN = (("circle_r1.0_v2.0_m0.05", 0.05, lambda: Circle(radius=1.0, speed=2.0)),
         ("circle_r1.0_v2.0_m0.4", 0.4, lambda: Circle(radius=1.0, speed=2.0)),
         ("circle_r1.5_v4.0_m0.05", 0.05, lambda: Circle(radius=1.5, speed=4.0)),
         ("circle_r1.5_v4.0_m0.4", 0.4, lambda: Circle(radius=1.5, speed=4.0)),
         ("lissajous_m0.2", 0.2, lambda: Lissajous(amplitude=(1.0, 1.0, 0.2), omega=(1.0, 2.0, 3.0))),
         ("hover_m0.2", 0.2, lambda: Hover()))
TEST = (("circle_m0.15", 0.15, lambda: Circle(radius=2.0, speed=5.0)),
        ("circle_m0.225", 0.225, lambda: Circle(radius=2.0, speed=5.0)),
        ("circle_m0.3", 0.3, lambda: Circle(radius=2.0, speed=5.0)),
        ("figure8_m0.1", 0.1, lambda: Figure8()),
        ("figure8_m0.3", 0.3, lambda: Figure8()),
        ("ring4_circle_m0.2", 0.2, lambda: Circle(radius=2.0, speed=5.0)))
"""Test flights: (name, cable mass kg, trajectory); a name starting `ring4` flies four
drones around a 0.5 kg load (`presets.ring(4)`), the others the seed's three."""
CONTROLLERS = ("massless", "physics", "learned", "oracle", "physics-mpc", "learned-mpc")
TRUTHS = {"chain": RigidChainCable, "lumped": LumpedCable}
TRUTH_TEXT = {"chain": "a link chain of {n} beads (`RigidChainCable`), RK4 at 2 ms",
              "lumped": "{n} spring beads (`LumpedCable`, the seed's axial stiffness and damping), RK4 at "
                        "the step and bead inertia floor its axial modes need (`rk4_step_and_floor`), "
                        "started with each segment stretched by the force it carries"}
ORACLE_TEXT = {"chain": "The oracle flies the truth's own chain, so its feed-forward is exact (what remains "
                        "is rounding).",
               "lumped": "The oracle inverts the link chain of the truth's beads: it knows their mass and "
                         "number, not the stretch of the springs between them, so it is the ceiling of a "
                         "rigid-link feed-forward, not an exact one."}


def _params(mass, case=""):
    p = u.system.presets.ring(4) if case.startswith("ring4") else u.system.presets.seed()
    return eqx.tree_at(lambda q: q.cable_mass, p, jnp.full((p.n,), float(mass)))


def _config(beads, iterations):
    return config_from_dict({
        "seed": 0,
        "data": {"train": ["<memory>"], "inputs": "recorded", "cable_shape": "auto"},
        "model": {"kind": "massive", "output": "structured", "physics": "chain", "beads": beads,
                  "width": 24, "depth": 1, "final_init": 0.0, "min_bead_mass": 1e-3,
                  "bead_correction": True, "at_rest": "zero", "end_correction": False},
        "training": {"mode": "ude", "iterations": iterations, "horizons": [0.5, 1.0], "stride": 0.5,
                     "batch_size": 0, "validation": 0.2, "validate_every": 5, "checkpoint_every": 10,
                     "patience": 15, "min_stage_iterations": 20},
        "optimizer": {"name": "lbfgs"},
        "loss": {"channels": ["load_pos", "load_vel", "drone_pos", "drone_vel"], "force_weight": 1.0},
        "solver": {"method": "rk4", "dt": 0.01},
    })


def _records(folder, truth, duration, beads):
    """`([(name, record)], skipped)`: the truth's flights of `TRAIN` (cached in `folder`), and
    `{name: why}` for those whose truth flight failed or left the dataset format's
    checks (a cable folded, a solver failure), which training then goes without."""
    os.makedirs(folder, exist_ok=True)
    out, skipped = [], {}
    for name, mass, make in TRAIN:
        path = os.path.join(folder, f"{name}.npz")
        if not os.path.exists(path):
            t0 = time.perf_counter()
            p = _params(mass)
            try:
                f = fly("physics", p, make(), truth=truth, duration=duration, beads=beads)
                save_dataset(path, flight_dataset(f, p, {"record": name, "controller": "physics"}))
            except (DatasetError, SolverError) as e:
                skipped[name] = str(e)
                print(f"record {name}: skipped, {e}", flush=True)
                continue
            print(f"record {name}: {time.perf_counter() - t0:.1f} s", flush=True)
        out.append((name, load_dataset(path)))
    return out, skipped


def _skipped(res):
    """The doc's words on the training flights the truth could not fly (none: empty)."""
    why = res.get("skipped", {})
    return "".join(f"; without {name}, whose truth flight failed: {msg}" for name, msg in why.items())


def _threads():
    """Which cores this process may run on, in words (`taskset` pins it)."""
    n = len(os.sched_getaffinity(0))
    return f"pinned to {n} of {os.cpu_count()} cores" if n < os.cpu_count() else f"all {n} cores"


def _doc(res, path):
    # results written before the spring-bead truth and the settings were recorded
    res = {"truth": "chain", "mpc": {"replan": 0.1, "horizon": 0.5, "knots": 6, "iterations": 3, "dt": 0.01},
           **res}
    mpc = res["mpc"]
    f = lambda v: f"{100 * v:.3g}"
    rows = ["| test flight | " + " | ".join(res["labels"][c] for c in CONTROLLERS) + " |",
            "|---|" + "---|" * len(CONTROLLERS)]
    for case, m in res["flights"].items():
        rows.append(f"| {case} | " + " | ".join(
            f"{f(m[c]['load_position_rmse_m'])} / {f(m[c]['load_position_max_m'])}"
            for c in CONTROLLERS) + " |")
    ratio = ["| test flight | massless / learned | physics / learned | learned / oracle | physics / physics, "
             "receding horizon | learned / learned, receding horizon | thrust max (N), limit |",
             "|---|---|---|---|---|---|---|"]
    for case, m in res["flights"].items():
        def r(a, b, m=m):
            return m[a]["load_position_rmse_m"] / m[b]["load_position_rmse_m"]

        exact = m["oracle"]["load_position_rmse_m"] < 1e-6  # a link-chain truth's own chain: rounding
        vs_oracle = "— (oracle exact)" if exact else f"{r('learned', 'oracle'):.3g}"
        top = max(m[c]["thrust_max_n"] for c in CONTROLLERS)
        saturated = any(m[c].get("thrust_saturated_fraction", 0) > 0 for c in CONTROLLERS)
        limit = m["massless"].get("thrust_limit_n")
        thrust = f"{top:.3g}, {limit:g}" + (" (saturated)" if saturated else "") if limit else f"{top:.3g}"
        ratio.append(f"| {case} | {r('massless', 'learned'):.3g} | {r('physics', 'learned'):.3g} | "
                     f"{vs_oracle} | {r('physics', 'physics-mpc'):.3g} | "
                     f"{r('learned', 'learned-mpc'):.3g} | {thrust} |")
    mpcs = [c for c in CONTROLLERS if c.endswith("-mpc")]
    cost = ["| test flight | " + " | ".join(f"{c} median / max (ms)" for c in mpcs) + " |",
            "|---|" + "---|" * len(mpcs)]
    for case, m in res["flights"].items():
        cells = [f"{m[c]['replan_ms_median']:.0f} / {m[c]['replan_ms_max']:.0f}" for c in mpcs]
        cost.append(f"| {case} | " + " | ".join(cells) + " |")
    sel = res["selection"]
    select = " --select-on " + " ".join(res["select_on"]) if res.get("select_on") else ""
    verdict = (f"Selection on {sel['on']} kept iteration {sel['best_iteration']} of {res['iterations']} "
               f"(held-out score {sel['best']:.4g} against the prior's {sel['prior']:.4g})."
               if sel["best_iteration"] else
               "No trained iterate scored better than the physics prior on the held-out tails, so the model "
               "returned is the prior itself (correction zero).")
    text = "\n".join([
        "# Flying with what was learned" + (", spring-bead truth" if res["truth"] == "lumped" else ""),
        "",
        f"Generated by `python experiments/fly_learned.py --out {res['out']} --truth {res['truth']} "
        f"--truth-beads {res['truth_beads']} --beads {res['beads']} --iterations {res['iterations']} "
        f"--duration {res['duration']:g}{select} --doc {path}` on {res['machine']}, {res['date']} "
        f"(JAX {res['jax']}).", "",
        f"Truth: the seed system, each cable {TRUTH_TEXT[res['truth']].format(n=res['truth_beads'])}, "
        "the geometric controller with the default gains. Training "
        f"records: truth flights with the physics feed-forward, {', '.join(res['train'])} "
        f"({res['duration']:g} s each, 100 Hz){_skipped(res)}. The model: "
        f"a {res['beads']}-bead chain hybrid with a learned force on each bead, trained in "
        f"{res['train_wall_s']:.0f} s. {verdict}", "",
        "Load position RMSE / max over the flight (cm), every flight from the truth's reference state at "
        f"t = 0, {res['duration']:g} s:", "", *rows, "",
        ORACLE_TEXT[res["truth"]],
        "", "Ratios of the load position RMSE:", "", *ratio, "",
        f"Wall time of one replanning step of the receding-horizon controllers (every {mpc['replan']:g} s, a "
        f"{mpc['horizon']:g} s horizon, {mpc['knots']} knots, at most {mpc['iterations']} "
        f"Levenberg-Marquardt steps, RK4 at {mpc['dt']:g} s; compile apart; "
        f"{res.get('threads', 'both cores')}; faster than real time below {1e3 * mpc['replan']:g} ms):", "",
        *cost, "",
        "Figures: `flights/<case>/tracking_error.png` in the output folder.", ""])
    with open(path, "w") as fh:
        fh.write(text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--truth", choices=sorted(TRUTHS), default="chain")
    ap.add_argument("--truth-beads", type=int, default=8)
    ap.add_argument("--beads", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--doc")
    ap.add_argument("--select-on", nargs="*", default=[], metavar="RECORD",
                    help="training flights held out whole for model selection (not trained on), "
                         "instead of the last 20 %% of every record")
    ap.add_argument("--from-results", action="store_true",
                    help="only write --doc from OUT/results.json (no training, no flights)")
    args = ap.parse_args(argv)
    if args.from_results:
        with open(os.path.join(args.out, "results.json")) as fh:
            _doc(json.load(fh), args.doc)
        return 0
    u.configure()
    truth = TRUTHS[args.truth](beads=args.truth_beads)
    records, skipped = _records(os.path.join(args.out, "records"), truth, args.duration, args.beads)
    unknown = set(args.select_on) - {n for n, _, _ in TRAIN}
    if unknown:
        ap.error(f"--select-on: {sorted(unknown)} are not training flights ({[n for n, _, _ in TRAIN]})")
    train = [ds for n, ds in records if n not in args.select_on]
    held = [ds for n, ds in records if n in args.select_on]
    cfg = _config(args.beads, args.iterations)
    t0 = time.perf_counter()
    result = Trainer(cfg, train, run_dir=os.path.join(args.out, "run"), validation=held or None,
                     progress=lambda m: print(m, flush=True), progress_every=10).run()
    wall = time.perf_counter() - t0
    save_model(os.path.join(args.out, "run", "model"), result.model, result.n)
    flights = {}
    for case, mass, make in TEST:
        p, traj = _params(mass, case), make()
        folder = os.path.join(args.out, "flights", case)
        os.makedirs(folder, exist_ok=True)
        metrics, curves = {}, []
        for c in CONTROLLERS:
            t1 = time.perf_counter()
            fl = fly(c, p, traj, truth=truth, duration=args.duration, beads=args.beads, model=result.model)
            metrics[c] = flight_metrics(fl)
            curves.append((c, tracking_error(fl)))
            print(f"{case} {c}: load RMSE {metrics[c]['load_position_rmse_m']:.3g} m "
                  f"({time.perf_counter() - t1:.0f} s)", flush=True)
        plot_tracking_errors(fl.ts, curves, os.path.join(folder, "tracking_error"), title=case)
        with open(os.path.join(folder, "metrics.json"), "w") as fh:
            json.dump(metrics, fh, indent=2)
        flights[case] = metrics
    res = {"out": args.out, "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
           "date": datetime.date.today().isoformat(), "jax": jax.__version__, "truth": args.truth,
           "truth_beads": args.truth_beads,
           "beads": args.beads, "iterations": result.iterations, "duration": args.duration,
           "train": [n for n, _, _ in TRAIN if n not in skipped and n not in args.select_on],
           "select_on": list(args.select_on), "skipped": skipped,
           "test": [n for n, _, _ in TEST], "train_wall_s": wall,
           "selection": result.selection, "flights": flights, "mpc": dataclasses.asdict(MPCSettings()),
           "threads": _threads(),
           "labels": {"massless": "massless", "physics": f"physics chain ({args.beads} beads)",
                      "learned": f"learned ({args.beads}-bead hybrid)",
                      "oracle": (f"oracle ({args.truth_beads}-bead truth)" if args.truth == "chain" else
                                 f"oracle ({args.truth_beads}-bead link chain)"),
                      "physics-mpc": "physics, receding horizon", "learned-mpc": "learned, receding horizon"}}
    with open(os.path.join(args.out, "results.json"), "w") as fh:
        json.dump(res, fh, indent=2)
    if args.doc:
        stem = os.path.splitext(os.path.basename(args.doc))[0]
        os.makedirs(os.path.join(os.path.dirname(args.doc), "data"), exist_ok=True)
        with open(os.path.join(os.path.dirname(args.doc), "data", f"{stem}.json"), "w") as fh:
            json.dump(res, fh, indent=2)
        _doc(res, args.doc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
