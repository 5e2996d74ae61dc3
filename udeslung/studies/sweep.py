"""Sweeps over cable mass: many closed-loop truth simulations as one jitted `vmap`.

Every member flies the same load trajectory with the geometric controller
(`udeslung.control.geometric`) following the massless flatness reference, with lumped-mass
cables (`udeslung.cables.LumpedCable`) whose mass is the swept value. The grid is
split into chunks of `batch` members (the last one padded, so one compiled program
serves every chunk); each chunk is one `jax.jit(jax.vmap(simulate))` call, and
chunks after the first can run several at a time on threads (`threads`).

With a fixed-step explicit solver (the default: RK4, dt = 1 ms) the lightest cables
set the stiffest axial mode, so each bead's inertia is floored at the smallest mass
that keeps every axial mode inside RK4's stability region at this step, damped
(`udeslung.cables.lumped.rk4_bead_mass_floor`); gravity always uses the true mass. The floor used is
recorded in every dataset's settings.
"""

import dataclasses
import itertools
import math
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._threads import map_in_order
from .._validate import integer
from ..cables.elastic import ElasticCable
from ..cables.lumped import LumpedCable, LumpedCableState, bead_nodes, rk4_bead_mass_floor
from ..control.flatness import FlatnessMap, _settings_of
from ..control.geometric import ControllerGains, GeometricController, SampledReference, sample_reference
from ..data.dataset import Dataset, dataset_from_solution, make_meta
from ..dynamics import SlungLoadSystem, external_wrenches, vector_field
from ..errors import ConfigError, SolverError
from ..scenarios import prestretched_start, pretensioned_start
from ..solve._integrate import Integration, integrate
from ..solve.simulate import _solution, simulate
from ..solve.solvers import SolverConfig
from ..system.params import SystemParams
from ..system.rotations import rot_to_quat, vee
from ..system.state import BodyState, SystemState

