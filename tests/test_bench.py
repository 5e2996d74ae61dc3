"""Smoke tests of the benchmark suite (`python -m benchmarks`, the package `benchmarks/`
beside the library) at tiny sizes (no timing is asserted), and the independent checks
its comparisons rest on: the NumPy baseline computes the same right-hand side as the
JAX model, the kernel's scan RK4 the same trajectory as diffrax's RK4."""

import dataclasses
import json
import os
import subprocess
import sys

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from benchmarks import (
    _timing,
    compile_times,
    config,
    forward,
    problems,
    report,
    runner,
    scaling,
    sharding,
    stragglers,
    sweep,
    training,
)
from benchmarks.__main__ import main

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def paper():
    return problems.paper_problem(horizon=0.3, direct_iterations=5)


def test_numpy_rhs_matches_vector_field(paper):
    model = problems.NumpyPaperModel(paper.system)
    states = paper.problem.target
    for k, t in enumerate(np.asarray(paper.ts)):
        s = u.SystemState(
            drones=u.BodyState(*(getattr(states.drones, f)[k] for f in ("pos", "vel", "quat", "omega"))),
            load=u.BodyState(*(getattr(states.load, f)[k] for f in ("pos", "vel", "quat", "omega"))),
        )
        ref = model.flatten_state(u.vector_field(t, s, paper.system))
        got = model(float(t), model.flatten_state(s))
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12 * np.max(np.abs(ref)))


def test_scan_rk4_matches_diffrax_rk4(paper):
    ts = paper.ts
    sol = u.simulate(paper.system, paper.state0, ts, u.SolverConfig(method="rk4", dt=0.01))
    ys = forward.scan_rk4(paper.system, paper.state0, ts[0], 0.01, int(ts.shape[0]) - 1, 10)
    np.testing.assert_allclose(np.asarray(ys.drones.pos), np.asarray(sol.states.drones.pos[1:]), atol=1e-12)
    np.testing.assert_allclose(np.asarray(ys.load.quat), np.asarray(sol.states.load.quat[1:]), atol=1e-12)


def test_fit_exponent_recovers_power_law():
    n = np.array([2.0, 4.0, 8.0, 16.0])
    assert _timing.fit_exponent(n, 3.0 * n**1.5) == pytest.approx(1.5, abs=1e-12)


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="BenchConfig.repeats"):
        config.BenchConfig(repeats=0)
    with pytest.raises(ValueError, match="BenchConfig.drones"):
        config.BenchConfig(drones=(1, 4))
    with pytest.raises(ValueError, match="sections"):
        runner.run_benchmarks(config.TINY, sections=("nope",))
    with pytest.raises(ValueError, match="--sections"):
        config.parse_sections("forward,warp")
    assert config.parse_sections(" all ") == config.SECTIONS
    assert config.parse_sections("scaling, forward") == ("scaling", "forward")


def test_compile_counter_counts_only_new_shapes():
    f = u.simulate
    params = u.presets.seed()
    s0, inputs, _ = u.hover(params, elastic=True)
    system = u.SlungLoadSystem(params=params, cable=u.ElasticCable(), inputs=inputs)
    solver = u.SolverConfig(method="rk4", dt=0.01)
    f(system, s0, jnp.linspace(0.0, 0.05, 3), solver)
    with _timing.CompileCounter() as c:
        f(system, s0, jnp.linspace(0.0, 0.04, 3), solver)
    assert c.count == 0
    with _timing.CompileCounter() as c:
        f(system, s0, jnp.linspace(0.0, 0.04, 4), solver)
    assert c.count >= 1


def test_time_interleaved_warms_each_then_goes_round_robin():
    calls = []
    fns = [lambda k=k: calls.append(k) or jnp.zeros(()) for k in "abc"]
    timings, outs = _timing.time_interleaved(fns, 2)
    assert calls == list("abc") + list("abc") * 2
    assert len(timings) == len(outs) == 3
    assert all(t.first >= 0 and t.min <= t.median for t in timings)
    calls.clear()
    _timing.time_interleaved(fns, 2, burst=2)
    assert calls == list("abc") + list("aabbcc") * 2


