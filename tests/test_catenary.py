"""Elastic catenary statics, and the static lumped cable against it."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from udeslung.cables.catenary import solve_catenary
from udeslung.cables.lumped import LumpedCable, LumpedCableState, chain_forces, static_chain

G = 9.81
A = np.array([0.0, 0.0, 0.0])
B = np.array([0.8, 0.1, 0.3])  # 0.81 m span, 0.3 m rise: the chord (0.86 m) < L0 = 1 m
L0, MASS, EA = 1.0, 0.1, 2000.0


@pytest.fixture(scope="module")
def cat():
    return solve_catenary(A, B, L0, MASS, EA, G)


def test_catenary_geometry_and_force_balance(cat):
    ends = np.asarray(cat.points(jnp.array([0.0, L0])))
    np.testing.assert_allclose(ends, np.stack([A, B]), atol=1e-10)
    fa, fb = np.asarray(cat.force_on_a), np.asarray(cat.force_on_b)
    np.testing.assert_allclose(fa[:2], -fb[:2], atol=1e-12)  # horizontal parts opposite
    np.testing.assert_allclose(fa[2] + fb[2], -MASS * G, atol=1e-12)  # weight shared by the supports
    # end forces point along the cable, magnitude T(p) = sqrt(H^2 + w^2 p^2)
    np.testing.assert_allclose(np.linalg.norm(fa), float(cat.tension(cat.p_a)), rtol=1e-12)
    h = 1e-6
    tangent = np.asarray(cat.points(jnp.array([h]))[0] - A) / h
    np.testing.assert_allclose(fa / np.linalg.norm(fa), tangent / np.linalg.norm(tangent), atol=1e-5)


def test_catenary_stretched_length_matches_tension():
    # Stretched length = ∫ (1 + T/EA) dp; compare with the arc length of the solved curve.
    c = solve_catenary(A, B, L0, MASS, 50.0, G)  # soft: 2 % stretch
    s = np.linspace(0.0, L0, 20001)
    pts = np.asarray(c.points(jnp.asarray(s)))
    arc = np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=-1))
    p = np.asarray(c.p_a) + s
    t = np.asarray(c.tension(jnp.asarray(p)))
    stretched = np.trapezoid(1.0 + t / 50.0, s)
    np.testing.assert_allclose(arc, stretched, rtol=1e-7)


def test_inextensible_limit_level_supports():
    # Level supports, span X, length L: L = (2H/w) sinh(wX / 2H) (rigid catenary).
    x_span = 0.7
    c = solve_catenary([0, 0, 0], [x_span, 0, 0], L0, MASS, 1e12, G)
    w = MASS * G / L0
    h = float(c.horizontal_tension)
    np.testing.assert_allclose(2 * h / w * np.sinh(w * x_span / (2 * h)), L0, rtol=1e-9)
    np.testing.assert_allclose(float(c.p_a), -L0 / 2, atol=1e-9)  # lowest point mid-span


def test_catenary_bad_input():
    with pytest.raises(ValueError, match="solve_catenary.mass"):
        solve_catenary(A, B, L0, 0.0, EA)
    with pytest.raises(ValueError, match="solve_catenary.a/b"):
        solve_catenary(A, [0, 0, 0.5], L0, MASS, EA)


def test_taut_limit_is_a_straight_spring():
    # Ends 1.01 L0 apart, level: closed form X = (2H/w) asinh(w L0 / 2H) + H L0 / EA,
    # and H → EA·ε as the weight vanishes.
    c = solve_catenary(A, [1.01 * L0, 0, 0], L0, MASS, EA, G)
    h, w = float(c.horizontal_tension), MASS * G / L0
    np.testing.assert_allclose(2 * h / w * np.arcsinh(w * L0 / (2 * h)) + h * L0 / EA, 1.01 * L0, rtol=1e-12)
    light = solve_catenary(A, [1.01 * L0, 0, 0], L0, 1e-6, EA, G)
    np.testing.assert_allclose(float(light.horizontal_tension), EA * 0.01, rtol=1e-9)


def test_lumped_static_matches_catenary_within_1pct_for_n20(cat):
    errors = {}
    for n in (10, 20, 40):
        s = (np.arange(n) + 0.5) / n * L0
        _, f = static_chain(A, B, L0, MASS, EA, n, G, guess=cat.points(jnp.asarray(s)))
        fa, fb = np.asarray(f.on_a[0]), np.asarray(f.on_b[0])
        err = max(np.linalg.norm(fa - cat.force_on_a) / np.linalg.norm(cat.force_on_a),
                  np.linalg.norm(fb - cat.force_on_b) / np.linalg.norm(cat.force_on_b))
        errors[n] = err
        # vertical end forces differ by the cable weight (to round-off)
        np.testing.assert_allclose(fa[2] + fb[2], -MASS * G, atol=1e-10)
        np.testing.assert_allclose(fa[:2], -fb[:2], atol=1e-10)
    assert errors[20] < 1e-2 and errors[40] < 1e-2
    # midpoint bead stations: second-order convergence
    order = np.log2(errors[20] / errors[40])
    assert 1.9 < order < 2.1, errors


def test_vertical_chain_carries_its_weight():
    # Hanging straight down between two points on one vertical: the top carries the
    # whole weight plus the bottom's pull; every segment stretched by its own tension.
    n = 4
    x, f = static_chain([0, 0, 1.0], [0, 0, -0.01], L0, MASS, EA, n, G)
    fa, fb = np.asarray(f.on_a[0]), np.asarray(f.on_b[0])
    np.testing.assert_allclose(fa[2] + fb[2], -MASS * G, atol=1e-10)
    np.testing.assert_allclose(fa[:2], 0.0, atol=1e-12)
    seg = np.asarray(f.segment[0])
    np.testing.assert_allclose(np.diff(seg), -MASS * G / n, rtol=1e-9)


def test_damped_chain_settles_to_static_equilibrium():
    # Integrate the bead dynamics of LumpedCable with both ends fixed, from the straight
    # line, with damping: the end forces settle to the Newton static solution.
    import diffrax

    from udeslung.system.presets import seed

    n = 4
    cable = LumpedCable(beads=n, drag_linear=0.5)  # drag damps the pendulum modes
    params = seed(cable_length=L0, cable_mass=MASS, cable_ea=EA, cable_damping=5.0)
    rest = cable.segment_rest(params)  # 3 identical cables, all with fixed ends A, B
    k, c = cable.segment_stiffness(params)
    a = jnp.broadcast_to(jnp.asarray(A), (3, 3))
    b = jnp.broadcast_to(jnp.asarray(B), (3, 3))
    z = jnp.zeros((3, 3))

    def rhs(t, y, args):
        f = chain_forces(a, z, y, b, z, rest, k, c)
        return LumpedCableState(pos=y.vel, vel=cable.bead_accelerations(params, y, f.on_beads))

    s = ((jnp.arange(n) + 0.5) / n)[None, :, None]
    y0 = LumpedCableState(pos=a[:, None] + s * (b - a)[:, None], vel=jnp.zeros((3, n, 3)))
    sol = diffrax.diffeqsolve(diffrax.ODETerm(rhs), diffrax.Tsit5(), 0.0, 12.0, None, y0,
                              stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-10),
                              max_steps=200_000)
    y1 = jax.tree_util.tree_map(lambda x: x[-1], sol.ys)
    f_dyn = chain_forces(a, z, y1, b, z, rest, k, c)
    _, f_stat = static_chain(A, B, L0, MASS, EA, n, G)
    for i in range(3):
        for dyn, stat in ((f_dyn.on_a[i], f_stat.on_a[0]), (f_dyn.on_b[i], f_stat.on_b[0])):
            np.testing.assert_allclose(np.asarray(dyn), np.asarray(stat), rtol=1e-6, atol=1e-8)
