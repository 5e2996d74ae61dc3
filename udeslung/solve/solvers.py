"""ODE solvers: diffrax's Tsit5, Kvaerno5 and Dopri8, a classical fixed-step RK4, and
`SolverConfig`, the immutable description of how to integrate.

diffrax does not ship the classical 4th-order Runge–Kutta method, so `RK4` is written
here as a Butcher tableau. It has no embedded error estimate: use it with
`ConstantStepSize` (which `SolverConfig(method="rk4", dt=...)` does), or step onto
saved times (`integrate(..., substeps=k)`).
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from diffrax._local_interpolation import AbstractLocalInterpolation
from diffrax._solver.runge_kutta import AbstractERK, ButcherTableau

from .._validate import integer, number
from ..errors import ConfigError

__all__ = ["ADJOINTS", "LOOPS", "METHODS", "RK4", "SolverConfig"]

_RK4_TABLEAU = ButcherTableau(
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),
    c=np.array([0.5, 0.5, 1.0]),
)


class _RK4Interpolation(AbstractLocalInterpolation):
    """The classical RK4's 3rd-order continuous extension,
    `y(t0 + θh) = y0 + Σ_j b_j(θ) k_j` with
    `b1 = θ − 3θ²/2 + 2θ³/3`, `b2 = b3 = θ² − 2θ³/3`, `b4 = −θ²/2 + 2θ³/3`
    (k_j are the stage increments h·f_j). It equals the RK4 step at θ = 1."""

    t0: float
    t1: float
    y0: object
    k: object

    @classmethod
    def from_k(cls, *, t0, t1, y0, y1, k):
        del y1
        return cls(t0=t0, t1=t1, y0=y0, k=k)

    def evaluate(self, t0, t1=None, left=True):
        del left
        if t1 is not None:
            return jtu.tree_map(lambda a, b: b - a, self.evaluate(t0), self.evaluate(t1))
        span = self.t1 - self.t0
        # vmapped solves take masked zero-length steps once a member has finished
        th = (t0 - self.t0) / jnp.where(span == 0, 1.0, span)
        th2, th3 = th * th, th * th * th
        b = jnp.stack([th - 1.5 * th2 + 2 * th3 / 3, th2 - 2 * th3 / 3, th2 - 2 * th3 / 3,
                       -0.5 * th2 + 2 * th3 / 3])
        return jtu.tree_map(lambda y0, k: y0 + jnp.tensordot(b.astype(k.dtype), k, axes=1),
                            self.y0, self.k)


class RK4(AbstractERK):
    """Classical 4th-order Runge–Kutta (Kutta 1901), 4 stages, fixed step only."""

    tableau: ClassVar[ButcherTableau] = _RK4_TABLEAU
    interpolation_cls: ClassVar[Callable[..., _RK4Interpolation]] = _RK4Interpolation.from_k

    def order(self, terms):
        del terms
        return 4


METHODS = ("tsit5", "rk4", "kvaerno5", "dopri8")
ADJOINTS = ("recursive", "backsolve", "forward")
LOOPS = ("diffrax", "scan")


class SolverConfig(eqx.Module):
    """How to integrate.

    - `method`: `"tsit5"` (adaptive, explicit 5(4)), `"rk4"` (fixed step `dt`),
      `"kvaerno5"` (adaptive, implicit ESDIRK, for stiff cables), `"dopri8"`.
    - `rtol`, `atol`: PID step-size controller tolerances (adaptive methods).
    - `dt`: fixed step (s) for `"rk4"`; initial step for the others (None: automatic).
    - `dtmax`: largest step (s) of the adaptive methods (None: no bound).
    - `max_steps`: step budget; exceeding it is reported as a failure.
    - `adjoint`: gradient method through the solver: `"recursive"` (discretise-then-
      optimise with recursive checkpointing, default), `"backsolve"` (continuous
      adjoint, optimise-then-discretise), `"forward"` (forward-mode autodiff).
    - `adjoint_checkpoints` (`"recursive"` only): how many steps the backward pass
      stores. None: diffrax's default, about √(2·max_steps), the other steps are
      recomputed (binomial checkpointing); an integer ≥ the number of steps taken
      stores every step and recomputes nothing (memory linear in the steps; diffrax
      clips it to the step budget of the solve). A solve that steps onto its saved
      times keeping every step (`integrate(..., substeps=k, save_steps=True)`, the
      UDE rollouts) knows its step count: there None means every step.
    - `loop` (`"rk4"` only): `"diffrax"` (`diffrax.diffeqsolve`, the default) or
      `"scan"`: the same RK4 steps as two nested `jax.lax.scan`s without diffrax's
      machinery (`integrate`; it needs `substeps`, detects no failure, and reverse
      mode through it stores every step: `adjoint` must be `"recursive"` or
      `"forward"`).
    """

    method: str = eqx.field(static=True, default="tsit5")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-10)
    dt: float | None = eqx.field(static=True, default=None)
    dtmax: float | None = eqx.field(static=True, default=None)
    max_steps: int = eqx.field(static=True, default=100_000)
    adjoint: str = eqx.field(static=True, default="recursive")
    adjoint_checkpoints: int | None = eqx.field(static=True, default=None)
    loop: str = eqx.field(static=True, default="diffrax")

    def __check_init__(self):
        if self.method not in METHODS:
            raise ConfigError(f"SolverConfig.method: expected one of {METHODS}, got {self.method!r}")
        if self.adjoint not in ADJOINTS:
            raise ConfigError(f"SolverConfig.adjoint: expected one of {ADJOINTS}, got {self.adjoint!r}")
        if self.loop not in LOOPS:
            raise ConfigError(f"SolverConfig.loop: expected one of {LOOPS}, got {self.loop!r}")
        if self.loop == "scan" and self.method != "rk4":
            raise ConfigError(f"SolverConfig.loop: 'scan' is the fixed-step RK4, method 'rk4'; got method "
                              f"{self.method!r}")
        if self.loop == "scan" and self.adjoint == "backsolve":
            raise ConfigError("SolverConfig.adjoint: the scan RK4 (loop='scan') is differentiated through "
                              "its steps ('recursive' or 'forward'), got 'backsolve'")
        number("SolverConfig.rtol", self.rtol, above=0)
        number("SolverConfig.atol", self.atol, above=0)
        if self.method == "rk4" and self.dt is None:
            raise ConfigError("SolverConfig.dt: method 'rk4' needs a fixed step dt > 0 s, got None")
        if self.dt is not None:
            number("SolverConfig.dt", self.dt, above=0, unit=" s")
        if self.dtmax is not None:
            number("SolverConfig.dtmax", self.dtmax, above=0, unit=" s")
        integer("SolverConfig.max_steps", self.max_steps, 1)
        c = self.adjoint_checkpoints
        if c is not None and (isinstance(c, bool) or not isinstance(c, int | np.integer) or c < 1):
            raise ConfigError(f"SolverConfig.adjoint_checkpoints: must be None or an integer >= 1, got {c!r}")

    def to_dict(self) -> dict:
        """Every field, JSON-ready (`from_dict` reads it back)."""
        return {f: getattr(self, f) for f in _FIELDS}

    @classmethod
    def from_dict(cls, d, where: str = "solver", defaults: dict | None = None) -> "SolverConfig":
        """A `SolverConfig` from a table (TOML `[solver]`, JSON), over `defaults`;
        errors name `where.field` (`ConfigError`)."""
        if not isinstance(d, dict):
            raise ConfigError(f"{where}: expected a table, got {d!r}")
        unknown = set(d) - set(_FIELDS)
        if unknown:
            raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed {sorted(_FIELDS)}")
        try:
            return cls(**{**(defaults or {}), **d})
        except ConfigError as e:  # "SolverConfig.dt: …" → "where.dt: …"
            field, _, msg = str(e).partition(": ")
            raise ConfigError(f"{field.replace('SolverConfig', where, 1)}: {msg}") from None

    def solver(self) -> diffrax.AbstractSolver:
        return {
            "tsit5": diffrax.Tsit5,
            "rk4": RK4,
            "kvaerno5": diffrax.Kvaerno5,
            "dopri8": diffrax.Dopri8,
        }[self.method]()

    def controller(self) -> diffrax.AbstractStepSizeController:
        if self.method == "rk4":
            return diffrax.ConstantStepSize()
        return diffrax.PIDController(rtol=self.rtol, atol=self.atol, dtmax=self.dtmax)

    def adjoint_obj(self) -> diffrax.AbstractAdjoint:
        if self.adjoint == "backsolve":
            # fixed step: the backward solve steps by -dt (also when the forward pass used StepTo)
            extra = {"dt0": -self.dt} if self.method == "rk4" else {}
            return diffrax.BacksolveAdjoint(solver=self.solver(), stepsize_controller=self.controller(),
                                            **extra)
        if self.adjoint == "forward":
            return diffrax.ForwardMode()
        return diffrax.RecursiveCheckpointAdjoint(checkpoints=self.adjoint_checkpoints)


_FIELDS = ("method", "rtol", "atol", "dt", "dtmax", "max_steps", "adjoint", "adjoint_checkpoints", "loop")
