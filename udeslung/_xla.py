"""The XLA setting udeslung applies when it is imported: XLA:CPU's elemental kernel
emitter instead of its MLIR fusion emitters.

udeslung's programs are many small kernels on 3-vectors and 3×3 matrices (a vector
field of a few hundred operations, its VJP, inside solver loops), and on CPU their
compile time is most of the wall time of a short run. With jaxlib 0.10, XLA:CPU's
older elemental emitter (`--xla_cpu_use_fusion_emitters=false`) compiled a reverse
pass, a solve and the lumped truth simulator in 0.56–0.84× the time, and the programs
ran as fast or faster (`docs/benchmarks.md`, section 6 and *Notes*).

XLA reads `XLA_FLAGS` once, when JAX starts its first backend, and aborts on a flag it
does not know. So the flag is added only

- for the jaxlib versions it was measured on (`MEASURED_JAXLIB`; XLA is retiring the
  elemental route, so a later jaxlib may not know the flag),
- when `XLA_FLAGS` does not set it already (the user's choice wins), and
- unless `UDESLUNG_XLA_DEFAULTS` is `0`, `off`, `false` or `no`.

It changes nothing once a backend has started (import udeslung first), and it is
inherited by child processes. It affects XLA:CPU only.
"""

import importlib.metadata
import os

FLAG = "--xla_cpu_use_fusion_emitters=false"
MEASURED_JAXLIB = ((0, 10),)
_OFF = ("0", "off", "false", "no")


def _jaxlib_minor() -> tuple[int, int] | None:
    try:
        major, minor = importlib.metadata.version("jaxlib").split(".")[:2]
        return int(major), int(minor)
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return None


def cpu_emitter_flag(environ, jaxlib: tuple[int, int] | None) -> str | None:
    """The `XLA_FLAGS` value to set given the environment `environ` (a mapping) and
    the jaxlib `(major, minor)` version, or None to leave `XLA_FLAGS` alone."""
    if environ.get("UDESLUNG_XLA_DEFAULTS", "").strip().lower() in _OFF:
        return None
    if jaxlib not in MEASURED_JAXLIB:
        return None
    flags = environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return None
    return f"{flags} {FLAG}".strip()


def apply_xla_defaults() -> bool:
    """Add `FLAG` to `os.environ["XLA_FLAGS"]` where `cpu_emitter_flag` says so;
    returns whether it did."""
    value = cpu_emitter_flag(os.environ, _jaxlib_minor())
    if value is None:
        return False
    os.environ["XLA_FLAGS"] = value
    return True
