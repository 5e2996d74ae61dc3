import json

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung import gradcheck as gc
from udeslung.gradcheck._fd import _batched_eval

# ---------------------------------------------------------------- analytic


def _loss(th):
    return jnp.sum(jnp.sin(th["a"]) ** 2) + jnp.sum(jnp.exp(th["b"]) * th["c"])


def _grad(th):
    a, b, c = (np.asarray(th[k], dtype=np.float64) for k in "abc")
    return np.concatenate([np.sin(2 * a), (np.exp(b) * c).ravel(), np.exp(b).ravel()])


THETA = {"a": jnp.linspace(0.1, 1.0, 4), "b": jnp.array([[0.3, -0.2], [0.5, 0.7]]),
         "c": jnp.array([[1.0, 2.0], [-0.5, 0.25]])}


@pytest.fixture(scope="module")
def analytic_report():
    methods = [gc.ADMethod("rev", _loss), gc.ADMethod("fwd", _loss, "forward")]
    return gc.check_gradients(THETA, methods=methods, fd_loss=_loss, reference_loss=_loss, repeats=1)


def test_flat_params_roundtrip_keeps_dtype():
    flat = gc.FlatParams(THETA)
    assert flat.size == 12
    for dt in (jnp.float64, jnp.float32):
        back = flat.unravel(flat.x0.astype(dt))
        for k in THETA:
            assert back[k].dtype == dt and back[k].shape == THETA[k].shape
            np.testing.assert_allclose(back[k], THETA[k], rtol=1e-6)
    with pytest.raises(ValueError, match="theta"):
        gc.FlatParams({"n": jnp.arange(3)})


def test_cast_floating_rebuilds_params_in_float32():
    p = gc.cast_floating(u.get_preset("seed"), jnp.float32)
    assert p.drone_mass.dtype == jnp.float32 and p.attach.dtype == jnp.float32


def test_compare_measures():
    r = np.array([1.0, -2.0, 3.0])
    assert gc.compare(r, r) == {"rel_l2": 0.0, "cosine": pytest.approx(1.0, abs=1e-15), "worst": 0.0}
    m = gc.compare(np.array([1.0, -2.0, 3.3]), r)
    assert m["rel_l2"] == pytest.approx(0.3 / np.sqrt(14), rel=1e-12)
    assert m["worst"] == pytest.approx(0.1, rel=1e-12)
    assert gc.compare(-r, r)["cosine"] == pytest.approx(-1.0, abs=1e-15)
    assert gc.compare(np.array([np.nan, 0, 0]), r)["rel_l2"] != gc.compare(r, r)["rel_l2"]


def test_fd_orders_of_accuracy():
    flat = gc.FlatParams(THETA)
    f = gc.flat_loss(_loss, flat)
    exact = _grad(THETA)
    for scheme, order in (("forward", 1), ("central", 2), ("five_point", 4)):
        e1 = np.linalg.norm(gc.fd_gradient(f, flat.x0, 2e-2, scheme) - exact)
        e2 = np.linalg.norm(gc.fd_gradient(f, flat.x0, 1e-2, scheme) - exact)
        assert np.log2(e1 / e2) == pytest.approx(order, abs=0.15), scheme


def test_richardson_matches_exact():
    flat = gc.FlatParams(THETA)
    g, err = gc.richardson_gradient(gc.flat_loss(_loss, flat), flat.x0, 1e-1, 5)
    exact = _grad(THETA)
    assert np.linalg.norm(g - exact) / np.linalg.norm(exact) < 1e-11
    assert np.all(err < 1e-8)


@pytest.mark.parametrize("levels", [2, 3])
def test_richardson_order_on_sin(levels):
    """Extrapolating central differences of Σ sin x over `levels` halvings removes
    h², …, h^(2(levels-1)): the error falls as h0^(2·levels)."""
    x = jnp.array([0.3, 1.1, 2.0])
    f = lambda v: jnp.sum(jnp.sin(v))
    errs = []
    for h0 in (0.4, 0.2):
        g, est = gc.richardson_gradient(f, x, h0, levels)
        err = np.abs(g - np.cos(np.asarray(x)))
        assert np.all(est >= err)  # the estimate (last two diagonal entries) bounds the error
        errs.append(np.linalg.norm(err))
    assert np.log2(errs[0] / errs[1]) == pytest.approx(2 * levels, abs=0.2)


