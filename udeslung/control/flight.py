"""Flying a load trajectory in a truth simulator with a chosen feed-forward, or with the
receding-horizon correction of one (`udeslung.control.mpc`: `"physics-mpc"`,
`"learned-mpc"`, `"oracle-mpc"`, each predicting with its feed-forward's cable model).

The drones run the geometric controller (`udeslung.control.geometric`); what differs is
the reference it tracks, i.e. what the feed-forward knows about the cables:

- `"massless"`: the massless flatness map (`FlatnessMap`), each cable's weight added to
  its drone's thrust (`cable_weight_feedforward`), as the sweeps fly.
- `"physics"`: the flatness map through a physics chain of a few beads
  (`ChainFlatnessMap` of a `RigidChainCable`, the cable mass known).
- `"learned"`: through a trained chain hybrid: its physics chain with its learned
  forces on the beads (`TensionNetwork.bead_forces`).
- `"oracle"`: through the truth simulator's own cable model (the ceiling).

The truth (`truth`) is a `RigidChainCable` of many beads, or a `LumpedCable` of spring
beads, started on the oracle's reference state at t = 0 (the load on its trajectory, the
cables on the shape they hold there; spring beads with each segment stretched by the
force it carries there, `stretched_start`), whichever controller flies; solved by RK4 at
a fixed step. For a link chain the oracle is the truth's own model, and its feed-forward
is exact; for spring beads it is the link chain of the same beads and inertia, which
does not know the stretch.

Frames: positions and velocities world (z up, m, m/s); thrust N along each drone's body z.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..cables.chain import RigidChainCable
from ..cables.lumped import LumpedCable, LumpedCableState, rk4_step_and_floor
from ..dynamics import SlungLoadSystem
from ..errors import ConfigError, SolverError
from ..solve.simulate import Solution, simulate
from ..solve.solvers import SolverConfig
from ..system.params import SystemParams
from ..system.rotations import rot_to_quat
from ..system.state import BodyState, SystemState
from .chain_flatness import ChainFlatnessMap
from .flatness import FlatnessMap
from .geometric import ControllerGains, GeometricController, SampledReference, sample_reference
from .mpc import MPCSettings, OffsetReference, Planner, estimate_beads, shift, wall_ms
from .trajectories import AbstractTrajectory

__all__ = ["CONTROLLERS", "FLY_TRAJECTORIES", "Flight", "FlyConfig", "TRUTHS", "check_learned", "feedforward",
           "flight_dataset", "flight_metrics", "fly", "oracle_chain", "stretched_start", "tracking_error"]

TRUTHS = ("chain", "lumped")
"""The truth simulators `udeslung fly` takes: link chains (`RigidChainCable`) or spring
beads (`LumpedCable`)."""

CONTROLLERS = ("massless", "physics", "learned", "oracle", "physics-mpc", "learned-mpc", "oracle-mpc")
"""Feed-forward controllers, then the receding-horizon ones (`udeslung.control.mpc`),
each predicting with the cable model of its feed-forward."""


def feedforward(controller: str, params: SystemParams, trajectory: AbstractTrajectory, *,
                truth: RigidChainCable, beads: int = 2, model=None, iterations: int = 3):
    """`(reference map, cable_weight_feedforward)` of `controller` (`CONTROLLERS`).

    `beads`: the physics chain's beads (`"physics"`); `model`: a trained chain hybrid
    (`TensionNetwork` with `physics = "chain"`, `"learned"`): its prior chain and its
    bead forces; its end corrections, if it has any, are not part of the feed-forward
    (a `ConfigError`: they depend on the inputs being computed). `iterations`: the
    fixed-point iterations of the learned bead forces (`ChainFlatnessMap`)."""
    if controller == "massless":
        return FlatnessMap(params, trajectory), True
    if controller.endswith("-mpc"):
        raise ConfigError(f"fly: {controller!r} is a receding-horizon controller; its feed-forward is "
                          f"{controller.removesuffix('-mpc')!r}")
    if controller == "physics":
        return ChainFlatnessMap(params, trajectory, RigidChainCable(beads=beads)), False
    if controller == "oracle":
        return ChainFlatnessMap(params, trajectory, truth), False
    if controller == "learned":
        check_learned(model)
        # a Partial of a module-level function: the compiled map is reused across models and masses
        force = eqx.Partial(_learned_bead_forces, model, params) if model.bead_mlp is not None else None
        cm = ChainFlatnessMap(params, trajectory, model.prior, bead_force=force, iterations=iterations)
        return cm, False
    raise ConfigError(f"fly: controller expected one of {CONTROLLERS}, got {controller!r}")


def _learned_bead_forces(model, params, state):
    return model.bead_forces(params, state)


def check_learned(model) -> None:
    """A `ConfigError` unless `model` is a chain hybrid whose feed-forward `feedforward`
    can compute: its physics chain and learned forces on the beads, no (non-zero)
    end corrections."""
    prior = None if model is None else getattr(model, "prior", None)
    if not isinstance(prior, RigidChainCable):
        raise ConfigError("fly: the 'learned' controller needs a trained chain hybrid (model.physics = "
                          f"'chain'), got {'no model' if model is None else type(prior).__name__ + ' prior'}")
    if model.spec.end_correction and not _zero_end_correction(model):
        raise ConfigError("fly: the 'learned' feed-forward uses a chain hybrid's learned forces on the "
                          "beads; this model also corrects the end forces (model.end_correction = true), "
                          "which depend on the inputs themselves; train with model.end_correction = false "
                          "and model.bead_correction = true")


def _zero_end_correction(model) -> bool:
    """Whether the end-correction network's last layer is all zero (it then adds nothing)."""
    last = model.mlp.layers[-1]
    return bool(np.all(np.asarray(last.weight) == 0) and np.all(np.asarray(last.bias) == 0))


