"""Parameter presets (SI units).

- `seed`: the numbers of the original paper's code (3 drones of 0.5 kg with an inertia
  about 100× a real quadrotor's, 0.225 kg load, 1 m cables). Its listed cable mass
  (0.1 kg) was never used there; here it is kept in `cable_mass` so that models with
  cable mass can use it, while massless models ignore it.
- `x500`: a realistic system: Holybro x500-class drones of 2.1 kg, a 1.66 kg load,
  attachment points on a 0.1 m radius at 120°, 2.3 m cables of 0.05 kg.
- `rotortm`: the payload/drone parameters of RotorTM's three-drone example.
- `ring(n)`: n identical drones on a regular polygon of attachment points, for tests
  and scaling studies with any n ≥ 2.

Thrust limits (`thrust_max`, N per drone): none of the sources gives one, so each
preset assumes about twice the hover thrust of a drone with its share of the load and
a heavy cable: seed 15 N ((0.5 + 0.075 + 0.2) kg · g ≈ 7.6 N at hover), x500 50 N,
rotortm 7 N, ring 15 N. Override with `thrust_max=inf` for unlimited drones.
"""

import numpy as np

from ..errors import ConfigError
from .params import SystemParams

__all__ = ["PRESETS", "SEED_ATTACH", "get_preset", "ring", "rotortm", "seed", "x500"]

SEED_ATTACH = np.array([[-0.42, -0.27, 0.0], [0.48, -0.27, 0.0], [-0.06, 0.55, 0.0]])


def seed(**overrides) -> SystemParams:
    kw = dict(
        drone_mass=0.5,  # kg
        drone_inertia=np.diag([2.32, 2.32, 4.0]),  # kg m^2 (as in the paper's code)
        load_mass=0.225,  # kg
        load_inertia=np.diag([2.1, 1.87, 3.97]),  # kg m^2
        attach=SEED_ATTACH,  # m, load frame
        cable_length=1.0,  # m
        cable_mass=0.1,  # kg (unused by massless models)
        cable_ea=2.0e3,  # N; 1 m cable -> 2000 N/m
        cable_damping=5.0,  # N s
        g=9.81,
        thrust_max=15.0,  # N, assumed (module docstring)
    )
    kw.update(overrides)
    return SystemParams(**kw)


def _ring_attach(n: int, radius: float, z: float = 0.0, phase: float = 0.0) -> np.ndarray:
    ang = phase + 2 * np.pi * np.arange(n) / n
    return np.stack([radius * np.cos(ang), radius * np.sin(ang), np.full(n, z)], axis=-1)


def x500(**overrides) -> SystemParams:
    kw = dict(
        drone_mass=2.1,
        drone_inertia=np.diag([0.0217, 0.0217, 0.040]),
        load_mass=1.66,
        load_inertia=np.diag([0.0102, 0.0138, 0.0210]),
        attach=_ring_attach(3, 0.1, phase=np.pi / 2),
        cable_length=2.3,
        cable_mass=0.05,
        cable_ea=5.0e3,
        cable_damping=10.0,
        g=9.81,
        thrust_max=50.0,
    )
    kw.update(overrides)
    return SystemParams(**kw)


def rotortm(**overrides) -> SystemParams:
    kw = dict(
        drone_mass=0.25,
        drone_inertia=np.diag([6.0e-4, 5.9e-4, 1.08e-3]),
        load_mass=0.278,
        load_inertia=np.diag([0.00625, 0.00625, 0.01246]),
        attach=np.array([[-0.154, -0.267, 0.011], [0.308, 0.0, 0.011], [-0.154, 0.267, 0.011]]),
        cable_length=1.0,
        cable_mass=0.0,
        cable_ea=2.0e3,
        cable_damping=5.0,
        g=9.81,
        thrust_max=7.0,
    )
    kw.update(overrides)
    return SystemParams(**kw)


def ring(n: int, *, radius: float = 0.3, **overrides) -> SystemParams:
    """n identical drones (0.5 kg) on a regular n-gon of attachment points.

    `n`: an integer >= 2 (a Python or NumPy integer; not a bool or a float).
    `radius`: m, finite and > 0, of the circle through the attachment points.
    """
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 2:
        raise ConfigError(f"ring.n: must be an integer >= 2 (the number of drones, n ≥ 2), got {n!r}")
    try:
        r = np.asarray(radius)
    except ValueError:  # ragged nested lists
        r = np.asarray(None)
    if r.dtype.kind not in "iuf" or r.shape != () or not (np.isfinite(r) and r > 0):
        raise ConfigError(f"ring.radius: must be a finite number > 0 m, got {radius!r}")
    kw = dict(
        drone_mass=0.5,
        drone_inertia=np.diag([0.01, 0.01, 0.02]),
        load_mass=0.5,
        load_inertia=np.diag([0.02, 0.02, 0.04]),
        attach=_ring_attach(n, radius),
        cable_length=1.0,
        cable_mass=0.0,
        cable_ea=2.0e3,
        cable_damping=5.0,
        thrust_max=15.0,
    )
    kw.update(overrides)
    return SystemParams(**kw)


PRESETS = {"seed": seed, "x500": x500, "rotortm": rotortm}


def get_preset(name: str, **overrides) -> SystemParams:
    """A preset by name (`seed`, `x500`, `rotortm`), with field overrides."""
    if name not in PRESETS:
        raise ConfigError(f"preset: unknown preset {name!r}; allowed {sorted(PRESETS)}")
    return PRESETS[name](**overrides)
