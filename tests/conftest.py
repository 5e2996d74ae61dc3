import os
import pathlib

# Tests compile far more than they run: at XLA:CPU's backend optimisation level 0 the
# suite's programs compile in about half the time (a short `udeslung simulate`: 8 s
# of compile against 18 s). Set before JAX starts its backend, so that it holds here
# and in the commands the tests run as child processes; a user's own setting wins.
# Only the tests use it: the library, the CLI and the benchmarks keep XLA's default.
TEST_XLA_FLAG = "--xla_backend_optimization_level=0"
if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAG}".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

import udeslung  # noqa: E402

udeslung.configure()  # float64 and the XLA:CPU settings, as the CLI has them
jax.config.update("jax_numpy_rank_promotion", "raise")

# The longest files (their wall seconds under the suite's two workers on the 2-core VM,
# with the flag above) start first, so that the workers finish together: `--dist
# loadfile` hands out whole files in collection order (`--no-loadscope-reorder`; xdist's
# own reorder sorts files by their number of tests, which put the few longest tests
# last and left one worker idle for 4 minutes). Unlisted files follow in their order.
LONGEST = {
    "test_bench.py": 168, "test_ude_training.py": 110, "test_gradcheck.py": 104,
    "test_reproduce.py": 87, "test_tutorial.py": 75, "test_solvers.py": 57,
    "test_reproduce_runner.py": 51, "test_dynamics.py": 51, "test_ude_chain.py": 47,
    "test_flatness.py": 36, "test_control.py": 33, "test_plots.py": 30, "test_chain.py": 29,
    "test_bad_input.py": 29, "test_sweep.py": 26, "test_ude_closed_loop.py": 21,
}


def pytest_collection_modifyitems(items):
    items.sort(key=lambda item: -LONGEST.get(pathlib.Path(str(item.path)).name, 0))


@pytest.fixture
def getkey():
    keys = iter(jax.random.split(jax.random.PRNGKey(0), 1000))
    return lambda: next(keys)
