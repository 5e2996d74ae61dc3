"""Shared test checks: a reverse-mode gradient against central differences and the
host callbacks in a program."""

import equinox as eqx
import jax
import jax.numpy as jnp


def assert_matches_central_differences(loss, params, args, keys, *, h=1e-6, rtol=1e-6, min_norm=1e-8):
    """`eqx.filter_grad(loss)(params, *args)` projected on one random direction per
    key in `keys` equals the central difference `(L(p + h v) − L(p − h v)) / 2h` to
    relative `rtol` (float64). Also checks the gradient is not trivially zero."""
    value = eqx.filter_jit(loss)
    grad = eqx.filter_jit(eqx.filter_grad(loss))(params, *args)
    flat_g, _ = jax.flatten_util.ravel_pytree(grad)
    flat_p, unravel = jax.flatten_util.ravel_pytree(params)
    assert float(jnp.linalg.norm(flat_g)) > min_norm
    for key in keys:
        v = jax.random.normal(key, flat_p.shape)
        lp, lm = value(unravel(flat_p + h * v), *args), value(unravel(flat_p - h * v), *args)
        ad = float(flat_g @ v)
        assert abs(float((lp - lm) / (2 * h)) - ad) <= rtol * abs(ad), (float((lp - lm) / (2 * h)), ad)


def host_callbacks(fn, *args) -> list[str]:
    """Names of the host-callback primitives (`pure_callback`, `io_callback`, …) in
    the jaxpr of `fn(*args)`, sub-jaxprs included. JAX's persistent compilation
    cache does not store a program that has any."""
    from udeslung.gradcheck._audit import _equations

    return [e.primitive.name for e in _equations(jax.make_jaxpr(fn)(*args).jaxpr)
            if "callback" in e.primitive.name]
