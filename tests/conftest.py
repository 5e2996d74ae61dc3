import collections
import json
import os
import pathlib

# Tests compile far more than they run: at XLA:CPU's backend optimisation level 0 the
# suite's programs compile in about half the time. Set before JAX starts its backend,
# so that it holds here and in the commands the tests run as child processes; a user's
# own setting wins (CI also runs the numerical tests at XLA's default level, `.ci/run`:
# no verdict may depend on it). Only the tests use it: the library, the CLI and the
# benchmarks keep XLA's default.
TEST_XLA_FLAG = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAG}".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

import udeslung  # noqa: E402

udeslung.configure()  # float64 and the XLA:CPU settings, as the CLI has them
jax.config.update("jax_numpy_rank_promotion", "raise")

# The longest files start first, so that the workers finish together: `--dist loadfile`
# hands out whole files in collection order (`--no-loadscope-reorder`; xdist's own
# reorder sorts files by their number of tests, which puts a few long tests last and
# leaves a worker idle). The seconds per file are the ones pytest measured in a run of
# `pytest --record-durations`, which rewrites `durations.json`; files it does not list
# follow in their order.
DURATIONS = pathlib.Path(__file__).with_name("durations.json")


def pytest_addoption(parser):
    parser.addoption("--record-durations", action="store_true",
                     help=f"write {DURATIONS.name}: the seconds each test file took in this run "
                          "(the suite starts the longest files first)")


def pytest_collection_modifyitems(items):
    seconds = json.loads(DURATIONS.read_text()) if DURATIONS.exists() else {}
    items.sort(key=lambda item: -seconds.get(pathlib.Path(str(item.path)).name, 0.0))


_measured: dict[str, float] = collections.defaultdict(float)


def pytest_runtest_logreport(report):
    _measured[pathlib.Path(report.nodeid.split("::")[0]).name] += report.duration


def pytest_sessionfinish(session):
    if session.config.getoption("record_durations") and not hasattr(session.config, "workerinput"):
        ordered = dict(sorted(((k, round(v, 1)) for k, v in _measured.items()), key=lambda kv: -kv[1]))
        DURATIONS.write_text(json.dumps(ordered, indent=1) + "\n")


@pytest.fixture
def getkey():
    keys = iter(jax.random.split(jax.random.PRNGKey(0), 1000))
    return lambda: next(keys)
