"""Input interpolation: the not-a-knot spline used for recorded thrusts, moments and
controller references (`udeslung.system.inputs.spline_coefficients`), checked against exact
polynomials, its convergence order, and scipy's CubicSpline; the host-side
backward-Hermite coefficients (`hermite_coefficients`) against diffrax's."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from udeslung.system.inputs import SampledInputs, cubic_evaluate, hermite_coefficients, spline_coefficients


def _interp(t, coeffs, tq):
    path = diffrax.CubicInterpolation(jnp.asarray(t), tuple(jnp.asarray(c) for c in coeffs))
    return np.stack([np.asarray(path.evaluate(x)) for x in tq])


def test_spline_reproduces_cubics_exactly_on_a_nonuniform_grid():
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0.0, 2.0, 9))
    poly = lambda x: np.stack([1.0 - 2.0 * x + 0.5 * x**2 + 0.3 * x**3, 4.0 * x**3], axis=-1)
    tq = np.linspace(t[0], t[-1], 101)
    assert np.allclose(_interp(t, spline_coefficients(t, poly(t)), tq), poly(tq), rtol=0, atol=1e-11)


def test_spline_matches_scipy_not_a_knot_and_keeps_trailing_shape():
    t = np.linspace(0.0, 1.0, 12)
    y = np.stack([np.sin(5 * t), np.exp(t)], axis=-1).reshape(12, 1, 2) * np.ones((1, 3, 1))
    tq = np.linspace(0.0, 1.0, 57)
    ours = _interp(t, spline_coefficients(t, y), tq)
    ref = CubicSpline(t, y, bc_type="not-a-knot")(tq)
    assert ours.shape == (57, 3, 2)
    assert np.allclose(ours, ref, rtol=0, atol=1e-12)


def test_spline_error_falls_as_h_to_the_fourth_and_beats_backward_hermite():
    f = lambda x: np.sin(3.0 * x)
    tq = np.linspace(0.0, 2.0, 801)
    errs, herm = [], []
    for k in (21, 41, 81):
        t = np.linspace(0.0, 2.0, k)
        errs.append(np.abs(_interp(t, spline_coefficients(t, f(t)), tq) - f(tq)).max())
        hc = diffrax.backward_hermite_coefficients(jnp.asarray(t), jnp.asarray(f(t)))
        herm.append(np.abs(_interp(t, hc, tq) - f(tq)).max())
    slopes = np.diff(np.log(errs)) / np.log(0.5)
    assert np.all(slopes > 3.7), slopes  # measured 4.4, 4.3 (h = 0.1, 0.05, 0.025 s)
    herm_slopes = np.diff(np.log(herm)) / np.log(0.5)
    assert np.all(herm_slopes < 2.2), herm_slopes  # measured 2.0: O(h²)
    ratios = np.array(errs) / np.array(herm)  # measured 0.029, 0.0056, 0.0012
    assert ratios[0] < 0.05 and np.all(np.diff(ratios) < 0)


def test_spline_rejects_too_few_samples_by_name():
    with pytest.raises(ValueError, match="spline_coefficients: need T >= 4"):
        spline_coefficients(np.arange(3.0), np.zeros((3, 2)))


@pytest.mark.parametrize("knots", [11, 200])
def test_cubic_evaluate_is_diffraxs_cubic_interpolation(knots):
    # The same interval choice (left-continuous at knots, end values held outside)
    # and arithmetic as diffrax.CubicInterpolation.evaluate, on a short grid
    # (compare-all search) and a long one (unrolled binary search), PyTree coeffs.
    rng = np.random.default_rng(knots)
    ts = np.cumsum(rng.uniform(0.05, 0.15, knots))
    ys = {"a": rng.normal(size=(knots, 3)), "b": rng.normal(size=(knots, 2, 4))}
    per_key = {k: spline_coefficients(ts, y) for k, y in ys.items()}
    coeffs = tuple({k: jnp.asarray(c[i]) for k, c in per_key.items()} for i in range(4))
    interp = diffrax.CubicInterpolation(jnp.asarray(ts), coeffs)
    tq = np.concatenate([rng.uniform(ts[0] - 1.0, ts[-1] + 1.0, 64), ts, [ts[0] - 5.0, ts[-1] + 5.0]])
    ours = jax.jit(jax.vmap(lambda t: cubic_evaluate(jnp.asarray(ts), coeffs, t)))(tq)
    ref = jax.vmap(lambda t: interp.evaluate(jnp.clip(t, ts[0], ts[-1])))(tq)
    assert eqx.tree_equal(ours, ref)


def test_cubic_evaluate_keeps_float32():
    ts = jnp.linspace(0.0, 1.0, 6, dtype=jnp.float32)
    raw = spline_coefficients(np.asarray(ts), np.sin(np.asarray(ts)))
    coeffs = tuple(jnp.asarray(c, jnp.float32) for c in raw)
    assert cubic_evaluate(ts, coeffs, jnp.float32(0.3)).dtype == jnp.float32


def test_hermite_coefficients_are_diffraxs_backward_hermite_on_the_host():
    # Same interpolant and arithmetic as diffrax.backward_hermite_coefficients (NaN-free
    # samples), on a non-uniform grid, for a PyTree of leaves of several shapes.
    rng = np.random.default_rng(3)
    ts = np.cumsum(rng.uniform(0.05, 0.15, 40))
    ys = {"a": rng.normal(size=(40,)), "b": rng.normal(size=(40, 2, 3))}
    ours = hermite_coefficients(ts, ys)
    ref = diffrax.backward_hermite_coefficients(jnp.asarray(ts), jax.tree_util.tree_map(jnp.asarray, ys))
    for o, r in zip(jax.tree_util.tree_leaves(ours), jax.tree_util.tree_leaves(ref), strict=True):
        assert o.shape == r.shape
        np.testing.assert_allclose(o, np.asarray(r), rtol=1e-13, atol=1e-13)
    # C¹: value and slope continuous at the inner knots
    d, c, b, a = (x["b"] for x in ours)
    h = np.diff(ts)[:, None, None]
    np.testing.assert_allclose((a + h * (b + h * (c + h * d)))[:-1], a[1:], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose((b + h * (2 * c + 3 * h * d))[:-1], b[1:], rtol=1e-9, atol=1e-9)


def test_hermite_coefficients_refuse_bad_samples():
    with pytest.raises(ValueError, match="hermite_coefficients.ts"):
        hermite_coefficients(np.array([0.0, 0.2, 0.1]), np.zeros(3))
    with pytest.raises(ValueError, match="hermite_coefficients.ys"):
        hermite_coefficients(np.arange(3.0), np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ValueError, match="hermite_coefficients.ys"):
        hermite_coefficients(np.arange(3.0), np.zeros((4, 2)))


def test_sampled_inputs_host_and_traced_coefficients_agree():
    rng = np.random.default_rng(4)
    ts = np.linspace(0.0, 1.0, 21)
    thrust, moment = rng.uniform(5.0, 10.0, (21, 3)), rng.normal(size=(21, 3, 3))
    host = SampledInputs(ts, thrust, moment)
    traced = eqx.filter_jit(lambda th, mo: SampledInputs(ts, th, mo))(thrust, moment)
    tq = jnp.linspace(-0.1, 1.1, 37)
    f = lambda u: jax.vmap(lambda t: u(t, None, None))(tq)
    for x, y in zip(f(host), f(traced), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-12, atol=1e-12)