def test_analytic_report(analytic_report):
    r = analytic_report
    assert r["n_params"] == 12
    rich = r["reference"]["richardson"]
    assert rich["rel_l2"] < 1e-11
    # the starting step is chosen by the tableau's own error estimate, not by the reference
    assert rich["error_estimate_rel"] == min(t["error_estimate_rel"] for t in rich["tried"])
    assert [t["h0"] for t in rich["tried"]] == [1e-2, 1e-3, 1e-4]
    rows = {(m["name"], m["dtype"]): m for m in r["methods"]}
    assert rows[("rev", "float64")]["rel_l2"] == 0.0
    assert rows[("fwd", "float64")]["rel_l2"] < 1e-15
    assert 1e-9 < rows[("rev", "float32")]["rel_l2"] < 1e-6  # float32 round-off
    sw = r["fd_sweep"]
    assert sw["float64"]["central"]["best_rel_l2"] < 1e-9
    assert sw["float64"]["five_point"]["best_rel_l2"] < 1e-11
    assert sw["float32"]["central"]["best_rel_l2"] > 1e-6
    # steps below float32 resolution of x (|x| ≤ 2, eps 1.2e-7) are unresolved, not silent zeros
    assert sw["float32"]["central"]["rel_l2"][-1] is None
    assert all(v is not None for v in sw["float64"]["central"]["rel_l2"])
    # the U-shape: truncation error falls, round-off error rises
    rel = sw["float64"]["central"]["rel_l2"]
    i = rel.index(sw["float64"]["central"]["best_rel_l2"])
    assert rel[0] > 100 * rel[i] and rel[-1] > 100 * rel[i]
    rr = r["timing"]["round_robin"]["functions"]
    assert set(rr) == {"loss", "rev", "fwd"}
    assert r["timing"]["ratios"]["rev_over_loss"] == rr["rev"]["ratio"] > 0
    json.dumps(r, allow_nan=False)
    md = gc.markdown_table(r, "analytic")
    assert "| fd-central | float64 |" in md and "| rev | float32 |" in md


def test_programs_compile_first_and_in_parallel_with_the_same_results(analytic_report):
    # With compile_workers=2 every program of the check (reference, each AD method per
    # dtype, the loss and its vmapped FD form per dtype; one loss object here, so 4 per
    # dtype) is in the cache before anything is measured; the numbers equal the
    # sequential check's.
    methods = [gc.ADMethod("rev", _loss), gc.ADMethod("fwd", _loss, "forward")]
    flat = gc.FlatParams(THETA)
    seen = []
    cache = {}
    r = gc.check_gradients(THETA, methods=methods, fd_loss=_loss, reference_loss=_loss, repeats=1,
                           cache=cache, compile_workers=2,
                           progress=lambda m: seen.append((m, len(cache))))
    assert seen[0] == ("compiling 8 programs, 2 at a time", 0)
    assert seen[1][0].startswith("reference") and seen[1][1] == len(cache) == 8
    assert all(len(k) == 5 and k[3] == flat.treedef for k in cache)
    for a, b in zip(r["methods"], analytic_report["methods"], strict=True):
        assert (a["name"], a["dtype"], a["step"]) == (b["name"], b["dtype"], b["step"])
        assert a["rel_l2"] == b["rel_l2"] and a["worst"] == b["worst"]
    assert r["fd_sweep"] == analytic_report["fd_sweep"]
    assert r["reference"]["gradient"] == analytic_report["reference"]["gradient"]
    before = dict(cache)
    gc.compile_programs(cache, flat, [("reverse", _loss, "float64")], workers=2)
    assert cache == before  # nothing compiled twice


def test_fd_threads_change_no_number(analytic_report):
    # the untimed FD evaluations (Richardson, the step sweep) on two threads: the same values
    flat = gc.FlatParams(THETA)
    floss = gc.flat_loss(_loss, flat)
    pts = np.asarray(flat.x0)[None] + 1e-3 * np.random.default_rng(1).standard_normal((23, flat.size))
    one = _batched_eval(floss, 4)(pts)
    assert one.shape == (23,) and np.array_equal(_batched_eval(floss, 4, threads=2)(pts), one)
    methods = [gc.ADMethod("rev", _loss), gc.ADMethod("fwd", _loss, "forward")]
    r = gc.check_gradients(THETA, methods=methods, fd_loss=_loss, reference_loss=_loss, repeats=1,
                           fd_threads=2)
    assert r["fd_sweep"] == analytic_report["fd_sweep"]
    assert r["reference"]["richardson"] == analytic_report["reference"]["richardson"]
    with pytest.raises(ValueError, match="fd_threads"):
        gc.check_gradients(THETA, methods=[], fd_loss=_loss, reference_loss=_loss, fd_threads=0)


