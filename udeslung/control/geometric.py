"""Geometric tracking control on SE(3) for each drone (Lee, Leok & McClamroch, CDC 2010).

Each drone i follows a reference (`DroneReference` of the flatness map, or any object
with the same fields) with feed-forward thrust and moment:

    e_x = x − x_d,  e_v = v − v_d                                   (world)
    F   = f_d R_d e₃ + m_c,i g e₃ − k_x e_x − k_v e_v                 (world, N)
    f   = F · R e₃   (saturated to [0, f_max], `thrust_max`)          (N)
    b₃c = F / |F|,   b₂c ∝ b₃c × R_d e₁,   R_c = [b₂c × b₃c, b₂c, b₃c]
    e_R = ½ vee(R_cᵀ R − Rᵀ R_c),   e_Ω = Ω − Rᵀ R_c Ω_d              (body)
    M   = −k_R e_R − k_Ω e_Ω + Ω × J Ω − J(Ω̂ Rᵀ R_c Ω_d − Rᵀ R_c Ω̇_d)   (body, N m)

`f_d R_d e₃ = m(ẍ_d + g e₃) + c ẋ_d − (cable force on the drone)` is the reference
thrust vector: it carries the feed-forward of the cable force. The optional term
`m_c,i g e₃` adds the weight of cable i, which a massless reference does not know and
which a hovering drone carries in full (`docs/control.md`). The commanded attitude
rates are approximated by the reference's (Ω_c ≈ Ω_d, Ω̇_c ≈ Ω̇_d); on the reference
(R = R_c = R_d) the law returns exactly `f_d` and `M_d = J Ω̇_d + Ω_d × J Ω_d`.
"""

import reprlib
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError
from ..system.inputs import AbstractInputs, cubic_evaluate, hermite_coefficients
from ..system.params import SystemParams, _concrete
from ..system.rotations import hat, vee
from .flatness import DroneReference, FlatnessMap
from .flatness import sample as flat_sample

__all__ = ["ConstantReference", "ControllerGains", "GeometricController", "SampledReference",
           "hover_reference", "sample_reference"]

_E3 = np.array([0.0, 0.0, 1.0])  # world z (up); NumPy, so that importing starts no JAX backend


def _gain(name: str, x):
    try:
        return jnp.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"ControllerGains.{name}: expected a number or an array of numbers > 0, "
                         f"got {reprlib.repr(x)}") from None


class ControllerGains(eqx.Module):
    """Gains of the geometric controller, one set per drone (SI units).

    - `kx` (n,) N/m and `kv` (n,) N s/m: position and velocity gains, > 0.
    - `kr` (n, 3) N m/rad and `komega` (n, 3) N m s/rad: attitude and body-rate gains
      per body axis, > 0.
    - `n`: the number of drones, an integer >= 1 (default: from the gains' shapes);
      gains given as scalars or per-axis (3,) are broadcast to it.

    `ControllerGains.default(params)` derives them from the masses and inertias.
    """

    kx: Float[Array, " n"]
    kv: Float[Array, " n"]
    kr: Float[Array, "n 3"]
    komega: Float[Array, "n 3"]

    def __init__(self, kx, kv, kr, komega, n: int | None = None):
        kx, kv = _gain("kx", kx), _gain("kv", kv)
        kr, komega = _gain("kr", kr), _gain("komega", komega)
        if n is not None and (isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 1):
            raise ConfigError(f"ControllerGains.n: must be an integer >= 1 (drones), got {n!r}")
        if n is None:
            n = next((a.shape[0] for a in (kx, kv) if a.ndim == 1), None)
            n = n or next((a.shape[0] for a in (kr, komega) if a.ndim == 2), 1)
        for name, a, shape in (("kx", kx, ()), ("kv", kv, ()), ("kr", kr, (3,)), ("komega", komega, (3,))):
            if a.shape not in ((n, *shape), shape, ()):
                raise ConfigError(f"ControllerGains.{name}: expected shape {(n, *shape)}, got {a.shape}")
        self.kx = jnp.broadcast_to(kx, (n,))
        self.kv = jnp.broadcast_to(kv, (n,))
        self.kr = jnp.broadcast_to(kr, (n, 3))
        self.komega = jnp.broadcast_to(komega, (n, 3))

    def __check_init__(self):
        for name in ("kx", "kv", "kr", "komega"):
            v = _concrete(getattr(self, name))
            if v is not None and not (np.all(np.isfinite(v)) and np.all(v > 0)):
                msg = f"ControllerGains.{name}: every gain must be finite and > 0, got {v}"
                raise ConfigError(" ".join(msg.split()))  # one line (array reprs)

    @classmethod
    def default(cls, params: SystemParams, *, position_bandwidth: float = 3.0,
                attitude_bandwidth: float = 25.0, damping: float = 1.0) -> "ControllerGains":
        """Gains placing each loop's poles at a bandwidth (rad/s) with a damping ratio.

        Position loop: `k_x = M ω_p²`, `k_v = 2ζ M ω_p` with M = m_i + m_L/n + m_c,i
        (the mass a drone moves at low frequency). Attitude loop, per body axis:
        `k_R = J_aa ω_a²`, `k_Ω = 2ζ J_aa ω_a` (J_aa the diagonal of J_i). The
        defaults (3 rad/s, 25 rad/s, ζ = 1) keep the attitude loop well above the
        position loop and the cable pendulum for the seed, x500 and rotortm presets.
        """
        for name, v in (("position_bandwidth", position_bandwidth),
                        ("attitude_bandwidth", attitude_bandwidth), ("damping", damping)):
            if not (_is_real(v) and np.isfinite(v) and v > 0):
                raise ConfigError(f"ControllerGains.default.{name}: must be finite and > 0, got {v!r}")
        m = params.drone_mass + params.load_mass / params.n + params.cable_mass
        j = jnp.diagonal(params.drone_inertia, axis1=-2, axis2=-1)
        wp, wa = position_bandwidth, attitude_bandwidth
        return cls(kx=m * wp**2, kv=2 * damping * m * wp, kr=j * wa**2, komega=2 * damping * j * wa)


