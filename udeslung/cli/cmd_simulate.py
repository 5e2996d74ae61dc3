"""`udeslung simulate`: fly a preset along a reference load trajectory with the exact
flatness inputs replayed open loop (default: the paper preset, hover-then-circle from
rest, rigid cables), or replay a dataset's inputs (`--data`) from its first state."""

import numpy as np

from ..cables import ElasticCable, RigidCable
from ..control.trajectories import TRAJECTORIES, make_trajectory
from ..data.dataset import (
    MAX_SAMPLES,
    QUAT_NORM_TOL,
    dataset_from_solution,
    initial_state,
    load_dataset,
    save_dataset,
)
from ..scenarios import hover
from ..solve.simulate import simulate
from ..solve.solvers import METHODS, SolverConfig
from ..system.inputs import SampledInputs
from ..system.presets import PRESETS, get_preset
from . import UserError
from ._common import positive_float, progress

HELP = ("integrate the slung-load system: a preset flying a load trajectory with exact flatness "
        "inputs (default: seed, hover-then-circle), or a dataset's inputs replayed")

CABLE_MODELS = {"rigid": RigidCable, "elastic": ElasticCable}


def add_arguments(p):
    p.add_argument("--preset", choices=sorted(PRESETS), default="seed",
                   help="the system: drones, load and cables (default seed: the paper's)")
    p.add_argument("--trajectory", choices=sorted(TRAJECTORIES), default="hover-then-circle",
                   help="load reference flown with its exact flatness inputs (rigid cables; "
                        "elastic cables: hover only). Default hover-then-circle: r = 2 m, 5 m/s, 2 s ramp")
    p.add_argument("--cable-model", choices=sorted(CABLE_MODELS), default="rigid",
                   help="rigid: inextensible massless cables (default); elastic: massless springs")
    p.add_argument("--data", help="replay this dataset's inputs (cubic interpolation) from its first state")
    p.add_argument("--solver", choices=METHODS, default="tsit5",
                   help="tsit5: adaptive (default); rk4: fixed step (--step)")
    p.add_argument("--rtol", type=positive_float("rtol"), default=1e-8,
                   help="tsit5's relative tolerance (default 1e-8)")
    p.add_argument("--atol", type=positive_float("atol"), default=1e-10,
                   help="tsit5's absolute tolerance (default 1e-10)")
    p.add_argument("--step", type=positive_float("step"), default=1e-3,
                   help="fixed step for --solver rk4 (s)")
    p.add_argument("--duration", type=positive_float("duration"), default=None,
                   help="s (default: hover-then-circle: ramp + one period = 4.513 s; else 2.5)")
    p.add_argument("--dt", type=positive_float("dt"), default=0.01, help="save interval (s)")
    p.add_argument("--out", default="simulation.npz", help="output dataset (.npz)")


def _times(duration, dt):
    count = int(np.floor(duration / dt + 1e-9)) + 1
    if count < 2:
        raise UserError(f"--duration {duration} s is shorter than one --dt {dt} s")
    if count > MAX_SAMPLES:
        raise UserError(f"--duration {duration:g} s at --dt {dt:g} s is {count:.3g} samples, more than a "
                        f"dataset holds ({MAX_SAMPLES:g}); choose a shorter --duration or a larger --dt")
    return dt * np.arange(count)


def run(args) -> int:
    from ._common import compile_cache, prepare_output

    prepare_output("--out", args.out, inputs=[("--data", args.data)], suffix=".npz")
    compile_cache(True)
    cable = CABLE_MODELS[args.cable_model]()
    solver = SolverConfig(method=args.solver, rtol=args.rtol, atol=args.atol,
                          dt=args.step if args.solver == "rk4" else None)
    reference = None
    if args.data:
        ds = load_dataset(args.data)
        params = ds.system_params()
        state0 = initial_state(ds)
        inputs = SampledInputs(ds.t, ds.thrust, ds.moment)
        ts = ds.t
        settings = {"replayed": args.data}
    elif args.cable_model == "elastic":
        if args.trajectory != "hover":
            raise UserError("--cable-model elastic without --data flies --trajectory hover only (the "
                            "flatness inputs are exact for rigid cables)")
        params = get_preset(args.preset)
        state0, inputs, _ = hover(params, elastic=True)
        ts = _times(args.duration or 2.5, args.dt)
        settings = {"trajectory": "hover", "preset": args.preset}
    else:
        import equinox as eqx

        from ..control.flatness import FlatnessMap, sample

        params = get_preset(args.preset)
        traj = make_trajectory(args.trajectory)
        fm = FlatnessMap(params, traj)
        duration = args.duration
        if duration is None:
            duration = (float(traj.ramp) + 2 * np.pi / float(traj.omega)
                        if args.trajectory == "hover-then-circle" else 2.5)
        ts = _times(duration, args.dt)
        fm.check(ts)
        state0 = eqx.filter_jit(fm.state)(ts[0])
        inputs = fm.inputs()
        reference = sample(fm, ts)
        settings = {"trajectory": args.trajectory, "preset": args.preset,
                    "inputs": "exact flatness inputs (FlatnessMap, min-norm), open loop"}
    from ..dynamics import SlungLoadSystem

    system = SlungLoadSystem(params=params, cable=cable, inputs=inputs)
    progress(args, f"simulating {ts[-1] - ts[0]:.4g} s ({args.cable_model} cables, {args.solver}) ...")
    sol = simulate(system, state0, ts, solver)
    sol.raise_if_failed()
    if reference is not None:
        err = np.linalg.norm(np.asarray(sol.states.load.pos - reference.load.pos), axis=-1)
        settings["load_position_error_m"] = {"max": float(err.max()), "final": float(err[-1])}
        progress(args, f"open-loop load position error vs the reference: final {err[-1]:.3g} m, "
                       f"max {err.max():.3g} m")
    if args.data:
        err = np.linalg.norm(np.asarray(sol.states.load.pos) - ds.load_pos, axis=-1)
        settings["load_position_error_m"] = {"max": float(err.max()), "final": float(err[-1])}
        progress(args, f"replay load position error vs the dataset: final {err[-1]:.3g} m, "
                       f"max {err.max():.3g} m")
    drift = max(float(np.max(np.abs(np.linalg.norm(np.asarray(q), axis=-1) - 1.0)))
                for q in (sol.states.drones.quat, sol.states.load.quat))
    if drift > QUAT_NORM_TOL:
        how = (f"take a smaller --step (now {args.step:g} s)" if args.solver == "rk4"
               else f"tighten --rtol/--atol (now {args.rtol:g}/{args.atol:g})")
        raise UserError(f"the solution's attitude quaternions drifted {drift:.3g} from unit norm, more than "
                        f"a dataset allows ({QUAT_NORM_TOL:g}): the solve is too coarse; {how}")
    settings.update(cable_model=args.cable_model, solver=args.solver)
    save_dataset(args.out, dataset_from_solution(sol, params, "udeslung simulate", settings))
    progress(args, f"wrote {args.out} ({len(ts)} samples, {int(sol.num_steps)} solver steps)")
    return 0