__all__ = ["SweepResult", "cable_mass_sweep", "closed_loop_dataset", "closed_loop_record",
           "closed_loop_setup", "controller_record", "fixed_substeps", "load_state", "run_members",
           "sweep_chunks", "time_segments"]


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """Result of `cable_mass_sweep` (NumPy arrays, B members, T saved times, n drones,
    N beads; world frame unless stated).

    - `masses` (B,) kg per cable; `ts` (T,) s; `success` (B,) bool.
    - `drone_pos`, `drone_vel` (B, T, n, 3); `drone_quat` (B, T, n, 4); `drone_omega`
      (B, T, n, 3) body; the same for `load_*` (B, T, 3 or 4).
    - `thrust` (B, T, n) N, `moment` (B, T, n, 3) N m body: the controller's output.
    - `on_drone`, `on_load` (B, T, n, 3) N: cable forces at both ends.
    - `bead_pos`, `bead_vel` (B, T, n, N, 3).
    - `ref_drone_pos` (T, n, 3) (tabulated reference, interpolated), `ref_load_pos`
      (T, 3) (exact): the reference.
    - `reference`: dict field → (T, …) of the controller's drone reference at `ts`
      (the `DroneReference` fields: pos, vel, acc, jerk world; rot; omega, alpha
      body; thrust N; moment N m body).
    - `gains`: `ControllerGains` given to the sweep, or None (the default gains of
      each member's parameters).
    - `num_steps` (B,); `wall_s`: wall time of the solves, s (the first chunk's compile
      included); `settings`: dict.
    - `index` (B,): each member's index in the whole sweep, when only some of its chunks
      were solved (`cable_mass_sweep(chunks=...)`); None: the members are 0 … B-1.
    """

    masses: np.ndarray
    ts: np.ndarray
    success: np.ndarray
    arrays: dict
    ref_drone_pos: np.ndarray
    ref_load_pos: np.ndarray
    num_steps: np.ndarray
    wall_s: float
    params: SystemParams
    settings: dict
    reference: dict = dataclasses.field(default_factory=dict)
    gains: ControllerGains | None = None
    index: np.ndarray | None = None  # (B,) each member's index in the whole sweep (None: 0 .. B-1)

    def member(self, b: int) -> int:
        """Member `b`'s index in the whole sweep (`cable_mass_sweep(chunks=...)` solves a part)."""
        return int(b if self.index is None else self.index[b])

    def __getattr__(self, name):
        arrays = self.__dict__.get("arrays", {})
        if name in arrays:
            return arrays[name]
        raise AttributeError(name)

    def summary(self) -> list[dict]:
        """One row per member: mass, success, max/mean of |drone-end| and |load-end|
        force (N, over time and cables), their mean difference (N), max drone and
        load tracking errors (m)."""
        fd = np.linalg.norm(self.on_drone, axis=-1)
        fl = np.linalg.norm(self.on_load, axis=-1)
        ed = np.linalg.norm(self.drone_pos - self.ref_drone_pos[None], axis=-1)
        el = np.linalg.norm(self.load_pos - self.ref_load_pos[None], axis=-1)
        rows = []
        for b, m in enumerate(self.masses):
            ok = bool(self.success[b])
            f = (lambda x: float(x)) if ok else (lambda x: float("nan"))
            rows.append({
                "cable_mass": float(m), "success": ok, "num_steps": int(self.num_steps[b]),
                "drone_end_max": f(fd[b].max()), "drone_end_mean": f(fd[b].mean()),
                "load_end_max": f(fl[b].max()), "load_end_mean": f(fl[b].mean()),
                "end_difference_mean": f((fd[b] - fl[b]).mean()),
                "end_difference_max": f(np.abs(fd[b] - fl[b]).max()),
                "drone_tracking_max": f(ed[b].max()), "load_tracking_max": f(el[b].max()),
            })
        return rows

    def dataset(self, b: int, settings: dict | None = None) -> Dataset:
        """Member `b` in the dataset format, with the cable shape `cable_pos`, `cable_vel`
        (T, n, N, 3) world, the beads in the dataset's node convention (`bead_nodes`), and
        the extras `cable_bead_pos`,
        `cable_bead_vel` (T, n, N, 3) world, `tension_drone_end`, `tension_load_end`
        (T, n) N, `ref_drone_pos` (T, n, 3) and the controller's reference
        `reference_<field>` (see `SweepResult.reference`); the controller gains used
        are in `meta["settings"]["controller_gains"]`, so the closed loop can be
        rebuilt from the record (`udeslung.ude.data.make_windows(inputs="controller")`).
        Raises `SolverError` for a failed member."""
        if not self.success[b]:
            raise SolverError(f"sweep member {self.member(b)} (cable mass {self.masses[b]:.6g} kg) failed: "
                              "no dataset")
        a = {k: v[b] for k, v in self.arrays.items()}
        p = eqx.tree_at(lambda q: q.cable_mass, self.params,
                        jnp.full((self.params.n,), float(self.masses[b])))
        k = ControllerGains.default(p) if self.gains is None else self.gains
        settings = dict(self.settings, cable_mass=float(self.masses[b]), member=self.member(b),
                        controller_gains=_gains_settings(k), **(settings or {}))
        return Dataset(
            t=self.ts,
            **{f"drone_{k}": a[f"drone_{k}"] for k in ("pos", "vel", "quat", "omega")},
            **{f"load_{k}": a[f"load_{k}"] for k in ("pos", "vel", "quat", "omega")},
            thrust=a["thrust"], moment=a["moment"],
            tension_drone=a["on_drone"], tension_load=a["on_load"],
            **dict(zip(("cable_pos", "cable_vel"), _nodes(p, a), strict=True)),
            meta=make_meta(p, "udeslung sweep", settings),
            extras={"cable_bead_pos": a["bead_pos"], "cable_bead_vel": a["bead_vel"],
                    "tension_drone_end": np.linalg.norm(a["on_drone"], axis=-1),
                    "tension_load_end": np.linalg.norm(a["on_load"], axis=-1),
                    "ref_drone_pos": self.ref_drone_pos,
                    **{f"reference_{f}": v for f, v in self.reference.items()}},
        )


@jax.jit
def _bead_nodes(params, a):
    body = lambda who: BodyState(**{k: a[f"{who}_{k}"] for k in ("pos", "vel", "quat", "omega")})
    return jax.vmap(lambda d, l, bp, bv: bead_nodes(params, d, l, LumpedCableState(pos=bp, vel=bv)))(
        body("drone"), body("load"), a["bead_pos"], a["bead_vel"])


