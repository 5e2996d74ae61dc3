"""Configuration objects refuse bad input where they are built.

Each case asserts a one-line `ValueError` that names `Class.field` (and no error from
deep inside JAX/NumPy, no silent NaN/inf); the last tests check that the same
constructors still work on traced values (inside `jit` and `vmap`)."""

import math
import re

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from udeslung import presets
from udeslung.cables import LumpedCable, RigidCable, RigidChainCable
from udeslung.control.geometric import ControllerGains, SampledReference
from udeslung.control.trajectories import (
    Circle,
    Figure8,
    Hover,
    HoverThenCircle,
    Lissajous,
    LoadAttitude,
    RestToRest,
)
from udeslung.system.inputs import ConstantInputs, SampledInputs

NAN = float("nan")
INF = float("inf")
TINY = 1e-320  # subnormal: 1 / TINY overflows


def assert_refused(build, where: str):
    """`build()` raises a one-line ValueError starting with `where:`."""
    with pytest.raises(ValueError) as e:
        build()
    msg = str(e.value)
    assert msg.startswith(f"{where}:"), msg
    assert "\n" not in msg, msg


# --- 1. RigidCable.alpha ------------------------------------------------------------

@pytest.mark.parametrize("alpha", [-5.0, NAN, INF, "x", None, [1.0, 2.0]])
def test_rigid_cable_alpha(alpha):
    assert_refused(lambda: RigidCable(alpha=alpha), "RigidCable.alpha")


def test_rigid_cable_alpha_message_states_the_range():
    with pytest.raises(ValueError, match=re.escape(">= 0 1/s")):
        RigidCable(alpha=-5.0)


@pytest.mark.parametrize("alpha", [0.0, 10, np.float32(3.0), jnp.asarray(2.0)])
def test_rigid_cable_alpha_accepted(alpha):
    RigidCable(alpha=alpha)


# --- 2. SampledInputs ---------------------------------------------------------------

TS = np.linspace(0.0, 0.4, 5)
TH = np.ones((5, 3))
MO = np.zeros((5, 3, 3))


def _with(a, index, value):
    a = np.array(a, dtype=float)
    a[index] = value
    return a


SAMPLED_BAD = [
    (dict(moment=np.ones((5, 2, 3))), "moment"),  # drone count differs from thrust's
    (dict(moment=np.ones((5, 3, 2))), "moment"),
    (dict(moment=np.ones((4, 3, 3))), "moment"),  # T differs
    (dict(thrust=np.ones(5)), "thrust"),  # not (T, n)
    (dict(thrust=np.ones((4, 3))), "thrust"),
    (dict(ts=np.ones((5, 1))), "ts"),
    (dict(ts=np.zeros(1), thrust=np.ones((1, 3)), moment=np.zeros((1, 3, 3))), "ts"),  # T < 2
    (dict(ts=TS[::-1]), "ts"),  # decreasing
    (dict(ts=_with(TS, 2, TS[1])), "ts"),  # repeated time
    (dict(ts=_with(TS, 0, NAN)), "ts"),
    (dict(thrust=_with(TH, (2, 1), NAN)), "thrust"),
    (dict(moment=_with(MO, (3, 0, 2), INF)), "moment"),
    (dict(thrust="x"), "thrust"),
    (dict(kind="quadratic"), "kind"),
]


@pytest.mark.parametrize("kind", ["cubic", "linear"])
@pytest.mark.parametrize(("change", "field"), SAMPLED_BAD)
def test_sampled_inputs(kind, change, field):
    kw = dict(ts=TS, thrust=TH, moment=MO, kind=kind) | change
    assert_refused(lambda: SampledInputs(**kw), f"SampledInputs.{field}")


def test_sampled_inputs_shapes_checked_under_jit():
    build = eqx.filter_jit(lambda th, mo: SampledInputs(TS, th, mo))
    assert_refused(lambda: build(jnp.asarray(TH), jnp.ones((5, 2, 3))), "SampledInputs.moment")


# --- 3. ConstantInputs --------------------------------------------------------------