def test_validation():
    with pytest.raises(ValueError, match="ADMethod.mode"):
        gc.ADMethod("x", _loss, mode="sideways")
    with pytest.raises(ValueError, match="steps"):
        gc.check_gradients(THETA, methods=[], fd_loss=_loss, reference_loss=_loss, steps=[0.0])
    with pytest.raises(ValueError, match="dtypes"):
        gc.check_gradients(THETA, methods=[], fd_loss=_loss, reference_loss=_loss, dtypes=["float16"])
    leaky = lambda th: jnp.sum(th["a"].astype(jnp.float64))
    with pytest.raises(ValueError, match="dtype"):
        gc.flat_loss(leaky, gc.FlatParams(THETA))(gc.FlatParams(THETA).x0.astype(jnp.float32))
    with pytest.raises(ValueError, match="reference gradient"):
        gc.check_gradients(THETA, methods=[], fd_loss=None, reference_loss=lambda th: 0.0 * _loss(th))


def test_float64_ops_finds_a_float64_leak():
    x = jnp.ones(3, dtype=jnp.float32)
    assert gc.float64_ops(lambda v: jnp.sum(jnp.sin(v) * 2.0), x) == []
    leak = gc.float64_ops(lambda v: jnp.sum(v.astype(jnp.float64) * jnp.arange(3.0)), x)
    assert "convert_element_type" in leak and "mul" in leak


def test_time_gradients_round_robin():
    r = gc.time_gradients(THETA, {"loss": (_loss, "value"), "rev": (_loss, "reverse"),
                                  "fwd": (_loss, "forward")}, repeats=3)
    f = r["functions"]
    assert set(f) == {"loss", "rev", "fwd"} and r["n_params"] == 12
    assert f["loss"]["ratio"] == 1.0 and f["loss"]["ratio_min"] == 1.0
    assert all(0 < v["min_s"] <= v["median_s"] and v["compile_s"] > 0 for v in f.values())
    assert all(0 <= v["cpu_min_s"] <= v["cpu_median_s"] for v in f.values())
    assert "| rev |" in gc.adjoint_timing_table(r)
    with pytest.raises(ValueError, match="baseline"):
        gc.time_gradients(THETA, {"rev": (_loss, "reverse")})


def test_solver_config_adjoint_checkpoints():
    import diffrax

    adj = u.SolverConfig(method="rk4", dt=0.01, adjoint_checkpoints=30).adjoint_obj()
    assert isinstance(adj, diffrax.RecursiveCheckpointAdjoint) and adj.checkpoints == 30
    assert u.SolverConfig().adjoint_obj().checkpoints is None
    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="adjoint_checkpoints"):
            u.SolverConfig(adjoint_checkpoints=bad)
    assert u.SolverConfig(method="rk4", dt=0.01, adjoint="backsolve").adjoint_obj().kwargs["dt0"] == -0.01


# ---------------------------------------------------------------- the UDE training loss


@pytest.fixture(scope="module")
def small_ude():
    return u.ude.paper_ude_problem(horizon=0.3, sample_dt=0.1)  # 4 samples: the input spline's minimum


