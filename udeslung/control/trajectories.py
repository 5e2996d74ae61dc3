"""Reference trajectories of the load pose, as pure JAX functions of time.

Each trajectory is an immutable `equinox.Module` with validated fields and two
methods of the time `t` (s, a float scalar):

- `position(t)`: (3,) m, load centre of mass, **world** frame (z up).
- `rot(t)`: (3, 3) load attitude, body→world (from roll-pitch-yaw angles of the
  `attitude` field, `R = Rz(yaw) Ry(pitch) Rx(roll)`).

Every trajectory is smooth to the order the flatness map needs (x_L⁽⁶⁾, Ω_L⁽⁵⁾):
sums of sines, or polynomial blends whose first 7 derivatives vanish at the blend
points (C⁷). Derivatives are taken by forward-mode autodiff in `t`
(`derivatives`, `angular_velocity`), never by finite differences.

Constructors check concrete (not traced) values: a bad field raises a one-line
`ValueError` naming `Class.field`, and so does a field that makes a derivative of
order ≤ 7 overflow (e.g. a subnormal radius, period, ramp or duration).
"""

import abc
import math
import reprlib

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError
from ..system.params import _concrete
from ..system.rotations import rpy_to_rot, vee

__all__ = ["AbstractTrajectory", "BLEND_ORDER", "Circle", "Figure8", "Hover", "HoverThenCircle", "Lissajous",
           "LoadAttitude", "RestToRest", "TRAJECTORIES", "angular_velocity", "derivatives", "make_trajectory",
           "smoothstep", "smoothstep_integral", "taylor"]

BLEND_ORDER = 7
"""Polynomial blends have vanishing derivatives of orders 1…BLEND_ORDER at both ends."""


def _fail(cls: str, field: str, msg: str) -> None:
    raise ConfigError(" ".join(f"{cls}.{field}: {msg}".split()))  # one line (array reprs)


def _arr(cls, name, x, shape=()):
    try:
        x = jnp.asarray(x, dtype=float)
    except (TypeError, ValueError):  # None, strings, ragged lists, ...
        what = "a number" if shape == () else f"an array of numbers of shape {shape}"
        _fail(cls, name, f"expected {what}, got {reprlib.repr(x)}")
    if x.shape != shape:
        _fail(cls, name, f"expected shape {shape}, got {x.shape}")
    v = _concrete(x)
    if v is not None and not np.all(np.isfinite(v)):
        _fail(cls, name, f"must be finite, got {v}")
    return x


def _check(cls, name, x, cond, allowed):
    v = _concrete(x)
    if v is not None and not cond(v):
        _fail(cls, name, f"must be {allowed}, got {v}")


def _attitude(cls, attitude) -> "LoadAttitude":
    if attitude is None:
        return LoadAttitude()
    if not isinstance(attitude, LoadAttitude):
        _fail(cls, "attitude", f"expected a LoadAttitude or None, got {reprlib.repr(attitude)}")
    return attitude


def _check_rate(cls, name, got, what, scale_rate, *fields):
    """A motion of size `scale` at the rate `rate` (1/s) has derivatives of order
    k ≤ BLEND_ORDER of size scale·rateᵏ; they must be finite (the flatness map takes
    them to order 6). `scale_rate(*fields)` gives both from the fields' NumPy values;
    skipped while any is traced. `got` is the value of the field `name`; `what` is
    `(rate, size)` as the message writes them, e.g. `("ω = speed/radius", "radius·ω^7")`."""
    vals = [_concrete(f) for f in fields]
    if any(v is None for v in vals):
        return
    with np.errstate(all="ignore"):
        scale, rate = scale_rate(*(np.asarray(v, dtype=float) for v in vals))
        size = np.abs(scale) * np.maximum(np.abs(rate), 1.0) ** BLEND_ORDER
    if not np.all(np.isfinite(size)):
        _fail(cls, name, f"must keep the derivatives up to order {BLEND_ORDER} finite, got {_concrete(got)} "
                         f"({what[0]} = {rate} 1/s: {what[1]} overflows)")


def _smoothstep_coeffs(k: int = BLEND_ORDER):
    """Polynomial coefficients (highest first, exact rationals rounded once) of S(u)
    with S(0)=0, S(1)=1 and S⁽ʲ⁾(0)=S⁽ʲ⁾(1)=0 for j = 1…k (S' ∝ uᵏ(1−u)ᵏ), and of
    its integral I(u)=∫₀ᵘS."""
    from fractions import Fraction

    ds = [Fraction(0)] * (2 * k + 1)  # ascending powers of uᵏ(1−u)ᵏ
    for i in range(k + 1):
        ds[k + i] = Fraction(math.comb(k, i) * (-1) ** i)
    s = [Fraction(0)] + [c / (p + 1) for p, c in enumerate(ds)]
    total = sum(s)
    s = [c / total for c in s]
    i = [Fraction(0)] + [c / (p + 1) for p, c in enumerate(s)]
    return tuple(float(c) for c in s[::-1]), tuple(float(c) for c in i[::-1])