def test_forward_and_scaling_sections_tiny(paper):
    cfg = config.TINY  # the command-line test below then hits the compile cache
    fw = forward.bench_forward(cfg, paper, progress=lambda m: None)
    assert [c["solver"] for c in fw["cases"]][:3] == ["tsit5 rtol=1e-6", "rk4 dt=1e-3", "rk4 dt=0.1"]
    assert fw["cases"][1]["steps"] == fw["cases"][3]["steps"]  # the scan RK4 takes the same steps
    assert (
        abs(fw["cases"][1]["load_pos_error_vs_tight_m"] - fw["cases"][3]["load_pos_error_vs_tight_m"]) < 1e-12
    )
    assert all(c["median_ms"] > 0 and c["steps"] > 0 for c in fw["cases"])
    sp = fw["scipy"]
    assert sp["success"] and sp["rhs_rel_error_vs_jax"] < 1e-12
    assert sp["load_pos_diff_vs_jax_tsit5_m"] < 1e-4  # both at rtol 1e-6 over 0.3 s
    assert fw["per_step"]["scan_vs_diffrax_load_pos_diff_m"] < 1e-12
    sc = scaling.bench_scaling(cfg, progress=lambda m: None)
    assert [r["n"] for r in sc["drones"]] == [2, 3]
    assert all(r[k]["success"] for r in sc["drones"] for k in ("elastic", "rigid", "ude"))
    assert [r["beads"] for r in sc["beads"]] == [0, 1] and all(r["success"] for r in sc["beads"])
    md = report.markdown(_timing.jsonable({"machine": _timing.machine_info(), "forward": fw, "scaling": sc}))
    assert "## 1. Forward solve" in md and "## 5. Scaling" in md and "SciPy / JAX Tsit5" in md
    assert "## Notes" in md and report.read_notes().strip() in md  # the prose of benchmarks/notes.md


def test_main_tiny_writes_json_and_markdown(tmp_path):
    out, doc = tmp_path / "bench.json", tmp_path / "bench.md"
    assert main(["--quiet", "--tiny", "--sections", "scaling", "--out", str(out), "--doc", str(doc)]) == 0
    res = json.loads(out.read_text())
    assert res["machine"]["cores"] >= 1 and "load_average" in res["machine"]
    assert res["command"].startswith("python -m benchmarks --tiny --sections scaling")
    assert set(res["scaling"]["drone_exponents"]) == {"elastic", "rigid", "ude"}
    assert "## 5. Scaling" in doc.read_text()


def test_main_writes_no_markdown_without_doc(tmp_path, monkeypatch):
    # the page is written only where --doc names it: not docs/benchmarks.md by default
    ran = []
    fake = {"machine": {"cores": 1}, "scaling": {}}
    monkeypatch.setattr(runner, "run_benchmarks",
                        lambda cfg, sections, progress: ran.append(sections) or fake)
    monkeypatch.chdir(tmp_path)
    page = os.path.join(ROOT, "docs", "benchmarks.md")
    before = os.stat(page).st_mtime_ns if os.path.exists(page) else None
    assert main(["--quiet", "--tiny", "--sections", "scaling", "--out", "out/bench.json"]) == 0
    assert ran == [("scaling",)]
    assert json.loads((tmp_path / "out" / "bench.json").read_text())["command"] == (
        "python -m benchmarks --tiny --sections scaling --out out/bench.json")
    assert [p.name for p in tmp_path.rglob("*") if p.is_file()] == ["bench.json"]
    assert (os.stat(page).st_mtime_ns if os.path.exists(page) else None) == before


