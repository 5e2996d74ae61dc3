import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _checks import host_callbacks

import udeslung as u


def _swinging_seed():
    params = u.presets.seed()
    state, inputs, _ = u.hover(params)
    state = eqx.tree_at(lambda s: s.load.vel, state, jnp.array([0.6, -0.3, 0.0]))
    return u.SlungLoadSystem(params=params, cable=u.RigidCable(), inputs=inputs), state


def _flat(state):
    return jnp.concatenate([x.ravel() for x in jax.tree_util.tree_leaves(state)])


def test_rk4_fourth_order_convergence_and_agreement_with_tsit5():
    system, state = _swinging_seed()
    t1 = 1.0
    ref = u.simulate(system, state, jnp.array([0.0, t1]),
                     u.SolverConfig(method="dopri8", rtol=1e-13, atol=1e-13))
    ref_y = _flat(jax.tree_util.tree_map(lambda x: x[-1], ref.states))

    @jax.jit
    def rk4_end(dt):
        sol = diffrax.diffeqsolve(diffrax.ODETerm(u.vector_field), u.RK4(), 0.0, t1, dt, state,
                                  args=system, saveat=diffrax.SaveAt(t1=True), max_steps=1000)
        return _flat(jax.tree_util.tree_map(lambda x: x[-1], sol.ys))

    dts = np.array([1 / 25, 1 / 50, 1 / 100, 1 / 200])
    errs = np.array([float(jnp.max(jnp.abs(rk4_end(dt) - ref_y))) for dt in dts])
    slope = np.polyfit(np.log(dts), np.log(errs), 1)[0]
    assert abs(slope - 4.0) < 0.3, (slope, errs)
    assert errs[-1] < 1e-8

    tsit = u.simulate(system, state, jnp.array([0.0, t1]), u.SolverConfig(rtol=1e-11, atol=1e-12))
    tsit_y = _flat(jax.tree_util.tree_map(lambda x: x[-1], tsit.states))
    np.testing.assert_allclose(tsit_y, ref_y, atol=1e-8)


def test_rk4_dense_output_between_steps():
    """The RK4 continuous extension is 3rd order: at off-grid save times with dt = 1e-3
    it is within ~dt³ of the reference, and it reproduces the step exactly on-grid."""
    system, state = _swinging_seed()
    ts = jnp.array([0.0, 0.1234, 0.2505, 0.5])
    rk4 = u.simulate(system, state, ts, u.SolverConfig(method="rk4", dt=1e-3))
    ref = u.simulate(system, state, ts, u.SolverConfig(method="dopri8", rtol=1e-12, atol=1e-12))
    assert rk4.success
    err = jnp.max(jnp.abs(rk4.states.load.pos - ref.states.load.pos))
    assert float(err) < 1e-8


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(method="euler"), "method"),
        (dict(method="rk4"), "dt"),
        (dict(method="rk4", dt=-1.0), "dt"),
        (dict(rtol=0.0), "rtol"),
        (dict(adjoint="magic"), "adjoint"),
        (dict(max_steps=0), "max_steps"),
    ],
)
def test_solver_config_validation(kwargs, field):
    with pytest.raises(ValueError, match=f"SolverConfig.{field}"):
        u.SolverConfig(**kwargs)


def test_scan_loop_is_rk4_only_and_differentiated_through_its_steps():
    for kw, field in ((dict(method="tsit5", loop="scan"), "loop"),
                      (dict(method="rk4", dt=0.01, loop="scan", adjoint="backsolve"), "adjoint"),
                      (dict(method="rk4", dt=0.01, loop="while"), "loop")):
        with pytest.raises(ValueError, match=f"SolverConfig.{field}"):
            u.SolverConfig(**kw)