_S_COEFFS, _I_COEFFS = _smoothstep_coeffs()


def _polyval(coeffs, u):
    out = jnp.zeros_like(u)
    for c in coeffs:
        out = out * u + c
    return out


def smoothstep(u):
    """C⁷ step: 0 for u ≤ 0, 1 for u ≥ 1, a degree-15 polynomial between."""
    return _polyval(_S_COEFFS, jnp.clip(u, 0.0, 1.0))


def smoothstep_integral(u):
    """∫₀ᵘ smoothstep, valid for every u (linear, slope 1, for u ≥ 1)."""
    uc = jnp.clip(u, 0.0, 1.0)
    return _polyval(_I_COEFFS, uc) + jnp.maximum(u - 1.0, 0.0)


class LoadAttitude(eqx.Module):
    """Load attitude motion as roll-pitch-yaw angles (rad) of time:

    `roll = tilt·sin(tilt_freq·t)`, `pitch = tilt·sin(tilt_freq·t + π/3)`,
    `yaw = yaw + yaw_rate·t`. The default is a level, non-rotating load.

    - `yaw`: rad, initial yaw. `yaw_rate`: rad/s.
    - `tilt`: rad, amplitude of the small tilt oscillation, |tilt| ≤ π/6.
    - `tilt_freq`: rad/s, ≥ 0.
    """

    yaw: Float[Array, ""]
    yaw_rate: Float[Array, ""]
    tilt: Float[Array, ""]
    tilt_freq: Float[Array, ""]

    def __init__(self, yaw=0.0, yaw_rate=0.0, tilt=0.0, tilt_freq=1.0):
        c = "LoadAttitude"
        self.yaw = _arr(c, "yaw", yaw)
        self.yaw_rate = _arr(c, "yaw_rate", yaw_rate)
        self.tilt = _arr(c, "tilt", tilt)
        self.tilt_freq = _arr(c, "tilt_freq", tilt_freq)
        _check(c, "tilt", self.tilt, lambda v: abs(v) <= math.pi / 6, "in [-π/6, π/6] rad")
        _check(c, "tilt_freq", self.tilt_freq, lambda v: v >= 0, ">= 0 rad/s")
        _check_rate(c, "tilt_freq", self.tilt_freq, ("tilt_freq", "tilt·tilt_freq^7"), lambda a, w: (a, w),
                    self.tilt, self.tilt_freq)
        _check_rate(c, "yaw_rate", self.yaw_rate, ("yaw_rate", "yaw_rate^7"), lambda w: (1.0, w),
                    self.yaw_rate)

    def __call__(self, t) -> Float[Array, " 3"]:
        ph = self.tilt_freq * t
        return jnp.stack([self.tilt * jnp.sin(ph), self.tilt * jnp.sin(ph + math.pi / 3),
                          self.yaw + self.yaw_rate * t])


class AbstractTrajectory(eqx.Module):
    """A load pose reference `t ↦ (position (3,) world, rot (3,3) body→world)`."""

    attitude: eqx.AbstractVar[LoadAttitude]

    @abc.abstractmethod
    def position(self, t) -> Float[Array, " 3"]:
        raise NotImplementedError

    def rot(self, t) -> Float[Array, "3 3"]:
        return rpy_to_rot(self.attitude(t))

    def rot_series(self, t, order: int) -> Float[Array, "k 3 3"]:
        """(order+1, 3, 3): `[R_L, Ṙ_L, …, R_L⁽ᵒʳᵈᵉʳ⁾]` at `t`, exact.

        Same values as differentiating `rot`, computed cheaply: the cosine and sine
        series of the three angles (Taylor mode), each elementary rotation linear in
        them, and the product `Rz Ry Rx` by the Leibniz rule.
        """
        from jax.experimental import jet

        t = jnp.asarray(t, dtype=float)
        one, zero = jnp.ones_like(t), jnp.zeros_like(t)
        tser = ((one,) + (zero,) * (order - 1),)
        c0, cs = jet.jet(lambda t: jnp.cos(self.attitude(t)), (t,), tser)
        s0, ss = jet.jet(lambda t: jnp.sin(self.attitude(t)), (t,), tser)
        c = jnp.stack([c0, *cs])  # (K+1, 3): roll, pitch, yaw
        s = jnp.stack([s0, *ss])
        unit = jnp.zeros(order + 1).at[0].set(1.0)
        elem = [jnp.einsum("k,ij->kij", c[:, a], _COS[a]) + jnp.einsum("k,ij->kij", s[:, a], _SIN[a])
                + jnp.einsum("k,ij->kij", unit, _ONE[a]) for a in range(3)]
        b = jnp.asarray(_leibniz(order))
        ryx = jnp.einsum("kij,iab,jbc->kac", b, elem[1], elem[0])
        return jnp.einsum("kij,iab,jbc->kac", b, elem[2], ryx)