@dataclasses.dataclass(frozen=True)
class Flight:
    """One flight: `solution` (the truth's `Solution`), the saved times `ts` (T,) s, the
    load's desired position `load_ref` (T, 3) m and the drones' references
    `drone_ref` (T, n, 3) m (world); `replan_ms`: the wall time of every replanning step
    after the first (which compiles), ms (receding-horizon controllers; None otherwise);
    `thrust_max` (n,) N: the drones' thrust limits (`SystemParams.thrust_max`)."""

    controller: str
    solution: Solution
    ts: np.ndarray
    load_ref: np.ndarray
    drone_ref: np.ndarray
    replan_ms: list | None = None
    thrust_max: np.ndarray | None = None


def fly(controller: str, params: SystemParams, trajectory: AbstractTrajectory, *, truth: RigidChainCable,
        duration: float, save_dt: float = 0.01, step: float = 2e-3, gains: ControllerGains | None = None,
        beads: int = 2, model=None, reference_dt: float = 2e-3, mpc: MPCSettings | None = None) -> Flight:
    """Fly `trajectory` for `duration` s in the truth (`truth`, a `RigidChainCable`) with
    the feed-forward of `controller` (`feedforward`), saved every `save_dt` s; RK4 at
    `step` s; the references tabulated every `reference_dt` s (`SampledReference`).
    `"<feed-forward>-mpc"` controllers fly the receding-horizon correction of that
    feed-forward (`mpc`, default `MPCSettings()`), predicting with its cable model.
    Raises `SolverError` if the truth's solve fails or leaves finite numbers."""
    if not isinstance(truth, RigidChainCable | LumpedCable):
        raise ConfigError("fly: truth expected a RigidChainCable or a LumpedCable, got "
                          f"{type(truth).__name__}")
    if controller not in CONTROLLERS:
        raise ConfigError(f"fly: controller expected one of {CONTROLLERS}, got {controller!r}")
    count = int(np.floor(duration / save_dt + 1e-9)) + 1
    if count < 2:
        raise ConfigError(f"fly: duration {duration} s is shorter than one save interval {save_dt} s")
    ts = save_dt * np.arange(count)
    if isinstance(truth, LumpedCable):  # its RK4 step and bead inertia floor from its axial modes
        step, floor = rk4_step_and_floor(params, truth.beads, save_dt, max_step=step)
        truth = dataclasses.replace(truth, min_bead_mass=floor)
    chain = oracle_chain(truth)
    oracle = ChainFlatnessMap(params, trajectory, chain)
    state0 = oracle.state(0.0)
    if isinstance(truth, LumpedCable):
        state0 = stretched_start(params, truth, state0, oracle.sample(0.0).segment)
    base = controller.removesuffix("-mpc")
    ref, weight = feedforward(base, params, trajectory, truth=chain, beads=beads, model=model)
    # the last plans look a horizon past the end
    ahead = (mpc or MPCSettings()).horizon if controller.endswith("-mpc") else 0.0
    table = SampledReference.tabulate(ref, 0.0, float(ts[-1]) + ahead, reference_dt)
    k = ControllerGains.default(params) if gains is None else gains
    sub = max(1, int(np.ceil(save_dt / step - 1e-9)))
    solver = SolverConfig(method="rk4", dt=save_dt / sub)
    replan_ms = None
    if controller.endswith("-mpc"):
        predictor = {"physics": ref.cable, "learned": model, "oracle": chain}[base]
        sol, replan_ms = _fly_mpc(params, trajectory, truth, predictor, ref, table, k, state0, ts, solver,
                                  sub, mpc or MPCSettings(), exact_beads=base == "oracle")
    else:
        system = SlungLoadSystem(params=params, cable=truth,
                                 inputs=GeometricController(table, k, cable_weight_feedforward=weight))
        sol = simulate(system, state0, jnp.asarray(ts), solver, substeps=sub)
    if not bool(sol.success) or not np.all(np.isfinite(np.asarray(sol.states.load.pos))):
        raise SolverError(f"fly: the truth simulation with the {controller!r} controller failed "
                          f"({sol.result})")
    load_ref = np.asarray(_positions(trajectory, jnp.asarray(ts)))
    drone_ref = np.asarray(sample_reference(table, jnp.asarray(ts)).pos)  # the feed-forward's, no offsets
    return Flight(controller=controller, solution=sol, ts=ts, load_ref=load_ref, drone_ref=drone_ref,
                  replan_ms=replan_ms, thrust_max=np.asarray(params.thrust_max))


