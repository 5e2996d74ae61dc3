import os
import subprocess
import sys

import pytest

from udeslung import _setup as _xla

MEASURED = _xla.MEASURED_JAXLIB[0]


@pytest.mark.parametrize("off", ["0", "off", "OFF", "false", "no", " no "])
def test_the_opt_out_leaves_xla_flags_alone(off):
    assert _xla.xla_flags({"UDESLUNG_XLA_DEFAULTS": off}, MEASURED) is None


@pytest.mark.parametrize("jaxlib", [None, (0, 4), (0, 9), (0, 11), (1, 0)])
def test_only_measured_jaxlib_versions_get_the_flag(jaxlib):
    # an unknown flag in XLA_FLAGS aborts the process, so unmeasured versions get nothing
    assert _xla.xla_flags({}, jaxlib) is None


EMITTER, LOOPS = (flag for _, flag in _xla.SETTINGS)


def test_the_flags_are_appended_to_the_users_flags():
    assert _xla.FLAGS == f"{EMITTER} {LOOPS}"
    assert LOOPS.endswith(f"xla_cpu_small_while_loop_byte_threshold={_xla.LOOP_BYTES}")
    assert _xla.xla_flags({}, MEASURED) == _xla.FLAGS
    assert _xla.xla_flags({"UDESLUNG_XLA_DEFAULTS": "1"}, MEASURED) == _xla.FLAGS
    got = _xla.xla_flags({"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}, MEASURED)
    assert got == f"--xla_force_host_platform_device_count=2 {_xla.FLAGS}"
    # the tests' own backend flag is not the loop threshold's option
    got = _xla.xla_flags({"XLA_FLAGS": "--xla_backend_optimization_level=0"}, MEASURED)
    assert got == f"--xla_backend_optimization_level=0 {_xla.FLAGS}"


@pytest.mark.parametrize("theirs, added", [
    ("--xla_cpu_use_fusion_emitters=true", LOOPS),
    ("--xla_cpu_use_fusion_emitters=false", LOOPS),
    ("--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1024", EMITTER),
    # any backend options of the user's: a second --xla_backend_extra_options would replace them
    ("--xla_backend_extra_options=xla_cpu_copy_insertion_use_region_analysis=true", EMITTER),
    ("--xla_cpu_use_fusion_emitters=true --xla_backend_extra_options=a=1", None),
])
def test_a_users_own_setting_wins(theirs, added):
    want = None if added is None else f"{theirs} {added}"
    assert _xla.xla_flags({"XLA_FLAGS": theirs}, MEASURED) == want


def _fresh_python(code, **env):
    clean = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "UDESLUNG_XLA_DEFAULTS")}
    return subprocess.run([sys.executable, "-c", code], env={**clean, **env}, capture_output=True,
                          text=True, timeout=120)


def test_configure_sets_the_flag_and_xla_accepts_it_and_import_alone_does_not():
    code = ("import os, udeslung, jax.numpy as jnp; print(os.environ.get('XLA_FLAGS')); "
            "udeslung.configure(); "
            "print(float(jnp.sin(jnp.arange(3.0)).sum())); print(os.environ.get('XLA_FLAGS')); "
            "print(jnp.zeros(1).dtype)")
    run = _fresh_python(code)
    assert run.returncode == 0, run.stderr[-2000:]
    before, value, flags, dtype = run.stdout.split("\n")[:4]
    assert before == "None" and dtype == "float64"  # import: float64, no XLA flags
    assert float(value) == pytest.approx(0.8414709848078965 + 0.9092974268256817, rel=1e-15)
    if _xla._jaxlib_minor() in _xla.MEASURED_JAXLIB:
        assert flags == _xla.FLAGS
    else:
        assert flags == "None"
    off = _fresh_python("import os, udeslung; udeslung.configure(); print(os.environ.get('XLA_FLAGS'))",
                        UDESLUNG_XLA_DEFAULTS="off")
    assert off.returncode == 0 and off.stdout.strip() == "None"


def test_configure_after_the_backend_started_warns_and_changes_nothing():
    code = ("import os, warnings, udeslung, jax.numpy as jnp; jnp.zeros(1).block_until_ready(); "
            "warnings.simplefilter('error'); "
            "\ntry:\n    udeslung.configure()\nexcept UserWarning as e:"
            "\n    print('warned', 'started' in str(e))"
            "\nprint(os.environ.get('XLA_FLAGS'))")
    run = _fresh_python(code)
    assert run.returncode == 0, run.stderr[-2000:]
    if _xla._jaxlib_minor() in _xla.MEASURED_JAXLIB:
        assert run.stdout.split("\n")[:2] == ["warned True", "None"]


# a loop over 300 float64 (2.4 kB of state): over XLA's 1 kB threshold, under udeslung's
_LOOP = ("import udeslung, jax, jax.numpy as jnp; udeslung.configure(); "
         "f = jax.jit(lambda x: jax.lax.fori_loop(0, 10, lambda i, c: jnp.sin(c) + jnp.sum(c), x)); "
         "print('xla_cpu_small_call' in f.lower(jnp.ones(300)).compile().as_text())")


@pytest.mark.skipif(_xla._jaxlib_minor() not in _xla.MEASURED_JAXLIB,
                    reason="udeslung sets no XLA flags on this jaxlib")
def test_xla_compiles_a_small_loop_as_one_kernel_only_with_the_setting():
    # XLA marks a loop it compiles as one function with this attribute; if a jaxlib stops
    # reading the option, this fails rather than the solves silently slowing down
    on = _fresh_python(_LOOP)
    assert on.returncode == 0, on.stderr[-2000:]
    assert on.stdout.strip() == "True"
    off = _fresh_python(_LOOP, UDESLUNG_XLA_DEFAULTS="off")
    assert off.returncode == 0, off.stderr[-2000:]
    assert off.stdout.strip() == "False"
