"""Cable-mass sweeps: stability floor, vmap equals a single run, CLI output."""

import csv
import itertools
import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables.lumped import LumpedCableState, chain_forces, rk4_bead_mass_floor
from udeslung.cli import main
from udeslung.cli._common import parse_grid
from udeslung.control.trajectories import Circle
from udeslung.data.dataset import load_dataset
from udeslung.studies.sweep import (
    _member,
    cable_mass_sweep,
    closed_loop_setup,
    fixed_substeps,
)


def test_parse_grid():
    np.testing.assert_allclose(parse_grid("0:0.3:4"), [0.0, 0.1, 0.2, 0.3])
    np.testing.assert_allclose(parse_grid("0.05,0.1"), [0.05, 0.1])
    for bad in ("0:1", "a,b", "-1:1:3", "0:1:0"):
        with pytest.raises(ValueError, match="--cable-mass"):
            parse_grid(bad)


def test_sweep_cli_solver_keeps_the_default_step_budget_where_it_suffices():
    from argparse import Namespace

    from udeslung.cli.cmd_sweep import sweep_solver

    rk4 = lambda duration: sweep_solver(Namespace(solver="rk4", step=1e-3, duration=duration))
    assert rk4(2.5) == u.SolverConfig(method="rk4", dt=1e-3)  # the library sweep's default
    assert rk4(250.0).max_steps == 2 * 250_001 > u.SolverConfig(method="rk4", dt=1e-3).max_steps
    ts5 = sweep_solver(Namespace(solver="tsit5", rtol=1e-6, atol=1e-8, duration=2.5))
    assert (ts5.method, ts5.rtol, ts5.max_steps) == ("tsit5", 1e-6, 10**6)


def test_bead_floor_keeps_the_fixed_end_modes_inside_the_stability_bound():
    # Independent check: eigenvalues of the linearised bead dynamics (fixed ends, taut
    # chain) at the sweep's floor mass (`rk4_bead_mass_floor`, whose bound also covers the
    # free ends), from the Jacobian of the actual force law.
    p = u.presets.seed()
    n_beads, dt = 3, 1e-3
    m = rk4_bead_mass_floor(p, n_beads, dt)
    cab = u.cables.LumpedCable(beads=n_beads, min_bead_mass=m)
    p0 = u.presets.seed(cable_mass=0.0)  # inertia = the floor, no gravity sag
    rest = cab.segment_rest(p0)
    k, c = cab.segment_stiffness(p0)
    a = jnp.zeros((3, 3))
    b = jnp.broadcast_to(jnp.array([0.0, 0.0, -1.01]), (3, 3))  # 1 % stretch: taut
    s = ((jnp.arange(n_beads) + 0.5) / n_beads)[None, :, None]
    x0 = (a[:, None] + s * (b - a)[:, None])[0].reshape(-1)

    def f(y):
        pos, vel = y[: 3 * n_beads].reshape(1, n_beads, 3), y[3 * n_beads:].reshape(1, n_beads, 3)
        bs = LumpedCableState(pos=jnp.broadcast_to(pos, (3, n_beads, 3)),
                              vel=jnp.broadcast_to(vel, (3, n_beads, 3)))
        fr = chain_forces(a, jnp.zeros((3, 3)), bs, b, jnp.zeros((3, 3)), rest, k, c)
        acc = cab.bead_accelerations(p0, bs, fr.on_beads)
        return jnp.concatenate([vel.reshape(-1), acc[0].reshape(-1)])

    y0 = jnp.concatenate([x0, jnp.zeros(3 * n_beads)])
    lam = np.linalg.eigvals(np.asarray(jax.jit(jax.jacfwd(f))(y0)))
    assert 1.5 < np.max(np.abs(lam)) * dt <= 2.5 * (1 + 1e-9)


@pytest.fixture(scope="module")
def small_sweep():
    p = u.presets.seed()
    return p, cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), [0.0, 0.1, 0.3], duration=0.3,
                               save_dt=0.05, beads=2, batch=2)


def test_vmapped_chunks_equal_single_runs(small_sweep):
    p, r = small_sweep
    assert np.all(r.success)
    fm, ref, cable, s0 = closed_loop_setup(p, Circle(radius=2.0, speed=5.0), beads=2, duration=0.3,
                                           min_bead_mass=r.settings["min_bead_mass"])
    solver = u.SolverConfig("rk4", dt=1e-3)
    assert fixed_substeps(0.05, solver) == 50 and r.settings["step"] == pytest.approx(1e-3)
    sol = _member(jnp.asarray(0.3), p, ref, cable, s0, jnp.asarray(r.ts), solver, None, 50)
    np.testing.assert_allclose(r.drone_pos[2], np.asarray(sol.states.drones.pos), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r.on_drone[2], np.asarray(sol.cable.on_drone), rtol=1e-9, atol=1e-10)