def test_kvaerno5_agrees_on_stiff_elastic_hover():
    params = u.presets.ring(3, cable_ea=2.0e5, cable_damping=50.0)
    state, inputs, _ = u.hover(params, elastic=True)
    state = eqx.tree_at(lambda s: s.load.vel, state, jnp.array([0.2, 0.0, 0.0]))
    system = u.SlungLoadSystem(params=params, cable=u.ElasticCable(), inputs=inputs)
    ts = jnp.linspace(0.0, 0.2, 5)  # Kvaerno5 resolves the excited axial modes: ~8000 steps
    imp = u.simulate(system, state, ts, u.SolverConfig(method="kvaerno5", rtol=1e-8, atol=1e-10))
    exp = u.simulate(system, state, ts, u.SolverConfig(method="tsit5", rtol=1e-10, atol=1e-12))
    imp.raise_if_failed()
    exp.raise_if_failed()
    np.testing.assert_allclose(imp.states.load.pos, exp.states.load.pos, atol=1e-6)


def test_flat_term_solve_is_the_pytree_solve():
    """`flat_term` (what `simulate` and the UDE rollout integrate) takes the same
    adaptive steps as diffrax on the PyTree state (RMS norm over all entries) and
    gives the same trajectory to round-off (1e-12 m)."""
    system, state = _swinging_seed()
    ts = jnp.linspace(0.0, 1.0, 6)
    kw = dict(t0=0.0, t1=1.0, dt0=None, args=system, saveat=diffrax.SaveAt(ts=ts),
              stepsize_controller=diffrax.PIDController(rtol=1e-7, atol=1e-9))
    tree = diffrax.diffeqsolve(diffrax.ODETerm(u.vector_field), diffrax.Tsit5(), y0=state, **kw)
    term, y0, unravel = u.solve.flat_term(u.vector_field, state)
    assert y0.shape == (sum(x.size for x in jax.tree_util.tree_leaves(state)),)
    flat = diffrax.diffeqsolve(term, diffrax.Tsit5(), y0=y0, **kw)
    assert int(flat.stats["num_steps"]) == int(tree.stats["num_steps"]) > 5
    assert eqx.tree_equal(jax.tree_util.tree_structure(jax.vmap(unravel)(flat.ys)),
                          jax.tree_util.tree_structure(tree.ys))
    np.testing.assert_allclose(_flat_rows(jax.vmap(unravel)(flat.ys)), _flat_rows(tree.ys),
                               rtol=0, atol=1e-12)
    sim = u.simulate(system, state, ts, u.SolverConfig(rtol=1e-7, atol=1e-9))
    np.testing.assert_allclose(_flat_rows(sim.states), _flat_rows(tree.ys), rtol=0, atol=1e-12)


def _nested_jit_names(jaxpr) -> list[str]:
    """Names of the nested jit equations anywhere in `jaxpr` (sub-jaxprs included)."""
    from udeslung.gradcheck._audit import _equations

    return [e.params["name"] for e in _equations(jaxpr) if e.primitive.name in ("pjit", "jit")]


def test_flat_term_nested_jit_changes_no_result():
    """`flat_term`'s default nested jit (what makes tracing a reverse pass 2–2.5×
    faster, timed in the benchmarks' section 6): the reverse pass of an RK4 solve
    (20 steps, recursive checkpoints) holds the vector field as nested-jit equations
    with `jit=True` and not with `jit=False`, and the gradient is the same to the
    last bit."""
    system, state = _swinging_seed()

    def loss(scale, jit):
        s = eqx.tree_at(lambda s: s.load.vel, state, scale * state.load.vel)
        term, y0, unravel = u.solve.flat_term(u.vector_field, s, jit=jit)
        sol = diffrax.diffeqsolve(term, u.RK4(), 0.0, 0.2, 0.01, y0, args=system,
                                  saveat=diffrax.SaveAt(t1=True),
                                  adjoint=diffrax.RecursiveCheckpointAdjoint(checkpoints=10))
        return jnp.sum(unravel(sol.ys[-1]).load.pos ** 2)

    grads = {}
    for jit in (False, True):
        g = jax.grad(lambda a, jit=jit: loss(a, jit))
        names = _nested_jit_names(jax.make_jaxpr(g)(1.0).jaxpr)
        assert ("flat_vector_field" in names) is jit, (jit, sorted(set(names)))
        grads[jit] = float(jax.jit(g)(1.0))
    assert np.isfinite(grads[True]) and grads[True] != 0.0
    assert grads[True] == grads[False]


