"""`udeslung records --out DIR [--group G ...] [--only NAME ...]`: the study's records
(`udeslung.studies.records`)."""

from ._common import progress

HELP = "write the study's records (exact flatness circles and test trajectories, truth-simulator records)"


def add_arguments(p):
    from ..studies.records import GROUPS

    p.add_argument("--out", default="runs/ude_data", help="output folder (default runs/ude_data)")
    p.add_argument("--only", nargs="*", metavar="NAME",
                   help="the records to (re)write (default: every missing record of the groups)")
    p.add_argument("--group", action="append", choices=GROUPS,
                   help="write only these groups (repeatable; default all but mass_fine): exact flatness "
                        "records, the closed-loop paper circle, the cable-mass records, the cable-mass "
                        "records of a finer (4-bead, 0.5 ms) truth")


def run(args) -> int:
    from ..studies.records import write_records
    from ._common import compile_cache

    compile_cache(True)
    write_records(args.out, groups=args.group, only=args.only, progress=lambda m: progress(args, m))
    return 0