def test_padded_sweeps_of_any_size_and_trajectory_share_one_program(small_sweep, caplog):
    # `pad=True`: a 1-member sweep runs as a chunk of `batch` members (the padding is
    # discarded) and reuses the program of the 3-member sweep, even for another
    # trajectory type; the member equals its unpadded run.
    import logging

    p, r = small_sweep
    caplog.set_level(logging.WARNING, logger="jax")
    jax.config.update("jax_log_compiles", True)
    try:
        one = cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), [0.1], duration=0.3, save_dt=0.05,
                               beads=2, batch=2, pad=True)
        fig8 = cable_mass_sweep(p, u.trajectories.Figure8(amplitude=1.5, period=4.0), [0.1], duration=0.3,
                                save_dt=0.05, beads=2, batch=2, pad=True)
    finally:
        jax.config.update("jax_log_compiles", False)
    compiles = [m.getMessage() for m in caplog.records]
    assert not [m for m in compiles if m.startswith("Compiling jit(members_on_devices)")]
    assert one.masses.shape == (1,) and one.drone_pos.shape[0] == 1 and np.all(fig8.success)
    np.testing.assert_allclose(one.drone_pos[0], r.drone_pos[1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(one.on_drone[0], r.on_drone[1], rtol=1e-10, atol=1e-10)
    assert not np.allclose(fig8.drone_pos[0], one.drone_pos[0])


def test_a_sweep_in_time_segments_gives_the_one_shot_numbers():
    # Two one-member chunks, 6 saved intervals, in segments of 2 intervals, each from the
    # last state of the one before, the forces at the end (what `generate --cable-model
    # lumped` does for long records): every array equal to the one-shot solve's to
    # rounding (the programs differ, so their last bits may), every flag and step count
    # exactly, `on_segment` called with the saved times solved so far.

    kw = dict(duration=0.3, save_dt=0.05, beads=2, batch=1)
    one = cable_mass_sweep(u.presets.seed(), Circle(radius=2.0, speed=5.0), [0.0, 0.3], **kw)
    reached = []
    seg = cable_mass_sweep(u.presets.seed(), Circle(radius=2.0, speed=5.0), [0.0, 0.3], segments=3,
                           on_segment=reached.append, **kw)
    assert sorted(seg.arrays) == sorted(one.arrays) and reached == [3, 5, 7] * 2
    for k, x in one.arrays.items():
        np.testing.assert_allclose(seg.arrays[k], x, rtol=1e-12, atol=1e-12 * np.max(np.abs(x)), err_msg=k)
    np.testing.assert_array_equal(seg.success, one.success)
    np.testing.assert_array_equal(seg.num_steps, one.num_steps)
    assert one.success.all()


def test_time_segments_have_two_intervals_or_more_and_at_most_two_lengths():
    from udeslung.studies.sweep import time_segments

    assert time_segments(6, 3) == [(0, 2), (2, 4), (4, 6)]
    assert time_segments(7, 3) == [(0, 3), (3, 7)]  # a last interval alone joins the one before
    assert time_segments(3, 20) == [(0, 3)]  # too short to split
    for intervals in range(1, 60):
        for segments in (1, 2, 3, 20):
            spans = time_segments(intervals, segments)
            assert spans[0][0] == 0 and spans[-1][1] == intervals
            assert all(a1 == b0 for (_, a1), (b0, _) in itertools.pairwise(spans))
            lengths = {b - a for a, b in spans}
            assert len(spans) == 1 or (min(lengths) >= 2 and len(lengths) <= 2), (intervals, segments, spans)
            assert len(spans) <= max(1, segments)


def test_threads_change_no_number_and_progress_stays_in_order(small_sweep):
    # 5 members in chunks of 2 (the small sweep's program): the first chunk alone, the
    # other two on two threads at once; every array equal to the one-thread sweep's
    p, _ = small_sweep
    masses = [0.0, 0.1, 0.3, 0.2, 0.05]
    runs, said = {}, {}
    for threads in (1, 2):
        said[threads] = []
        runs[threads] = cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), masses, duration=0.3, save_dt=0.05,
                                         beads=2, batch=2, threads=threads, progress=said[threads].append)
    one, two = runs[1], runs[2]
    assert np.all(two.success) and set(one.arrays) == set(two.arrays)
    for k in one.arrays:
        np.testing.assert_array_equal(two.arrays[k], one.arrays[k], err_msg=k)
    np.testing.assert_array_equal(two.num_steps, one.num_steps)
    assert [m.split(" (")[0] for m in said[2]] == [f"sweep: {k}/5 members" for k in (2, 4, 5)]
    # the rate and the time to go, from the rounds after the first (which compiles)
    assert "members/s" not in said[1][0], said[1]
    assert re.search(r", [0-9.]+ members/s, about \d+ s to go$", said[1][1]), said[1]
    assert re.search(r", [0-9.]+ members/s$", said[1][2]), said[1]
    # a part of the sweep (chunks 2 and 0, as a process's share or a resumed sweep's rest):
    # those chunks' members, named by `index`, each round handed over as it is solved
    rounds = []
    part = cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), masses, duration=0.3, save_dt=0.05, beads=2,
                            batch=2, chunks=[2, 0], on_round=rounds.append)
    np.testing.assert_array_equal(part.index, [4, 0, 1])
    assert part.member(0) == 4 and part.dataset(0).meta["settings"]["member"] == 4
    for k in one.arrays:
        np.testing.assert_array_equal(part.arrays[k], one.arrays[k][[4, 0, 1]], err_msg=k)
    assert [r.index.tolist() for r in rounds] == [[4], [0, 1]]
    np.testing.assert_array_equal(rounds[1].on_drone, one.on_drone[:2])
    kept = []
    assert cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), masses, duration=0.3, save_dt=0.05, beads=2,
                            batch=2, chunks=[1], on_round=kept.append, collect=False) is None
    np.testing.assert_array_equal(kept[0].load_pos, one.load_pos[2:4])
    with pytest.raises(ValueError, match=r"expected distinct chunk indices 0 \.\. 2"):
        cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), masses, duration=0.3, batch=2, chunks=[3])
    with pytest.raises(ValueError, match=r"cable_mass_sweep.threads: must be an integer >= 1, got True"):
        cable_mass_sweep(p, Circle(radius=2.0, speed=5.0), masses, duration=0.3, threads=True)


