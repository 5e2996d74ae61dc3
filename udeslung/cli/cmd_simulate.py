"""`udeslung simulate`."""

import numpy as np

from ..cables import ElasticCable, RigidCable
from ..dataset import dataset_from_solution, initial_state, load_dataset, save_dataset
from ..equilibrium import hover
from ..inputs import SampledInputs
from ..presets import PRESETS, get_preset
from ..simulate import simulate
from ..solvers import METHODS, SolverConfig
from ._common import positive_float, progress

HELP = "integrate the slung-load system (a preset from hover, or a dataset's inputs replayed)"

CABLE_MODELS = {"rigid": RigidCable, "elastic": ElasticCable}


def add_arguments(p):
    p.add_argument("--preset", choices=sorted(PRESETS), default="seed")
    p.add_argument("--cable-model", choices=sorted(CABLE_MODELS), default="rigid")
    p.add_argument("--data", help="replay this dataset's inputs from its first state")
    p.add_argument("--solver", choices=METHODS, default="tsit5")
    p.add_argument("--rtol", type=positive_float("rtol"), default=1e-8)
    p.add_argument("--atol", type=positive_float("atol"), default=1e-10)
    p.add_argument("--step", type=positive_float("step"), default=1e-3,
                   help="fixed step for --solver rk4 (s)")
    p.add_argument("--duration", type=positive_float("duration"), default=2.5, help="s")
    p.add_argument("--dt", type=positive_float("dt"), default=0.01, help="save interval (s)")
    p.add_argument("--out", default="simulation.npz", help="output dataset (.npz)")


def run(args) -> int:
    cable = CABLE_MODELS[args.cable_model]()
    solver = SolverConfig(method=args.solver, rtol=args.rtol, atol=args.atol,
                          dt=args.step if args.solver == "rk4" else None)
    if args.data:
        ds = load_dataset(args.data)
        params = ds.system_params()
        state0 = initial_state(ds)
        inputs = SampledInputs(ds.t, ds.thrust, ds.moment)
        ts = ds.t
        settings = {"replayed": args.data}
    else:
        params = get_preset(args.preset)
        state0, inputs, _ = hover(params, elastic=args.cable_model == "elastic")
        ts = np.arange(0.0, args.duration + 0.5 * args.dt, args.dt)
        settings = {"trajectory": "hover", "preset": args.preset}
    from ..dynamics import SlungLoadSystem

    system = SlungLoadSystem(params=params, cable=cable, inputs=inputs)
    progress(args, f"simulating {ts[-1] - ts[0]:.3g} s ({args.cable_model} cables, {args.solver}) ...")
    sol = simulate(system, state0, ts, solver)
    sol.raise_if_failed()
    settings.update(cable_model=args.cable_model, solver=args.solver)
    save_dataset(args.out, dataset_from_solution(sol, params, "udeslung simulate", settings))
    progress(args, f"wrote {args.out} ({len(ts)} samples, {int(sol.num_steps)} solver steps)")
    return 0