@pytest.mark.slow
def test_ude_problem_differentiates_the_training_loss(small_ude):
    """The checked loss is `ude.losses.trajectory_loss` itself; the scan rollout, the
    adjoints and float32 agree with it to their stated tolerances."""
    import jax

    from udeslung.ude.losses import trajectory_loss as training_loss

    prob = small_ude
    rk4 = u.SolverConfig(method="rk4", dt=0.01)
    n = prob.num_steps(rk4)
    assert n == 30
    direct = float(training_loss(prob.theta, prob.loss_static(rk4), prob.windows))
    assert float(prob.loss(rk4)(prob.theta)) == pytest.approx(direct, rel=1e-14)
    scan = u.SolverConfig(method="rk4", dt=0.01, loop="scan")
    assert float(prob.loss(scan)(prob.theta)) == pytest.approx(direct, rel=1e-12)
    # one window: the network's layers elementwise; what finite differences vmap, matrix products
    assert float(prob.loss(rk4).for_vmap(prob.theta)) == pytest.approx(direct, rel=1e-13)

    flat = gc.FlatParams(prob.theta)
    grad = lambda sv: np.asarray(jax.jit(jax.grad(gc.flat_loss(prob.loss(sv), flat)))(flat.x0))
    opts = u.ude.adjoint_options(rk4, n)
    assert opts["checkpoint-every-step"][0].adjoint_checkpoints == n
    assert opts["checkpoint-half"][0].adjoint_checkpoints == (n + 1) // 2 < n
    g = grad(opts["checkpoint-half"][0])  # some steps recomputed in the backward pass
    assert gc.compare(grad(opts["checkpoint-every-step"][0]), g)["rel_l2"] < 1e-14
    # (backsolve and the scan gradient are measured by `udeslung gradcheck`; compiling
    # them here would double this test's time)

    # float32: cast θ, and the loss computes in float32 end to end
    audit = gc.float32_audit(prob.theta, prob.loss(rk4))
    assert audit == {"loss": {}, "reverse": {}}
    assert gc.float32_audit(prob.theta, prob.loss(rk4), reverse=False) == {"loss": {}}
    x32 = flat.x0.astype(jnp.float32)
    g32 = jax.jit(jax.grad(gc.flat_loss(prob.loss(rk4), flat)))(x32)
    assert g32.dtype == jnp.float32
    assert 1e-9 < gc.compare(g32, g)["rel_l2"] < 1e-4


def test_paper_ude_problem_from_a_record(small_ude):
    """Built from a record sampled every 0.05 s (`record=`, what `udeslung gradcheck
    --data` does), the problem is the one built from the flatness samples every 0.1 s:
    the same times and loss (1e-10 relative: different rounding of the sample times);
    a record whose interval does not divide `sample_dt`, or too short, is refused."""
    from udeslung.control.flatness import generate_dataset
    from udeslung.control.trajectories import Circle

    rec = generate_dataset(u.get_preset("seed"), Circle(radius=2.0, speed=5.0), np.arange(0.0, 0.425, 0.05))
    prob = u.ude.paper_ude_problem(horizon=0.3, sample_dt=0.1, record=rec)
    np.testing.assert_allclose(prob.ts, small_ude.ts, rtol=0, atol=1e-15)
    assert prob.info["record"] == rec.source and "trajectory" not in prob.info
    rk4 = u.SolverConfig(method="rk4", dt=0.01)
    assert float(prob.loss(rk4)(prob.theta)) == pytest.approx(float(small_ude.loss(rk4)(small_ude.theta)),
                                                              rel=1e-10)
    with pytest.raises(ValueError, match="does not divide sample_dt"):
        u.ude.paper_ude_problem(horizon=0.3, sample_dt=0.125, record=rec)
    with pytest.raises(ValueError, match="shorter than horizon"):
        u.ude.paper_ude_problem(horizon=0.5, sample_dt=0.1, record=rec)


def test_training_loss_programs_go_into_the_compile_cache(small_ude, tmp_path, monkeypatch):
    """The RK4 training loss and its reverse pass have no host callbacks, so
    `compile_cache(True)` (what train, evaluate, plot, simulate and sweep call) stores
    their programs (the loss is compiled here); `compile_cache(False)` (gradcheck,
    bench) neither stores nor reads them."""
    import jax
    from _checks import host_callbacks
    from jax.experimental.compilation_cache import compilation_cache

    from udeslung.cli import _common

    prob = small_ude
    flat = gc.FlatParams(prob.theta)
    f = gc.flat_loss(prob.loss(u.SolverConfig(method="rk4", dt=0.01)), flat)
    assert host_callbacks(f, flat.x0) == [] and host_callbacks(jax.grad(f), flat.x0) == []
    saved = {k: getattr(jax.config, k) for k in ("jax_compilation_cache_dir", "jax_enable_compilation_cache",
                                                 "jax_persistent_cache_min_compile_time_secs")}
    cache = tmp_path / "cache"
    monkeypatch.setenv("UDESLUNG_CACHE", str(cache))
    monkeypatch.setattr(_common, "CACHE_MIN_COMPILE_S", 0.0)  # store even fast compiles
    entries = lambda: sorted(p.name for p in cache.glob("jit_*")) if cache.exists() else []
    try:
        assert _common.compile_cache(True) == str(cache)
        jax.jit(f).lower(flat.x0).compile()  # (the loss: its reverse pass is as storable, above)
        stored = entries()
        assert any(name.startswith("jit_f-") for name in stored), stored
        assert _common.compile_cache(False) is None
        jax.jit(lambda x: 2.0 * f(x)).lower(flat.x0).compile()
        assert entries() == stored
        monkeypatch.setenv("UDESLUNG_CACHE", "off")
        assert _common.compile_cache(True) is None
    finally:
        for k, v in saved.items():
            jax.config.update(k, v)
        compilation_cache.reset_cache()


