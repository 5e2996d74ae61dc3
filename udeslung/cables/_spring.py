"""The axial law of a tension-only spring–damper, shared by every elastic cable model."""

import jax.numpy as jnp


def axial_force(stretch, rate, stiffness, damping):
    """Axial force `k s + c ṡ` (N) of a spring–damper stretched by `stretch` s (m) at
    `rate` ṡ (m/s), stiffness k (N/m) and damping c (N s/m); positive pulls. Any
    broadcastable shapes."""
    return stiffness * stretch + damping * rate


def tension_only(force, stretch):
    """The force a cable carries: `max(0, force)` while stretched (`stretch` > 0), else
    0 (a slack cable pushes nothing)."""
    return jnp.where(stretch > 0, jnp.maximum(force, 0.0), 0.0)