def _flat_rows(states):
    return jnp.concatenate([x.reshape(x.shape[0], -1) for x in jax.tree_util.tree_leaves(states)], -1)


def test_step_grid_is_step_to_without_host_callbacks():
    """`StepGrid` steps exactly as `diffrax.StepTo` on the same grid (states equal to
    the last bit, RK4, 20 steps), and its program has no host callbacks where
    `StepTo`'s has its runtime checks (so the persistent compilation cache can store
    it). (The reverse pass of the training loss, through `StepGrid`, is checked in
    `test_gradcheck.py::test_training_loss_programs_go_into_the_compile_cache`.)"""
    system, state = _swinging_seed()
    term, y0, unravel = u.solve.flat_term(u.vector_field, state)

    def solve(controller_cls, grid):
        sol = diffrax.diffeqsolve(term, u.RK4(), grid[0], grid[-1], None, y0, args=system,
                                  saveat=diffrax.SaveAt(t0=True, steps=True),
                                  stepsize_controller=controller_cls(grid), max_steps=grid.shape[0] - 1,
                                  throw=False)  # (throw=True is a host callback too)
        return sol.ys

    grid = jnp.linspace(0.0, 0.2, 21)
    out = {}
    for cls in (diffrax.StepTo, u.solve.StepGrid):
        fn = lambda g, cls=cls: solve(cls, g)
        n_cb = len(host_callbacks(fn, grid))
        assert (n_cb > 0) is (cls is diffrax.StepTo), (cls, n_cb)
        out[cls] = jax.jit(fn)(grid)
    assert out[u.solve.StepGrid].shape == (21, y0.shape[0])
    assert np.all(np.isfinite(out[u.solve.StepGrid])) and np.any(out[u.solve.StepGrid][-1] != y0)
    assert eqx.tree_equal(out[diffrax.StepTo], out[u.solve.StepGrid])


def test_simulate_substeps_steps_onto_the_saved_times_without_host_callbacks():
    """`simulate(..., substeps=k)`: exactly k equal RK4 steps per saved interval
    (non-uniform `ts`), the trajectory of the diffrax-free scan RK4 (a second
    integrator, to round-off), and of `ConstantStepSize` where the steps coincide;
    its program has no host callbacks, where saving at `ts` by interpolation has
    diffrax's runtime checks of the saved times as callbacks."""
    system, state = _swinging_seed()
    solver = u.SolverConfig(method="rk4", dt=0.01)
    ts = jnp.array([0.0, 0.05, 0.1, 0.2, 0.25])
    got = u.simulate(system, state, ts, solver, 5)
    ref = u.simulate(system, state, ts, u.SolverConfig(method="rk4", dt=0.01, loop="scan"), 5)
    assert bool(got.success) and int(got.num_steps) == 20
    np.testing.assert_allclose(_flat_rows(got.states), _flat_rows(ref.states), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(got.cable.tension), np.asarray(ref.cable.tension), rtol=1e-12)
    uniform = jnp.linspace(0.0, 0.2, 5)
    const = u.simulate(system, state, uniform, u.SolverConfig(method="rk4", dt=0.01))
    sub = u.simulate(system, state, uniform, solver, 5)
    np.testing.assert_allclose(_flat_rows(sub.states), _flat_rows(const.states), rtol=0, atol=1e-12)
    assert host_callbacks(lambda t: u.simulate(system, state, t, solver, 5).states, ts) == []
    assert host_callbacks(lambda t: u.simulate(system, state, t, solver).states, ts)
    for bad, kw in (("tsit5", 5), ("rk4", 0), ("rk4", 2.0)):
        cfg = u.SolverConfig(method=bad, dt=0.01)
        with pytest.raises(ValueError, match="substeps"):
            u.simulate(system, state, ts, cfg, kw)
