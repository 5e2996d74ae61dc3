"""The Markdown page of a benchmark run (`docs/benchmarks.md`), from its JSON result alone.

`markdown(res, command)` writes the targets table, one part per section present in the
result, and the notes: `notes.md` beside this module (what bounds the figures, how to
read them), followed by `bounds.md` (the measurements of the scripts outside the suite:
`loops.py`, `kernels.py`, `stage_loop.py`, `constraint_solves.py`).
"""

import os

HERE = os.path.dirname(os.path.abspath(__file__))
NOTES = os.path.join(HERE, "notes.md")
"""The page's *Notes*: prose, kept beside the code that measures what it discusses."""
BOUNDS = os.path.join(HERE, "bounds.md")
"""Measured by `benchmarks/loops.py`, `kernels.py`, `stage_loop.py` and `constraint_solves.py`,
outside the suite; copied after the notes."""


def read_notes(path: str = NOTES) -> str:
    """The notes' Markdown (`FileNotFoundError` naming `path` if it is missing)."""
    with open(path, encoding="utf-8") as f:
        return f.read()


def _f(v, spec=".3g"):
    """`v` formatted by `spec`, or an em dash for a figure that was not measured (None)."""
    return "—" if v is None else format(v, spec)


def threads_ab(c: dict) -> str:
    """The sentence on the cable-mass sweep's one-thread / several-threads A/B (`c` its
    JSON row), or "" if it did not run."""
    ab = c.get("threads_ab")
    if not ab:
        return ""
    runs = "one run each" if ab["runs_each"] == 1 else f"best of {ab['runs_each']} alternating runs each"
    return (f" Compiled, in the same process ({runs}): "
            f"one thread {_f(ab['one_thread_s'])} s, {c['threads']} threads {_f(ab['threads_s'])} s, "
            f"{ab['speedup']:.2f}× faster.")


def _targets(res: dict) -> list[str]:
    """The performance targets against the measured values: the page's *Targets* table
    (no lines if no section of `res` has a target)."""
    rows = []
    yes = lambda ok: "met" if ok else "**missed**"
    fw = res.get("forward")
    if fw:
        t = fw["cases"][0]["median_ms"]
        ip = fw.get("in_program")
        inner = "" if ip is None else (f" per `simulate` call; {ip['median_ms']:.2f} ms inside a "
                                       "compiled program")
        rows.append(("Forward 2.5 s UDE solve (Tsit5) after compile", "≤ 1 ms", f"{t:.2f} ms{inner}",
                     yes(t <= 1)))
        sp = fw.get("scipy", {})
        if "ratio_scipy_over_jax_tsit5" in sp:
            r = sp["ratio_scipy_over_jax_tsit5"]
            rows.append(("… faster than SciPy RK45 in the same run", "≥ 50×", f"{r:.0f}×", yes(r >= 50)))
    for c in res.get("gradient", {}).get("cases", []):
        r = c["ratio_reverse_over_forward"]
        if "lax.scan" in c["solver"]:  # gradcheck's second implementation, not what trains
            rows.append(("… the same RK4 loss by the scan RK4 (`SolverConfig(loop=\"scan\")`, gradcheck's "
                         "second implementation, not the training path)", "no target", f"{r:.2f}×",
                         "reference"))
            continue
        rows.append(
            (f"Reverse-mode gradient / forward solve ({c['solver']})", "≤ 5×", f"{r:.2f}×", yes(r <= 5))
        )
    for r in res.get("training", {}).get("runs", []):
        if r["name"] == "paper_ude":
            w = r["wall_incl_compile_s"]
            rows.append(
                (
                    "`paper_ude` to target, wall incl. compile",
                    "≤ 60 s",
                    f"{w:.0f} s ({r['wall_excl_compile_s']:.0f} s excl.; figures "
                    f"{'met' if r['targets_met'] else 'not all met'})",
                    yes(w <= 60 and r["targets_met"]),
                )
            )
    c = res.get("sweep", {}).get("cable_mass_sweep")
    if c and c["members"] >= 1024:
        rows.append(
            (
                f"Sweep of {c['members']} cable masses, 2.5 s each",
                "≤ 60 s",
                f"{c['wall_s']:.1f} s",
                yes(c["wall_s"] <= 60),
            )
        )
    ex = res.get("scaling", {}).get("drone_exponents")
    if ex:
        rows.append(
            (
                "Scaling in the number of drones",
                "near-linear",
                ", ".join(f"{k} n^{v:.2f}" for k, v in ex.items()),
                yes(all(v <= 1.3 for v in ex.values())),
            )
        )
    if not rows:
        return []
    out = ["## Targets", "", "| target | wanted | measured | |", "|---|---|---|---|"]
    out += [f"| {a} | {b} | {c} | {d} |" for a, b, c, d in rows]
    return out + ["", "What bounds the misses is discussed under each section and in *Notes*. The last "
                  "section measures what the solves' loops cost: XLA's small-loop threshold both ways, "
                  "kernel launches counted and costed, the stage loop unrolled, XLA options.", ""]