@pytest.mark.parametrize(("thrust", "moment", "field"), [
    (np.ones(2), np.zeros((3, 3)), "moment"),  # n disagree
    (np.ones(3), np.zeros((3, 2)), "moment"),
    (np.ones(3), np.zeros(3), "moment"),
    (1.0, np.zeros((3, 3)), "thrust"),  # not (n,)
    (np.ones((3, 1)), np.zeros((3, 3)), "thrust"),
    (np.array([1.0, NAN, 1.0]), np.zeros((3, 3)), "thrust"),
    (np.ones(3), np.full((3, 3), INF), "moment"),
    ("x", np.zeros((3, 3)), "thrust"),
    (np.ones(3), None, "moment"),
])
def test_constant_inputs(thrust, moment, field):
    assert_refused(lambda: ConstantInputs(thrust=thrust, moment=moment), f"ConstantInputs.{field}")


def test_constant_inputs_accepted():
    inp = ConstantInputs(thrust=[1.0, 2.0, 3.0], moment=np.zeros((3, 3)))
    th, mo = inp(0.0, None, None)
    assert th.shape == (3,) and mo.shape == (3, 3)
    ConstantInputs(thrust=jnp.full(3, -5.0), moment=jnp.zeros((3, 3)))  # any sign


# --- 4. trajectories ----------------------------------------------------------------

TRAJ_BAD = [
    (lambda: Circle(radius=None), "Circle.radius"),
    (lambda: Circle(radius="x"), "Circle.radius"),
    (lambda: Circle(speed="fast"), "Circle.speed"),
    (lambda: Circle(attitude=1.0), "Circle.attitude"),
    (lambda: Circle(radius=TINY), "Circle.radius"),
    (lambda: Circle(radius=1e-60), "Circle.radius"),  # ω finite, ω⁷ (its derivatives) not
    (lambda: Circle(period=TINY), "Circle.period"),
    (lambda: Circle(speed=1e308, radius=1e-10), "Circle.speed"),
    (lambda: HoverThenCircle(radius=TINY), "HoverThenCircle.radius"),
    (lambda: HoverThenCircle(ramp=TINY), "HoverThenCircle.ramp"),
    (lambda: HoverThenCircle(center=None), "HoverThenCircle.center"),
    (lambda: HoverThenCircle(attitude=(0.0, 0.0, 0.0)), "HoverThenCircle.attitude"),
    (lambda: Figure8(period=TINY), "Figure8.period"),
    (lambda: Figure8(amplitude=None), "Figure8.amplitude"),
    (lambda: Figure8(attitude="level"), "Figure8.attitude"),
    (lambda: Lissajous(omega=(1.0, 1e300, 1.0)), "Lissajous.omega"),
    (lambda: Lissajous(amplitude=[1.0, None, 1.0]), "Lissajous.amplitude"),
    (lambda: Lissajous(attitude=LoadAttitude), "Lissajous.attitude"),
    (lambda: RestToRest(duration=TINY), "RestToRest.duration"),
    (lambda: RestToRest(end=None), "RestToRest.end"),
    (lambda: RestToRest(attitude=0), "RestToRest.attitude"),
    (lambda: Hover(pos=None), "Hover.pos"),
    (lambda: Hover(attitude=np.eye(3)), "Hover.attitude"),
    (lambda: LoadAttitude(tilt=0.1, tilt_freq=1e300), "LoadAttitude.tilt_freq"),
    (lambda: LoadAttitude(yaw_rate=1e300), "LoadAttitude.yaw_rate"),
    (lambda: LoadAttitude(yaw=None), "LoadAttitude.yaw"),
]


@pytest.mark.parametrize(("build", "where"), TRAJ_BAD, ids=[w for _, w in TRAJ_BAD])
def test_trajectories(build, where):
    assert_refused(build, where)


def test_trajectory_derivatives_stay_finite_at_the_limit():
    """A fast but accepted circle has finite 6th derivatives (the flatness map's)."""
    from udeslung.control.trajectories import derivatives

    c = Circle(radius=1e-6, speed=1e30)  # ω = 1e36 rad/s: ω⁷ r = 1e246
    assert np.all(np.isfinite(np.asarray(derivatives(c, 0.3, 6))))


# --- 5. ControllerGains -------------------------------------------------------------