def _axis_parts():
    """Rx, Ry, Rz as `cos·COS + sin·SIN + ONE` (constant 3×3 matrices)."""
    cos = np.zeros((3, 3, 3))
    sin = np.zeros((3, 3, 3))
    one = np.zeros((3, 3, 3))
    for a in range(3):
        i, j = [k for k in range(3) if k != a]
        cos[a, i, i] = cos[a, j, j] = 1.0
        sign = -1.0 if a == 1 else 1.0  # Ry has +sin above the diagonal
        sin[a, j, i], sin[a, i, j] = sign, -sign
        one[a, a, a] = 1.0
    return cos, sin, one


_COS, _SIN, _ONE = _axis_parts()


def _leibniz(order: int) -> np.ndarray:
    """(K+1, K+1, K+1) with `b[k, j, k−j] = C(k, j)`: `(fg)⁽ᵏ⁾ = Σ_jk b f⁽ʲ⁾ g⁽ˡ⁾`."""
    b = np.zeros((order + 1,) * 3)
    for k in range(order + 1):
        for j in range(k + 1):
            b[k, j, k - j] = math.comb(k, j)
    return b


def taylor(fn, order: int):
    """`t ↦ (fn(t), fn'(t), …, fn⁽ᵒʳᵈᵉʳ⁾(t))` by nested forward-mode autodiff.

    `fn` maps a scalar time to a PyTree of arrays; so does each derivative.
    """
    if order == 0:
        return lambda t: (fn(t),)
    lower = taylor(fn, order - 1)

    def f(t):
        primals, tangents = jax.jvp(lower, (t,), (jnp.ones_like(t),))
        return (*primals, tangents[-1])

    return f


@eqx.filter_jit
def derivatives(traj: AbstractTrajectory, t, order: int = 2) -> Float[Array, "k 3"]:
    """(order+1, 3): position and its first `order` time derivatives, world frame
    (Taylor-mode autodiff; jitted, `order` static)."""
    from jax.experimental import jet

    t = jnp.asarray(t, dtype=float)
    if order == 0:
        return traj.position(t)[None]
    one, zero = jnp.ones_like(t), jnp.zeros_like(t)
    p, s = jet.jet(traj.position, (t,), ((one,) + (zero,) * (order - 1),))
    return jnp.stack([p, *s])


def angular_velocity(traj: AbstractTrajectory, t):
    """Load angular velocity Ω_L (3,, rad/s) and acceleration Ω̇_L (3,, rad/s²),
    both in the **load body** frame: `Ω̂ = RᵀṘ`, `Ω̂̇ = skew(RᵀR̈)`."""
    t = jnp.asarray(t, dtype=float)
    r, rd, rdd = taylor(traj.rot, 2)(t)
    return vee(r.T @ rd), vee(r.T @ rdd)


class Hover(AbstractTrajectory):
    """The load at rest at `pos` (3,) m, world."""

    pos: Float[Array, " 3"]
    attitude: LoadAttitude

    def __init__(self, pos=(0.0, 0.0, 0.0), attitude: LoadAttitude | None = None):
        self.pos = _arr("Hover", "pos", pos, (3,))
        self.attitude = _attitude("Hover", attitude)

    def position(self, t):
        return self.pos + 0.0 * t


def _omega(cls, radius, speed, period, default_speed):
    if speed is not None and period is not None:
        _fail(cls, "speed", "give either speed or period, not both")
    if period is not None:
        period = _arr(cls, "period", period)
        _check(cls, "period", period, lambda v: v > 0, "> 0 s")
        omega = 2 * jnp.pi / period
        _check_rate(cls, "period", period, ("ω = 2π/period", "radius·ω^7"), lambda r, p: (r, 2 * np.pi / p),
                    radius, period)
        return omega
    name = "radius" if speed is None else "speed"
    speed = _arr(cls, "speed", default_speed if speed is None else speed)
    _check(cls, "speed", speed, lambda v: v > 0, "> 0 m/s")
    omega = speed / radius
    _check_rate(cls, name, radius if name == "radius" else speed, ("ω = speed/radius", "radius·ω^7"),
                lambda r, v: (r, v / r), radius, speed)
    return omega


