"""Integration: the solvers and their configuration (`solvers`), the one integration
kernel every solve goes through (`integrate`), and `simulate`, which integrates the
slung-load system and evaluates its forces at the saved times (`simulate_batch`: from
many initial states at once, in cache-sized chunks)."""

from ._integrate import Integration as Integration
from ._integrate import StepGrid as StepGrid
from ._integrate import flat_term as flat_term
from ._integrate import integrate as integrate
from ._integrate import rk4_step as rk4_step
from ._integrate import substep_grid as substep_grid
from .simulate import BATCH_CHUNK as BATCH_CHUNK
from .simulate import Solution as Solution
from .simulate import simulate as simulate
from .simulate import simulate_batch as simulate_batch
from .solvers import RK4 as RK4
from .solvers import SolverConfig as SolverConfig

__all__ = ["BATCH_CHUNK", "Integration", "RK4", "Solution", "SolverConfig", "StepGrid", "flat_term",
           "integrate", "rk4_step", "simulate", "simulate_batch", "substep_grid"]