def _is_real(v) -> bool:
    """A real scalar (a Python or NumPy number, a 0-d array), not a string or None."""
    return np.ndim(v) == 0 and np.asarray(v).dtype.kind in "biuf"


# A reference that does not change in time (hover): a `DroneReference` whose
# `drone_reference(t)` returns itself.
ConstantReference = DroneReference


class SampledReference(eqx.Module):
    """A reference tabulated on a time grid and interpolated (C¹ cubic Hermite,
    `udeslung.system.inputs.hermite_coefficients`, diffrax's backward-Hermite interpolant),
    field by field.

    The flatness map differentiates the load trajectory to sixth order at every call;
    inside an ODE right-hand side that dominates compile and run time. Tabulating it
    once (`SampledReference.tabulate(fm, t0, t1, dt)`) costs one vmapped evaluation;
    the interpolation error is O(dt³) in the positions. Outside [t0, t1] the end
    values are held. `drone_reference(t)` returns the same PyTree type as the
    tabulated object's.
    """

    interp: diffrax.CubicInterpolation

    @classmethod
    def tabulate(cls, reference, t0: float, t1: float, dt: float = 2e-3) -> "SampledReference":
        """Sample `reference.drone_reference` on `[t0, t1]` every ≈ `dt` s (> 0)."""
        for name, v in (("t0", t0), ("t1", t1), ("dt", dt)):
            if not (_is_real(v) and np.isfinite(v)):
                raise ConfigError(f"SampledReference.{name}: must be a finite number (s), got {v!r}")
        if not dt > 0:
            raise ConfigError(f"SampledReference.dt: must be finite and > 0 s, got {dt}")
        if not t1 > t0:
            raise ConfigError(f"SampledReference.t1: must be > t0 = {t0}, got {t1}")
        k = max(int(np.ceil((t1 - t0) / dt)), 3)
        ts = np.linspace(t0, t1, k + 1)
        # fixed-size chunks: one compiled program serves every duration
        pad = -ts.size % _CHUNK
        grid = np.concatenate([ts, ts[-1] + (ts[1] - ts[0]) * np.arange(1, pad + 1)])
        parts = [sample_reference(reference, jnp.asarray(c)) for c in grid.reshape(-1, _CHUNK)]
        ys = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x)[: ts.size], *parts)
        coeffs = jax.tree_util.tree_map(jnp.asarray, hermite_coefficients(ts, ys))
        return cls(interp=diffrax.CubicInterpolation(jnp.asarray(ts), coeffs))

    def drone_reference(self, t):
        return cubic_evaluate(self.interp.ts, self.interp.coeffs, t)


