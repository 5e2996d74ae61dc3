"""`udeslung import FORMAT SOURCE... --params PARAMS --out FILE.npz` (see docs/import.md)."""

import os

from ..data.dataset import save_dataset
from ..data.importing import FORMATS, ImportOptions, import_record
from . import UserError
from ._common import prepare_output, progress

HELP = "convert external records (CSV, or NPZ/HDF5 with a key mapping) into the dataset format"


def _number(s: str) -> float | str:
    try:
        return float(s)
    except ValueError:
        return s


def _integer(s: str) -> int | str:
    try:
        return int(s)
    except ValueError:
        return s


def add_arguments(p):
    # Values are checked by ImportOptions (one-line errors naming the option and its range),
    # not by argparse, whose errors print the usage too.
    p.add_argument("format", metavar="FORMAT", help=f"one of {', '.join(FORMATS)}")
    p.add_argument("sources", metavar="SOURCE", nargs="+", help="record files (different rates allowed)")
    p.add_argument("--params", help="SystemParams of the record: a .json or .toml file (required)")
    p.add_argument("--out", help="output dataset (.npz, required)")
    p.add_argument("--map", dest="mapping", help="npz/hdf5: key mapping file (.toml or .json)")
    p.add_argument("--dt", type=_number, default=None,
                   help="uniform time base step (s); default: the first source's timestamps")
    p.add_argument("--t0", type=_number, default=None,
                   help="keep only the time base from T0 s on (the record's own clock, inclusive), e.g. to "
                        "drop a recorded ramp-up")
    p.add_argument("--t1", type=_number, default=None,
                   help="keep only the time base up to T1 s (the record's own clock, inclusive); T0 < T1")
    p.add_argument("--interp", default="cubic", help="vector interpolation: cubic (default) or linear; "
                   "quaternions always use SLERP")
    p.add_argument("--derive-velocities", action="store_true",
                   help="derive missing velocities and angular velocities (flagged in the dataset)")
    p.add_argument("--window", type=_integer, default=11,
                   help="differentiator window, odd, 3-201 samples (default 11)")
    p.add_argument("--order", type=_integer, default=3,
                   help="differentiator polynomial degree, 1 to window-1 (default 3)")
    p.add_argument("--world-frame", default="enu", help="enu (default) or ned")
    p.add_argument("--body-frame", default=None, help="flu or frd (default: flu with enu, frd with ned)")
    p.add_argument("--omega-frame", default="body", help="frame of angular velocities: body or world")
    p.add_argument("--quat-order", default="wxyz",
                   help="npz/hdf5 default attitude order: wxyz, xyzw or rpy (angles)")
    p.add_argument("--quat-tol", type=_number, default=1e-3,
                   help="allowed | |q| - 1 | of source quaternions (they are then normalised)")
    p.add_argument("--ignore-unknown", action="store_true", help="csv: skip columns not in the layout")


def run(args) -> int:
    if args.format not in FORMATS:
        raise UserError(f"FORMAT must be one of {list(FORMATS)}, got {args.format!r}")
    if not args.params:
        raise UserError("--params is required: a .json or .toml file of SystemParams fields")
    if not args.out:
        raise UserError("--out is required: the output dataset file (.npz)")
    if not args.out.endswith(".npz") or os.path.isdir(args.out):
        raise UserError(f"--out must name a .npz file, got {args.out!r}")
    prepare_output("--out", args.out, suffix=".npz",
                   inputs=[("SOURCE", s) for s in args.sources] + [("--params", args.params),
                                                                   ("--map", args.mapping)])
    options = ImportOptions(
        dt=args.dt, interp=args.interp, derive_velocities=args.derive_velocities, window=args.window,
        order=args.order, world_frame=args.world_frame, body_frame=args.body_frame,
        omega_frame=args.omega_frame, quat_order=args.quat_order, quat_tol=args.quat_tol,
        ignore_unknown=args.ignore_unknown, t0=args.t0, t1=args.t1,
    )
    ds = import_record(args.format, args.sources, args.params, options, mapping=args.mapping)
    save_dataset(args.out, ds)
    derived = ds.meta["settings"]["derived"]
    note = f", derived {sorted(derived)}" if derived else ""
    progress(args, f"wrote {args.out} ({ds.t.shape[0]} samples, {ds.t[-1] - ds.t[0]:.6g} s, n={ds.n}, "
                   f"tensions: {'yes' if ds.has_tensions else 'no'}{note})")
    return 0
