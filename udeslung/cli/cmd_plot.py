"""`udeslung plot RUN_DIR [--out DIR] [--format png,pdf]`: regenerate every figure of
a run folder (training run, sweep, gradcheck report, or a folder of those such as
`udeslung reproduce`'s output); see `udeslung.plots.run`."""

from . import UserError
from ._common import add_format_argument, figure_formats, progress

HELP = ("regenerate every figure (PNG, PDF) of a run folder: training run, sweep, gradcheck, "
        "or a reproduce folder")


def add_arguments(p):
    p.add_argument("run_dir", metavar="RUN_DIR",
                   help="a folder written by `udeslung train`, `sweep`, `gradcheck` or `reproduce`")
    p.add_argument("--out", metavar="DIR", help="write the figures here (default: RUN_DIR itself; "
                                                "a reproduce folder's runs go to DIR/<run>)")
    add_format_argument(p)


def run(args) -> int:
    from ..plots import plot_folder
    from ..plots.run import RunFolderError
    from ._common import compile_cache

    formats = figure_formats(args)
    compile_cache(True)
    try:
        written = plot_folder(args.run_dir, args.out, formats, progress=lambda m: progress(args, m))
    except RunFolderError as e:
        raise UserError(str(e)) from None
    if not written:
        raise UserError(f"RUN_DIR {args.run_dir}: no figure could be made (see the messages above)")
    progress(args, f"plot: wrote {len(written)} file(s) under {args.out or args.run_dir}")
    return 0
