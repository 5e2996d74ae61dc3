"""The CLI reference (`docs/cli.md`), generated from the argument parsers so that it
cannot drift: `python -m udeslung.cli._reference > docs/cli.md` rewrites it and a test
checks it is current."""

import argparse
import io
import os


def reference_markdown() -> str:
    from . import build_parser

    os.environ.setdefault("COLUMNS", "100")
    parser = build_parser()
    out = io.StringIO()
    out.write("# CLI reference\n\n")
    out.write("Generated from the argument parsers by `python -m udeslung.cli._reference > docs/cli.md`.\n")
    out.write("Every command exits with status 2 and a one-line message on bad input, with "
              "status 3 and a one-line message when a solve or a training fails numerically, "
              "and with status 1 on an internal error (add `--debug` for the traceback).\n\n")
    out.write("Environment: `UDESLUNG_CACHE`, the folder of JAX's persistent compilation cache "
              "(default `~/.cache/udeslung/jax`; `off` disables it); `UDESLUNG_XLA_DEFAULTS=off` "
              "keeps XLA:CPU's defaults instead of the two settings the command selects on "
              "jaxlib 0.10 (`udeslung.configure()`), the elemental kernel emitter and small loops "
              "compiled as one kernel.\n\n")
    out.write("```text\n" + parser.format_help() + "```\n")
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in sub.choices.items():
        out.write(f"\n## `udeslung {name}`\n\n```text\n{p.format_help()}```\n")
    return out.getvalue()


if __name__ == "__main__":  # pragma: no cover
    print(reference_markdown(), end="")