GAINS_BAD = [
    (lambda: ControllerGains(kx="a", kv=1.0, kr=1.0, komega=1.0), "ControllerGains.kx"),
    (lambda: ControllerGains(kx=1.0, kv=None, kr=1.0, komega=1.0), "ControllerGains.kv"),
    (lambda: ControllerGains(kx=1.0, kv=1.0, kr=[["a", 1, 1]], komega=1.0), "ControllerGains.kr"),
    (lambda: ControllerGains(kx=1.0, kv=1.0, kr=1.0, komega={}), "ControllerGains.komega"),
    (lambda: ControllerGains(kx=1.0, kv=1.0, kr=1.0, komega=1.0, n=2.5), "ControllerGains.n"),
    (lambda: ControllerGains(kx=1.0, kv=1.0, kr=1.0, komega=1.0, n=True), "ControllerGains.n"),
    (lambda: ControllerGains(kx=1.0, kv=1.0, kr=1.0, komega=1.0, n=0), "ControllerGains.n"),
    (lambda: ControllerGains.default(presets.seed(), position_bandwidth="x"),
     "ControllerGains.default.position_bandwidth"),
    (lambda: SampledReference.tabulate(None, 0.0, 1.0, dt="x"), "SampledReference.dt"),
    (lambda: SampledReference.tabulate(None, 0.0, INF), "SampledReference.t1"),
    (lambda: SampledReference.tabulate(None, NAN, 1.0), "SampledReference.t0"),
]


@pytest.mark.parametrize(("build", "where"), GAINS_BAD, ids=[w for _, w in GAINS_BAD])
def test_controller_gains(build, where):
    assert_refused(build, where)


# --- 6. presets.ring, bead counts ---------------------------------------------------

@pytest.mark.parametrize("n", [2.5, 3.0, True, "3", None, 1, 0, -3])
def test_ring_n(n):
    assert_refused(lambda: presets.ring(n), "ring.n")


@pytest.mark.parametrize("radius", [None, "x", NAN, 0.0, -1.0])
def test_ring_radius(radius):
    assert_refused(lambda: presets.ring(3, radius=radius), "ring.radius")


def test_ring_accepts_integers():
    assert presets.ring(np.int64(4)).n == 4
    assert presets.ring(2).n == 2


@pytest.mark.parametrize("cls", [LumpedCable, RigidChainCable])
@pytest.mark.parametrize(("field", "value"), [
    ("beads", True), ("beads", False), ("beads", 2.0), ("beads", "4"),
    ("drag_linear", "x"), ("drag_quadratic", None), ("min_bead_mass", [1e-3]),
])
def test_bead_chain_fields(cls, field, value):
    assert_refused(lambda: cls(**{field: value}), f"{cls.__name__}.{field}")


# --- traced values still build ------------------------------------------------------

def test_constructors_accept_tracers():
    @jax.jit
    def build(x):
        cab = RigidCable(alpha=x)
        inp = ConstantInputs(thrust=jnp.full(3, x), moment=jnp.zeros((3, 3)) * x)
        traj = Circle(radius=x, speed=2 * x)
        traj8 = Figure8(period=x)
        h = HoverThenCircle(radius=x, ramp=x)
        r = RestToRest(duration=x)
        g = ControllerGains(kx=x, kv=x, kr=x, komega=x, n=3)
        s = SampledInputs(jnp.linspace(0.0, 1.0, 5) * x, jnp.ones((5, 3)) * x, jnp.zeros((5, 3, 3)),
                          kind="linear")
        return (cab.alpha + inp.thrust.sum() + traj.position(0.1).sum() + traj8.omega
                + h.position(0.1).sum() + r.position(0.1).sum() + g.kx.sum() + s(0.5, None, None)[0].sum())

    assert np.isfinite(float(build(2.0)))
    assert np.all(np.isfinite(np.asarray(jax.vmap(build)(jnp.array([1.0, 2.0, 3.0])))))


def test_rigid_alpha_vmapped_in_a_simulation():
    """A vmapped alpha goes through `RigidCable` inside a compiled right-hand side."""
    from udeslung import SlungLoadSystem, forces_and_accelerations
    from udeslung.scenarios import hover

    p = presets.seed()
    state, inputs = hover(p)[:2]

    def tension(alpha):
        system = SlungLoadSystem(params=p, cable=RigidCable(alpha=alpha), inputs=inputs)
        return forces_and_accelerations(0.0, state, system)[2].tension

    out = np.asarray(jax.vmap(tension)(jnp.array([0.0, 5.0, 10.0])))
    assert np.all(np.isfinite(out)) and math.isclose(out[0, 0], out[2, 0], rel_tol=1e-9)