# ---------------------------------------------------------------- trajectory loss through diffrax


def _elastic_problem(solver):
    """Cable stiffness (EA = 100 θ_ea N) and damping (θ_c N s) of three elastic cables,
    fitted to a 0.3 s trajectory of the same model with EA = 150 N, C = 2 N s."""
    p = u.get_preset("seed")
    p = eqx.tree_at(lambda q: (q.cable_ea, q.cable_damping), p, (jnp.full(3, 150.0), jnp.full(3, 2.0)))
    s0, inputs, _ = u.hover(p, elastic=True)
    s0 = eqx.tree_at(lambda s: s.load.vel, s0, jnp.array([0.3, -0.2, 0.1]))
    ts = np.linspace(0.0, 0.3, 4)

    def make(th):
        q = eqx.tree_at(lambda q: (q.cable_ea, q.cable_damping), p, (100.0 * th["ea"], th["c"]))
        return u.SlungLoadSystem(params=q, cable=u.ElasticCable(), inputs=inputs)

    truth = {"ea": jnp.full(3, 1.5), "c": jnp.full(3, 2.0)}
    target = u.simulate(make(truth), s0, ts, u.SolverConfig(method="rk4", dt=0.01)).states
    return make, s0, ts, target, truth


THETA_CABLE = {"ea": jnp.array([1.0, 1.2, 1.4]), "c": jnp.array([1.0, 1.5, 0.5])}


@pytest.fixture(scope="module")
def elastic():
    rk4 = u.SolverConfig(method="rk4", dt=0.01)
    make, s0, ts, target, truth = _elastic_problem(rk4)
    loss = u.ude.state_error_loss(make, s0, ts, target, rk4)
    fwd = u.ude.state_error_loss(make, s0, ts, target,
                                 u.SolverConfig(method="rk4", dt=0.01, adjoint="forward"))
    report = gc.check_gradients(
        THETA_CABLE, methods=[gc.ADMethod("reverse", loss), gc.ADMethod("forward", fwd, "forward")],
        fd_loss=loss, reference_loss=loss, dtypes=["float64"], steps=[1e-2, 1e-4, 1e-5, 1e-6, 1e-8],
        richardson_h0=1e-2, repeats=1, time_sequential_fd=False)
    return loss, truth, report


@pytest.mark.slow
def test_trajectory_loss_gradients(elastic):
    loss, truth, r = elastic
    assert float(loss(truth)) == pytest.approx(0.0, abs=1e-20)  # same model, same solver: zero
    rows = {m["name"]: m for m in r["methods"]}
    # independent check of reverse mode through diffrax: Richardson central differences
    assert r["reference"]["richardson"]["rel_l2"] < 1e-8
    assert rows["forward"]["rel_l2"] < 1e-12
    assert rows["fd-central"]["rel_l2"] < 1e-7
    assert rows["fd-forward"]["rel_l2"] > 10 * rows["fd-central"]["rel_l2"]


