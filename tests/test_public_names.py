"""What each public module exports (`__all__`), and the command line's small promises
(`--version`, negative values)."""

import importlib
import importlib.metadata
import pkgutil
import types

import pytest

import udeslung
from udeslung.cli import main

PUBLIC = sorted(m.name for m in pkgutil.walk_packages(udeslung.__path__, "udeslung.")
                if not any(part.startswith("_") for part in m.name.split(".")[1:])
                and not m.name.startswith("udeslung.cli"))


@pytest.mark.parametrize("name", PUBLIC)
def test_every_public_module_says_what_it_exports(name):
    mod = importlib.import_module(name)
    assert isinstance(getattr(mod, "__all__", None), list | tuple), f"{name} has no __all__"
    assert len(set(mod.__all__)) == len(mod.__all__)
    for n in mod.__all__:
        value = getattr(mod, n)  # every name is there
        if isinstance(value, types.ModuleType):  # only udeslung's own modules are re-exported
            assert value.__name__.startswith("udeslung."), (name, n)
    namespace = {}
    exec(f"from {name} import *", namespace)
    assert not {"np", "jnp", "eqx", "jax", "math", "os", "dataclasses"} & set(namespace), name


def test_the_top_level_names_the_new_layers():
    assert {"distributed", "ClusterError", "load_dataset", "ConfigError"} <= set(udeslung.__all__)


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"udeslung {importlib.metadata.version('udeslung')}"


def test_a_negative_range_end_is_a_value_with_its_own_message(capsys, tmp_path):
    rc = main(["--quiet", "sweep", "--cable-mass", "-0.1:0.3:4", "--out", str(tmp_path / "s")])
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and "--cable-mass: masses must be finite and >= 0 kg, got '-0.1:0.3:4'" in line
    with pytest.raises(SystemExit):  # a negative number is still checked where it is given
        main(["--quiet", "sweep", "--cable-mass", "0:0.3:4", "--radius", "-1", "--out", str(tmp_path / "s")])
    assert "--radius: must be a finite number > 0, got -1.0" in capsys.readouterr().err
