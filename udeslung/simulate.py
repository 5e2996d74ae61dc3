"""`simulate`: integrate the slung-load system and evaluate forces at the saved times."""

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .cables._base import CableForces
from .dynamics import SlungLoadSystem, evaluate, vector_field
from .kinematics import Accelerations
from .solvers import SolverConfig
from .state import SystemState


class Solution(eqx.Module):
    """Result of `simulate` (arrays gain leading batch axes under `vmap`).

    - `ts`: (T,) s. `states`: `SystemState` with a leading T axis.
    - `thrust` (T, n) N, `moment` (T, n, 3) N m (drone body frames): the inputs applied.
    - `cable`: `CableForces` at each saved time (world frame).
    - `acc`: `Accelerations` at each saved time.
    - `success`: the solver finished and every saved state is finite.
    - `slack`: some cable would have had to push (tension below −1e-9 of the system's
      weight) at a saved time; for the rigid model the trajectory past that point is
      not physical.
    - `result`: diffrax's result code; `num_steps`, `num_accepted_steps`,
      `num_rejected_steps`: step statistics.
    """

    ts: Float[Array, " T"]
    states: SystemState
    thrust: Float[Array, "T n"]
    moment: Float[Array, "T n 3"]
    cable: CableForces
    acc: Accelerations
    success: Bool[Array, ""]
    slack: Bool[Array, ""]
    result: diffrax.RESULTS
    num_steps: Int[Array, ""]
    num_accepted_steps: Int[Array, ""]
    num_rejected_steps: Int[Array, ""]

    def raise_if_failed(self) -> "Solution":
        """Raise `RuntimeError` describing every failed member (works batched)."""
        ok = np.asarray(self.success)
        slack = np.asarray(self.slack)
        if np.all(ok) and not np.any(slack):
            return self
        codes = np.asarray(self.result._value)
        msgs = []
        for idx in np.ndindex(ok.shape):
            where = f"member {idx}: " if idx else ""
            if not ok[idx]:
                msgs.append(where + _result_message(int(codes[idx])))
            elif slack[idx]:
                msgs.append(where + "a cable went slack (negative constraint tension)")
        raise RuntimeError("simulate failed: " + "; ".join(msgs))


def _result_message(code: int) -> str:
    for name in ("successful", "max_steps_reached", "singular", "breakdown", "divergence",
                 "max_steps_rejected", "internal_error", "event_occurred", "dt_min_reached"):
        r = getattr(diffrax.RESULTS, name, None)
        if r is not None and int(r._value) == code:
            if name == "successful":
                return "non-finite state (NaN or inf) in the solution"
            return f"solver stopped: {name.replace('_', ' ')}"
    return f"solver stopped with diffrax result code {code}"


def _simulate(system: SlungLoadSystem, state0: SystemState, ts: Float[Array, " T"],
             solver: SolverConfig = SolverConfig()) -> Solution:
    """Integrate from `state0` at `ts[0]` and save at every time in `ts` (s, increasing).

    Jittable and vmappable over `system` (parameters, inputs), `state0` and `ts`.
    Failures never raise here: they are flagged in `Solution.success`; call
    `Solution.raise_if_failed()` outside `jit`/`vmap` to raise.
    """
    ts = jnp.asarray(ts, dtype=float)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(vector_field),
        solver.solver(),
        t0=ts[0],
        t1=ts[-1],
        dt0=solver.dt,
        y0=state0,
        args=system,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=solver.controller(),
        max_steps=solver.max_steps,
        adjoint=solver.adjoint_obj(),
        throw=False,
    )
    states = sol.ys
    thrust, moment, cf, acc = jax.vmap(evaluate, in_axes=(0, 0, None))(ts, states, system)
    finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(states)]))
    success = (sol.result == diffrax.RESULTS.successful) & finite
    # Round-off tolerance: 1e-9 of the system's weight (or of its mass, with g = 0).
    scale = system.params.total_mass * jnp.maximum(system.params.g, 1.0)
    slack = jnp.any(cf.tension < -1e-9 * scale)
    return Solution(
        ts=ts, states=states, thrust=thrust, moment=moment, cable=cf, acc=acc,
        success=success, slack=slack, result=sol.result,
        num_steps=sol.stats["num_steps"], num_accepted_steps=sol.stats["num_accepted_steps"],
        num_rejected_steps=sol.stats["num_rejected_steps"],
    )


simulate = eqx.filter_jit(_simulate)
