"""Reference trajectories: analytic values and derivatives, smoothness of the blends,
validation, and the `udeslung generate` command."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from udeslung.cli import main
from udeslung.control.trajectories import (
    _S_COEFFS,
    BLEND_ORDER,
    Circle,
    Figure8,
    Hover,
    HoverThenCircle,
    Lissajous,
    LoadAttitude,
    RestToRest,
    angular_velocity,
    derivatives,
    make_trajectory,
    smoothstep,
    taylor,
)
from udeslung.data.dataset import load_dataset
from udeslung.system.rotations import hat


def test_circle_derivatives_are_analytic():
    c = Circle(radius=2.0, speed=5.0, height=1.5, phase=0.4, center=(1.0, -1.0))
    w = 2.5
    for t in (0.0, 0.7, 2.1):
        d = np.asarray(derivatives(c, t, 6))
        th = w * t + 0.4
        for k in range(7):
            # d^k/dt^k (cos θ, sin θ) = w^k (cos(θ + kπ/2), sin(θ + kπ/2))
            ref = 2.0 * w**k * np.array([math.cos(th + k * math.pi / 2), math.sin(th + k * math.pi / 2), 0.0])
            if k == 0:
                ref += np.array([1.0, -1.0, 1.5])
            np.testing.assert_allclose(d[k], ref, rtol=1e-12, atol=1e-12 * w**k)
    assert abs(float(c.period) - 2 * math.pi * 2 / 5) < 1e-15
    assert abs(float(Circle(radius=2.0, period=3.0).omega) - 2 * math.pi / 3) < 1e-15


def test_figure8_and_lissajous_derivatives():
    f = Figure8(amplitude=1.5, period=4.0, height=0.5)
    w = 2 * math.pi / 4.0
    t = 0.9
    d = np.asarray(derivatives(f, t, 6))
    np.testing.assert_allclose(d[6, 0], -1.5 * w**6 * math.sin(w * t), rtol=1e-12)
    np.testing.assert_allclose(d[6, 1], -0.75 * (2 * w) ** 6 * math.sin(2 * w * t), rtol=1e-12)
    lj = Lissajous(amplitude=(1.0, 0.5, 0.2), omega=(1.0, 2.0, 3.0), phase=(0.1, 0.2, 0.3))
    d = np.asarray(derivatives(lj, t, 4))
    om = np.array([1.0, 2.0, 3.0])
    ref = np.array([1.0, 0.5, 0.2]) * om**4 * np.sin(om * t + np.array([0.1, 0.2, 0.3]))
    np.testing.assert_allclose(d[4], ref, rtol=1e-12)


def test_smoothstep_blend_is_c7():
    # the polynomial between the clips: S(0) = 0, S(1) = 1, S^(j) = 0 at both ends for j ≤ 7
    poly = np.array(_S_COEFFS)
    assert len(poly) == 2 * BLEND_ORDER + 2  # degree 15
    assert np.polyval(poly, 0.0) == 0.0 and np.polyval(poly, 1.0) == 1.0
    for j in range(1, BLEND_ORDER + 1):
        dj = np.polyder(poly, j)
        scale = np.max(np.abs(dj))
        assert abs(np.polyval(dj, 0.0)) < 1e-12 * scale and abs(np.polyval(dj, 1.0)) < 1e-12 * scale
    assert abs(np.polyval(np.polyder(poly, BLEND_ORDER + 1), 0.0)) > 1.0
    np.testing.assert_allclose(float(smoothstep(0.5)), 0.5, atol=1e-15)
    assert float(smoothstep(-1.0)) == 0.0 and float(smoothstep(2.0)) == 1.0


def test_hover_then_circle_starts_at_rest_and_joins_the_circle():
    htc = HoverThenCircle(radius=2.0, speed=5.0, ramp=2.0)
    d0 = np.asarray(derivatives(htc, 0.0, 6))
    np.testing.assert_allclose(d0[0], [2.0, 0.0, 0.0], atol=1e-15)
    assert np.max(np.abs(d0[1:])) < 1e-12
    # after the ramp: the steady circle, shifted in phase by ω·ramp·∫S = ω·ramp/2
    circle = Circle(radius=2.0, speed=5.0, phase=-2.5 * 2.0 / 2)
    for t in (2.0, 2.3, 3.5):
        np.testing.assert_allclose(np.asarray(derivatives(htc, t, 6)), np.asarray(derivatives(circle, t, 6)),
                                   rtol=1e-9, atol=1e-9)
    # continuous derivatives up to the 6th across the blend end (the flatness map needs x⁽⁶⁾)
    left = np.asarray(derivatives(htc, 2.0 - 1e-9, 6))
    right = np.asarray(derivatives(htc, 2.0 + 1e-9, 6))
    np.testing.assert_allclose(left, right, atol=1e-5)


def test_rest_to_rest():
    r = RestToRest(start=(0.0, 0.0, 0.0), end=(2.0, -1.0, 1.0), duration=3.0, t0=0.5)
    for t in (0.0, 0.5, 3.5, 4.0):
        d = np.asarray(derivatives(r, t, 6))
        assert np.max(np.abs(d[1:])) < 1e-10  # rounding of the degree-15 polynomial at u = 1
    np.testing.assert_allclose(np.asarray(r.position(2.0)), [1.0, -0.5, 0.5], atol=1e-15)
    np.testing.assert_allclose(np.asarray(r.position(4.0)), [2.0, -1.0, 1.0], atol=1e-15)


def test_load_attitude_rates_match_the_rotation_series():
    att = LoadAttitude(yaw=0.3, yaw_rate=0.8, tilt=0.2, tilt_freq=1.7)
    h = Hover(attitude=att)
    t = jnp.asarray(0.6)
    # rot_series (cheap path) equals nested forward-mode differentiation of rot
    nested = jax.jit(lambda t: jnp.stack(taylor(h.rot, 4)(t)))(t)
    np.testing.assert_allclose(np.asarray(h.rot_series(t, 4)), np.asarray(nested), rtol=1e-11, atol=1e-12)
    w, wd = angular_velocity(h, t)
    # yaw-only motion: Ω = (0, 0, yaw_rate) in the body frame
    w2, wd2 = angular_velocity(Hover(attitude=LoadAttitude(yaw_rate=0.8)), t)
    np.testing.assert_allclose(np.asarray(w2), [0.0, 0.0, 0.8], atol=1e-15)
    np.testing.assert_allclose(np.asarray(wd2), 0.0, atol=1e-15)
    # Ṙ = R Ω̂
    r, rd = taylor(h.rot, 1)(t)
    np.testing.assert_allclose(np.asarray(rd), np.asarray(r @ hat(w)), atol=1e-14)
    assert float(jnp.linalg.norm(wd)) > 0


@pytest.mark.parametrize(
    "build, pattern",
    [
        (lambda: Circle(radius=-1.0), r"Circle.radius: must be > 0 m"),
        (lambda: Circle(speed=1.0, period=2.0), r"Circle.speed: give either speed or period"),
        (lambda: Circle(period=0.0), r"Circle.period: must be > 0 s"),
        (lambda: Circle(center=(0.0, 0.0, 0.0)), r"Circle.center: expected shape \(2,\)"),
        (lambda: HoverThenCircle(ramp=0.0), r"HoverThenCircle.ramp: must be > 0 s"),
        (lambda: Figure8(amplitude=float("nan")), r"Figure8.amplitude: must be finite"),
        (lambda: Lissajous(omega=(1.0, -1.0, 0.0)), r"Lissajous.omega: must be >= 0 rad/s"),
        (lambda: RestToRest(duration=-2.0), r"RestToRest.duration: must be > 0 s"),
        (lambda: LoadAttitude(tilt=1.0), r"LoadAttitude.tilt: must be in \[-π/6, π/6\] rad"),
        (lambda: make_trajectory("spiral"), r"trajectory: unknown trajectory 'spiral'"),
    ],
)
def test_validation(build, pattern):
    with pytest.raises(ValueError, match=pattern):
        build()


def test_registry_and_defaults():
    from udeslung import trajectories as tr

    # the defaults are the paper's circle (r = 2 m at 5 m/s) and the way into it from rest
    assert isinstance(make_trajectory("hover-then-circle"), HoverThenCircle) and float(Circle().omega) == 2.5
    for name, cls in tr.TRAJECTORIES.items():
        assert type(make_trajectory(name)) is cls


def test_trajectories_are_vmappable_pytrees():
    radii = jnp.array([1.0, 2.0, 3.0])
    pos = jax.vmap(lambda r: Circle(radius=r, speed=1.0).position(0.0))(radii)
    np.testing.assert_allclose(np.asarray(pos[:, 0]), np.asarray(radii))


def test_cli_generate_paper_circle(tmp_path, capsys):
    out = tmp_path / "circle.npz"
    assert main(["--quiet", "generate", "circle", "--preset", "seed", "--out", str(out)]) == 0
    ds = load_dataset(out)
    assert ds.t.shape == (26,) and abs(ds.t[-1] - 2.5) < 1e-12 and abs(ds.t[1] - 0.1) < 1e-15
    tension = np.linalg.norm(ds.tension_load, axis=-1)
    assert 1.18 <= tension.min() and tension.max() <= 1.20
    assert ds.meta["settings"]["trajectory"]["type"] == "Circle"
    assert ds.meta["settings"]["trajectory"]["omega"] == 2.5
    for k in ("rel_pos", "rel_vel", "rel_acc"):
        assert ds.extras[k].shape == (26, 3, 3)
    # bad option combinations: one line, status 2
    assert main(["generate", "figure8", "--radius", "1", "--out", str(out)]) == 2
    assert "--radius does not apply to trajectory 'figure8'" in capsys.readouterr().err
    assert main(["generate", "circle", "--duration", "0.05", "--out", str(out)]) == 2
    assert "need at least 2 samples" in capsys.readouterr().err