class Circle(AbstractTrajectory):
    """Horizontal circle `c + r(cos θ, sin θ, 0) + h e₃`, θ = ω t + phase.

    - `radius`: m, > 0. Either `speed` (m/s, > 0; default 5) or `period` (s, > 0).
    - `height`: m (world z). `phase`: rad. `center`: (2,) m, world x, y.

    The paper's circle is `Circle(radius=2, speed=5)` (period 2.513 s).
    """

    radius: Float[Array, ""]
    omega: Float[Array, ""]
    height: Float[Array, ""]
    phase: Float[Array, ""]
    center: Float[Array, " 2"]
    attitude: LoadAttitude

    def __init__(self, radius=2.0, speed=None, period=None, height=0.0, phase=0.0,
                 center=(0.0, 0.0), attitude: LoadAttitude | None = None):
        c = "Circle"
        self.radius = _arr(c, "radius", radius)
        _check(c, "radius", self.radius, lambda v: v > 0, "> 0 m")
        self.omega = _omega(c, self.radius, speed, period, 5.0)
        self.height = _arr(c, "height", height)
        self.phase = _arr(c, "phase", phase)
        self.center = _arr(c, "center", center, (2,))
        self.attitude = _attitude(c, attitude)

    @property
    def period(self):
        return 2 * jnp.pi / self.omega

    def position(self, t):
        th = self.omega * t + self.phase
        return jnp.stack([self.center[0] + self.radius * jnp.cos(th),
                          self.center[1] + self.radius * jnp.sin(th), self.height + 0.0 * t])


class HoverThenCircle(AbstractTrajectory):
    """From rest on the circle into the steady circle of `Circle`.

    The angular rate is `θ̇ = ω S(t / ramp)` with the C⁷ `smoothstep` S, so the load
    is at rest (all derivatives zero) for t ≤ 0 and flies the steady circle for
    t ≥ `ramp`; the blend is a degree-15/16 polynomial between.

    - `radius` m, `speed` m/s (default 5) or `period` s of the final circle.
    - `ramp`: s, > 0 (default 2). `height`, `phase`, `center`: as `Circle`.
    """

    radius: Float[Array, ""]
    omega: Float[Array, ""]
    ramp: Float[Array, ""]
    height: Float[Array, ""]
    phase: Float[Array, ""]
    center: Float[Array, " 2"]
    attitude: LoadAttitude

    def __init__(self, radius=2.0, speed=None, period=None, ramp=2.0, height=0.0, phase=0.0,
                 center=(0.0, 0.0), attitude: LoadAttitude | None = None):
        c = "HoverThenCircle"
        self.radius = _arr(c, "radius", radius)
        _check(c, "radius", self.radius, lambda v: v > 0, "> 0 m")
        self.omega = _omega(c, self.radius, speed, period, 5.0)
        self.ramp = _arr(c, "ramp", ramp)
        _check(c, "ramp", self.ramp, lambda v: v > 0, "> 0 s")
        _check_rate(c, "ramp", self.ramp, ("1/ramp", "radius·ω·ramp/ramp^7"),
                    lambda r, w, T: (r * w * T, 1 / T), self.radius, self.omega, self.ramp)
        self.height = _arr(c, "height", height)
        self.phase = _arr(c, "phase", phase)
        self.center = _arr(c, "center", center, (2,))
        self.attitude = _attitude(c, attitude)

    def position(self, t):
        th = self.phase + self.omega * self.ramp * smoothstep_integral(t / self.ramp)
        return jnp.stack([self.center[0] + self.radius * jnp.cos(th),
                          self.center[1] + self.radius * jnp.sin(th), self.height + 0.0 * t])