@pytest.mark.parametrize("argv, names", [
    (["--sections", "forward,warp", "--out", "x.json"], "--sections"),
    (["--tiny", "--sections", "nope", "--out", "x.json"], "--sections"),
    (["--out", "x.txt"], "--out"),
    (["--sections", "forward"], "--out"),  # argparse's own: a required option missing
    (["--quick", "--tiny", "--out", "x.json"], "--tiny"),  # argparse's own: not allowed together
    (["--out", "x.json", "--doc", ""], "--doc"),
])
def test_main_bad_arguments_one_line(argv, names, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and names in err[0] and err[0].startswith("python -m benchmarks: error:"), err
    assert not list(tmp_path.iterdir())  # nothing written


def test_python_m_benchmarks_bad_sections_exit_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "benchmarks", "--tiny", "--sections", "nope", "--out",
                        str(tmp_path / "x.json")], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--sections" in p.stderr
    assert not (tmp_path / "x.json").exists()


def test_missing_experiment_config_names_the_file(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(training, "EXPERIMENTS", str(tmp_path / "experiments"))
    with pytest.raises(FileNotFoundError, match="paper_direct.toml"):
        training.experiment_config("paper_direct")
    out = tmp_path / "bench.json"
    assert main(["--quiet", "--tiny", "--sections", "training", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(tmp_path / "experiments" / "paper_direct.toml") in err[0], err
    assert not out.exists()


def test_experiment_configs_come_from_the_checkout():
    for name in ("paper_direct", "paper_ude"):
        d, where = training.experiment_config(name, iterations=7)
        assert where == os.path.join("experiments", f"{name}.toml")
        assert d["training"]["iterations"] == 7 and d["data"] == {"train": ["paper_circle (in memory)"]}
    assert training.experiment_config("paper_ude")[0]["training"]["mode"] == "ude"


def test_installed_package_does_not_import_benchmarks(tmp_path):
    code = ("import sys, udeslung, udeslung.cli, udeslung.plots\n"
            "udeslung.cli.build_parser()  # imports every command's module\n"
            "bad = sorted(m for m in sys.modules if m == 'benchmarks' or m.startswith('benchmarks.'))\n"
            "assert not bad, bad\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(p for p in (ROOT, os.environ.get("PYTHONPATH")) if p))
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert p.returncode == 0, p.stderr


@pytest.mark.slow
def test_training_stragglers_sharding_tiny(monkeypatch):
    quiet = lambda m: None
    own = training.experiment_config

    def with_adam(name, iterations=None):
        # plumbing only: Adam compiles a smaller program (no line search), and one
        # curriculum stage compiles one step (the others would compile ahead on threads)
        d, where = own(name, iterations)
        return dict(d, optimizer={"name": "adam"}, training=dict(d["training"], horizons=[0.1])), where

    monkeypatch.setattr(training, "experiment_config", with_adam)
    cfg = dataclasses.replace(config.TINY, train_direct_iterations=2, train_ude_iterations=2,
                              straggler_members=2)  # one chunk: the chunked runs reuse the batch compile
    tr = training.bench_training(cfg, quiet)
    assert [r["name"] for r in tr["runs"]] == ["paper_direct", "paper_ude"]
    for r in tr["runs"]:
        assert r["iterations"] == 2 and 0 < r["wall_excl_compile_s"] <= r["wall_incl_compile_s"]
    st = stragglers.bench_stragglers(cfg, quiet)
    assert st["adaptive_all_succeeded"] and st["steps_max"] > st["steps_min"]
    assert 0 < st["useful_fraction_one_batch"] <= st["useful_fraction_sorted_chunks"] <= 1
    sh = sharding.bench_sharding(cfg, quiet)
    assert sh.get("devices") == 2 and "batch" in sh["output_sharding"], sh


@pytest.mark.slow
def test_cable_mass_sweep_times_one_thread_against_several(monkeypatch):
    import udeslung._threads

    monkeypatch.setattr(udeslung._threads, "usable_cpus", lambda at_most, cpus=None: 2)
    cfg = dataclasses.replace(config.TINY, sweep_members=6, sweep_chunk=2)  # 3 chunks: the A/B runs
    row = sweep.bench_cable_mass_sweep(cfg, u.presets.seed(), lambda m: None, duration=0.05)
    assert row["succeeded"] == 6 and row["threads"] == 2 and row["chunk"] == 2
    ab = row["threads_ab"]
    assert ab["runs_each"] == 2 and ab["speedup"] == pytest.approx(ab["one_thread_s"] / ab["threads_s"])
    text = report.threads_ab(row)
    assert "one thread" in text and "2 threads" in text and f"{ab['speedup']:.2f}×" in text
    two = sweep.bench_cable_mass_sweep(dataclasses.replace(cfg, sweep_members=4), u.presets.seed(),
                                       lambda m: None, duration=0.05)
    assert "threads_ab" not in two and report.threads_ab(two) == ""  # 2 chunks: nothing to run beside


SCAN = u.SolverConfig(method="rk4", dt=0.005, loop="scan")


def test_scan_rk4_equals_diffrax_rk4_and_vmaps():
    params = u.presets.seed()
    s0, inputs, _ = u.hover(params, elastic=True)
    kick = u.BodyState(
        pos=s0.load.pos, vel=jnp.array([0.1, 0.0, 0.05]), quat=s0.load.quat, omega=jnp.array([0.0, 0.1, 0.0])
    )
    s0 = u.SystemState(drones=s0.drones, load=kick)
    system = u.SlungLoadSystem(params=params, cable=u.ElasticCable(), inputs=inputs)
    ts = jnp.linspace(0.0, 0.2, 5)
    ref = u.simulate(system, s0, ts, u.SolverConfig(method="rk4", dt=0.005))
    got = u.simulate(system, s0, ts, SCAN, 10)
    assert bool(got.success) and int(got.num_steps) == int(ref.num_steps) == 40
    for a, c in zip(
        jax.tree_util.tree_leaves(got.states), jax.tree_util.tree_leaves(ref.states), strict=True
    ):
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=0, atol=1e-13)
    np.testing.assert_allclose(np.asarray(got.cable.tension), np.asarray(ref.cable.tension), rtol=1e-11)
    batch = jax.vmap(
        lambda dz: u.simulate(system, eqx.tree_at(lambda s: s.load.pos, s0, s0.load.pos + dz), ts, SCAN, 10)
    )(jnp.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.01]]))
    np.testing.assert_allclose(
        np.asarray(batch.states.load.pos[0]), np.asarray(got.states.load.pos), atol=1e-13
    )
    with pytest.raises(ValueError, match="substeps"):
        u.simulate(system, s0, ts, SCAN, 0)
    with pytest.raises(ValueError, match="substeps"):  # the scan steps onto the saved times
        u.simulate(system, s0, ts, SCAN)


