"""`udeslung.configure()`: the process-wide settings udeslung wants, applied on request.

`import udeslung` enables JAX's float64 (`jax_enable_x64`) and nothing else: the
physics, the flatness map and the gradient checks need double precision, and a physics
toolkit that silently computed in float32 would be a trap. `configure()` (called by
the `udeslung` command, by the test suite and by the benchmarks; call it first thing
in a script or notebook) also selects two XLA:CPU settings for jaxlib 0.10, which must
be in `XLA_FLAGS` before JAX starts its backend.

udeslung's programs are many small kernels on 3-vectors and 3×3 matrices (a vector
field of a few hundred operations, its VJP, inside solver loops). Two settings act on
that:

- **The elemental kernel emitter** (`--xla_cpu_use_fusion_emitters=false`) instead of
  the MLIR fusion emitters. On CPU compile time is most of the wall time of a short
  run, and the elemental emitter compiles udeslung's reverse passes, solves and truth
  simulator in less time, the programs running as fast or faster (`docs/benchmarks.md`,
  section 6).
- **Small loops as one kernel** (`xla_cpu_small_while_loop_byte_threshold`, raised from
  XLA's 1 kB to `LOOP_BYTES`). XLA:CPU runs a loop whose body moves less than the
  threshold per iteration as one compiled function; a larger loop runs its body as a
  sequence of kernels, each launched by XLA's runtime. A solver loop over one
  trajectory launches tens of thousands of kernels per solve, and the launches would be
  most of its time: the solves, the training losses and their reverse passes run as
  one function each (`benchmarks/bounds.md`). The cost is in batches under `vmap`:
  their step loops stay above the threshold, but diffrax's loops that write the saved
  states fall under it and run slower. The setting favours single trajectories and
  small batches.

XLA reads `XLA_FLAGS` once, when JAX starts its first backend, and aborts on a flag it
does not know. So a setting is added only

- for the jaxlib versions it was measured on (`MEASURED_JAXLIB`; XLA is retiring the
  elemental route, so a later jaxlib may not know the flag),
- when `XLA_FLAGS` does not name its option already (the user's choice wins; any
  `--xla_backend_extra_options` of the user's leaves the loop threshold alone), and
- unless `UDESLUNG_XLA_DEFAULTS` is `0`, `off`, `false` or `no` (then neither is added).

They change nothing once a backend has started (`configure` then warns), and they are
inherited by child processes. They affect XLA:CPU only.
"""

import importlib.metadata
import os
import warnings

LOOP_BYTES = 1024 * 1024
# (the option a user's XLA_FLAGS may name, the flag udeslung adds)
SETTINGS = (
    ("xla_cpu_use_fusion_emitters", "--xla_cpu_use_fusion_emitters=false"),
    ("xla_backend_extra_options",
     f"--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={LOOP_BYTES}"),
)
FLAGS = " ".join(flag for _, flag in SETTINGS)
MEASURED_JAXLIB = ((0, 10),)
_OFF = ("0", "off", "false", "no")


def _jaxlib_minor() -> tuple[int, int] | None:
    try:
        major, minor = importlib.metadata.version("jaxlib").split(".")[:2]
        return int(major), int(minor)
    except (importlib.metadata.PackageNotFoundError, ValueError):
        return None


def xla_flags(environ, jaxlib: tuple[int, int] | None) -> str | None:
    """The `XLA_FLAGS` value to set given the environment `environ` (a mapping) and
    the jaxlib `(major, minor)` version, or None to leave `XLA_FLAGS` alone."""
    if environ.get("UDESLUNG_XLA_DEFAULTS", "").strip().lower() in _OFF:
        return None
    if jaxlib not in MEASURED_JAXLIB:
        return None
    flags = environ.get("XLA_FLAGS", "")
    added = [flag for option, flag in SETTINGS if option not in flags]
    if not added:
        return None
    return " ".join([flags, *added]).strip()


def _backend_started() -> bool:
    try:
        from jax._src import xla_bridge
    except ImportError:  # pragma: no cover - another JAX layout: assume not started
        return False
    started = getattr(xla_bridge, "backends_are_initialized", None)
    return bool(started()) if callable(started) else False


def configure(*, xla_defaults: bool = True) -> dict:
    """Apply udeslung's process-wide settings; call it before anything runs on JAX.

    - float64 (`jax_enable_x64`), which `import udeslung` has already enabled.
    - `xla_defaults`: add the XLA:CPU settings of this module's docstring to
      `os.environ["XLA_FLAGS"]` (unless `UDESLUNG_XLA_DEFAULTS` is `off`, the
      jaxlib version was not measured, or `XLA_FLAGS` names the options already). If
      JAX's backend has started, the flags cannot act any more: a `UserWarning` says
      so and nothing is changed.

    Returns `{"float64": True, "xla_flags": the flags added, or None}`. Idempotent."""
    import jax

    jax.config.update("jax_enable_x64", True)
    added = None
    if xla_defaults:
        value = xla_flags(os.environ, _jaxlib_minor())
        if value is not None:
            if _backend_started():
                warnings.warn("udeslung.configure: JAX's backend has already started, so the XLA:CPU "
                              "settings cannot apply in this process; call configure() before any JAX "
                              "computation", stacklevel=2)
            else:
                before = os.environ.get("XLA_FLAGS", "")
                os.environ["XLA_FLAGS"] = value
                added = value[len(before):].strip()
    return {"float64": True, "xla_flags": added}
