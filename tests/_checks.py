"""Shared test checks: a reverse-mode gradient against central differences, the host
callbacks in a program, a command that refuses and leaves every file as it was, and a
constant hover record."""

import hashlib
import os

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


def file_digests(folder) -> dict:
    """SHA-256 of every file under `folder` (path relative to it → hex)."""
    out = {}
    for root, _, names in os.walk(folder):
        for name in names:
            path = os.path.join(root, name)
            with open(path, "rb") as f:
                out[os.path.relpath(path, folder)] = hashlib.sha256(f.read()).hexdigest()
    return out


def cli_refused(capsys, argv, folder, *words, status: int = 2) -> str:
    """The one stderr line of `udeslung argv`, which must exit with `status`, contain
    every one of `words` and leave every file under `folder` byte-identical (none added)."""
    from udeslung.cli import main

    before = file_digests(folder)
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and "internal error" not in err, err
    for w in words:
        assert w in lines[0], (w, lines[0])
    assert file_digests(folder) == before
    return lines[0]


def hover_dataset(path, samples: int = 3, generator: str = "test"):
    """Write a constant hover record of the seed preset, built from the equilibrium (no
    solver), to `path`."""
    import numpy as np

    import udeslung as u
    from udeslung.data.dataset import Dataset, make_meta, save_dataset

    params = u.presets.seed()
    state, inputs, tension = u.hover(params)
    rep = lambda x: np.repeat(np.asarray(x, float)[None], samples, axis=0)
    on_drone = -tension[:, None] * np.array([0.0, 0.0, 1.0])
    save_dataset(path, Dataset(
        t=np.linspace(0.0, 0.2, samples),
        **{f"drone_{k}": rep(getattr(state.drones, k)) for k in ("pos", "vel", "quat", "omega")},
        **{f"load_{k}": rep(getattr(state.load, k)) for k in ("pos", "vel", "quat", "omega")},
        thrust=rep(inputs.thrust), moment=rep(inputs.moment),
        tension_drone=rep(on_drone), tension_load=rep(-on_drone),
        meta=make_meta(params, generator),
    ))


TINY_TRAIN_CONFIG = """seed = 1
[data]
train = ["{data}"]
[model]
width = 6
[training]
mode = "direct"
iterations = {iterations}
checkpoint_every = 1
validation = 0.0
horizons = [0.1]
[optimizer]
learning_rate = 0.01
[solver]
method = "rk4"
dt = 0.025
"""
"""A 6-wide network trained directly (`{data}`: the record, `{iterations}`), a checkpoint
every iteration: the smallest training the command-line tests run."""
