"""Exact statics of an elastic catenary between two fixed points.

A cable of unstretched length L₀, weight per unstretched length w = m_c g / L₀ (N/m)
and axial rigidity EA (N) hangs between the points A and B (world frame, z up). With
p the unstretched arclength measured from the (possibly virtual) lowest point and H
the horizontal tension (N), the cable's shape in its vertical plane is

    x(p) = (H/w) asinh(w p / H) + H p / EA
    z(p) = √((H/w)² + p²) + w p² / (2 EA)

its vertical force V(p) = w p and tension T(p) = √(H² + w² p²). The ends sit at
p_A and p_B = p_A + L₀; `solve_catenary` finds H and p_A from the end positions with
a Newton iteration. The forces the cable applies to the supports are

    F_A = H e_h + w p_A e₃,    F_B = −H e_h − w p_B e₃     (e_h: horizontal unit A → B)

so their horizontal parts are opposite and F_A + F_B = −w L₀ e₃ (the cable's weight).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError, SolverError

__all__ = ["Catenary", "solve_catenary"]


class Catenary(eqx.Module):
    """Solution of `solve_catenary` (SI units, world frame).

    - `horizontal_tension` H () N; `p_a`, `p_b` () m: arclength coordinates of the ends.
    - `w` () N/m, `ea` () N, `a`, `b` (3,) m: the problem.
    - `e_h` (3,): horizontal unit vector from A to B.
    - `residual` () m: |end-position error| after the Newton iteration.
    """

    horizontal_tension: Float[Array, ""]
    p_a: Float[Array, ""]
    p_b: Float[Array, ""]
    w: Float[Array, ""]
    ea: Float[Array, ""]
    a: Float[Array, " 3"]
    b: Float[Array, " 3"]
    e_h: Float[Array, " 3"]
    residual: Float[Array, ""]

    @property
    def force_on_a(self) -> Float[Array, " 3"]:
        """Force (3,) N, world, the cable applies to support A."""
        return self.horizontal_tension * self.e_h + self.w * self.p_a * jnp.array([0.0, 0.0, 1.0])

    @property
    def force_on_b(self) -> Float[Array, " 3"]:
        """Force (3,) N, world, the cable applies to support B."""
        return -self.horizontal_tension * self.e_h - self.w * self.p_b * jnp.array([0.0, 0.0, 1.0])

    def tension(self, p) -> Array:
        """Tension T(p) = √(H² + w² p²), N, at arclength coordinate(s) p."""
        return jnp.sqrt(self.horizontal_tension**2 + (self.w * p) ** 2)

    def points(self, s) -> Float[Array, "k 3"]:
        """World positions (k, 3) of the material points at unstretched arclength
        `s` (k,) from A (0 ≤ s ≤ L₀)."""
        p = self.p_a + jnp.asarray(s)
        h = self.horizontal_tension
        dx = _x(p, h, self.w, self.ea) - _x(self.p_a, h, self.w, self.ea)
        dz = _z(p, h, self.w, self.ea) - _z(self.p_a, h, self.w, self.ea)
        return self.a[None, :] + dx[:, None] * self.e_h[None, :] + dz[:, None] * jnp.array([[0.0, 0.0, 1.0]])


def _x(p, h, w, ea):
    return (h / w) * jnp.arcsinh(w * p / h) + h * p / ea


def _z(p, h, w, ea):
    return jnp.sqrt((h / w) ** 2 + p**2) + w * p**2 / (2 * ea)


def solve_catenary(a, b, length, mass, ea, g=9.81, *, iterations: int = 60) -> Catenary:
    """Elastic catenary between fixed points `a`, `b` (3,) m, world frame.

    **Arguments:** `length` L₀ (m, unstretched, > 0), `mass` (kg, > 0, whole cable),
    `ea` (N, > 0), `g` (m/s², > 0). The ends must not lie on one vertical line
    (horizontal span > 1e-9 m). Newton's method on (log H, p_A), started from the
    parabolic estimate; raises `SolverError` if it does not converge (residual > 1e-9 m)
    when called outside `jit`.
    """
    a = jnp.asarray(a, dtype=float)
    b = jnp.asarray(b, dtype=float)
    for name, v, ok in (("length", length, "> 0 m"), ("mass", mass, "> 0 kg"), ("ea", ea, "> 0 N"),
                        ("g", g, "> 0 m/s^2")):
        if not isinstance(v, jax.core.Tracer) and not (np.isfinite(v) and float(v) > 0):
            raise ConfigError(f"solve_catenary.{name}: must be {ok}, got {v}")
    length = jnp.asarray(length, dtype=float)
    w = jnp.asarray(mass, dtype=float) * g / length
    ea = jnp.asarray(ea, dtype=float)
    d = b - a
    span = jnp.sqrt(d[0] ** 2 + d[1] ** 2)
    if not isinstance(span, jax.core.Tracer) and float(span) < 1e-9:
        raise ConfigError("solve_catenary.a/b: the ends lie on one vertical line (no horizontal span)")
    e_h = jnp.array([d[0], d[1], 0.0]) / span
    dz = d[2]

    def residual(y):
        h = jnp.exp(y[0])
        pa = y[1]
        pb = pa + length
        return jnp.stack([_x(pb, h, w, ea) - _x(pa, h, w, ea) - span,
                          _z(pb, h, w, ea) - _z(pa, h, w, ea) - dz])

    # Irvine's parabolic start: λ from the slack ratio, V_B = w/2 (dz coth λ + L₀)
    ratio = (length**2 - dz**2) / span**2 - 1.0
    lam = jnp.where(ratio > 1e-6, jnp.sqrt(3.0 * jnp.maximum(ratio, 1e-6)), 0.2)
    h0 = jnp.abs(w * span / (2 * lam))
    pb0 = 0.5 * (dz / jnp.tanh(lam) + length)
    y0 = jnp.stack([jnp.log(h0), pb0 - length])

    def step(_, y):
        r = residual(y)
        jac = jax.jacfwd(residual)(y)
        dy = jnp.linalg.solve(jac, -r)
        # damp steps that would change H by more than a factor e
        scale = jnp.minimum(1.0, 1.0 / jnp.maximum(jnp.abs(dy[0]), 1e-300))
        return y + scale * dy

    y = jax.lax.fori_loop(0, iterations, step, y0)
    res = jnp.sqrt(jnp.sum(residual(y) ** 2))
    if not isinstance(res, jax.core.Tracer) and not float(res) < 1e-9:
        raise SolverError(f"solve_catenary: Newton iteration did not converge (residual {float(res):.3g} m)")
    return Catenary(horizontal_tension=jnp.exp(y[0]), p_a=y[1], p_b=y[1] + length, w=w, ea=ea, a=a, b=b,
                    e_h=e_h, residual=res)
