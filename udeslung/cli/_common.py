"""Helpers shared by the subcommands (argument types, progress, output folders)."""

import json
import os
import sys


def positive_float(name):
    def parse(s):
        try:
            v = float(s)
        except ValueError:
            raise ValueError(f"--{name}: expected a number, got {s!r}") from None
        if not v > 0:
            raise ValueError(f"--{name}: must be > 0, got {v}")
        return v

    return parse


def progress(args, msg: str) -> None:
    if not getattr(args, "quiet", False):
        print(msg, file=sys.stderr, flush=True)


def write_json(path, obj) -> None:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.tmp"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True)
        f.write("\n")
    os.replace(tmp, path)