def test_end_forces_differ_by_cable_weight_and_momentum(small_sweep):
    # Newton for each whole cable, vertical, averaged over the run: the forces ON the
    # cable from its two ends (minus what it applies to them) and its weight change
    # its momentum, so mean(−F_drone,z − F_load,z) = m_c g + ΔP_z / T, with P_z from
    # the recorded bead velocities (trapezoid over 0.05 s samples: ~2e-3 N).
    _, r = small_sweep
    span = r.ts[-1] - r.ts[0]
    for b, m in enumerate(r.masses):
        fz = -r.on_drone[b][..., 2] - r.on_load[b][..., 2]  # (T, n)
        mean_f = np.trapezoid(fz, r.ts, axis=0) / span
        m_b = max(m / 2, r.settings["min_bead_mass"])  # inertia of each of the 2 beads
        pz = m_b * r.bead_vel[b][..., 2].sum(-1)  # (T, n)
        np.testing.assert_allclose(mean_f, m * 9.81 + (pz[-1] - pz[0]) / span, rtol=5e-3, atol=5e-3)
        # mostly the weight; the rest is the momentum of the beads (of the inertia floor for m = 0)
        np.testing.assert_allclose(mean_f, m * 9.81, rtol=0.03, atol=1e-2)
    rows = r.summary()
    d = [row["end_difference_mean"] for row in rows]
    assert d[0] < d[1] < d[2]


def test_cli_writes_datasets_and_summary(tmp_path):
    out = tmp_path / "sw"
    rc = main(["--quiet", "sweep", "--trajectory", "circle", "--cable-mass", "0:0.3:3", "--duration", "0.3",
               "--dt", "0.05", "--batch", "2", "--out", str(out)])
    assert rc == 0
    with open(out / "summary.csv") as f:
        rows = list(csv.DictReader(f))
    assert [float(r["cable_mass"]) for r in rows] == [0.0, 0.15, 0.3]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["failed"] == [] and summary["settings"]["cable_model"] == "lumped"
    ds = load_dataset(os.path.join(out, rows[2]["dataset"]))
    assert ds.has_tensions and ds.extras["cable_bead_pos"].shape == (ds.t.size, 3, 2, 3)
    np.testing.assert_allclose(ds.meta["params"]["cable_mass"], [0.3] * 3)
    # the two ends differ: the drones carry the cable
    assert np.mean(ds.extras["tension_drone_end"]) > np.mean(ds.extras["tension_load_end"]) + 2.0


def test_cli_bad_grid(capsys):
    assert main(["sweep", "--cable-mass", "1:0", "--out", "/tmp/never"]) == 2
    assert "--cable-mass" in capsys.readouterr().err


def test_generate_lumped_bad_input(capsys, tmp_path):
    out = str(tmp_path / "g.npz")
    assert main(["generate", "circle", "--cable-model", "lumped", "--cable-mass", "-0.1", "--out", out]) == 2
    assert "--cable-mass" in capsys.readouterr().err
    assert main(["generate", "circle", "--cable-model", "lumped", "--beads", "0", "--out", out]) == 2
    assert "--beads" in capsys.readouterr().err
    assert not os.path.exists(out)