_CHUNK = 256


def sample_reference(reference, ts):
    """`reference.drone_reference` at every time of `ts` (T,) s, with a leading T axis,
    in compiled calls: for a `FlatnessMap`, the two stages of `flatness.sample` (the
    load's derivatives, then the rest, whose program every trajectory shares); for any
    other reference, one vmapped call (one compile per reference type and grid size)."""
    if isinstance(reference, FlatnessMap):
        return flat_sample(reference, ts).drones
    return _sample_vmapped(reference, ts)


@eqx.filter_jit
def _sample_vmapped(reference, ts):
    return jax.vmap(reference.drone_reference)(ts)


def hover_reference(params: SystemParams, *, load_pos=(0.0, 0.0, 0.0)) -> ConstantReference:
    """Hover of the massless-cable system: drones straight above the attachment points
    (level load at `load_pos`, world), thrust `m_i g + T_i` with the hover tensions."""
    from ..scenarios import hover_tensions

    t = hover_tensions(params)
    n = params.n
    pos = (np.asarray(load_pos, dtype=float)[None, :] + np.asarray(params.attach)
           + np.asarray(params.cable_length)[:, None] * np.array([[0.0, 0.0, 1.0]]))
    z = jnp.zeros((n, 3))
    return ConstantReference(pos=jnp.asarray(pos), vel=z, acc=z, jerk=z,
                             rot=jnp.broadcast_to(jnp.eye(3), (n, 3, 3)), omega=z, alpha=z,
                             thrust=jnp.asarray(np.asarray(params.drone_mass) * float(params.g) + t),
                             moment=z)


class GeometricController(AbstractInputs):
    """Closed-loop drone inputs: the SE(3) tracking law of the module docstring.

    **Fields:**

    - `reference`: an object with `drone_reference(t)` returning the drone references
      (`udeslung.control.flatness.FlatnessMap`, `ConstantReference`, …).
    - `gains`: `ControllerGains` (n drones).
    - `cable_weight_feedforward`: add each cable's weight `m_c,i g e₃` to the thrust
      vector (static; default True).

    `__call__(t, state, params)` returns thrust (n,) N and moment (n, 3) N m in the
    drone body frames, from the state it sees (full-state feedback, no delay).
    """

    reference: eqx.Module | Callable
    gains: ControllerGains
    cable_weight_feedforward: bool = eqx.field(static=True, default=True)

    def __call__(self, t, state, params):
        ref = self.reference.drone_reference(t)
        g = self.gains
        d = state.drones
        r = d.rot
        e_x = d.pos - ref.pos
        e_v = d.vel - ref.vel
        f_ref = ref.thrust[:, None] * ref.rot[..., :, 2]
        if self.cable_weight_feedforward:
            f_ref = f_ref + (params.cable_mass * params.g)[:, None] * _E3[None, :]
        force = f_ref - g.kx[:, None] * e_x - g.kv[:, None] * e_v
        thrust = jnp.clip(jnp.sum(force * r[..., :, 2], axis=-1), 0.0, params.thrust_max)  # saturated

        b3 = force / jnp.linalg.norm(force, axis=-1, keepdims=True)
        b2 = jnp.cross(b3, ref.rot[..., :, 0])
        b2 = b2 / jnp.linalg.norm(b2, axis=-1, keepdims=True)
        rc = jnp.stack([jnp.cross(b2, b3), b2, b3], axis=-1)

        rt_rc = jnp.einsum("nji,njk->nik", r, rc)  # Rᵀ R_c
        e_r = 0.5 * vee(jnp.swapaxes(rt_rc, -1, -2) - rt_rc)
        w_c = jnp.einsum("nij,nj->ni", rt_rc, ref.omega)
        a_c = jnp.einsum("nij,nj->ni", rt_rc, ref.alpha)
        e_w = d.omega - w_c
        jw = jnp.einsum("nij,nj->ni", params.drone_inertia, d.omega)
        ff = jnp.einsum("nij,nj->ni", params.drone_inertia,
                        jnp.einsum("nij,nj->ni", hat(d.omega), w_c) - a_c)
        moment = -g.kr * e_r - g.komega * e_w + jnp.cross(d.omega, jw) - ff
        return thrust, moment