def test_unrolled_stage_solvers_equal_diffrax():
    # benchmarks/stage_loop.py times diffrax's stage loop against the same methods with
    # their stages written out: on a damped oscillator under the PID controller they
    # take the same steps to rounding (Tsit5) and equal the RK4 of udeslung.solve.solvers
    import diffrax

    from benchmarks.stage_loop import UnrolledRK4, UnrolledTsit5
    from udeslung.solve.solvers import RK4

    term = diffrax.ODETerm(lambda t, y, a: jnp.stack([y[1], -y[0] - 0.3 * y[1] + jnp.sin(2.0 * t)]))
    y0, ts = jnp.array([1.0, 0.0]), jnp.linspace(0.0, 5.0, 11)
    solve = lambda solver, **kw: diffrax.diffeqsolve(term, solver, 0.0, 5.0, 0.05, y0,
                                                     saveat=diffrax.SaveAt(ts=ts), **kw)
    pid = dict(stepsize_controller=diffrax.PIDController(rtol=1e-6, atol=1e-9))
    a, b_ = solve(diffrax.Tsit5(), **pid), solve(UnrolledTsit5(), **pid)
    assert int(a.stats["num_steps"]) == int(b_.stats["num_steps"]) > 20
    np.testing.assert_allclose(b_.ys, a.ys, rtol=0, atol=1e-13)
    c, d = solve(RK4()), solve(UnrolledRK4())
    np.testing.assert_allclose(d.ys, c.ys, rtol=0, atol=1e-14)
    g = jax.grad(lambda y: jnp.sum(diffrax.diffeqsolve(term, UnrolledTsit5(), 0.0, 5.0, 0.05, y,
                                                       **pid).ys ** 2))(y0)
    assert bool(jnp.all(jnp.isfinite(g)))