def _fly_mpc(params, trajectory, truth, predictor, ref, table, gains, state0, ts, solver, sub,
             settings: MPCSettings, exact_beads: bool):
    """The truth flown by the receding-horizon controller (`udeslung.control.mpc`):
    `(Solution over ts, per-replanning wall times in ms)`. The replanning interval must
    be a whole number of save intervals."""
    save_dt = float(ts[1] - ts[0])
    per = int(round(settings.replan / save_dt))
    if per < 1 or abs(per * save_dt - settings.replan) > 1e-9:
        raise ConfigError(f"fly: mpc.replan {settings.replan} s is not a whole number of save intervals "
                          f"({save_dt} s)")
    planner = Planner(params=params, model=predictor, table=table, gains=gains, trajectory=trajectory,
                      settings=settings, cable_weight_feedforward=False)
    spacing = settings.horizon / (settings.knots - 1)
    rounds = -(-(len(ts) - 1) // per)  # the last one shorter where the flight ends between replannings
    starts = save_dt * per * np.arange(rounds)
    offsets = jnp.zeros((settings.knots, params.n, 3))
    disturbance = jnp.zeros(3)
    state, pieces, times = state0, [], []
    refs = _ref_states(ref, jnp.asarray(starts))
    model_state = jax.tree_util.tree_map(lambda x: x[0], refs)
    for r, t in enumerate(starts):
        t = jnp.asarray(t)
        if settings.beads_from == "reference":
            model_state = jax.tree_util.tree_map(lambda x, r=r: x[r], refs)
        beads = state.cable if exact_beads else estimate_beads(params, state, model_state)
        est = SystemState(drones=state.drones, load=state.load, cable=beads)
        (offsets, model_state), ms = wall_ms(planner.plan, offsets, est, t, disturbance)
        times.append(ms)
        system = SlungLoadSystem(params=params, cable=truth, inputs=GeometricController(
            OffsetReference(table, t, spacing, offsets), gains, cable_weight_feedforward=False))
        seg = simulate(system, state, jnp.asarray(ts[r * per:min((r + 1) * per, len(ts) - 1) + 1]), solver,
                       substeps=sub)
        pieces.append(seg)
        state = jax.tree_util.tree_map(lambda x: x[-1], seg.states)
        if settings.disturbance:
            disturbance = disturbance + (state.load.pos - model_state.load.pos)
        offsets = jnp.asarray(shift(np.asarray(offsets), settings))
    return _joined(pieces), times[1:] or times  # the first replanning compiles


def oracle_chain(truth) -> RigidChainCable:
    """The link chain the oracle inverts: the truth itself, or for spring beads
    (`LumpedCable`) the chain of the same beads, inertia floor and drag."""
    if isinstance(truth, RigidChainCable):
        return truth
    return RigidChainCable(beads=truth.beads, min_bead_mass=truth.min_bead_mass,
                           drag_linear=truth.drag_linear)


def stretched_start(params: SystemParams, cable: LumpedCable, state: SystemState, segment) -> SystemState:
    """`state` (beads of a link chain at their rest lengths) for spring beads: from the
    attachment point up, every segment j stretched along its own direction by
    `segment[:, j] / k_j` (its force, N, over its axial stiffness), the beads and the
    drone moved accordingly (velocities kept). World frame."""
    from ..system.kinematics import attachment_points

    k, _ = cable.segment_stiffness(params)  # (n, N + 1), drone end first
    p, _ = attachment_points(params, state.load)
    nodes = jnp.concatenate([state.drones.pos[:, None], state.cable.pos, p[:, None]], axis=1)
    d = nodes[:, 1:] - nodes[:, :-1]  # (n, N + 1, 3)
    stretched = d * (1.0 + jnp.maximum(segment, 0.0) / (k * jnp.linalg.norm(d, axis=-1)))[..., None]
    new = p[:, None] - jnp.flip(jnp.cumsum(jnp.flip(stretched, axis=1), axis=1), axis=1)  # nodes 0 … N
    drones = eqx.tree_at(lambda b: b.pos, state.drones, new[:, 0])
    beads = LumpedCableState(pos=new[:, 1:], vel=state.cable.vel)
    return SystemState(drones=drones, load=state.load, cable=beads)


@eqx.filter_jit
def _ref_states(ref, ts):
    """The `SystemState`s (beads included) of a chain feed-forward `ref` at times `ts`."""
    def one(t):
        s = ref.sample(t)
        d = s.drones
        return SystemState(drones=BodyState(pos=d.pos, vel=d.vel, quat=rot_to_quat(d.rot), omega=d.omega),
                           load=s.load, cable=s.beads)

    return jax.vmap(one)(ts)


def _joined(pieces) -> Solution:
    """One `Solution` from consecutive segments (each starting where the last ended)."""
    cat = lambda *xs: jnp.concatenate([xs[0]] + [x[1:] for x in xs[1:]])
    series = {f: jax.tree_util.tree_map(cat, *[getattr(p, f) for p in pieces])
              for f in ("ts", "states", "thrust", "moment", "cable", "acc")}
    last = pieces[-1]
    return Solution(**series, success=jnp.all(jnp.stack([p.success for p in pieces])),
                    start_finite=pieces[0].start_finite, slack=jnp.any(jnp.stack([p.slack for p in pieces])),
                    result=last.result, num_steps=sum(p.num_steps for p in pieces),
                    num_accepted_steps=sum(p.num_accepted_steps for p in pieces),
                    num_rejected_steps=sum(p.num_rejected_steps for p in pieces))


@jax.jit
def _positions(trajectory, ts):
    return jax.vmap(trajectory.position)(ts)


def flight_metrics(flight: Flight) -> dict:
    """The tracking figures of a flight: `load_position_rmse_m`, `load_position_max_m`
    (the load against its desired path), `drone_position_rmse_m` (every drone against
    its own reference), `load_tilt_rmse_deg` (the load's body z from the world's),
    `thrust_max_n`, `thrust_min_n`, `thrust_saturated_fraction` (of the samples of every
    drone, those where the controller's thrust sat at its limit; 0: within the limits
    throughout) and, where the drones have one, `thrust_limit_n` (the lowest); for a
    receding-horizon controller also `replan_ms_median`, `replan_ms_max` (wall time of a
    replanning step, compile apart)."""
    s = flight.solution.states
    e_load = np.linalg.norm(np.asarray(s.load.pos) - flight.load_ref, axis=-1)
    e_drone = np.linalg.norm(np.asarray(s.drones.pos) - flight.drone_ref, axis=-1)
    rz = np.asarray(s.load.rot)[..., 2, 2]
    tilt = np.degrees(np.arccos(np.clip(rz, -1.0, 1.0)))
    thrust = np.asarray(flight.solution.thrust)
    extra = {} if not flight.replan_ms else {"replan_ms_median": float(np.median(flight.replan_ms)),
                                             "replan_ms_max": float(np.max(flight.replan_ms))}
    limit = np.full(thrust.shape[-1], np.inf) if flight.thrust_max is None else flight.thrust_max
    extra["thrust_saturated_fraction"] = float(np.mean(thrust >= limit * (1 - 1e-12)))
    if np.any(np.isfinite(limit)):
        extra["thrust_limit_n"] = float(np.min(limit))
    return {**extra, "load_position_rmse_m": float(np.sqrt(np.mean(e_load**2))),
            "load_position_max_m": float(np.max(e_load)),
            "drone_position_rmse_m": float(np.sqrt(np.mean(e_drone**2))),
            "load_tilt_rmse_deg": float(np.sqrt(np.mean(tilt**2))),
            "thrust_max_n": float(np.max(thrust)), "thrust_min_n": float(np.min(thrust))}


def flight_dataset(flight: Flight, params: SystemParams, settings: dict | None = None):
    """The truth's record of a flight as a `Dataset` (generator `"udeslung fly"`), with
    the cables' shape (`cable_pos`, `cable_vel`: the truth's beads as the format's
    interior nodes, `udeslung.cables.lumped.bead_nodes`) and both end forces."""
    from ..data.dataset import dataset_from_solution

    ds = dataset_from_solution(flight.solution, params, "udeslung fly", settings)
    pos, vel = _nodes(params, flight.solution.states)
    return dataclasses.replace(ds, cable_pos=np.asarray(pos), cable_vel=np.asarray(vel))


@jax.jit
def _nodes(params, states):
    from ..cables.lumped import bead_nodes

    return jax.vmap(lambda d, ld, c: bead_nodes(params, d, ld, c))(states.drones, states.load, states.cable)


def tracking_error(flight: Flight) -> np.ndarray:
    """(T,) m: the load's distance from its desired position at every saved time."""
    return np.linalg.norm(np.asarray(flight.solution.states.load.pos) - flight.load_ref, axis=-1)


@dataclasses.dataclass(frozen=True)
class FlyConfig:
    """What `udeslung fly` flies (the `[fly]` table of a TOML config, or its options).

    - `preset`: a system preset's name, or `"ring"`: `drones` identical 0.5 kg drones
      around a 0.5 kg load (`udeslung.system.presets.ring`); `drones`: an integer ≥ 3,
      for `"ring"` only. `cable_mass`: kg per cable (≥ 0).
    - `trajectory`: `"circle"` (the paper's, r = 2 m, 5 m/s) or `"figure8"` (A = 2 m).
    - `truth`: `"chain"` (a `RigidChainCable`) or `"lumped"` (spring beads, `LumpedCable`);
      `truth_beads`: its beads per cable (≥ 1).
    - `beads`: beads of the `"physics"` feed-forward chain (≥ 1).
    - `controllers`: names from `CONTROLLERS`, flown in this order.
    - `run`: a trained run folder (or model) for `"learned"`; None without it.
    - `duration`, `dt`, `step`: s (> 0): flight length, save interval, RK4 step bound.
    - `mpc`: `MPCSettings` of the receding-horizon controllers (a `[fly.mpc]` table).
    """

    preset: str = "seed"
    drones: int | None = None
    cable_mass: float = 0.225
    trajectory: str = "circle"
    truth: str = "chain"
    truth_beads: int = 8
    beads: int = 2
    controllers: tuple = ("massless", "physics", "oracle")
    run: str | None = None
    duration: float = 10.0
    dt: float = 0.01
    step: float = 2e-3
    mpc: MPCSettings = MPCSettings()

    def __post_init__(self):
        from .._validate import integer, number
        from ..system.presets import PRESETS

        if self.preset not in (*PRESETS, "ring"):
            raise ConfigError(f"fly.preset: expected one of {sorted(PRESETS) + ['ring']}, got "
                              f"{self.preset!r}")
        if self.preset == "ring":
            if self.drones is None:
                raise ConfigError("fly.drones: preset 'ring' needs the number of drones (drones = 4)")
            integer("fly.drones", self.drones, 3)
        elif self.drones is not None:
            raise ConfigError(f"fly.drones: applies to preset 'ring' only (preset {self.preset!r} has its "
                              "own drones)")
        if self.trajectory not in FLY_TRAJECTORIES:
            raise ConfigError(f"fly.trajectory: expected one of {sorted(FLY_TRAJECTORIES)}, got "
                              f"{self.trajectory!r}")
        number("fly.cable_mass", self.cable_mass, at_least=0, unit=" kg")
        integer("fly.truth_beads", self.truth_beads, 1)
        if self.truth not in TRUTHS:
            raise ConfigError(f"fly.truth: expected one of {TRUTHS}, got {self.truth!r}")
        integer("fly.beads", self.beads, 1)
        for name in ("duration", "dt", "step"):
            number(f"fly.{name}", getattr(self, name), above=0, unit=" s")
        if not isinstance(self.controllers, tuple) or not self.controllers:
            raise ConfigError(f"fly.controllers: expected a non-empty list of {CONTROLLERS}, got "
                              f"{self.controllers!r}")
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ConfigError(f"fly.controllers: expected names from {CONTROLLERS}, got {c!r}")
        if len(set(self.controllers)) != len(self.controllers):
            raise ConfigError(f"fly.controllers: each controller once, got {list(self.controllers)}")
        if self.needs_model and self.run is None:
            raise ConfigError("fly.run: the 'learned' and 'learned-mpc' controllers need a trained run "
                              "folder (run = \"DIR\")")
        if self.run is not None and not isinstance(self.run, str):
            raise ConfigError(f"fly.run: expected a path (a string), got {self.run!r}")
        if isinstance(self.mpc, dict):
            from .._toml import section

            object.__setattr__(self, "mpc", section(MPCSettings, "fly.mpc", self.mpc))
        if not isinstance(self.mpc, MPCSettings):
            raise ConfigError(f"fly.mpc: expected a table of MPCSettings fields, got {self.mpc!r}")
        if self.duration / self.dt < 1:
            raise ConfigError(f"fly.duration: {self.duration} s is shorter than one dt ({self.dt} s)")

    @property
    def needs_model(self) -> bool:
        """Whether a controller flies a trained model (`learned`, `learned-mpc`)."""
        return any(c.removesuffix("-mpc") == "learned" for c in self.controllers)

    def system(self) -> SystemParams:
        """The preset with every cable's mass set to `cable_mass`."""
        import equinox as eqx

        from ..system.presets import get_preset, ring

        p = ring(self.drones) if self.preset == "ring" else get_preset(self.preset)
        return eqx.tree_at(lambda q: q.cable_mass, p, jnp.full((p.n,), float(self.cable_mass)))

    def truth_cable(self):
        """The truth's cable model (`truth`, `truth_beads`)."""
        return (RigidChainCable if self.truth == "chain" else LumpedCable)(beads=self.truth_beads)

    def load_trajectory(self) -> AbstractTrajectory:
        return FLY_TRAJECTORIES[self.trajectory]()

    @classmethod
    def from_toml(cls, path: str) -> "FlyConfig":
        """The `[fly]` table of the TOML file at `path` (keys: this class's fields)."""
        from .._toml import check_keys, read_toml, section

        doc = check_keys(f"config {path}", read_toml(path), ("fly",))
        return section(cls, f"config {path}: [fly]", doc.get("fly", {}))


def _circle():
    from .trajectories import Circle

    return Circle(radius=2.0, speed=5.0)


def _figure8():
    from .trajectories import Figure8

    return Figure8()


FLY_TRAJECTORIES = {"circle": _circle, "figure8": _figure8}
"""The load trajectories `fly` takes by name: the paper's circle (r = 2 m, 5 m/s) and
the figure-8 (`Figure8()`'s defaults)."""
