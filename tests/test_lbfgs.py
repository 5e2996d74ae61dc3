"""The host-side L-BFGS of `udeslung.ude.lbfgs` on problems with known minima."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from udeslung.ude.lbfgs import Evaluation, LineSearchSettings, lbfgs_optimizer, lbfgs_step, strong_state

_rosen = jax.jit(jax.value_and_grad(
    lambda p: jnp.sum(100.0 * (p["x"][1:] - p["x"][:-1] ** 2) ** 2 + (1.0 - p["x"][:-1]) ** 2)))


def _evaluate(p):
    v, g = _rosen(p)
    return Evaluation(value=float(v), grads=g, aux=None, finite=math.isfinite(float(v)))


def test_rosenbrock_converges_with_wolfe_steps():
    """5-D Rosenbrock from (−1.2, 1, …): at the minimum (1, …, 1) to 1e-6 within 100
    iterations; every accepted step satisfies the weak-Wolfe conditions and lowers
    the loss."""
    opt = lbfgs_optimizer()
    p = {"x": jnp.array([-1.2, 1.0, -1.2, 1.0, -1.2])}
    cur = _evaluate(p)
    state = strong_state(opt.init(p))
    for _ in range(100):
        before = cur.value
        p, cur, state, info = lbfgs_step(_evaluate, p, cur, state, opt)
        assert cur.value <= before
        if info.step > 0:
            assert info.wolfe or info.reset
        if cur.value < 1e-16:
            break
    np.testing.assert_allclose(np.asarray(p["x"]), 1.0, atol=1e-6)


def test_trial_points_compile_once_for_every_step_length(caplog):
    """The line search's trial points `params − t d` compile one program whatever the
    step lengths t tried (t is passed as an array, not as a static Python float): 30
    Rosenbrock iterations, which try several step lengths, compile `_along` at most
    once."""
    import logging

    opt = lbfgs_optimizer()
    p = {"x": jnp.array([-1.2, 1.0, -1.2, 1.0, -1.2])}
    cur, state = _evaluate(p), strong_state(opt.init(p))
    caplog.set_level(logging.WARNING, logger="jax")
    jax.config.update("jax_log_compiles", True)
    try:
        steps = set()
        for _ in range(30):
            p, cur, state, info = lbfgs_step(_evaluate, p, cur, state, opt)
            steps.add(info.step)
    finally:
        jax.config.update("jax_log_compiles", False)
    assert len(steps) >= 3, steps  # several step lengths were accepted (more were tried)
    along = [r for r in caplog.records if r.getMessage().startswith("Compiling jit(_along)")]
    assert len(along) <= 1, [r.getMessage() for r in along]


def test_non_finite_trial_points_are_backtracked():
    """A loss that is NaN beyond x = 0.5 (as a diverging solve): the search never
    accepts a NaN point and still moves towards the minimum at 0.4."""
    vg = jax.jit(jax.value_and_grad(lambda p: jnp.where(p["x"][0] > 0.5, jnp.nan, (p["x"][0] - 0.4) ** 2)))

    def evaluate(p):
        v, g = vg(p)
        return Evaluation(value=float(v), grads=g, aux=None, finite=math.isfinite(float(v)))

    opt = lbfgs_optimizer()
    p = {"x": jnp.array([-3.0])}
    cur, state = evaluate(p), strong_state(opt.init(p))
    for _ in range(30):
        p, cur, state, _ = lbfgs_step(evaluate, p, cur, state, opt)
        assert cur.finite
    assert abs(float(p["x"][0]) - 0.4) < 1e-6


def test_no_decrease_keeps_the_parameters():
    """When no trial point lowers the loss (an evaluator whose loss is higher
    everywhere but at the start, as at round-off), the parameters stay put, the
    memory is cleared, and the search stops at `max_evaluations`."""
    opt = lbfgs_optimizer()
    p = {"x": jnp.zeros(3)}
    g = {"x": jnp.array([1.0, -2.0, 0.5])}
    calls = []

    def evaluate(q):
        calls.append(q)
        return Evaluation(value=2.0, grads=g, aux=None, finite=True)

    cur = Evaluation(value=1.0, grads=g, aux=None, finite=True)
    p2, cur2, state, info = lbfgs_step(evaluate, p, cur, strong_state(opt.init(p)), opt,
                                       LineSearchSettings(max_evaluations=5))
    assert (info.step, info.evaluations, info.reset, len(calls)) == (0.0, 5, True, 5)
    assert cur2 is cur and int(state.count) == 0
    np.testing.assert_array_equal(np.asarray(p2["x"]), np.asarray(p["x"]))


def test_settings_are_validated():
    with pytest.raises(ValueError, match="c1, c2"):
        LineSearchSettings(c1=0.9, c2=0.1)
    with pytest.raises(ValueError, match="max_evaluations"):
        LineSearchSettings(max_evaluations=0)
