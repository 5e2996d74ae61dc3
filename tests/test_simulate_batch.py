"""`simulate_batch`: each member's solution is `simulate`'s, in chunks or all at once,
with a remainder chunk, for a fixed and an adaptive solver; it differentiates; a bad
chunk is one clear error."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u

B = 5


@pytest.fixture(scope="module")
def case():
    params = u.presets.seed()
    s0, inputs, _ = u.hover(params, elastic=True)
    system = u.SlungLoadSystem(params=params, cable=u.ElasticCable(), inputs=inputs)
    d = jnp.asarray(np.random.default_rng(0).uniform(-0.02, 0.02, (B, 3)))
    states = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (B, *x.shape)), s0)
    states = eqx.tree_at(lambda s: (s.drones.pos, s.load.pos), states,
                         (states.drones.pos + d[:, None, :], states.load.pos + d))
    return system, states, jnp.linspace(0.0, 0.3, 7)


SOLVERS = [u.SolverConfig(method="rk4", dt=0.01), u.SolverConfig(rtol=1e-8, atol=1e-10)]


@pytest.mark.parametrize("solver", SOLVERS, ids=["rk4", "tsit5"])
def test_each_member_is_what_simulate_gives_it(case, solver):
    system, states, ts = case
    member = lambda sol, k: jax.tree_util.tree_map(lambda x: np.asarray(x[k]), sol)
    ones = [u.simulate(system, jax.tree_util.tree_map(lambda x, k=k: x[k], states), ts, solver)
            for k in range(B)]
    for chunk in (2, None, "auto"):  # two chunks of two and a remainder of one; all at once; the default
        sol = u.simulate_batch(system, states, ts, solver, chunk=chunk)
        assert sol.states.load.pos.shape == (B, 7, 3) and np.asarray(sol.success).all()
        for k, one in enumerate(ones):
            got, want = member(sol, k), jax.tree_util.tree_map(np.asarray, one)
            for path, a, b in zip(jax.tree_util.tree_leaves_with_path(got), jax.tree_util.tree_leaves(got),
                                  jax.tree_util.tree_leaves(want), strict=True):
                if a.dtype.kind == "f":
                    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12, err_msg=f"{chunk} {k} {path[0]}")
    assert not np.allclose(np.asarray(ones[0].states.load.pos), np.asarray(ones[1].states.load.pos))


def test_it_differentiates_as_the_members_do(case):
    system, states, ts = case
    solver = u.SolverConfig(method="rk4", dt=0.01)

    def loss(mass, chunk):
        s = eqx.tree_at(lambda q: q.params.load_mass, system, mass)
        if chunk == "vmap":  # the members' own solves, side by side
            pos = jax.vmap(lambda s0: u.simulate(s, s0, ts, solver).states.load.pos)(states)
        else:
            pos = u.simulate_batch(s, states, ts, solver, chunk=chunk).states.load.pos
        return jnp.sum(pos[:, :, 2] ** 2)

    m = jnp.asarray(system.params.load_mass)
    want = jax.grad(loss)(m, "vmap")
    assert float(want) != 0.0
    assert float(jax.grad(loss)(m, 2)) == pytest.approx(float(want), rel=1e-10)  # in chunks


@pytest.mark.parametrize("chunk", [0, -1, 2.5, True, "all"])
def test_a_bad_chunk_is_one_clear_error(case, chunk):
    system, states, ts = case
    with pytest.raises(u.ConfigError, match=r"simulate_batch.chunk: expected an integer >= 1, 'auto' or Non"):
        u.simulate_batch(system, states, ts, chunk=chunk)