def _forward(fw: dict) -> list[str]:
    """The `forward` section's part of the page."""
    L: list[str] = []
    pr = fw["problem"]
    L += [
        "## 1. Forward solve: the paper's 2.5 s circle with its tension network",
        "",
        f"Seed preset, circle radius {pr['trajectory']['radius']} m at {pr['trajectory']['speed']} m/s, "
        f"{pr['network']['parameters']}-parameter network ({pr['network']['inputs']} → "
        f"{pr['network']['width']} tanh → {pr['network']['outputs']}) trained directly (loss "
        f"{pr['direct_loss']:.2e}), recorded inputs replayed (cubic), {pr['saved_times']} saved times.",
        "",
        "| solver | median (ms) | min (ms) | compile (s) | steps | µs/step | max load-position "
        "error vs rtol 1e-11 (m) |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in fw["cases"]:
        L.append(
            f"| {c['solver']} | {_f(c['median_ms'])} | {_f(c['min_ms'])} | {_f(c['compile_s'])} | "
            f"{c['steps']} | {_f(c['us_per_step'])} | {_f(c['load_pos_error_vs_tight_m'], '.2e')} |"
        )
    sp = fw.get("scipy", {})
    L.append("")
    if "missing" in sp:
        L.append(f"SciPy baseline: {sp['missing']}.")
    elif sp:
        L += [
            f"**SciPy baseline** (the same model in NumPy, `solve_ivp` RK45, rtol {sp['rtol']:g}, atol "
            f"{sp['atol']:g}): {_f(sp['median_s'])} s, {sp['nfev']} right-hand-side calls of "
            f"{_f(sp['rhs_us'])} µs each. **Ratio SciPy / JAX Tsit5: "
            f"{sp['ratio_scipy_over_jax_tsit5']:.0f}×.** "
            f"Same model: right-hand sides agree to {sp['rhs_rel_error_vs_jax']:.1e} (relative), "
            f"trajectories to {sp['load_pos_diff_vs_jax_tsit5_m']:.1e} m (load position, both "
            "at rtol 1e-6; "
            f"SciPy vs rtol 1e-11: {sp['load_pos_diff_vs_tight_m']:.1e} m)."
        ]
    ly = fw.get("layers")
    if ly:
        L += [
            "",
            f"**Network layers.** The solves above compute the network's layers elementwise "
            f"(`TensionNetwork.dense = \"elementwise\"`, for one trajectory at a time). With matrix "
            f"products, the default (best under `vmap` over many trajectories), the {ly['solver']} solve "
            f"takes {_f(ly['dot_ms'])} ms in the same run, {ly['ratio_dot_over_elementwise']:.2f}× "
            f"(trajectories agree to {ly['load_pos_diff_m']:.1e} m).",
        ]
    ps = fw["per_step"]
    L += [
        "",
        f"**Per-step cost** (RK4, dt = {ps['dt']:g} s, {ps['steps']} steps): diffrax "
        f"{_f(ps['diffrax_rk4_us_per_step'])} µs/step, the scan RK4 (two nested `lax.scan`s, "
        f"`SolverConfig(loop=\"scan\")`) of the same vector field {_f(ps['scan_us_per_step'])} µs/step "
        f"(ratio {ps['ratio_diffrax_over_scan']:.2f}×; "
        f"trajectories agree to {ps['scan_vs_diffrax_load_pos_diff_m']:.1e} m). One vector-field "
        f"evaluation inside a compiled loop: {_f(ps['vector_field_us'])} µs "
        f"(4 per RK4 step: {_f(ps['rk4_floor_us_per_step'])} µs). "
        f"`simulate(system, state0, ts, SolverConfig(method=\"rk4\", loop=\"scan\", ...), substeps)` is "
        f"that scan as a toolkit path (same `Solution`, same trajectory): "
        f"{_f(ps['simulate_fixed_us_per_step'])} µs/step. What acted on the solver overhead: the flat state "
        "vector (`udeslung.solve.flat_term`) and the loops compiled as one function each "
        "(`udeslung.configure()`, `udeslung._setup`); see *Notes*.",
        "",
    ]
    ip = fw.get("in_program")
    if ip:
        L += [
            f"**Inside a compiled program.** The {ip['solver']} solve, jitted with `simulate` inside "
            f"and returning only the load's positions, takes {_f(ip['median_ms'])} ms against "
            f"{_f(ip['simulate_call_ms'])} ms per `simulate` call. The difference is the call's "
            f"dispatch: {ip['arrays_in']} arrays in (the system's parameters, network and inputs, the "
            f"state, the times) and {ip['arrays_out']} out (the `Solution`).",
            "",
        ]
    fl = fw.get("solver_floor")
    if fl:
        L += [
            f"**Solver floor**: diffrax's own Tsit5 machinery for "
            f"{fl['steps']} steps — the same state size, saved times and step-size controller, on the "
            f"trivial `ẏ = −0.3 y` (a step cap forces the step count) — takes {_f(fl['median_ms'])} ms "
            f"({_f(fl['us_per_step'])} µs/step), {100 * fl['fraction_of_tsit5_solve']:.0f} % of the "
            "UDE solve above, before any model is evaluated.",
            "",
        ]
    return L


def _gradient(gr: dict) -> list[str]:
    """The `gradient` section's part of the page."""
    L: list[str] = []
    L += [
        "## 2. Gradient of the trajectory loss",
        "",
        f"{gr['parameters']} parameters; loss = the UDE training loss (per-channel scaled position "
        "and velocity errors at the saved times, the 2.5 s record as one window). "
        "Central differences at h = 1e-6 (2p evaluations), vmapped in chunks; sequential = 2p calls of "
        "the compiled loss.",
        "",
        "| solver | forward (ms) | reverse (ms) | reverse / forward | FD vmapped (ms) | FD "
        "sequential (ms) "
        "| FD / reverse | FD vs reverse (rel. L2) | compile reverse (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in gr["cases"]:
        seq = c.get("fd_central_sequential_ms")
        L.append(
            f"| {c['solver']} | {_f(c['forward']['median_ms'])} | {_f(c['reverse']['median_ms'])} | "
            f"{c['ratio_reverse_over_forward']:.2f} | {_f(c['fd_central_vmapped']['median_ms'])} | "
            f"{_f(seq)} | "
            f"{_f(c.get('ratio_fd_sequential_over_reverse', c['ratio_fd_vmapped_over_reverse']))}"
            f" | {_f(c['fd_vs_reverse']['rel_l2'], '.1e')} | {_f(c['reverse']['compile_s'])} |"
        )
    L.append("")
    for c in gr["cases"]:
        ev = c.get("other_checkpoints")
        if ev:
            L += [
                f"**Checkpoints** ({c['solver']}): the reverse pass above stores "
                f"{ev['checkpoints_default']} of the {ev['steps']} steps "
                "(every step, as training does). Storing "
                f"{ev['checkpoints']} instead, the others recomputed backwards: "
                f"{_f(ev['reverse']['median_ms'])} ms, "
                f"{ev['ratio_reverse_over_forward']:.2f}× the forward evaluation, "
                f"{ev['ratio_over_default_reverse']:.2f}× the reverse pass above "
                f"(same gradient to {_f(ev['vs_default_gradient']['rel_l2'], '.1e')}).",
                "",
            ]
    pb = gr.get("pullback")
    if pb:
        L += [
            f"**What one reverse step costs** (`pullback_costs`: compiled loops of {pb['loops']}, the "
            "network and system above on the flat state): a vector-field evaluation "
            f"{_f(pb['vector_field_us'])} µs, evaluation plus its VJP {_f(pb['vector_field_vjp_us'])} µs "
            f"({pb['vector_field_vjp_over_eval']:.1f}×); an RK4 step {_f(pb['rk4_step_us'])} µs, "
            f"step plus its VJP {_f(pb['rk4_step_vjp_us'])} µs ({pb['rk4_step_vjp_over_eval']:.1f}×).",
            "",
        ]
    return L


def _training(tr: dict) -> list[str]:
    """The `training` section's part of the page."""
    L: list[str] = []
    L += [
        "## 3. Training",
        "",
        f"The paper's circle, exact flatness data every {tr['data']['sample_dt_s']} s over "
        f"{tr['data']['duration_s']} s, `udeslung.ude.Trainer` with the experiment configs "
        f"({', '.join(sorted({r['config'] for r in tr['runs']}))}), judged over the whole record by "
        "`evaluate_model`. Compile excluded: the first iteration of each newly compiled step replaced "
        "by its stage's median iteration.",
        "",
        "| run | iterations | wall incl. compile (s) | excl. compile (s) | compile + setup (s) | "
        "median iteration (ms) | figures | targets met |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in tr["runs"]:
        r = dict(r, name=f"{r['name']} ({r['optimizer']})")
        figs = ", ".join(f"{k} {_f(v)} (target < {r['targets'][k]:g})" for k, v in r["metrics"].items())
        L.append(
            f"| {r['name']} | {r['iterations']} | {_f(r['wall_incl_compile_s'])} | "
            f"{_f(r['wall_excl_compile_s'])} | {_f(r['compile_and_setup_s'])} | "
            f"{_f(r['median_iteration_ms'])} | {figs} | {'yes' if r['targets_met'] else 'no'} |"
        )
    L.append("")
    return L


def _sweep(sw: dict) -> list[str]:
    """The `sweep` section's part of the page."""
    L: list[str] = []
    L += ["## 4. Batch sweeps under `vmap`", ""]
    for key, title in (("lumped", "Lumped-cable truth simulator"), ("ude", "UDE")):
        if key not in sw:
            continue
        L += [
            f"**{title}** ({sw[key]['model']}):",
            "",
            "| batch | wall (s) | compile (s) | trajectories/s | simulated s / wall s |",
            "|---|---|---|---|---|",
        ]
        for r in sw[key]["rows"]:
            L.append(
                f"| {r['batch']} | {_f(r['median_s'])} | {_f(r['compile_s'])} | "
                f"{_f(r['trajectories_per_s'])} | {_f(r['simulated_s_per_wall_s'])} |"
            )
        L.append("")
    if "cable_mass_sweep" in sw:
        c = sw["cable_mass_sweep"]
        L += [
            f"**Cable-mass sweep** (`cable_mass_sweep`, {c['members']} masses 0–0.2 kg, "
            f"{c['duration_s']} s each, chunks of {c['chunk']}, {c.get('threads', 1)} at a time): "
            f"{_f(c['wall_s'])} s wall including compile ({_f(c['solve_wall_s'])} s in the solves), "
            f"{c['succeeded']}/{c['members']} succeeded." + threads_ab(c),
            "",
        ]
    if "stragglers" in sw:
        s = sw["stragglers"]
        L += [
            f"**Wait for the slowest** (Tsit5, {s['members']} lumped-cable members, cable mass "
            f"{s['masses_kg'][0]}–{s['masses_kg'][1]} kg, {s['duration_s']} s): steps per member "
            f"{s['steps_min']}–{s['steps_max']} (mean {s['steps_mean']:.0f}). A vmapped adaptive solve "
            "steps every member until the slowest is done, so only "
            f"{s['useful_fraction_one_batch']:.0%} of "
            f"the batch's steps are useful in one batch ({s['useful_fraction_shuffled_chunks']:.0%} in "
            f"{s['chunks']} shuffled chunks, {s['useful_fraction_sorted_chunks']:.0%} in "
            "chunks grouped by "
            f"mass). Wall: one batch {_f(s['one_batch_s'])} s, shuffled chunks "
            f"{_f(s['shuffled_chunks_s'])} s, "
            f"grouped chunks {_f(s['sorted_chunks_s'])} s ({s['speedup_sorted_over_shuffled']:.2f}×); "
            f"fixed-step RK4 at {s['fixed_rk4_dt']:g} s (no stragglers by construction): "
            f"{_f(s['fixed_rk4_s'])} s.",
            "",
        ]
    if "sharding" in sw:
        s = sw["sharding"]
        if "error" in s:
            L += [f"Sharding: failed ({s['error']}).", ""]
        else:
            L += [
                "**Sharding** (`jax.sharding.NamedSharding` over the batch axis, "
                f"{s['devices']} CPU devices "
                f"via `XLA_FLAGS=--xla_force_host_platform_device_count`, batch {s['batch']}, "
                f"{s['duration_s']} s): one device {_f(s['one_device_s'])} s, sharded "
                f"{_f(s['sharded_s'])} s, "
                f"speed-up {s['speedup']:.2f}×.",
                "",
            ]
    return L


def _scaling(sc: dict) -> list[str]:
    """The `scaling` section's part of the page."""
    L: list[str] = []
    L += [
        "## 5. Scaling",
        "",
        f"Hover, RK4 dt = 1 ms over {sc['duration_s']} s; cost = wall s per simulated s"
        + (f", timed inside a compiled program, all points round-robin ({sc['rounds']} rounds of "
           f"{sc.get('burst', 1)} calls)." if "rounds" in sc else "."),
        "",
        "| drones n | elastic | rigid | UDE |",
        "|---|---|---|---|",
    ]
    for r in sc["drones"]:
        L.append(
            f"| {r['n']} | "
            + " | ".join(f"{_f(r[k]['cost_per_simulated_s'])}" for k in ("elastic", "rigid", "ude"))
            + " |"
        )
    ex = sc.get("drone_exponents", {})
    L += [
        "",
        "Fitted exponent (cost ∝ n^k, n ≥ 4): " + ", ".join(f"{k} {v:.2f}" for k, v in ex.items()),
        "",
        "| beads per cable | cost (s per simulated s) | µs/step |",
        "|---|---|---|",
    ]
    for r in sc["beads"]:
        L.append(f"| {r['beads']} | {_f(r['cost_per_simulated_s'])} | {_f(r['us_per_step'])} |")
    L += ["", f"Fitted exponent in the beads (N ≥ 4): {_f(sc.get('bead_exponent'), '.2f')}", ""]
    return L


def _compile(cp: dict) -> list[str]:
    """The `compile` section's part of the page."""
    L: list[str] = []
    L += ["## 6. Compile times and recompilation", "", "| what | seconds |", "|---|---|"]
    for k, v in cp.items():
        if k not in ("recompilation", "nested_jit", "cpu_emitters") and v is not None:
            L.append(f"| {k} | {_f(v)} |")
    nj = cp.get("nested_jit")
    if nj:
        L += [
            "",
            f"The vector field as a nested jit (`flat_term`'s default) against a plain function "
            f"(`jit=False`), one reverse pass of a {_f(nj['horizon_s'])} s RK4 solve "
            f"({nj['steps']} steps), in this process (the nested jit first, so it pays any "
            "first-use costs):",
            "",
            "| vector field | trace + lower (s) | XLA compile (s) |",
            "|---|---|---|",
            f"| plain function | {_f(nj['plain']['trace_lower_s'])} | {_f(nj['plain']['compile_s'])} |",
            f"| nested jit | {_f(nj['nested_jit']['trace_lower_s'])} "
            f"| {_f(nj['nested_jit']['compile_s'])} |",
            "",
            f"Trace + lower, plain / nested jit: {_f(nj['trace_lower_ratio'])}×; gradients "
            f"bit-identical: {'yes' if nj['gradients_bit_identical'] else '**no**'}.",
        ]
    em = cp.get("cpu_emitters")
    if em:
        L += [
            "",
            "XLA:CPU's kernel emitters for that reverse gradient (2.5 s), one lowered program "
            "compiled both ways in this process (the fusion emitters first): XLA's default, "
            "the MLIR fusion emitters, against the elemental emitter that `udeslung.configure()` "
            "selects on jaxlib 0.10 (`udeslung._setup`):",
            "",
            "| emitter | XLA compile (s) | run (ms, median) |",
            "|---|---|---|",
            f"| fusion emitters (XLA default) | {_f(em['fusion_emitters']['compile_s'])} "
            f"| {_f(em['fusion_emitters']['run_ms'])} |",
            f"| elemental (udeslung's setting) | {_f(em['elemental']['compile_s'])} "
            f"| {_f(em['elemental']['run_ms'])} |",
            "",
            f"Elemental / fusion emitters: compile {_f(em['compile_ratio'], '.2f')}×, run "
            f"{_f(em['run_ratio'], '.2f')}×; largest gradient difference {_f(em['max_abs_diff'])}.",
        ]
    L += [
        "",
        "Backend compiles during repeated `simulate` calls (counted with `jax.monitoring`):",
        "",
        "| call | compiles |",
        "|---|---|",
    ]
    for r in cp["recompilation"]:
        L.append(f"| {r['call']} | {r['backend_compiles']} |")
    L.append("")
    return L


def _peers(pe: dict) -> list[str]:
    """The `peers` section's part of the page."""
    L = ["## 7. Against the PyTorch peers (torchdiffeq, torchode)", ""]
    if not pe.get("available"):
        return L + ["Not measured: PyTorch, torchdiffeq or torchode was not installed (the extra `peers`).",
                    ""]
    v = pe["versions"]
    L += [
        f"The paper's UDE written by hand for PyTorch (`benchmarks/peers.py`: the same network and "
        f"weights, float64, the right-hand side equal to udeslung's to rounding, `tests/test_peers.py`), "
        f"solved by torchdiffeq {v['torchdiffeq']} and torchode {v['torchode']} on torch {v['torch']}, "
        f"against udeslung's `simulate_batch` (chunks of 64 members, vmapped within a chunk; the whole "
        f"batch vmapped at once in its own column), in one process that could run on "
        f"{pe['cpus']} CPU(s), PyTorch on {pe['torch_threads']} thread(s). Tolerances rtol {pe['rtol']:g}, "
        f"atol {pe['atol']:g} (dopri5, Tsit5); RK4 at dt {pe['rk4_dt']:g} s (torchdiffeq's `rk4` is the 3/8 "
        "rule). Gradients: of the load-position trajectory loss over all members, with respect to the "
        "network's parameters. Ratio = peer / udeslung (above 1: udeslung ahead); udeslung's compile "
        "time is apart (its first call minus the median), the peers' first call beside it.",
        "",
        "| task | B | peer | peer (s) | udeslung (s) | ratio | udeslung members/s | udeslung compile (s) "
        "| udeslung, all at once (s) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in pe["rows"]:
        L.append(f"| `{r['task']}` | {r['batch']} | {r['peer']} | {_f(r['peer_s'])} | {_f(r['udeslung_s'])} "
                 f"| {_f(r['ratio'])}× | {_f(r['batch'] / r['udeslung_s'])} "
                 f"| {_f(r['udeslung_compile_s'])} | {_f(r.get('udeslung_vmap_s'))} |")
    if pe.get("udeslung_alone"):
        L += ["", "udeslung alone, at batches where the peers' gradients are not timed: "
              + "; ".join(f"`{r['task']}` {_f(r['udeslung_s'])} s "
                          f"({_f(1e3 * r['udeslung_s'] / r['batch'])} ms per member)"
                          for r in pe["udeslung_alone"]) + "."]
    fl = pe.get("floor")
    if fl:
        L += ["", f"What bounds a batched solve: XLA's cost analysis of the vector field vmapped over "
              f"{fl['batch']} members counts {_f(fl['rhs_flops'])} floating-point operations and "
              f"{_f(fl['rhs_bytes'])} bytes accessed per member and evaluation; one evaluation took "
              f"{_f(1e6 * fl['rhs_s_per_member'])} µs per member, {_f(fl['rhs_gflops'])} GFLOP/s and "
              f"{_f(fl['rhs_gbytes_per_s'])} GB/s, against {_f(fl['dense_gflops'])} GFLOP/s on a dense "
              "1024³ float64 matrix product here: the batched vector field is bound by memory traffic, "
              "not arithmetic (its working set per evaluation is the batch times the bytes above)."]
    cs = pe.get("cold_start")
    if cs:
        L += ["", "Cold start, the clock a user waits: a fresh process from `import` to the first finished "
              "gradient of one 2.5 s solve's trajectory loss (udeslung's persistent compilation cache empty, "
              "then warm from that run; torchdiffeq, backpropagation):", "",
              "| solver | udeslung, empty cache (s) | udeslung, warm cache (s) | peer | peer (s) "
              "| peer / udeslung, empty / warm |", "|---|---|---|---|---|---|"]
        for r in cs["rows"]:
            L.append(f"| {r['solver']} | {_f(r['udeslung_cold_s'])} | {_f(r['udeslung_warm_cache_s'])} "
                     f"| {r['peer']} | {_f(r['peer_s'])} | {_f(r['ratio_cold'])}× / {_f(r['ratio_warm'])}× |")
        tr = cs.get("train_paper_ude")
        if tr:
            fig = tr.get("empty_cache_figures", {})
            L += ["", f"`udeslung train experiments/paper_ude.toml` in a fresh process, to its end: "
                  f"{_f(tr['empty_cache_s'])} s with an empty compilation cache, {_f(tr['warm_cache_s'])} s "
                  f"with a warm one (load / drone position RMSE {_f(fig.get('load_position_rmse_m'))} / "
                  f"{_f(fig.get('drone_position_rmse_m'))} m after {fig.get('iterations')} iterations)."]
    return L + [""]


def markdown(res: dict, command: str = "python -m benchmarks --out bench.json",
             notes: str | None = None) -> str:
    """The page of the result `res` of `run_benchmarks` (as JSON, or as returned), which
    the command line `command` produced. `notes`: the *Notes* prose (None: `notes.md`;
    "": no notes and no `bounds.md`)."""
    if notes is None:
        notes = read_notes()
    m = res["machine"]
    la = m["load_average"]
    L = [
        "# Benchmarks",
        "",
        f"Produced by `{command}` (the suite is the package `benchmarks/`) on {m['date']}. "
        "Every figure is the median of repeated calls after a "
        "warm-up call, each ended by `jax.block_until_ready`; compile time (warm-up minus median) is "
        "reported apart. Comparisons ran in the same process.",
        "",
        f"- Machine: {m['cpu']}, {m['cores']} cores, backend `{m['backend']}` ({', '.join(m['devices'])}), "
        f"{m['platform']}",
        f"- Versions: Python {m['python']}, JAX {m['jax']}, jaxlib {m['jaxlib']}, diffrax {m['diffrax']}, "
        f"equinox {m['equinox']}, NumPy {m['numpy']}, SciPy {m['scipy']}; float64",
        f"- Load average at the start: {la[0]:.2f} / {la[1]:.2f} / {la[2]:.2f} (1/5/15 min); at the end: "
        + " / ".join(f"{x:.2f}" for x in res.get("machine_after", {}).get("load_average", [])),
    ]
    # sections replaced by a later run (merged by hand): {"sections", "command", "date", "why", "raw"}
    for r in res.get("section_reruns", []):
        L.append(f"- **{', '.join(r['sections'])}** from a later run, `{r['command']}` at {r['date']}, "
                 f"{r['why']} (raw JSON `{r['raw']}`).")
    L.append("")
    L += _targets(res)
    for name, part in (("forward", _forward), ("gradient", _gradient), ("training", _training),
                       ("sweep", _sweep), ("scaling", _scaling), ("compile", _compile), ("peers", _peers)):
        if name in res:
            L += part(res[name])
    if notes:
        L += ["## Notes", "", notes.strip(), ""]
        if os.path.exists(BOUNDS):
            with open(BOUNDS, encoding="utf-8") as f:
                L += [f.read().strip(), ""]
    return "\n".join(L) + "\n"