def test_kernel_counts_sees_every_kernel_of_a_loop():
    # benchmarks/kernels.py counts kernel launches from a profiler trace; in a child with
    # the trace flag on, a chain of 16 reductions in a 50-step loop runs ≥ 32 kernels a step
    import os
    import subprocess
    import sys

    code = ("import json, jax, jax.numpy as jnp\n"
            "from benchmarks.kernels import _chain, kernel_counts\n"
            "print(json.dumps(sum(kernel_counts(_chain(16, 50), jnp.ones(9), calls=2).values())))\n")
    env = dict(os.environ, XLA_FLAGS="--xla_cpu_enable_xprof_traceme=true")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    per_step = json.loads(out.stdout.strip().splitlines()[-1]) / 50
    assert 32 <= per_step < 60


def test_emitter_ab_compiles_one_program_both_ways_and_reports_it():
    from udeslung import _setup as _xla

    x = jnp.linspace(0.0, 1.0, 7)
    lowered = jax.jit(jax.grad(lambda x: jnp.sum(jnp.sin(x) ** 2 * jnp.cos(x)))).lower(x)
    em = compile_times.emitter_ab(lowered, x, repeats=3)
    machine = _timing.machine_info()
    if em is None:  # only where this XLA has no such option: then the section has no table
        assert _xla._jaxlib_minor() not in _xla.MEASURED_JAXLIB
        compile_section = {"cpu_emitters": None, "recompilation": []}
        md = report.markdown(_timing.jsonable({"machine": machine, "compile": compile_section}))
        assert "## 6. Compile times" in md and "| elemental (udeslung's setting) |" not in md
        return
    for k in ("fusion_emitters", "elemental"):
        assert em[k]["compile_s"] > 0 and em[k]["run_ms"] > 0
    fe, el = em["fusion_emitters"], em["elemental"]
    assert em["compile_ratio"] == pytest.approx(el["compile_s"] / fe["compile_s"])
    assert em["max_abs_diff"] <= 1e-15
    md = report.markdown(_timing.jsonable({"machine": machine, "compile": {
        "simulate tsit5 compile_s": 1.0, "cpu_emitters": em, "recompilation": []}}))
    assert "| elemental (udeslung's setting) |" in md and "cpu_emitters" not in md


