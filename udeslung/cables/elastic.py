"""Massless, tension-only spring–damper cables."""

import jax.numpy as jnp

from ._base import AbstractCableModel, CableForces, Correction, soft_plus
from ._spring import axial_force, tension_only
from .rigid import cable_geometry

__all__ = ["ElasticCable"]


class ElasticCable(AbstractCableModel):
    """Massless, tension-only spring–damper cables.

    Stretch `s = |x_i − p_i| − l_i`, rate `ṡ`; stiffness `EA/l`, damping `C/l`
    (`SystemParams.cable_ea`, `.cable_damping`). Tension
    `T = max(0, (EA/l)·s + (C/l)·ṡ)` while `s > 0`, else 0: the cable goes slack
    naturally and never pushes.
    """

    def _law(self, params, state):
        """`(unit vectors q drone → attachment (n, 3), stretch (n,) m, axial force (n,) N)`."""
        d, ddot, length, q = cable_geometry(params, state)
        l0 = params.cable_length
        stretch = length - l0
        rate = jnp.sum(d * ddot, axis=-1) / length
        return q, stretch, axial_force(stretch, rate, params.cable_ea / l0, params.cable_damping / l0)

    def __call__(self, t, state, params, ext) -> CableForces:
        q, stretch, force = self._law(params, state)
        tension = tension_only(force, stretch)
        on_drone = tension[:, None] * q
        return CableForces(on_drone=on_drone, on_load=-on_drone, tension=tension)

    def potential_energy(self, params, state):
        """Elastic energy Σ ½ (EA/l) s₊² in J."""
        _, _, length, _ = cable_geometry(params, state)
        s = jnp.maximum(length - params.cable_length, 0.0)
        return jnp.sum(0.5 * params.cable_ea / params.cable_length * s**2)

    def corrected(self, t, state, params, ext, correction: Correction) -> CableForces:
        """The spring–damper tension plus the learned tension correction, kept ≥ 0 by
        the soft clamp (`T = soft₊(T_spring + ΔT)`, ε = `correction.smoothing`; where
        the cable is slack the spring part is 0), along the cable, and the learned end
        forces added."""
        q, stretch, force = self._law(params, state)
        tension = soft_plus(jnp.where(stretch > 0, force, 0.0) + correction.tension, correction.smoothing)
        return CableForces(on_drone=tension[:, None] * q + correction.on_drone,
                           on_load=-tension[:, None] * q + correction.on_load, tension=tension)