def _nodes(params, a) -> tuple[np.ndarray, np.ndarray]:
    """The record's cable shape (T, n, N, 3), world: the beads in the dataset's node
    convention (`bead_nodes`)."""
    keys = [f"{w}_{k}" for w in ("drone", "load") for k in ("pos", "vel", "quat", "omega")]
    pos, vel = _bead_nodes(params, {k: jnp.asarray(a[k]) for k in keys + ["bead_pos", "bead_vel"]})
    return np.asarray(pos), np.asarray(vel)


@eqx.filter_jit
def _positions(trajectory, ts):
    return jax.vmap(trajectory.position)(ts)


def _at_start(reference):
    """`reference.drone_reference(0)`, compiled (an eager call compiles each operation)."""
    return jax.tree_util.tree_map(lambda x: x[0], sample_reference(reference, jnp.zeros(1)))


@eqx.filter_jit
def load_state(trajectory, t) -> BodyState:
    """The load's reference `BodyState` at time `t` (s): position and velocity (world),
    attitude, body angular velocity `Ω = vee(Rᵀ Ṙ)` (exact, forward-mode autodiff)."""
    t = jnp.asarray(t, dtype=float)
    pos, vel = jax.jvp(trajectory.position, (t,), (jnp.ones_like(t),))
    rs = trajectory.rot_series(t, 1)
    return BodyState(pos=pos, vel=vel, quat=rot_to_quat(rs[0]), omega=vee(rs[0].T @ rs[1]))


def closed_loop_setup(params: SystemParams, trajectory, *, beads: int, duration: float,
                      min_bead_mass: float = 1e-3, reference_dt: float = 2e-3,
                      internal_force: str = "min-norm", pretension: float = 0.0):
    """The pieces of a closed-loop lumped-cable run: `(flatness map, tabulated
    reference, cable, state0)`.

    The flatness reference of `trajectory` (massless cables) is tabulated on
    [0, duration]; the initial state is the reference state at t = 0 with the beads
    on the straight cable lines at their rest lengths. Each member of a sweep then
    pre-tensions that chain for its own cable mass (`pretensioned_start`).
    """
    fm = FlatnessMap(params, trajectory, internal_force, pretension=pretension)
    ref = SampledReference.tabulate(fm, 0.0, float(duration), reference_dt)
    cable = LumpedCable(beads=beads, min_bead_mass=min_bead_mass)
    d = _at_start(ref)  # a grid node: exact
    drones = BodyState(pos=d.pos, vel=d.vel, quat=rot_to_quat(d.rot), omega=d.omega)
    load = load_state(trajectory, 0.0)
    state0 = SystemState(drones=drones, load=load, cable=cable.init_state(params, drones, load))
    return fm, ref, cable, state0


def fixed_substeps(save_dt: float, solver: SolverConfig) -> int | None:
    """Steps per saved interval of `save_dt` s for a fixed-step RK4 `solver`: the fewest
    equal steps of at most `solver.dt`, `ceil(save_dt / dt)` (None for adaptive
    solvers, which step on their own)."""
    return max(1, math.ceil(save_dt / solver.dt - 1e-9)) if solver.method == "rk4" else None


def _members(masses, params, ref, cable, state0, ts, solver, gains=None, substeps=None):
    """`vmap` of `_member` over `masses` (B,) kg."""
    return jax.vmap(_member, in_axes=(0, None, None, None, None, None, None, None, None))(
        masses, params, ref, cable, state0, ts, solver, gains, substeps)


@eqx.filter_jit
def run_members(masses, params, ref, cable, state0, ts, solver, gains=None, substeps=None):
    """`vmap` of `_member` over `masses` (B,) kg on one device, compiled once per shape and
    solver (`cable_mass_sweep` runs `_members` once per device of its mesh)."""
    return _members(masses, params, ref, cable, state0, ts, solver, gains, substeps)