def test_speedup_compares_only_figures_of_the_same_size(tmp_path, capsys):
    from benchmarks import speedup

    def run(cpu, sweep_duration, lumped, members, iterations, scale):
        return {"machine": {"cpu": cpu, "cores": 2, "devices": [cpu], "date": "d"},
                "config": {"sweep_duration": sweep_duration},
                "sweep": {"lumped": {"rows": [{"batch": b, "median_s": scale * b} for b in lumped]},
                          "ude": {"rows": [{"batch": 4, "median_s": 2 * scale}]},
                          "cable_mass_sweep": {"members": members, "duration_s": 2.5, "wall_s": 60 * scale,
                                               "threads_ab": {"threads_s": 20 * scale}}},
                "training": {"runs": [{"name": "paper_ude", "iterations": iterations,
                                       "wall_incl_compile_s": 30 * scale,
                                       "wall_excl_compile_s": 10 * scale}]}}

    base = run("cpu", 0.5, (1, 64, 256), 1024, 200, 1.0)
    gpu = run("gpu", 0.5, (64, 256, 4096), 1024, 200, 0.25)
    rows = speedup.compare(base, gpu)
    assert [r["figure"] for r in rows] == [
        "lumped-cable sweep, batch 64", "lumped-cable sweep, batch 256", "UDE under vmap, batch 4",
        "cable-mass sweep of 1024, wall incl. compile", "cable-mass sweep of 1024, compiled",
        "paper_ude (200 it), wall incl. compile", "paper_ude (200 it), wall excl. compile"]
    assert all(r["speedup"] == pytest.approx(4.0) for r in rows)
    # another simulated duration, member count or iteration count: not compared
    other = run("gpu", 1.0, (64,), 128, 100, 0.25)
    assert [r["figure"] for r in speedup.compare(base, other)] == ["UDE under vmap, batch 4"]
    # one file per section, merged; the table names both machines
    sweep = {k: v for k, v in gpu.items() if k != "training"}
    training = {"machine": {"cpu": "later"}, "training": gpu["training"]}
    paths = []
    for i, r in enumerate((base, sweep, training)):
        paths.append(tmp_path / f"{i}.json")
        paths[-1].write_text(json.dumps(r))
    assert speedup.main([str(p) for p in paths]) == 0
    text = capsys.readouterr().out
    assert "- other: gpu, 2 cores, devices gpu" in text and text.count("| 4.00× |") == 7
    assert speedup.main([str(paths[0]), str(tmp_path / "missing.json")]) == 2
    # forward solves and gradients by solver configuration, under a former name too
    old = {"forward": {"cases": [{"solver": "rk4 dt=1e-3, simulate_fixed (lax.scan)", "median_ms": 8.0},
                                 {"solver": "tsit5 rtol=1e-6", "median_ms": 1.0}]},
           "gradient": {"cases": [{"solver": "rk4 dt=0.01", "forward": {"median_ms": 1.0},
                                   "reverse": {"median_ms": 4.0}}]}}
    new = {"forward": {"cases": [{"solver": "tsit5 rtol=1e-6", "median_ms": 0.5},
                                 {"solver": "rk4 dt=1e-3, scan RK4 (lax.scan)", "median_ms": 4.0}]},
           "gradient": {"cases": [{"solver": "rk4 dt=0.01", "forward": {"median_ms": 0.5},
                                   "reverse": {"median_ms": 2.0}}]}}
    rows = speedup.compare(old, new)
    assert [r["figure"] for r in rows] == [
        "forward solve, tsit5 rtol=1e-6", "forward solve, rk4 dt=1e-3, scan RK4 (lax.scan)",
        "gradient section, rk4 dt=0.01, forward", "gradient section, rk4 dt=0.01, reverse"]
    assert all(r["speedup"] == pytest.approx(2.0) for r in rows)


def test_loops_children_differ_only_in_the_loop_threshold(monkeypatch):
    # benchmarks/loops.py compares XLA's and udeslung's thresholds in child processes:
    # each child gets this process's flags, its own threshold instead of any backend options
    from benchmarks import loops

    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false "
                       "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=7")
    flags = {n: loops._flags(n) for n in (1024, 1048576)}
    for n, f in flags.items():
        assert f == ("--xla_cpu_use_fusion_emitters=false "
                     f"--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold={n}")
    monkeypatch.delenv("XLA_FLAGS")
    assert loops._flags(1024) == "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=1024"


def test_constraint_solves_benchmark_tiny():
    from benchmarks import constraint_solves as cs

    res = cs.run(drones=(2,), beads=(1,), rounds=1, duration=0.01)
    assert [r["n"] for r in res["rigid"]] == [2] and [r["beads"] for r in res["chain"]] == [1]
    for r in res["rigid"] + res["chain"]:
        assert r["success"] and r["max_force_diff_N"] <= 1e-12 * r["max_force_N"]


def test_ab_times_both_sides_round_robin_and_reports_the_same_round_ratio():
    from benchmarks import ab

    class Fake:
        def __init__(self, names, scale):
            self.names, self.scale, self.calls = names, scale, []

        def run(self, name):
            self.calls.append(name)
            return self.scale * (1 + 0.1 * (len(self.calls) % 3))  # a load that drifts

    base, other = Fake(["a", "b", "only-base"], 2.0), Fake(["a", "b", "only-other"], 1.0)
    res = ab.compare(base, other, rounds=5, warmup=1)
    assert list(res) == ["a", "b"]  # the figures both sides have
    assert len(base.calls) == len(other.calls) == 2 * (1 + 5)
    for v in res.values():
        assert v["speedup"] == pytest.approx(2.0, rel=0.25) and v["speedup_of_minima"] == pytest.approx(2.0)
        assert v["base_median_s"] > v["other_median_s"]
