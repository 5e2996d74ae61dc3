"""`udeslung gradcheck [CONFIG] --out REPORT.json` (+ REPORT.md, REPORT.png): the
gradient-check study (`udeslung.studies.gradcheck`)."""

from ..files import atomic_write
from ._common import prepare_output, progress, write_json

HELP = ("gradient accuracy of the paper network's UDE trajectory loss: reverse mode, forward mode "
        "and finite differences against a reference (JSON + Markdown + PNG)")


def add_arguments(p):
    p.add_argument("config", nargs="?", default=None,
                   help="TOML config (see experiments/gradcheck.toml; default: one RK4 case, "
                        "built-in settings)")
    p.add_argument("--out", default="gradcheck.json",
                   help="report JSON; the Markdown table and the PNG are written beside it")
    p.add_argument("--data", metavar="RECORD.npz",
                   help="take the problem's samples from this record (dataset format; e.g. the "
                        "study's paper_circle.npz) instead of computing the circle's flatness samples; "
                        "problem.preset, radius and speed are then unused")


def run(args) -> int:
    from ..studies.gradcheck import load_gradcheck_config, markdown_report, run_gradcheck

    cfg = load_gradcheck_config(args.config)
    out = args.out
    inputs = [("CONFIG", args.config), ("--data", args.data)]
    prepare_output("--out", out, suffix=".json", inputs=inputs)
    for extra in (".md", ".png"):
        prepare_output("--out", out[:-5] + extra, inputs=inputs)
    from ..plots.gradcheck import plot_fd_sweeps
    from ._common import compile_cache

    compile_cache(False)  # it reports compile times
    record = None
    if args.data:
        from ..data.dataset import load_dataset

        record = load_dataset(args.data)
    report, panels = run_gradcheck(cfg, record, progress=lambda m: progress(args, m),
                                   on_case=lambda partial: write_json(out, partial))
    write_json(out, report)
    stem = out[:-5]
    atomic_write(stem + ".md", markdown_report(report))
    if panels:
        plot_fd_sweeps(panels, stem + ".png")
    progress(args, f"wrote {out}, {stem}.md" + (f", {stem}.png" if panels else "")
             + f" ({report['wall_s']:.0f} s)")
    return 0
