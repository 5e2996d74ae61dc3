"""LumpedCable: hover with heavy cables, energy balance, massless limit, slack."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import udeslung as u
from udeslung.cables import LumpedCable, LumpedCableState, RigidCable
from udeslung.cables.lumped import chain_forces
from udeslung.dynamics import SlungLoadSystem, kinetic_energy, vector_field
from udeslung.scenarios import lumped_hover
from udeslung.system.inputs import ConstantInputs, FunctionInputs


def test_validation():
    with pytest.raises(ValueError, match="LumpedCable.beads"):
        LumpedCable(beads=0)
    with pytest.raises(ValueError, match="LumpedCable.drag_linear"):
        LumpedCable(drag_linear=-1.0)
    with pytest.raises(ValueError, match="LumpedCable.min_bead_mass"):
        LumpedCable(min_bead_mass=0.0)


def test_segments_push_never_and_sum_to_length():
    p = u.presets.seed()
    cab = LumpedCable(beads=3)
    np.testing.assert_allclose(np.sum(np.asarray(cab.segment_rest(p)), axis=1), 1.0, rtol=1e-14)
    a, b, z = jnp.zeros((1, 3)), jnp.array([[0.0, 0.0, -0.5]]), jnp.zeros((1, 3))
    beads = LumpedCableState(pos=jnp.array([[[0.0, 0.0, -0.1], [0.0, 0.0, -0.2], [0.0, 0.0, -0.3]]]),
                             vel=jnp.zeros((1, 3, 3)))
    rest = jnp.full((1, 4), 0.25)
    f = chain_forces(a, z, beads, b, z, rest, jnp.full((1, 4), 100.0), jnp.full((1, 4), 1.0))
    assert np.all(np.asarray(f.segment) == 0.0)  # compressed chain: slack, no push
    assert np.all(np.asarray(f.on_a) == 0.0) and np.all(np.asarray(f.on_b) == 0.0)


@pytest.mark.parametrize("preset", ["seed", "x500"])
def test_hover_with_heavy_cables_is_an_exact_equilibrium(preset):
    p = u.get_preset(preset)
    p = u.get_preset(preset, cable_mass=float(p.load_mass))  # each cable as heavy as the load
    cab = LumpedCable(beads=3)
    state, inputs, t_load, t_drone = lumped_hover(p, cab)
    # each drone carries its share of the load plus its whole cable's weight
    np.testing.assert_allclose(t_drone, t_load + np.asarray(p.cable_mass) * 9.81, rtol=1e-14)
    np.testing.assert_allclose(np.sum(t_load), float(p.load_mass) * 9.81, rtol=1e-12)
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs)
    thrust, _, cf, acc = u.forces_and_accelerations(0.0, state, system)
    np.testing.assert_allclose(np.asarray(cf.on_drone[:, 2]), -t_drone, rtol=1e-9)
    np.testing.assert_allclose(np.asarray(cf.on_load[:, 2]), t_load, rtol=1e-9)
    d = vector_field(0.0, state, system)
    for leaf in jax.tree_util.tree_leaves(d):
        assert float(jnp.max(jnp.abs(leaf))) < 1e-8
    sol = u.simulate(system, state, jnp.linspace(0.0, 0.5, 6), u.SolverConfig(rtol=1e-9, atol=1e-12))
    assert bool(sol.success)
    np.testing.assert_allclose(np.asarray(sol.states.load.pos[-1]), 0.0, atol=1e-7)


def test_energy_is_conserved_without_damping_and_drag():
    # Free flight (no thrust) of the whole system with stretched, swinging heavy cables:
    # kinetic + gravity + elastic energy of bodies and beads is constant.
    p = u.presets.seed(cable_mass=0.1, cable_damping=0.0, cable_ea=500.0)
    cab = LumpedCable(beads=3)
    state, _, _, _ = lumped_hover(p, cab)
    key = jax.random.PRNGKey(1)
    k1, k2, k3, k4 = jax.random.split(key, 4)
    drones = eqx.tree_at(lambda d: (d.vel, d.omega), state.drones,
                         (0.5 * jax.random.normal(k1, (3, 3)), 0.3 * jax.random.normal(k2, (3, 3))))
    load = eqx.tree_at(lambda b: (b.vel, b.omega), state.load,
                       (0.5 * jax.random.normal(k3, (3,)), 0.3 * jax.random.normal(k4, (3,))))
    beads = LumpedCableState(pos=state.cable.pos, vel=0.5 * jax.random.normal(key, (3, 3, 3)))
    state = u.SystemState(drones=drones, load=load, cable=beads)
    inputs = ConstantInputs(thrust=jnp.zeros(3), moment=jnp.zeros((3, 3)))
    system = SlungLoadSystem(params=p, cable=cab, inputs=inputs, quat_gain=0.0)
    ts = jnp.linspace(0.0, 1.0, 21)
    sol = u.simulate(system, state, ts, u.SolverConfig(rtol=1e-11, atol=1e-13, max_steps=200_000))
    assert bool(sol.success)

    e = np.asarray(jax.vmap(lambda s: u.total_energy(p, cab, s))(sol.states))
    scale = float(cab.kinetic_energy(p, state) + kinetic_energy(p, state))
    assert np.max(np.abs(e - e[0])) < 1e-7 * scale
    # the cables did work: elastic energy changed by much more than the tolerance
    pe = np.asarray(jax.vmap(lambda s: cab.potential_energy(p, s) - 0.0)(sol.states))
    assert np.ptp(pe) > 1e-3 * scale


@pytest.mark.slow
def test_massless_limit_matches_rigid_cable_within_1pct():
    # Light beads (1e-4 kg per cable) and stiff segments (EA = 1e5 N): the lumped
    # cable's end forces follow the rigid constraint forces on the same smooth
    # manoeuvre, from the same hover (both start in equilibrium).
    p_rigid = u.presets.seed()
    p = u.presets.seed(cable_mass=1e-4, cable_ea=1e5, cable_damping=2.0)
    cab = LumpedCable(beads=1, min_bead_mass=1e-4)
    s_l, _, _, t_drone = lumped_hover(p, cab)
    s_r, _, t_r = u.hover(p_rigid)
    base = jnp.asarray(np.asarray(p.drone_mass) * 9.81 + t_drone)

    def fn(t):
        ramp = 0.5 - 0.5 * jnp.cos(jnp.pi * jnp.clip(t / 0.3, 0.0, 1.0))
        thrust = base * (1.0 + jnp.array([0.15, -0.05, 0.08]) * ramp)
        moment = jnp.array([[0.3, 0.0, 0.0], [0.0, -0.3, 0.0], [0.2, 0.2, 0.0]]) * ramp
        return thrust, moment

    ts = jnp.linspace(0.0, 0.6, 31)
    inputs = FunctionInputs(fn)
    sol_l = u.simulate(SlungLoadSystem(params=p, cable=cab, inputs=inputs), s_l, ts,
                       u.SolverConfig(rtol=1e-7, atol=1e-9, max_steps=500_000))
    sol_r = u.simulate(SlungLoadSystem(params=p_rigid, cable=RigidCable(), inputs=inputs), s_r, ts,
                       u.SolverConfig(rtol=1e-9, atol=1e-11))
    assert bool(sol_l.success) and bool(sol_r.success)
    t_l = np.linalg.norm(np.asarray(sol_l.cable.on_drone), axis=-1)
    t_rig = np.asarray(sol_r.cable.tension)
    rel = np.max(np.abs(t_l - t_rig)) / np.max(np.abs(t_rig))
    assert rel < 1e-2, rel
    # the manoeuvre is not trivial: tensions changed by tens of percent
    assert np.ptp(t_rig) > 0.2 * np.max(t_rig)
    np.testing.assert_allclose(np.asarray(sol_l.states.load.pos), np.asarray(sol_r.states.load.pos),
                               atol=1e-3)


# --- fixed-step RK4: the axial modes, the inertia floor, the record check ------------------


def test_rk4_damping_region_has_the_classical_stability_limits():
    from udeslung.cables.lumped import RK4_MAX_Z, rk4_amplification, rk4_damps

    # |R| = 1 at the real-axis limit 2.785 and at 2√2 on the imaginary axis
    assert abs(abs(rk4_amplification(-2.785)) - 1.0) < 2e-3
    assert abs(abs(rk4_amplification(2j * np.sqrt(2.0))) - 1.0) < 1e-12
    assert rk4_damps(-2.0) and not rk4_damps(-2.3)  # decays at least half as fast as exp(z): z >= -2.1
    assert rk4_damps(2.4j) and not rk4_damps(1j * (RK4_MAX_Z + 0.01))  # the margin on the imaginary axis
    assert rk4_damps(0.0)  # a zero mode is resolved


def test_axial_modes_with_heavy_end_bodies_are_the_fixed_end_chain():
    # Drones and load 1e9 times heavier than the beads: the modes are those of a chain
    # with fixed ends, m λ² + C σ λ + EA σ = 0 for every eigenvalue σ of the segment
    # Laplacian (Σ 1/l_j), end segments half as long.
    from udeslung.cables.lumped import axial_eigenvalues

    N, m = 5, 0.02
    p = u.presets.seed(drone_mass=1e7, load_mass=1e7, load_inertia=1e7 * np.eye(3))
    inv = 1.0 / np.asarray(LumpedCable(beads=N).segment_rest(p))[0]
    lap = np.diag(inv[:-1] + inv[1:]) - np.diag(inv[1:-1], 1) - np.diag(inv[1:-1], -1)
    ea, c = float(p.cable_ea[0]), float(p.cable_damping[0])
    expect = np.concatenate([np.roots([m, c * s, ea * s]) for s in np.linalg.eigvalsh(lap)])
    lam = axial_eigenvalues(p, N, m)
    fast = lam[np.abs(lam) > 1.0]  # the end bodies' own (slow) modes apart
    assert fast.size == 3 * expect.size  # three cables
    for e in expect:
        assert np.min(np.abs(fast - e)) < 1e-6 * abs(e), e

    # Beads held (infinite inertia), seed preset: the load on the n load-end segments
    # (k = 2N EA/l, c = 2N C/l, half-length), m_L λ² + n c λ + n k = 0 for its vertical
    # mode; the fastest of its roots stays however heavy the beads are.
    N = 20
    p = u.presets.seed()
    k, c = 2 * N * float(p.cable_ea[0]), 2 * N * float(p.cable_damping[0])
    load_z = np.roots([float(p.load_mass), 3 * c, 3 * k])
    lam = axial_eigenvalues(p, N, np.inf)
    for e in load_z:
        assert np.min(np.abs(lam - e)) < 1e-2 * abs(e), (e, lam)
    assert np.max(np.abs(lam)) < 1.01 * np.max(np.abs(load_z))


def test_the_rk4_floor_and_where_none_exists():
    from udeslung.cables.lumped import rk4_bead_mass_floor, rk4_max_step, rk4_resolves, rk4_step_and_floor

    p = u.presets.seed(cable_mass=0.2)
    # the floor chosen before for 20 beads at 1 ms (fixed ends): not resolved
    assert not rk4_resolves(p, 20, 0.1344, 1e-3)
    with pytest.raises(ValueError, match=r"step: RK4 at 0.001 s cannot resolve a chain of 20 beads") as e:
        rk4_bead_mass_floor(p, 20, 1e-3)
    assert e.value.field == "step"
    bound = rk4_max_step(p, 20, np.inf)
    assert 0.5e-3 < bound < 1e-3
    floor = rk4_bead_mass_floor(p, 20, 0.5e-3)
    assert rk4_resolves(p, 20, floor, 0.5e-3) and not rk4_resolves(p, 20, 0.9 * floor, 0.5e-3)
    # the default: the step at which the true 0.01 kg beads need no floor
    step, floor = rk4_step_and_floor(p, 20, 0.01)
    assert floor <= 0.2 / 20 and rk4_resolves(p, 20, 0.2 / 20, step)
    assert abs(0.01 / step - round(0.01 / step)) < 1e-6  # samples on step ends
    # two beads of the seed preset keep 1 ms; massless cables take the floor at 1 ms
    assert rk4_step_and_floor(u.presets.seed(), 2, 0.1)[0] == 1e-3
    step0, floor0 = rk4_step_and_floor(u.presets.seed(cable_mass=0.0), 2, 0.01)
    assert step0 == 1e-3 and 0.0134 < floor0 < 0.02


def _hover_balance(path):
    from udeslung.data.dataset import load_dataset

    ds = load_dataset(str(path))
    total = ds.tension_drone + ds.tension_load  # (T, n, 3) N, world
    weight = 0.2 * 9.81
    return np.max(np.abs(np.mean(total[..., 2], axis=0) + weight)) / weight, ds


@pytest.mark.slow
def test_generate_a_20_bead_hover_balances_the_cable_weight(tmp_path, capsys):
    # The hover's end forces carry the cable's weight, per cable, to 1 % with the
    # default step and floor (with the fixed-end floor at 1 ms they were 9 % off).
    from udeslung.cli import main

    out = tmp_path / "hover20.npz"
    assert main(["--quiet", "generate", "hover", "--preset", "seed", "--cable-model", "lumped",
                 "--cable-mass", "0.2", "--beads", "20", "--duration", "1", "--dt", "0.01",
                 "--out", str(out)]) == 0
    off, ds = _hover_balance(out)
    assert off < 1e-2, off
    assert ds.meta["settings"]["end_force_balance"] < 1e-2
    assert ds.meta["settings"]["min_bead_mass"] <= 0.2 / 20  # no inertia added


def test_generate_refuses_a_step_no_floor_resolves(tmp_path, capsys):
    from udeslung.cli import main

    rc = main(["--quiet", "generate", "hover", "--cable-model", "lumped", "--cable-mass", "0.2", "--beads",
               "20", "--step", "1e-3", "--out", str(tmp_path / "x.npz")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert "cannot resolve a chain of 20 beads" in err[0] and "(--step)" in err[0]
    assert "Traceback" not in err[0] and not (tmp_path / "x.npz").exists()


@pytest.mark.slow
def test_generate_refuses_a_record_whose_end_forces_do_not_balance(tmp_path, capsys, monkeypatch):
    # An unresolved chain (two beads, 1 ms, a bead inertia below RK4's bound) oscillates
    # at the step frequency; sampled, it offsets the end forces: refused, not written.
    from udeslung.cables import lumped
    from udeslung.cli import main

    assert not lumped.rk4_resolves(u.presets.seed(cable_mass=0.02), 2, 0.011, 1e-3)
    monkeypatch.setattr(lumped, "rk4_step_and_floor", lambda *a, **k: (1e-3, 0.011))
    out = tmp_path / "x.npz"
    rc = main(["generate", "hover", "--cable-model", "lumped", "--cable-mass", "0.02", "--duration", "1",
               "--dt", "0.01", "--out", str(out)])
    err = [line for line in capsys.readouterr().err.strip().splitlines() if "error" in line]
    assert rc == 3 and len(err) == 1, err
    assert "does not balance" in err[0] and "% of its weight" in err[0] and "--step" in err[0]
    assert not out.exists()


def test_beads_start_on_a_recorded_cable_shape():
    # The dataset's cable shape (K nodes at arc fractions k/(K+1)) resampled to the beads'
    # stations (b - 1/2)/N: on a straight cable it is the straight start; on a sagging one
    # the beads sit on the recorded curve.
    p = u.presets.seed()
    cab = LumpedCable(beads=3)
    state, _, _, _ = lumped_hover(p, cab)
    drones, load = state.drones, state.load
    x0, x1 = np.asarray(drones.pos), np.asarray(p.attach)  # level load at the origin
    frac = np.arange(1, 8) / 8.0  # K = 7 nodes
    straight = x0[:, None] + frac[None, :, None] * (x1 - x0)[:, None]
    beads = cab.state_from_nodes(p, drones, load, jnp.asarray(straight), jnp.zeros(straight.shape))
    expect = cab.init_state(p, drones, load)
    np.testing.assert_allclose(np.asarray(beads.pos), np.asarray(expect.pos), atol=1e-12)
    sag = straight + 0.1 * np.sin(np.pi * frac)[None, :, None] * np.array([1.0, 0.0, 0.0])
    beads = cab.state_from_nodes(p, drones, load, jnp.asarray(sag), jnp.asarray(sag - straight))
    s = (np.arange(3) + 0.5) / 3
    curve = x0[:, None] + s[None, :, None] * (x1 - x0)[:, None]
    bump = 0.1 * np.sin(np.pi * s)[None, :, None] * np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(np.asarray(beads.pos), curve + bump, atol=2e-3)  # linear interpolation
    np.testing.assert_allclose(np.asarray(beads.vel), np.broadcast_to(bump, (3, 3, 3)), atol=2e-3)


def test_bead_nodes_put_the_beads_on_the_datasets_node_convention():
    # Beads at (b - 1/2)/N on a straight cable → nodes exactly on the chord at k/(K+1);
    # on a sagging hover, resampling the nodes back to the beads' stations returns the
    # beads to within the linear interpolation's error (sag curvature times spacing²).
    from udeslung.cables.lumped import bead_nodes

    p = u.presets.seed()
    cab = LumpedCable(beads=4)
    state, _, _, _ = lumped_hover(p, cab)
    drones, load = state.drones, state.load
    x0, x1 = np.asarray(drones.pos), np.asarray(p.attach)
    straight = cab.init_state(p, drones, load)
    pos, vel = bead_nodes(p, drones, load, straight, nodes=7)
    frac = np.arange(1, 8) / 8.0
    chord = x0[:, None] + frac[None, :, None] * (x1 - x0)[:, None]
    np.testing.assert_allclose(np.asarray(pos), chord, atol=1e-12)
    np.testing.assert_allclose(np.asarray(vel), 0.0, atol=1e-12)
    heavy = eqx.tree_at(lambda q: q.cable_mass, p, jnp.full((3,), 0.2))
    state, _, _, _ = lumped_hover(heavy, cab)
    pos, vel = bead_nodes(heavy, state.drones, state.load, state.cable)
    back = cab.state_from_nodes(heavy, state.drones, state.load, pos, vel)
    err = float(np.max(np.abs(np.asarray(back.pos) - np.asarray(state.cable.pos))))
    s = (np.arange(4) + 0.5) / 4
    x0, x1 = np.asarray(state.drones.pos), np.asarray(heavy.attach)
    on_chord = x0[:, None] + s[None, :, None] * (x1 - x0)[:, None]
    sag = float(np.max(np.abs(np.asarray(state.cable.pos) - on_chord)))
    assert sag > 1e-4 and err < 0.15 * sag, (err, sag)  # linear interpolation of a near-vertical, taut cable


def test_sweep_records_carry_their_cable_shape():
    from udeslung.control.trajectories import Hover
    from udeslung.studies.sweep import cable_mass_sweep

    ds = cable_mass_sweep(u.presets.seed(), Hover(), [0.2], duration=0.05, beads=3).dataset(0)
    assert ds.has_cable_shape and ds.cable_pos.shape == (ds.t.size, 3, 3, 3)
    # nodes at 1/4, 1/2, 3/4 of the arc, beads at 1/6, 1/2, 5/6: the middle node is the middle bead
    np.testing.assert_allclose(ds.cable_pos[:, :, 1], ds.extras["cable_bead_pos"][:, :, 1], atol=1e-12)
    np.testing.assert_allclose(ds.cable_vel[:, :, 1], ds.extras["cable_bead_vel"][:, :, 1], atol=1e-12)