def _member_system(mass, params, ref, cable, gains):
    """`(parameters, closed-loop system)` of the member whose every cable has mass `mass` kg."""
    n = params.n
    p = eqx.tree_at(lambda q: q.cable_mass, params, jnp.broadcast_to(mass, (n,)))
    k = ControllerGains.default(p) if gains is None else gains
    return p, SlungLoadSystem(params=p, cable=cable, inputs=GeometricController(ref, k))


def _pretensioned(p, system, cable, state0, t0):
    """`state0` with its chains pre-tensioned for the inputs at `t0` (`pretensioned_start`:
    the segments carry the link forces of inextensible cables, so the load is not dropped)."""
    thrust, moment = system.inputs(t0, state0, p)
    return pretensioned_start(p, cable, state0, external_wrenches(p, state0, thrust, moment))


def _member(mass, params, ref, cable, state0, ts, solver, gains, substeps=None):
    """One closed-loop simulation with every cable of mass `mass` (kg), from `state0`
    with its chains pre-tensioned (`_pretensioned`); `substeps`: as in `simulate`."""
    p, system = _member_system(mass, params, ref, cable, gains)
    state0 = _pretensioned(p, system, cable, state0, ts[0])
    return simulate(system, state0, ts, solver, substeps)


# `_member` in time segments (`cable_mass_sweep(segments=...)`): the start, the states of
# each segment from the last state of the one before, and the forces at every saved time.
# With RK4 stepping onto the saved times each interval is its own solve from the state
# saved at its start, so the pieces give the one-shot solve's numbers (to the bit on
# XLA:CPU for segments of two intervals or more: tests/test_sweep.py).

def _member_start(mass, params, ref, cable, state0, t0, gains):
    p, system = _member_system(mass, params, ref, cable, gains)
    return _pretensioned(p, system, cable, state0, t0), diffrax.RESULTS.successful


def _member_span(mass, y0, result, params, ref, cable, ts, solver, gains, substeps):
    _, system = _member_system(mass, params, ref, cable, gains)
    out = integrate(vector_field, y0, jnp.asarray(ts, dtype=float), solver, system, substeps=substeps)
    result = diffrax.RESULTS.where(result == diffrax.RESULTS.successful, out.result, result)
    return out.ys, result, out.num_steps


def _member_finish(mass, y0, ys, result, steps, params, ref, cable, ts, gains):
    _, system = _member_system(mass, params, ref, cable, gains)
    return _solution(system, jnp.asarray(ts, dtype=float), y0,
                     Integration(ys=ys, result=result, num_steps=steps, num_accepted_steps=steps,
                                 num_rejected_steps=jnp.zeros_like(steps)))


def _starts(masses, params, ref, cable, state0, t0, gains):
    return jax.vmap(_member_start, in_axes=(0, None, None, None, None, None, None))(
        masses, params, ref, cable, state0, t0, gains)


def _spans(members, params, ref, cable, ts, solver, gains, substeps):
    return jax.vmap(_member_span, in_axes=(0, 0, 0) + (None,) * 7)(
        *members, params, ref, cable, ts, solver, gains, substeps)


def _finishes(members, params, ref, cable, ts, gains):
    return jax.vmap(_member_finish, in_axes=(0,) * 5 + (None,) * 5)(*members, params, ref, cable, ts, gains)