@pytest.mark.slow
def test_trajectory_loss_float32(elastic):
    loss, _, r = elastic
    l64 = loss(THETA_CABLE)
    l32 = loss(gc.cast_floating(THETA_CABLE, jnp.float32))
    assert l32.dtype == jnp.float32 and l64.dtype == jnp.float64
    assert abs(float(l32) - float(l64)) / float(l64) < 1e-3
    flat = gc.FlatParams(THETA_CABLE)
    g32 = gc.fd_gradient(gc.flat_loss(loss, flat), flat.x0.astype(jnp.float32), 1e-3, "central")
    assert g32.dtype == jnp.float32
    err = gc.compare(g32, r["reference"]["gradient"])["rel_l2"]
    assert 1e-5 < err < 1.0  # float32 central differences: far worse than float64, still a gradient


# ---------------------------------------------------------------- report files and the command line


def test_fd_sweep_figure(analytic_report, tmp_path):
    from udeslung.plots.gradcheck import plot_fd_sweeps

    path = tmp_path / "sweep.png"
    plot_fd_sweeps([("analytic", analytic_report["fd_sweep"], analytic_report["methods"])], str(path))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_config_resolves_defaults():
    from udeslung.studies.gradcheck import load_gradcheck_config as load_config

    cfg = load_config("experiments/gradcheck.toml")
    assert [c.name for c in cfg.cases] == ["tsit5", "tsit5-loose", "rk4"]  # RK4 (the timed targets) last
    assert cfg.check.steps[0] == 0.1 and cfg.check.steps[-1] == 1e-12
    assert load_config(None).problem.width == 20


