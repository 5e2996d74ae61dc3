"""`udeslung fly [CONFIG.toml] --out DIR`: fly a load trajectory in the truth simulator
(cables of many beads) with each chosen feed-forward, and report how well each tracks
(`udeslung.control.flight`, docs/control.md)."""

import dataclasses
import os

from ..control.flight import CONTROLLERS, FLY_TRAJECTORIES, TRUTHS, FlyConfig
from ..system.presets import PRESETS
from ._common import add_format_argument, positive_float, progress, whole_number

HELP = ("fly a trajectory in the truth simulator with massless, physics, learned and oracle feed-forward, "
        "or their receding-horizon corrections")

_FIELDS = [f.name for f in dataclasses.fields(FlyConfig)]


def add_arguments(p):
    p.add_argument("config", nargs="?", metavar="CONFIG.toml",
                   help="a TOML file with a [fly] table of the options below (underscores for dashes); "
                        "options given on the command line override it")
    p.add_argument("--preset", choices=sorted(PRESETS) + ["ring"],
                   help="system preset (default seed); ring: --drones identical drones around the load")
    p.add_argument("--drones", type=whole_number("drones", 3), help="drones of --preset ring (>= 3)")
    p.add_argument("--cable-mass", type=float, help="kg per cable (default 0.225)")
    p.add_argument("--trajectory", choices=sorted(FLY_TRAJECTORIES), help="load trajectory (default circle)")
    p.add_argument("--truth", choices=TRUTHS,
                   help="the truth simulator's cables: chain (links, default) or lumped (spring beads)")
    p.add_argument("--truth-beads", type=whole_number("truth-beads"),
                   help="beads per cable of the truth simulator's cables (default 8)")
    p.add_argument("--beads", type=whole_number("beads"),
                   help="beads per cable of the 'physics' feed-forward chain (default 2)")
    p.add_argument("--controllers", help=f"comma-separated, from {', '.join(CONTROLLERS)} "
                                         "(default massless,physics,oracle)")
    p.add_argument("--run", metavar="RUN_DIR", help="trained chain hybrid for the 'learned' controller")
    p.add_argument("--duration", type=positive_float("duration"), help="s (default 10)")
    p.add_argument("--dt", type=positive_float("dt"), help="save interval, s (default 0.01)")
    p.add_argument("--step", type=positive_float("step"), help="RK4 step bound, s (default 2e-3)")
    p.add_argument("--horizon", type=positive_float("horizon"), help="receding horizon, s (default 0.5)")
    p.add_argument("--replan", type=positive_float("replan"), help="replanning interval, s (default 0.1)")
    add_format_argument(p)
    p.add_argument("--out", required=True, metavar="DIR",
                   help="run folder: config.json, metrics.json, one dataset per controller, "
                        "tracking_error.png")


def _config(args) -> FlyConfig:
    base = FlyConfig.from_toml(args.config) if args.config else FlyConfig()
    given = {k: getattr(args, k) for k in _FIELDS if getattr(args, k, None) is not None}
    if "controllers" in given:
        given["controllers"] = tuple(c.strip() for c in given["controllers"].split(",") if c.strip())
    mpc = {k: getattr(args, k) for k in ("horizon", "replan") if getattr(args, k, None) is not None}
    if mpc:
        given["mpc"] = dataclasses.replace(base.mpc, **mpc)
    return dataclasses.replace(base, **given)


def run(args) -> int:
    from ..control.flight import flight_dataset, flight_metrics, fly
    from ..data.dataset import save_dataset
    from ..files import RUN_MARKERS
    from ..plots.run import plot_fly_run
    from . import UserError
    from ._common import compile_cache, figure_formats, live_bar, prepare_output, run_inputs, write_json

    cfg = _config(args)
    inputs = ([("CONFIG", args.config)] if args.config else []) + (run_inputs(cfg.run) if cfg.run else [])
    prepare_output("--out", args.out, inputs=inputs, folder=True)
    if any(os.path.isfile(os.path.join(args.out, m)) for m in RUN_MARKERS):
        raise UserError(f"--out: {args.out} is a training run folder; fly writes its own config.json and "
                        "metrics.json, so it takes a folder of its own")
    compile_cache(True)
    model = None
    if cfg.needs_model:
        from ..control.flight import check_learned
        from ..ude.serialization import load_model

        model, _ = load_model(cfg.run)
        check_learned(model)
    params = cfg.system()
    truth = cfg.truth_cable()
    traj = cfg.load_trajectory()
    os.makedirs(args.out, exist_ok=True)
    write_json(os.path.join(args.out, "config.json"), {"fly": dataclasses.asdict(cfg)})
    metrics = {}
    with live_bar(args, len(cfg.controllers), "flights", "fly") as update:
        for i, name in enumerate(cfg.controllers):
            progress(args, f"flying {cfg.trajectory} for {cfg.duration:g} s with the {name} controller "
                           f"({cfg.truth_beads}-bead {cfg.truth} truth, {cfg.cable_mass:g} kg cables) ...")
            flight = fly(name, params, traj, truth=truth, duration=cfg.duration, save_dt=cfg.dt,
                         step=cfg.step, beads=cfg.beads, model=model, mpc=cfg.mpc)
            m = flight_metrics(flight)
            metrics[name] = m
            settings = {"controller": name, "fly": dataclasses.asdict(cfg),
                        "truth": f"{type(truth).__name__}, {cfg.truth_beads} beads", "metrics": m}
            save_dataset(os.path.join(args.out, f"{name}.npz"), flight_dataset(flight, params, settings))
            replan = (f"; replanning {m['replan_ms_median']:.3g} ms (median) every {cfg.mpc.replan:g} s"
                      if "replan_ms_median" in m else "")
            progress(args, f"  {name}: load RMSE {m['load_position_rmse_m']:.3g} m, max "
                           f"{m['load_position_max_m']:.3g} m; drones {m['drone_position_rmse_m']:.3g} m; "
                           f"thrust max {m['thrust_max_n']:.3g} N{replan}")
            update(i + 1, flown=name)
    if "massless" in metrics:
        base = metrics["massless"]["load_position_rmse_m"]
        for m in metrics.values():
            e = m["load_position_rmse_m"]
            m["massless_over_this"] = float(base / e) if e > 0 else float("inf")
    write_json(os.path.join(args.out, "metrics.json"), metrics)
    plot_fly_run(args.out, formats=figure_formats(args))
    progress(args, f"wrote {args.out}: metrics.json, tracking_error.png, "
                   + ", ".join(f"{n}.npz" for n in cfg.controllers))
    return 0