def time_segments(intervals: int, segments: int) -> list[tuple[int, int]]:
    """`(first, last)` saved-time indices of about `segments` consecutive time segments of
    a record of `intervals` saved intervals: each of two intervals or more (an interval
    alone compiles differently), of at most two lengths (each compiles once); one
    `(0, intervals)` if it has fewer than four."""
    segments = max(1, min(int(segments), intervals // 2))
    if segments == 1:
        return [(0, intervals)]
    size = math.ceil(intervals / segments)
    bounds = list(range(0, intervals, size)) + [intervals]
    if bounds[-1] - bounds[-2] < 2:  # a last interval alone joins the segment before
        del bounds[-2]
    return list(itertools.pairwise(bounds))


def cable_mass_sweep(params: SystemParams, trajectory, masses, *, duration: float = 2.5,
                     save_dt: float = 0.01, beads: int = 2,
                     solver: SolverConfig = SolverConfig(method="rk4", dt=1e-3),
                     batch: int = 64, min_bead_mass: float | None = None,
                     gains: ControllerGains | None = None, pad: bool = False, threads: int = 1,
                     devices=None, chunks=None, on_round: Callable[["SweepResult"], None] | None = None,
                     collect: bool = True, progress: Callable[[str], None] | None = None,
                     segments: int | None = None,
                     on_segment: Callable[[int], None] | None = None) -> "SweepResult | None":
    """Closed-loop lumped-cable simulations for every cable mass in `masses` (kg,
    the same for every cable).

    **Arguments:**

    - `params`: base `SystemParams` (its `cable_mass` is replaced per member).
    - `trajectory`: a `udeslung.control.trajectories` load trajectory (massless flatness
      reference for the controller).
    - `duration` s, `save_dt` s: saved times `0, save_dt, …, duration`.
    - `beads`: N per cable. `solver`: `SolverConfig` (default RK4 at 1 ms). A
      fixed-step RK4 sweep takes `ceil(save_dt / dt)` equal steps per saved interval
      (steps of at most `dt`, `settings["step"]`), saved at step ends
      (`simulate(..., substeps=...)`), so its compiled program has no host callbacks
      and goes into JAX's persistent compilation cache.
    - `batch`: members per vmapped chunk (memory ∝ batch · T); a sweep of fewer
      members runs as one chunk of its own size, unless `pad`.
    - `pad`: run every chunk at `batch` members (the last padded with copies of
      its last member, discarded), so sweeps of any size over the same setup (system,
      trajectory type, duration, solver) share one compiled program.
    - `min_bead_mass`: bead inertia floor, kg; default: `rk4_bead_mass_floor`
      for a fixed-step RK4 solver, 1e-3 kg otherwise.
    - `gains`: controller gains; default `ControllerGains.default` per member.
    - `threads`: chunks solved at a time, on threads of this process (XLA releases
      the GIL while a chunk runs, and XLA:CPU solves one chunk on about one core).
      The first chunk runs alone, since it compiles the program; the rest run
      `threads` at a time, with memory for that many chunks. Every number is the
      same as with `threads=1`. On a CPU with idle cores a sweep of several chunks
      is up to `threads`× faster; on a GPU the chunks share the device.
    - `devices`: the devices the chunks are spread over (default: this process's,
      `udeslung.distributed.cluster().devices`), D of them. Each device solves whole
      chunks, D at a time (the last round padded with a copy of its last chunk), with the
      per-device program of one chunk (`udeslung.distributed.map_members`, mesh axis
      `"members"`). The chunks are the same whatever runs them, so a member's numbers do
      not depend on which process or thread solved it; on several devices they agree with
      one device's to rounding (XLA:CPU compiles the multi-device program apart,
      docs/scale.md).
    - `chunks`: which chunks to solve (indices into `sweep_chunks(masses.size, batch)`;
      default all): a process's share of a multi-process sweep, or the unfinished part of
      a resumed one. The result holds those chunks' members, `index` naming them.
    - `on_round`: called after each round of chunks, in order, with a `SweepResult` of
      that round's members (`index` naming them): to write each member as soon as it is
      solved, so that a killed sweep keeps its finished members.
    - `collect`: False (with `on_round`): the rounds are handed to `on_round` and not
      kept, so that memory holds `threads` rounds however large the sweep; returns None.
    - `progress`: called with a one-line message after each round of chunks, in order.
    - `segments` (fixed-step RK4 only): solve each chunk in about that many consecutive
      time segments (`time_segments`), each from the last state of the one before, with
      the forces at the saved times computed at the end: the same numbers as one solve
      (to the bit on XLA:CPU, tests/test_sweep.py), and a point between segments to
      report progress at. `on_segment(k)`: called after each segment (once, at the end,
      where the record is too short to split) with the saved times solved so far, on
      the thread that solves the chunk (the simulated time reached is `ts[k - 1]`).

    Failed members (solver failure or non-finite state) are flagged in `success`,
    never raised.
    """
    import time

    masses = np.asarray(masses, dtype=float).reshape(-1)
    if masses.size == 0 or np.any(~np.isfinite(masses)) or np.any(masses < 0):
        raise ConfigError("cable_mass_sweep.masses: expected finite cable masses >= 0 kg")
    if not int(batch) >= 1:
        raise ConfigError(f"cable_mass_sweep.batch: must be >= 1, got {batch}")
    threads = integer("cable_mass_sweep.threads", threads, 1)
    if not (duration > 0 and save_dt > 0):
        raise ConfigError(f"cable_mass_sweep.duration/save_dt: must be > 0 s, got {duration}, {save_dt}")
    if min_bead_mass is None:
        min_bead_mass = (rk4_bead_mass_floor(params, beads, solver.dt) if solver.method == "rk4"
                         else 1e-3)
    batch = int(batch) if pad else int(min(batch, masses.size))
    from ..distributed import cluster, map_members, member_mesh

    devices = tuple(cluster().devices if devices is None else devices)
    every = sweep_chunks(masses.size, batch)
    chunks = list(range(len(every))) if chunks is None else [int(c) for c in chunks]
    if not chunks or any(not 0 <= c < len(every) for c in chunks) or len(set(chunks)) != len(chunks):
        raise ConfigError(f"cable_mass_sweep.chunks: expected distinct chunk indices 0 .. {len(every) - 1}, "
                          f"got {chunks}")
    index = np.concatenate([every[c] for c in chunks]) if chunks else np.zeros(0, dtype=int)
    ts = np.arange(0.0, duration + 0.5 * save_dt, save_dt)
    substeps = fixed_substeps(save_dt, solver)
    if segments is not None:
        segments = integer("cable_mass_sweep.segments", segments, 1)
    if segments is not None and substeps is None:
        raise ConfigError(f"cable_mass_sweep.segments: time segments need the fixed-step RK4 solver, got "
                          f"{solver.method!r}")
    spans = time_segments(ts.size - 1, segments or 1)
    fm, ref, cable, state0 = closed_loop_setup(params, trajectory, beads=beads, duration=duration,
                                               min_bead_mass=jnp.asarray(min_bead_mass, dtype=float))
    out = []
    t_wall = time.perf_counter()
    D = len(devices)
    rounds = [chunks[r:r + D] for r in range(0, len(chunks), D)]
    mesh = member_mesh(devices)
    solve_blocks = map_members(_members, mesh)
    if len(spans) > 1:
        start_blocks, span_blocks, finish_blocks = (map_members(f, mesh)
                                                    for f in (_starts, _spans, _finishes))

    def in_segments(members):
        tsj = jnp.asarray(ts)
        y0, result = start_blocks(members, params, ref, cable, state0, tsj[0], gains)
        y, steps, parts = y0, 0, []
        for a, b in spans:
            ys, result, n = span_blocks((members, y, result), params, ref, cable, tsj[a:b + 1], solver, gains,
                                        substeps)
            jax.block_until_ready(ys)
            parts.append(ys if not parts else jax.tree_util.tree_map(lambda x: x[:, 1:], ys))
            y, steps = jax.tree_util.tree_map(lambda x: x[:, -1], ys), steps + n
            if on_segment is not None:
                on_segment(b + 1)
        ys = jax.tree_util.tree_map(lambda *x: jnp.concatenate(x, axis=1), *parts)
        return finish_blocks((members, y0, ys, result, steps), params, ref, cable, tsj, gains)

    def solve(round_):
        blocks = [masses[every[c]] for c in round_] + [masses[every[round_[-1]]]] * (D - len(round_))
        padded = np.concatenate([np.concatenate([b, np.full(batch - b.size, b[-1])]) for b in blocks])
        if len(spans) > 1:
            sol = in_segments(jnp.asarray(padded))
        else:
            sol = solve_blocks(jnp.asarray(padded), params, ref, cable, state0, jnp.asarray(ts), solver,
                               gains, substeps)
        sol = jax.tree_util.tree_map(np.asarray, jax.block_until_ready(sol))
        if len(spans) == 1 and on_segment is not None:
            on_segment(ts.size)
        keep = np.concatenate([np.arange(k * batch, k * batch + every[c].size) for k, c in enumerate(round_)])
        return jax.tree_util.tree_map(lambda x: x[keep], sol)

    refs = sample_reference(ref, jnp.asarray(ts))
    settings = {
        "cable_model": "lumped", "beads": int(beads), "min_bead_mass": float(min_bead_mass),
        "initial_chain": "pretensioned (rigid-chain link forces at t = 0)",
        "solver": solver.method, "step": save_dt / substeps if substeps else solver.dt,
        "rtol": solver.rtol, "atol": solver.atol,
        "duration": float(duration), "save_dt": float(save_dt), "controller": "geometric SE(3) (Lee 2010)",
        "trajectory": _settings_of(trajectory),
    }
    reference = {f.name: np.asarray(getattr(refs, f.name)) for f in dataclasses.fields(refs)}
    ref_load_pos = np.asarray(_positions(trajectory, jnp.asarray(ts)))

    def assemble(sols, idx, wall, whole=False):
        cat = lambda f: np.concatenate([f(s) for s in sols], axis=0)
        body = ("pos", "vel", "quat", "omega")
        arrays = {
            **{f"drone_{k}": cat(lambda s, k=k: getattr(s.states.drones, k)) for k in body},
            **{f"load_{k}": cat(lambda s, k=k: getattr(s.states.load, k)) for k in body},
            "thrust": cat(lambda s: s.thrust), "moment": cat(lambda s: s.moment),
            "on_drone": cat(lambda s: s.cable.on_drone), "on_load": cat(lambda s: s.cable.on_load),
            "bead_pos": cat(lambda s: s.states.cable.pos), "bead_vel": cat(lambda s: s.states.cable.vel),
        }
        success = cat(lambda s: s.success)
        finite = np.all(np.stack([np.all(np.isfinite(v.reshape(v.shape[0], -1)), axis=1)
                                  for v in arrays.values()]), axis=0)
        return SweepResult(masses=masses[idx], ts=ts, success=success & finite, arrays=arrays,
                           ref_drone_pos=reference["pos"], ref_load_pos=ref_load_pos,
                           num_steps=cat(lambda s: s.num_steps), wall_s=wall, params=params,
                           settings=settings, reference=reference, gains=gains,
                           index=None if whole else idx)

    done, first, t_first = 0, 0, 0.0
    if not collect and on_round is None:
        raise ConfigError("cable_mass_sweep: collect=False needs on_round (else nothing is kept)")
    for r, sol in enumerate(map_in_order(solve, rounds, threads, "udeslung-sweep")):
        if collect:
            out.append(sol)
        done += sum(every[c].size for c in rounds[r])
        if on_round is not None:
            on_round(assemble([sol], np.concatenate([every[c] for c in rounds[r]]),
                              time.perf_counter() - t_wall))
        if progress is not None:
            el = time.perf_counter() - t_wall
            rate = (done - first) / (el - t_first) if r > 0 and el > t_first else None  # after the compile
            to_go = f", about {(index.size - done) / rate:.0f} s to go" if rate and done < index.size else ""
            progress(f"sweep: {done}/{index.size} members ({r + 1}/{len(rounds)} rounds of {D} "
                     f"chunk{'s' if D > 1 else ''}), {el:.1f} s"
                     + (f", {rate:.1f} members/s{to_go}" if rate else ""))
        if r == 0:
            first, t_first = done, time.perf_counter() - t_wall
    if not collect:
        return None
    return assemble(out, index, time.perf_counter() - t_wall, whole=chunks == list(range(len(every))))


def sweep_chunks(members: int, batch: int) -> list[np.ndarray]:
    """The chunks of a sweep of `members` members: consecutive blocks of `batch` member
    indices (the last one shorter), the unit each device solves."""
    return [np.arange(c, min(c + batch, members)) for c in range(0, members, batch)]


def controller_record(ts, reference, gains: ControllerGains) -> tuple[dict, dict]:
    """What a record needs to rebuild its closed loop: `(extras, settings)` with the
    extras `reference_<field>` (T, …) (the `DroneReference` fields of `reference` at
    `ts` (T,) s) and the settings entry `controller_gains` (lists)."""
    refs = sample_reference(reference, jnp.asarray(ts))
    extras = {f"reference_{f.name}": np.asarray(getattr(refs, f.name)) for f in dataclasses.fields(refs)}
    return extras, {"controller_gains": _gains_settings(gains)}


def _gains_settings(gains: ControllerGains) -> dict:
    """The gains as the lists a record's `meta.settings.controller_gains` holds."""
    return {f: np.asarray(getattr(gains, f)).tolist() for f in ("kx", "kv", "kr", "komega")}


def closed_loop_record(params: SystemParams, trajectory, ts, cable, *,
                       gains: ControllerGains | None = None,
                       solver: SolverConfig = SolverConfig(method="rk4", dt=1e-3),
                       generator: str = "udeslung closed loop") -> Dataset:
    """One closed-loop record with any **stateless** cable model (`RigidCable`,
    `ElasticCable`, a trained `TensionNetwork`): the geometric controller tracks the
    massless flatness reference of `trajectory`; saved at `ts` (T,) s from 0, from the
    reference state at t = 0 (elastic cables pre-stretched to their rigid tensions,
    `prestretched_start`, so the load is not dropped). The record carries its
    controller (`controller_record`). Raises `SolverError` if the simulation fails."""
    ts = np.asarray(ts, dtype=float)
    if ts.ndim != 1 or ts.size < 2 or ts[0] != 0.0:
        raise ConfigError("closed_loop_record.ts: expected increasing sample times starting at 0")
    fm = FlatnessMap(params, trajectory, "min-norm")
    ref = SampledReference.tabulate(fm, 0.0, float(ts[-1]), 2e-3)
    d = _at_start(ref)
    state0 = SystemState(drones=BodyState(pos=d.pos, vel=d.vel, quat=rot_to_quat(d.rot), omega=d.omega),
                         load=load_state(trajectory, 0.0))
    k = ControllerGains.default(params) if gains is None else gains
    system = SlungLoadSystem(params=params, cable=cable, inputs=GeometricController(ref, k))
    if isinstance(cable, ElasticCable):
        thrust, moment = system.inputs(jnp.asarray(0.0), state0, params)
        state0 = prestretched_start(params, state0, external_wrenches(params, state0, thrust, moment))
    sol = simulate(system, state0, jnp.asarray(ts), solver)
    if not bool(sol.success):
        raise SolverError(f"closed_loop_record: the simulation failed ({sol.result})")
    extras, settings = controller_record(ts, ref, k)
    if isinstance(cable, ElasticCable):
        settings["initial_state"] = "cables pre-stretched to the rigid tensions at t = 0"
    settings.update(cable_model=type(cable).__name__, controller="geometric SE(3) (Lee 2010)",
                    trajectory=_settings_of(trajectory), solver=solver.method, step=solver.dt)
    ds = dataset_from_solution(sol, params, generator, settings)
    return dataclasses.replace(ds, extras=extras)


def closed_loop_dataset(params: SystemParams, trajectory, ts, *, cable_mass: float, beads: int = 2,
                        solver: SolverConfig = SolverConfig(method="rk4", dt=1e-3),
                        settings: dict | None = None) -> Dataset:
    """One closed-loop lumped-cable dataset (a sweep of one member) sampled at `ts`
    (T,) s, uniform from 0. `cable_mass` kg per cable (≥ 0). Both end forces are
    recorded (`tension_drone`, `tension_load`). Raises `SolverError` if the simulation
    fails."""
    ts = np.asarray(ts, dtype=float)
    dt = np.diff(ts)
    if ts.ndim != 1 or ts.size < 2 or ts[0] != 0.0 or not np.allclose(dt, dt[0], rtol=1e-9, atol=0):
        raise ConfigError("closed_loop_dataset.ts: expected uniform sample times starting at 0")
    if not (np.isfinite(cable_mass) and cable_mass >= 0):
        raise ConfigError(f"cable_mass: must be finite and >= 0 kg, got {cable_mass}", field="cable_mass")
    res = cable_mass_sweep(params, trajectory, [float(cable_mass)], duration=float(ts[-1]),
                           save_dt=float(dt[0]), beads=beads, solver=solver, batch=1)
    if not res.success[0]:
        raise SolverError(f"closed-loop simulation with {cable_mass} kg cables failed "
                         "(solver failure or non-finite state)")
    return res.dataset(0, settings)