@pytest.mark.parametrize("text, match", [
    ("[problem]\nwidht = 3\n", "unknown key"),
    ("[[case]]\nname = 'a'\nmethod = 'rk4'\n", "dt"),
    ("[[case]]\nname = 'a'\nmethod = 'euler'\n", "method"),
    ("[[case]]\nname = 'a'\nmethod = 'tsit5'\ndtypes = ['float32']\n", "float64"),
    ("[check]\nsteps = [1e-3, -1.0]\n", "steps"),
    ("[check]\ncompile_workers = 0\n", "compile_workers"),
    ("[check]\nfd_threads = 0\n", "check.fd_threads: must be an integer >= 1 or 'auto'"),
    ("[check]\nfd_threads = 'many'\n", "check.fd_threads"),
    ("[check]\nrepeats = true\n", "check.repeats: must be an integer >= 1, got True"),
    ("[problem]\nwidth = true\n", "problem.width"),
    ("[[case]]\nname = 'a'\nmethod = 'tsit5'\nmax_steps = true\n", "max_steps"),
    ("[problem]\npoints = ['best']\n", "points"),
    ("not toml = = 1", "TOML"),
    # sections that are not tables
    ("problem = 3\n", "problem: expected a table, got 3"),
    ("[[problem]]\nseed = 1\n", "problem: expected a table"),
    ("check = 3\n", "check: expected a table, got 3"),
    ("case = [1]\n", "case[0]: expected a table, got 1"),
    ("case = [[{name = 'a', method = 'rk4', dt = 0.01}]]\n", "case[0]: expected a table"),
    # [problem]: types, ranges, finiteness and the sample count
    ("[problem]\nseed = 'x'\n", "problem.seed: must be an integer >= 0"),
    ("[problem]\nseed = 1.5\n", "problem.seed: must be an integer >= 0"),
    ("[problem]\nseed = -1\n", "problem.seed: must be an integer >= 0"),
    ("[problem]\nseed = true\n", "problem.seed: must be an integer >= 0"),
    ("[problem]\nseed = 18446744073709551616\n",
     "problem.seed: must be an integer >= 0 and <= 9223372036854775807"),
    ("[problem]\nhorizon = 0.3\nsample_dt = 0.2\n",
     "problem.horizon / problem.sample_dt: must give 4 to 1000000 loss samples"),
    ("[problem]\nhorizon = 1e300\n", "problem.horizon / problem.sample_dt: must give 4 to 1000000"),
    ("[problem]\nhorizon = inf\n", "problem.horizon: must be a finite number > 0, got inf"),
    ("[problem]\nradius = inf\n", "problem.radius: must be a finite number > 0, got inf"),
    ("[problem]\nspeed = inf\n", "problem.speed: must be a finite number > 0, got inf"),
    ("[problem]\nlearning_rate = inf\n", "problem.learning_rate: must be a finite number > 0, got inf"),
    ("[problem]\npreset = 3\n", "problem.preset: expected one of"),
    ("[problem]\npreset = ['seed']\n", "problem.preset: expected one of"),
    ("[problem]\ndepth = 'x'\n", "problem.depth: must be an integer >= 0"),
    ("[problem]\ndepth = true\n", "problem.depth: must be an integer >= 0"),
    ("[problem]\nwidth = 100000000000000000000\n", "problem.width: must be an integer >= 1 and <= 10000"),
    # [check]
    ("[check]\nsteps = [1e-3, inf]\n", "check.steps[]: must be a finite number > 0, got inf"),
    ("[check]\nrichardson_h0 = inf\n", "check.richardson_h0[]: must be a finite number > 0, got inf"),
    ("[check]\nrichardson_h0 = []\n", "check.richardson_h0: expected a step > 0 or a non-empty list"),
    # [[case]]
    ("[[case]]\nname = 3\nmethod = 'rk4'\ndt = 0.01\n", "case[0].name: must be a non-empty string, got 3"),
    ("[[case]]\nname = ['a']\nmethod = 'rk4'\ndt = 0.01\n", "case[0].name: must be a non-empty string"),
    ("[[case]]\nname = 'a'\nmethod = 'rk4'\ndt = inf\n", "case[0].dt: must be a finite number > 0, got inf"),
    ("[[case]]\nname = 'a'\nmethod = 'tsit5'\nrtol = inf\n", "case[0].rtol: must be a finite number > 0"),
    ("[[case]]\nname = 'a'\nmethod = 'tsit5'\nreference_atol = inf\n",
     "case[0].reference_atol: must be a finite"),
    ("[[case]]\nname = 'a'\nmethod = 'rk4'\ndt = 1e-300\n",
     "case[0].dt: rk4 over problem.horizon = 1 s needs"),
    ("[[case]]\nname = 'a'\nmethod = 'tsit5'\nmax_steps = 100000000000000000000\n",
     "case[0].max_steps: must be an integer >= 1 and <= 1000000"),
])
def test_cli_config_errors(tmp_path, capsys, monkeypatch, text, match):
    from udeslung.cli import main

    def accepted(*a, **k):  # a config that passes validation must not start the (long) check
        raise AssertionError("the bad config was accepted")

    import udeslung.studies.gradcheck as study

    monkeypatch.setattr(study, "run_gradcheck", accepted)
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    assert main(["gradcheck", str(cfg), "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert match in err and "Traceback" not in err and err.count("\n") == 1
    assert not (tmp_path / "r.json").exists()


def test_cli_config_limits_inclusive(tmp_path):
    from udeslung.studies.gradcheck import MAX_SEED, MAX_STEPS, MAX_WIDTH
    from udeslung.studies.gradcheck import load_gradcheck_config as load_config

    assert load_config("experiments/gradcheck_smoke.toml").problem.horizon == 0.3  # 4 samples
    cfg = tmp_path / "edge.toml"
    cfg.write_text(f"[problem]\nhorizon = 0.3\nsample_dt = 0.1\nseed = {MAX_SEED}\nwidth = {MAX_WIDTH}\n"
                   f"depth = 0\n[[case]]\nname = 'a'\nmethod = 'tsit5'\nmax_steps = {MAX_STEPS}\n"
                   f"[[case]]\nname = 'b'\nmethod = 'rk4'\ndt = 1e-6\n")  # 300000 steps
    c = load_config(str(cfg))
    assert c.problem.seed == MAX_SEED and c.cases[0].max_steps == MAX_STEPS


def test_cli_missing_config(tmp_path, capsys):
    from udeslung.cli import main

    assert main(["gradcheck", str(tmp_path / "none.toml")]) == 2
    assert "not found" in capsys.readouterr().err


@pytest.mark.slow
def test_paper_ude_problem_and_direct_training(small_ude):
    prob = small_ude
    assert prob.info["network"]["parameters"] == 263  # Dense 9→20 tanh → 3, as the paper
    assert gc.FlatParams(prob.theta).size == 263
    assert prob.ts.shape == (4,) and prob.target.load.pos.shape == (4, 3)
    assert prob.windows.ts.shape == (1, 4) and prob.info["loss"]["windows"] == 1
    before = float(prob.direct_loss(prob.theta))
    trained, after = u.ude.train_direct(prob, iterations=100)
    assert after < before / 10
    assert trained.theta is not prob.theta and trained.info == prob.info
