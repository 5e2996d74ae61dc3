import jax.numpy as jnp

from ._base import AbstractCableModel, CableForces
from .rigid import cable_geometry


class ElasticCable(AbstractCableModel):
    """Massless, tension-only spring–damper cables.

    Stretch `s = |x_i − p_i| − l_i`, rate `ṡ`; stiffness `EA/l`, damping `C/l`
    (`SystemParams.cable_ea`, `.cable_damping`). Tension
    `T = max(0, (EA/l)·s + (C/l)·ṡ)` while `s > 0`, else 0: the cable goes slack
    naturally and never pushes.
    """

    def __call__(self, t, state, params, ext) -> CableForces:
        d, ddot, length, q = cable_geometry(params, state)
        l0 = params.cable_length
        stretch = length - l0
        rate = jnp.sum(d * ddot, axis=-1) / length
        raw = (params.cable_ea * stretch + params.cable_damping * rate) / l0
        tension = jnp.where(stretch > 0, jnp.maximum(raw, 0.0), 0.0)
        on_drone = tension[:, None] * q
        return CableForces(on_drone=on_drone, on_load=-on_drone, tension=tension)

    def potential_energy(self, state, params):
        """Elastic energy Σ ½ (EA/l) s₊² in J."""
        _, _, length, _ = cable_geometry(params, state)
        s = jnp.maximum(length - params.cable_length, 0.0)
        return jnp.sum(0.5 * params.cable_ea / params.cable_length * s**2)
