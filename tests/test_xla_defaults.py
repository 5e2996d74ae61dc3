import os
import subprocess
import sys

import pytest

from udeslung import _xla

MEASURED = _xla.MEASURED_JAXLIB[0]


@pytest.mark.parametrize("off", ["0", "off", "OFF", "false", "no", " no "])
def test_the_opt_out_leaves_xla_flags_alone(off):
    assert _xla.cpu_emitter_flag({"UDESLUNG_XLA_DEFAULTS": off}, MEASURED) is None


@pytest.mark.parametrize("jaxlib", [None, (0, 4), (0, 9), (0, 11), (1, 0)])
def test_only_measured_jaxlib_versions_get_the_flag(jaxlib):
    # an unknown flag in XLA_FLAGS aborts the process, so unmeasured versions get nothing
    assert _xla.cpu_emitter_flag({}, jaxlib) is None


def test_the_flag_is_appended_to_the_users_flags():
    assert _xla.cpu_emitter_flag({}, MEASURED) == _xla.FLAG
    assert _xla.cpu_emitter_flag({"UDESLUNG_XLA_DEFAULTS": "1"}, MEASURED) == _xla.FLAG
    got = _xla.cpu_emitter_flag({"XLA_FLAGS": "--xla_force_host_platform_device_count=2"}, MEASURED)
    assert got == f"--xla_force_host_platform_device_count=2 {_xla.FLAG}"


@pytest.mark.parametrize("theirs", ["--xla_cpu_use_fusion_emitters=true",
                                    "--xla_cpu_use_fusion_emitters=false"])
def test_a_users_own_setting_wins(theirs):
    assert _xla.cpu_emitter_flag({"XLA_FLAGS": theirs}, MEASURED) is None


def _fresh_python(code, **env):
    clean = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "UDESLUNG_XLA_DEFAULTS")}
    return subprocess.run([sys.executable, "-c", code], env={**clean, **env}, capture_output=True,
                          text=True, timeout=120)


def test_importing_udeslung_sets_the_flag_and_xla_accepts_it():
    code = ("import os, udeslung, jax.numpy as jnp; "
            "print(float(jnp.sin(jnp.arange(3.0)).sum())); print(os.environ.get('XLA_FLAGS'))")
    run = _fresh_python(code)
    assert run.returncode == 0, run.stderr[-2000:]
    value, flags = run.stdout.split("\n")[:2]
    assert float(value) == pytest.approx(0.8414709848078965 + 0.9092974268256817, rel=1e-15)
    if _xla._jaxlib_minor() in _xla.MEASURED_JAXLIB:
        assert flags == _xla.FLAG
    else:
        assert flags == "None"
    off = _fresh_python("import os, udeslung; print(os.environ.get('XLA_FLAGS'))",
                        UDESLUNG_XLA_DEFAULTS="off")
    assert off.returncode == 0 and off.stdout.strip() == "None"