class Figure8(AbstractTrajectory):
    """Lemniscate of Gerono `c + (A sin ωt, (A/2) sin 2ωt, h)`, ω = 2π/period.

    - `amplitude` A: m, > 0. `period`: s, > 0. `height`: m. `center`: (2,) m.
    """

    amplitude: Float[Array, ""]
    omega: Float[Array, ""]
    height: Float[Array, ""]
    center: Float[Array, " 2"]
    attitude: LoadAttitude

    def __init__(self, amplitude=2.0, period=5.0, height=0.0, center=(0.0, 0.0),
                 attitude: LoadAttitude | None = None):
        c = "Figure8"
        self.amplitude = _arr(c, "amplitude", amplitude)
        _check(c, "amplitude", self.amplitude, lambda v: v > 0, "> 0 m")
        period = _arr(c, "period", period)
        _check(c, "period", period, lambda v: v > 0, "> 0 s")
        self.omega = 2 * jnp.pi / period
        _check_rate(c, "period", period, ("2ω = 4π/period", "amplitude·(2ω)^7"),
                    lambda a, p: (a, 4 * np.pi / p), self.amplitude, period)
        self.height = _arr(c, "height", height)
        self.center = _arr(c, "center", center, (2,))
        self.attitude = _attitude(c, attitude)

    def position(self, t):
        s = self.omega * t
        return jnp.stack([self.center[0] + self.amplitude * jnp.sin(s),
                          self.center[1] + 0.5 * self.amplitude * jnp.sin(2 * s),
                          self.height + 0.0 * t])


class Lissajous(AbstractTrajectory):
    """`center + amplitude · sin(omega t + phase)` per axis.

    - `amplitude`: (3,) m, ≥ 0. `omega`: (3,) rad/s, ≥ 0. `phase`: (3,) rad.
    - `center`: (3,) m, world.
    """

    amplitude: Float[Array, " 3"]
    omega: Float[Array, " 3"]
    phase: Float[Array, " 3"]
    center: Float[Array, " 3"]
    attitude: LoadAttitude

    def __init__(self, amplitude=(1.0, 1.0, 0.2), omega=(1.0, 2.0, 3.0), phase=(0.0, 0.0, 0.0),
                 center=(0.0, 0.0, 0.0), attitude: LoadAttitude | None = None):
        c = "Lissajous"
        self.amplitude = _arr(c, "amplitude", amplitude, (3,))
        _check(c, "amplitude", self.amplitude, lambda v: np.all(v >= 0), ">= 0 m")
        self.omega = _arr(c, "omega", omega, (3,))
        _check(c, "omega", self.omega, lambda v: np.all(v >= 0), ">= 0 rad/s")
        _check_rate(c, "omega", self.omega, ("omega", "amplitude·omega^7"), lambda a, w: (a, w),
                    self.amplitude, self.omega)
        self.phase = _arr(c, "phase", phase, (3,))
        self.center = _arr(c, "center", center, (3,))
        self.attitude = _attitude(c, attitude)

    def position(self, t):
        return self.center + self.amplitude * jnp.sin(self.omega * t + self.phase)


class RestToRest(AbstractTrajectory):
    """From rest at `start` to rest at `end` (both (3,) m, world) in `duration` s,
    `x = start + (end − start) S((t − t0)/duration)` with the C⁷ `smoothstep` S
    (a degree-15 polynomial; every derivative up to the 7th is zero at both ends)."""

    start: Float[Array, " 3"]
    end: Float[Array, " 3"]
    duration: Float[Array, ""]
    t0: Float[Array, ""]
    attitude: LoadAttitude

    def __init__(self, start=(0.0, 0.0, 0.0), end=(2.0, 0.0, 1.0), duration=3.0, t0=0.0,
                 attitude: LoadAttitude | None = None):
        c = "RestToRest"
        self.start = _arr(c, "start", start, (3,))
        self.end = _arr(c, "end", end, (3,))
        self.duration = _arr(c, "duration", duration)
        _check(c, "duration", self.duration, lambda v: v > 0, "> 0 s")
        _check_rate(c, "duration", self.duration, ("1/duration", "|end − start|/duration^7"),
                    lambda a, b, T: (np.linalg.norm(b - a), 1 / T), self.start, self.end, self.duration)
        self.t0 = _arr(c, "t0", t0)
        self.attitude = _attitude(c, attitude)

    def position(self, t):
        return self.start + (self.end - self.start) * smoothstep((t - self.t0) / self.duration)


TRAJECTORIES = {
    "hover": Hover,
    "circle": Circle,
    "hover-then-circle": HoverThenCircle,
    "figure8": Figure8,
    "lissajous": Lissajous,
    "rest-to-rest": RestToRest,
}


def make_trajectory(name: str, **kwargs) -> AbstractTrajectory:
    """A trajectory by name (see `TRAJECTORIES`) with keyword settings."""
    if name not in TRAJECTORIES:
        raise ConfigError(f"trajectory: unknown trajectory {name!r}; allowed {sorted(TRAJECTORIES)}")
    return TRAJECTORIES[name](**kwargs)
