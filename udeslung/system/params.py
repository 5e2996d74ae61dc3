"""Physical parameters of the n-drone slung-load system.

Units are SI. Attachment points `attach` are in the **load body frame**; everything
else is frame-free. The parameters are an immutable PyTree (an `equinox.Module`), so
they can be traced, vmapped (e.g. over cable mass) and differentiated.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..errors import ConfigError
from .rotations import hat

__all__ = ["SystemParams", "wrench_map"]


def _concrete(x) -> np.ndarray | None:
    """The value of `x` as NumPy, or None when it is traced (then we cannot check)."""
    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # pragma: no cover - exotic array types
        return None


def _fail(field: str, msg: str) -> None:
    raise ConfigError(" ".join(f"SystemParams.{field}: {msg}".split()))  # one line (array reprs)


def _as_float(field: str, x):
    try:
        return jnp.asarray(x, dtype=float)
    except (TypeError, ValueError):
        _fail(field, f"expected a number or a (nested) list of numbers, got {x!r}")


def wrench_map(attach: Float[Array, "n 3"]) -> Float[Array, "6 3n"]:
    """`P = [I … I ; ρ̂_1 … ρ̂_n]`: stacked cable forces on the load (load frame) → wrench.

    `P @ concat(μ_i)` gives `(Σ μ_i, Σ ρ_i × μ_i)`, the force and the moment about the
    load's centre of mass, both in the load frame.
    """
    n = attach.shape[0]
    top = jnp.tile(jnp.eye(3, dtype=attach.dtype), (1, n))
    bottom = jnp.concatenate(list(hat(attach)), axis=1)
    return jnp.concatenate([top, bottom], axis=0)


class SystemParams(eqx.Module):
    """All physical parameters (SI units).

    **Fields** (n = number of drones, n ≥ 2):

    - `drone_mass`: (n,) kg, > 0.
    - `drone_inertia`: (n, 3, 3) kg m², symmetric positive definite, drone body frame.
    - `load_mass`: () kg, > 0.
    - `load_inertia`: (3, 3) kg m², symmetric positive definite, load body frame.
    - `attach`: (n, 3) m, cable attachment points ρ_i on the load, load body frame.
    - `cable_length`: (n,) m, > 0. Rigid length, or unstretched length for elastic cables.
    - `cable_mass`: (n,) kg, ≥ 0. Only models with cable mass use it.
    - `cable_ea`: (n,) N, > 0. Axial rigidity EA; a whole cable has stiffness EA/L.
    - `cable_damping`: (n,) N s, ≥ 0. Axial damping C: axial force = EA ε + C ε̇.
    - `drone_drag`, `load_drag`: (n,), () N s/m, ≥ 0. Linear aerodynamic drag −c v.
    - `g`: () m/s², ≥ 0. Gravity acts along −z (world frame, z up); 0 switches it off.
    - `thrust_max`: (n,) N, > 0, may be `inf` (the default: no limit). The most thrust
      each drone's rotors give; controllers saturate their command there. `to_dict`
      leaves it out while every drone's is `inf`.
    """

    drone_mass: Float[Array, " n"]
    drone_inertia: Float[Array, "n 3 3"]
    load_mass: Float[Array, ""]
    load_inertia: Float[Array, "3 3"]
    attach: Float[Array, "n 3"]
    cable_length: Float[Array, " n"]
    cable_mass: Float[Array, " n"]
    cable_ea: Float[Array, " n"]
    cable_damping: Float[Array, " n"]
    drone_drag: Float[Array, " n"]
    load_drag: Float[Array, ""]
    g: Float[Array, ""]
    thrust_max: Float[Array, " n"]

    def __init__(
        self,
        *,
        drone_mass,
        drone_inertia,
        load_mass,
        load_inertia,
        attach,
        cable_length,
        cable_mass=0.0,
        cable_ea=1e4,
        cable_damping=0.0,
        drone_drag=0.0,
        load_drag=0.0,
        g=9.81,
        thrust_max=float("inf"),
    ):
        attach = _as_float("attach", attach)
        if attach.ndim != 2 or attach.shape[-1] != 3:
            _fail("attach", f"expected shape (n, 3), got {attach.shape}")
        n = attach.shape[0]

        def per_drone(name, x, shape=()):
            x = _as_float(name, x)
            full = (n, *shape)
            if x.shape == full:
                return x
            if x.shape == shape:
                return jnp.broadcast_to(x, full)
            _fail(name, f"expected shape {full} or {shape} (broadcast), got {x.shape}")

        def scalar(name, x):
            x = _as_float(name, x)
            if x.shape != ():
                _fail(name, f"expected a scalar, got shape {x.shape}")
            return x

        self.attach = attach
        self.drone_mass = per_drone("drone_mass", drone_mass)
        self.drone_inertia = per_drone("drone_inertia", drone_inertia, (3, 3))
        self.load_mass = scalar("load_mass", load_mass)
        li = _as_float("load_inertia", load_inertia)
        if li.shape != (3, 3):
            _fail("load_inertia", f"expected shape (3, 3), got {li.shape}")
        self.load_inertia = li
        self.cable_length = per_drone("cable_length", cable_length)
        self.cable_mass = per_drone("cable_mass", cable_mass)
        self.cable_ea = per_drone("cable_ea", cable_ea)
        self.cable_damping = per_drone("cable_damping", cable_damping)
        self.drone_drag = per_drone("drone_drag", drone_drag)
        self.load_drag = scalar("load_drag", load_drag)
        self.g = scalar("g", g)
        self.thrust_max = per_drone("thrust_max", thrust_max)

    def __check_init__(self):
        def check(name, cond_fn, allowed):
            v = _concrete(getattr(self, name))
            if v is None:
                return
            if not np.all(np.isfinite(v)):
                _fail(name, f"must be finite, got {v}")
            if not cond_fn(v):
                _fail(name, f"must be {allowed}, got {v}")

        if self.attach.shape[0] < 2:
            _fail("attach", f"need at least 2 drones (n ≥ 2), got n = {self.attach.shape[0]}")
        check("drone_mass", lambda v: np.all(v > 0), "> 0 kg")
        check("load_mass", lambda v: np.all(v > 0), "> 0 kg")
        check("cable_length", lambda v: np.all(v > 0), "> 0 m")
        check("cable_mass", lambda v: np.all(v >= 0), ">= 0 kg")
        check("cable_ea", lambda v: np.all(v > 0), "> 0 N")
        check("cable_damping", lambda v: np.all(v >= 0), ">= 0 N s")
        check("drone_drag", lambda v: np.all(v >= 0), ">= 0 N s/m")
        check("load_drag", lambda v: np.all(v >= 0), ">= 0 N s/m")
        check("g", lambda v: np.all(v >= 0), ">= 0 m/s^2")
        t = _concrete(self.thrust_max)
        if t is not None and not np.all((t > 0) & ~np.isnan(t)):
            _fail("thrust_max", f"must be > 0 N (inf: no limit), got {t}")
        check("attach", lambda v: True, "finite")
        for name in ("drone_inertia", "load_inertia"):
            v = _concrete(getattr(self, name))
            if v is None:
                continue
            if not np.all(np.isfinite(v)):
                _fail(name, "must be finite")
            if not np.allclose(v, np.swapaxes(v, -1, -2), rtol=1e-10, atol=1e-14):
                _fail(name, "must be symmetric")
            eig = np.linalg.eigvalsh(v)
            if not np.all(eig > 0):
                _fail(name, f"must be positive definite (eigenvalues > 0), got eigenvalues {eig}")
        a = _concrete(self.attach)
        if a is not None:
            n = a.shape[0]
            d = np.linalg.norm(a[:, None] - a[None], axis=-1) + np.eye(n)
            if np.any(d < 1e-6):
                _fail("attach", "attachment points must be pairwise distinct (> 1e-6 m apart)")
            rank = np.linalg.matrix_rank(np.asarray(wrench_map(jnp.asarray(a))), tol=1e-8)
            need = 6 if n >= 3 else 5
            if rank < need:
                _fail(
                    "attach",
                    f"the wrench map P has rank {rank} < {need}: attachment points must not be "
                    "collinear (n ≥ 3), otherwise the cables cannot hold the load's attitude",
                )

    @property
    def n(self) -> int:
        """Number of drones."""
        return self.attach.shape[0]

    @property
    def total_mass(self) -> Float[Array, ""]:
        return self.load_mass + jnp.sum(self.drone_mass) + jnp.sum(self.cable_mass)

    def to_dict(self) -> dict:
        """JSON-ready dict of every field (nested lists, SI units); `thrust_max` only
        where some drone's is finite (JSON has no infinity)."""
        out = {k: np.asarray(getattr(self, k)).tolist() for k in _FIELDS}
        t = np.asarray(self.thrust_max)
        if np.all(np.isinf(t)):
            del out["thrust_max"]
        elif not np.all(np.isfinite(t)):
            out["thrust_max"] = [float(x) if np.isfinite(x) else None for x in t]
        return out

    @classmethod
    def from_dict(cls, d: dict) -> "SystemParams":
        unknown = set(d) - set(_FIELDS)
        if unknown:
            raise ConfigError(f"SystemParams: unknown field(s) {sorted(unknown)}; allowed {_FIELDS}")
        return cls(**thrust_from_json(d))


def thrust_from_json(d: dict) -> dict:
    """`d` (a `to_dict` form) with `null` entries of `thrust_max` read as `inf` (no limit)."""
    t = d.get("thrust_max")
    if isinstance(t, list) and any(x is None for x in t):
        d = {**d, "thrust_max": [float("inf") if x is None else x for x in t]}
    return d


_FIELDS = (
    "drone_mass",
    "drone_inertia",
    "load_mass",
    "load_inertia",
    "attach",
    "cable_length",
    "cable_mass",
    "cable_ea",
    "cable_damping",
    "drone_drag",
    "load_drag",
    "g",
    "thrust_max",
)
