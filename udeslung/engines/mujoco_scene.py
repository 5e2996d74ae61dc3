"""A second, independent physics engine: the slung-load system as a MuJoCo scene.

n quadrotors carry one rigid load on cables; each cable is a chain of `links` rigid
links on ball joints, the cable's end at the load held by an equality constraint. The
drones are flown by udeslung's own `GeometricController` on the MuJoCo state, and the
result is a record in udeslung's dataset format (`docs/engines.md`). It checks
udeslung's cable models (`RigidChainCable`, `LumpedCable`) against an engine that
shares none of their code, and is a source of outside training data.

The scene (world frame, z up, SI units, gravity −g e₃):

- drone i: a free body, mass `drone_mass[i]`, inertia `drone_inertia[i]` (drone body
  frame), its body frame at its centre of mass;
- the load: a free body, `load_mass`, `load_inertia` (load body frame), its frame at
  its centre of mass, a site at every attachment point ρ_i (load frame);
- cable i: `links` bodies in a chain below drone i, each a uniform rod of length
  l = L_i/links and mass m = m_c,i/links (centre of mass at its middle, inertia
  m l²/12 about every axis through it; a rod's axial inertia is zero, and since the
  joints apply forces only on the link's axis the spin about it stays zero either
  way, so an isotropic inertia gives the rod's motion without a near-singular axis).
  The first link hangs from a ball joint at drone i's centre of mass (udeslung's cables
  attach there, so the cable exerts no moment on the drone), each further link from a
  ball joint at the far end of the one before; joint damping, armature and friction zero. The far end of
  the last link is held at the load's attachment point ρ_i (site `attach{i}`) by a
  `connect` equality constraint (a closed loop), made stiff with `solref` (time
  constant 2 × timestep, critically damped) and `solimp` (impedance 0.9999);
  collisions are off.

Every physics step (zero-order hold over the step), the controller's thrust f_i (along
drone body z) and moment M_i (drone body frame) become a world-frame wrench on drone i
(`xfrc_applied`), with linear drag `−c v` on the drones and the load.

Measured end forces (world, N), at every saved sample, after `mj_forward`: the force
cable i applies to drone i is what the drone's Newton equation leaves over,
`m_i a_i − (thrust and drag) + m_i g e₃` (`qacc` of its free joint; the first link's
ball joint is the only other force on it, and this equals minus `cfrc_int` of that
link after `mj_rnePostConstraint`); the force it applies to the load at ρ_i is minus the connect
constraint's force on the last link (`efc_force` of its three rows, world axes).

MuJoCo is an optional dependency (`pip install 'udeslung[mujoco]'`), imported only
inside these functions.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..cables._base import AbstractCableModel
from ..control.flatness import FlatnessMap, _settings_of
from ..control.geometric import ControllerGains, GeometricController, SampledReference, sample_reference
from ..control.trajectories import AbstractTrajectory
from ..data.dataset import Dataset, make_meta
from ..errors import ConfigError, SolverError
from ..solve.solvers import SolverConfig
from ..system.params import SystemParams
from ..system.rotations import quat_to_rot, rot_to_quat
from ..system.state import BodyState, SystemState

__all__ = ["INTEGRATORS", "LINK_RADIUS", "LOOP_IMPEDANCE", "LOOP_SOLIMP", "SOLVER_TOLERANCE", "agreement",
           "build_scene", "closed_loop_reference", "mujoco_record", "start_state", "udeslung_counterpart"]

INTEGRATORS = ("Euler", "implicitfast", "RK4")
LOOP_IMPEDANCE = 0.9999
"""Impedance of the loop-closing constraints (MuJoCo's largest): nearly hard."""
LOOP_SOLIMP = (LOOP_IMPEDANCE, LOOP_IMPEDANCE, 0.001, 0.5, 2.0)
"""`solimp` of the loop-closing constraints (the impedance at every violation)."""
SOLVER_TOLERANCE = 1e-12
"""Relative tolerance of MuJoCo's Newton constraint solver."""
LINK_RADIUS = 0.005
"""m, radius of the links' capsules: drawn only (no mass, no contact)."""


def _mujoco():
    try:
        import mujoco
    except ImportError:
        raise ConfigError("mujoco: the MuJoCo engine needs the mujoco package; "
                          "pip install 'udeslung[mujoco]'", field="mujoco") from None
    return mujoco


def _is_int(v) -> bool:
    return not isinstance(v, bool) and isinstance(v, int | np.integer)


def _positive(name: str, v) -> float:
    if isinstance(v, bool) or np.ndim(v) != 0 or np.asarray(v).dtype.kind not in "iuf" \
            or not (np.isfinite(v) and v > 0):
        raise ConfigError(f"{name}: must be a finite number > 0 s, got {v!r}", field=name.split(".")[-1])
    return float(v)


def _check_links(links) -> int:
    if not _is_int(links) or links < 1:
        raise ConfigError(f"mujoco_record.links: must be an integer >= 1 (rigid links per cable), "
                          f"got {links!r}", field="links")
    return int(links)


def _check_scene(params: SystemParams, links, timestep, integrator) -> tuple[int, float]:
    links = _check_links(links)
    timestep = _positive("mujoco_record.timestep", timestep)
    if integrator not in INTEGRATORS:
        raise ConfigError(f"mujoco_record.integrator: expected one of {INTEGRATORS}, got {integrator!r}",
                          field="integrator")
    if not isinstance(params, SystemParams):
        raise ConfigError(f"mujoco_record.params: expected SystemParams, got {type(params).__name__}",
                          field="params")
    m_c = np.asarray(params.cable_mass)
    if np.any(m_c <= 0):
        raise ConfigError(f"SystemParams.cable_mass: the MuJoCo link chain needs cables of mass > 0 kg, "
                          f"got {m_c.tolist()}", field="cable_mass")
    return links, timestep


def _f(x) -> str:
    return " ".join(f"{float(v):.17g}" for v in np.ravel(x))


def _full_inertia(j) -> str:
    j = np.asarray(j, dtype=float)
    return _f([j[0, 0], j[1, 1], j[2, 2], j[0, 1], j[0, 2], j[1, 2]])


def build_scene(params: SystemParams, links: int = 15, *, timestep: float = 5e-4,
                integrator: str = "Euler") -> str:
    """The MJCF (MuJoCo XML) of the scene of the module docstring, as a string.

    `links` ≥ 1 rigid links per cable, `timestep` s, `integrator` one of
    `INTEGRATORS`. Body names: `load`, `drone{i}`, `cable{i}_link{k}` (k = 0 … links − 1
    from the drone); sites `attach{i}` (on the load, at ρ_i) and `cable{i}_end` (far end
    of the last link); equality constraints `loop{i}`. In the model's reference
    configuration (qpos0) the load is level at the origin and every cable hangs
    straight down from its drone to its attachment point. Load it with
    `mujoco.MjModel.from_xml_string`.
    """
    links, timestep = _check_scene(params, links, timestep, integrator)
    n = params.n
    g = float(params.g)
    attach = np.asarray(params.attach, dtype=float)
    length = np.asarray(params.cable_length, dtype=float)
    m_c = np.asarray(params.cable_mass, dtype=float)
    lines = [
        '<mujoco model="udeslung slung load">',
        '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
        f'  <option timestep="{timestep:.17g}" gravity="0 0 {-g:.17g}" integrator="{integrator}"'
        ' solver="Newton" cone="pyramidal" jacobian="dense" iterations="100" ls_iterations="50"'
        f' tolerance="{SOLVER_TOLERANCE:g}">',
        '    <flag contact="disable"/>',
        '  </option>',
        '  <default><geom contype="0" conaffinity="0" density="0"/>',
        '    <joint damping="0" armature="0" frictionloss="0"/></default>',
        '  <worldbody>',
        '    <body name="load" pos="0 0 0">',
        '      <freejoint name="load"/>',
        f'      <inertial pos="0 0 0" mass="{float(params.load_mass):.17g}" '
        f'fullinertia="{_full_inertia(params.load_inertia)}"/>',
        '      <geom type="sphere" size="0.05" rgba="0.8 0.5 0.2 1"/>',
    ]
    for i in range(n):
        lines.append(f'      <site name="attach{i}" pos="{_f(attach[i])}" size="0.01"/>')
    lines.append('    </body>')
    for i in range(n):
        li = length[i] / links
        mi = m_c[i] / links
        inertia = mi * li**2 / 12.0
        top = attach[i] + np.array([0.0, 0.0, length[i]])
        lines += [
            f'    <body name="drone{i}" pos="{_f(top)}">',
            f'      <freejoint name="drone{i}"/>',
            f'      <inertial pos="0 0 0" mass="{float(params.drone_mass[i]):.17g}" '
            f'fullinertia="{_full_inertia(params.drone_inertia[i])}"/>',
            '      <geom type="box" size="0.1 0.1 0.02" rgba="0.2 0.3 0.8 1"/>',
        ]
        indent = "      "
        for k in range(links):
            pos = "0 0 0" if k == 0 else f"0 0 {-li:.17g}"
            lines += [
                f'{indent}<body name="cable{i}_link{k}" pos="{pos}">',
                f'{indent}  <joint name="cable{i}_joint{k}" type="ball"/>',
                f'{indent}  <inertial pos="0 0 {-li / 2:.17g}" mass="{mi:.17g}" '
                f'diaginertia="{_f([inertia] * 3)}"/>',
                f'{indent}  <geom type="capsule" fromto="0 0 0 0 0 {-li:.17g}" size="{LINK_RADIUS}" '
                'rgba="0.1 0.1 0.1 1"/>',
            ]
            indent += "  "
        lines.append(f'{indent}<site name="cable{i}_end" pos="0 0 {-li:.17g}" size="0.005"/>')
        for _ in range(links):
            indent = indent[:-2]
            lines.append(f"{indent}</body>")
        lines.append("    </body>")
    lines += ["  </worldbody>", "  <equality>"]
    solref = _f([2.0 * timestep, 1.0])
    solimp = _f(LOOP_SOLIMP)
    for i in range(n):
        lines.append(f'    <connect name="loop{i}" body1="cable{i}_link{links - 1}" body2="load" '
                     f'anchor="0 0 {-length[i] / links:.17g}" solref="{solref}" solimp="{solimp}"/>')
    lines += ["  </equality>", "</mujoco>"]
    return "\n".join(lines) + "\n"


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where the scene's quantities are in MuJoCo's arrays (indices)."""

    n: int
    links: int
    drone_body: np.ndarray  # (n,)
    load_body: int
    drone_qpos: np.ndarray  # (n,) start of each drone's free joint in qpos
    drone_qvel: np.ndarray  # (n,) ... in qvel
    load_qpos: int
    load_qvel: int
    link_body: np.ndarray  # (n, links)
    joint_qpos: np.ndarray  # (n, links) start of each ball joint in qpos
    joint_qvel: np.ndarray  # (n, links)
    end_site: np.ndarray  # (n,)
    attach_site: np.ndarray  # (n,)
    loop_eq: np.ndarray  # (n,)
    gather: np.ndarray  # indices into concat(qpos, qvel) of the flat state (13 (n + 1),)


def _layout(mujoco, model, n: int, links: int) -> _Layout:
    def body(name):
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)

    def joint_of(b):
        return int(model.body_jntadr[b])

    drone_body = np.array([body(f"drone{i}") for i in range(n)])
    load_body = body("load")
    link_body = np.array([[body(f"cable{i}_link{k}") for k in range(links)] for i in range(n)])
    jq = lambda b: int(model.jnt_qposadr[joint_of(b)])
    jv = lambda b: int(model.jnt_dofadr[joint_of(b)])
    site = lambda name: mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)
    dq = np.array([jq(b) for b in drone_body])
    dv = np.array([jv(b) for b in drone_body])
    lq, lv = jq(load_body), jv(load_body)
    nq = model.nq

    def free(q, v):  # pos 3, vel 3, quat 4, omega 3 (udeslung's BodyState order)
        return np.concatenate([q + np.arange(3), nq + v + np.arange(3), q + 3 + np.arange(4),
                               nq + v + 3 + np.arange(3)])

    gather = np.concatenate([free(q, v) for q, v in zip(dq, dv, strict=True)] + [free(lq, lv)])
    return _Layout(
        n=n, links=links, drone_body=drone_body, load_body=load_body, drone_qpos=dq, drone_qvel=dv,
        load_qpos=lq, load_qvel=lv, link_body=link_body,
        joint_qpos=np.vectorize(jq)(link_body), joint_qvel=np.vectorize(jv)(link_body),
        end_site=np.array([site(f"cable{i}_end") for i in range(n)]),
        attach_site=np.array([site(f"attach{i}") for i in range(n)]),
        loop_eq=np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, f"loop{i}")
                          for i in range(n)]),
        gather=gather,
    )


def _np_rot(q) -> np.ndarray:
    return np.asarray(quat_to_rot(jnp.asarray(q, dtype=float)))


def _link_frame(u) -> np.ndarray:
    """A rotation (3, 3) whose z axis is −u (a link's local −z points along u, world)."""
    z = -u / np.linalg.norm(u)
    a = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, z)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def _set_state(mujoco, model, data, lay: _Layout, params: SystemParams, drones: BodyState,
               load: BodyState) -> None:
    """Bodies at `drones`, `load` (udeslung frames); every chain straight from the
    drone's centre of mass to its attachment point, turning with the line between
    them (its ends' velocities perpendicular to it, as for an inextensible cable)."""
    data.qpos[:] = model.qpos0
    data.qvel[:] = 0.0
    dp, dv = np.asarray(drones.pos, float), np.asarray(drones.vel, float)
    dq, dw = np.asarray(drones.quat, float), np.asarray(drones.omega, float)
    for i in range(lay.n):
        q, v = lay.drone_qpos[i], lay.drone_qvel[i]
        data.qpos[q:q + 3], data.qpos[q + 3:q + 7] = dp[i], dq[i] / np.linalg.norm(dq[i])
        data.qvel[v:v + 3], data.qvel[v + 3:v + 6] = dv[i], dw[i]
    lq, lv = lay.load_qpos, lay.load_qvel
    data.qpos[lq:lq + 3] = np.asarray(load.pos, float)
    data.qpos[lq + 3:lq + 7] = np.asarray(load.quat, float) / np.linalg.norm(load.quat)
    data.qvel[lv:lv + 3] = np.asarray(load.vel, float)
    data.qvel[lv + 3:lv + 6] = np.asarray(load.omega, float)
    r_load = _np_rot(load.quat)
    w_load = r_load @ np.asarray(load.omega, float)
    rho_w = np.asarray(params.attach, float) @ r_load.T
    p = np.asarray(load.pos, float)[None] + rho_w
    pdot = np.asarray(load.vel, float)[None] + np.cross(w_load[None], rho_w)
    r_drone = _np_rot(dq)
    for i in range(lay.n):
        d = p[i] - dp[i]
        dist = np.linalg.norm(d)
        u = d / dist
        r_link = _link_frame(u)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (r_drone[i].T @ r_link).ravel())
        data.qpos[lay.joint_qpos[i, 0]:lay.joint_qpos[i, 0] + 4] = quat
        w_link = np.cross(u, pdot[i] - dv[i]) / dist  # world
        w_rel = r_link.T @ (w_link - r_drone[i] @ dw[i])  # ball joint rates: child frame
        data.qvel[lay.joint_qvel[i, 0]:lay.joint_qvel[i, 0] + 3] = w_rel
    mujoco.mj_forward(model, data)


def _measure(mujoco, model, data, lay: _Layout) -> dict:
    """End forces, cable nodes and loop gaps of the current (forwarded) state."""
    # drone i: m a = (thrust and drag: xfrc_applied) + gravity + the force of its cable's first joint
    mass = model.body_mass[lay.drone_body]
    acc = np.asarray(data.qacc[lay.drone_qvel[:, None] + np.arange(3)])
    on_drone = (mass[:, None] * (acc - model.opt.gravity[None, :])
                - np.asarray(data.xfrc_applied[lay.drone_body, 0:3]))
    nefc = data.nefc
    rows_type = np.asarray(data.efc_type[:nefc])
    rows_id = np.asarray(data.efc_id[:nefc])
    force = np.asarray(data.efc_force[:nefc])
    on_load = np.empty((lay.n, 3))
    for i, eq in enumerate(lay.loop_eq):
        rows = np.nonzero((rows_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY) & (rows_id == eq))[0]
        if rows.size != 3:
            raise SolverError(f"mujoco: the loop constraint of cable {i} has {rows.size} rows, expected 3")
        on_load[i] = -force[rows]
    inner = lay.link_body[:, 1:]  # the links' top joints below the first: the interior nodes
    pos = np.asarray(data.xpos[inner])
    cvel = np.asarray(data.cvel[inner])  # (rot, lin) at the subtree centre of mass of the root, world
    centre = np.asarray(data.subtree_com[model.body_rootid[inner]])
    vel = cvel[..., 3:6] + np.cross(cvel[..., 0:3], pos - centre)
    gap = np.linalg.norm(data.site_xpos[lay.end_site] - data.site_xpos[lay.attach_site], axis=-1)
    return {"on_drone": on_drone, "on_load": on_load, "cable_pos": pos, "cable_vel": vel, "gap": gap}


def _controller_step(controller: GeometricController, params: SystemParams):
    """One compiled call: flat state (13 (n + 1),) → world wrench on every drone (n, 6)
    (force, torque; thrust, moment and drag) and the inputs (n, 4) (thrust N, moment
    N m drone body frame)."""
    n = params.n

    def body(x):
        return BodyState(pos=x[..., 0:3], vel=x[..., 3:6], quat=x[..., 6:10], omega=x[..., 10:13])

    @jax.jit
    def step(t, x):
        drones = body(x[:13 * n].reshape(n, 13))
        load = body(x[13 * n:])
        thrust, moment = controller(t, SystemState(drones=drones, load=load), params)
        r = drones.rot
        force = (thrust[:, None] * r[..., :, 2] - params.drone_drag[:, None] * drones.vel)
        torque = jnp.einsum("nij,nj->ni", r, moment)
        return jnp.concatenate([force, torque], axis=-1), jnp.concatenate([thrust[:, None], moment], -1)

    return step


def _steps(name: str, value: float, timestep: float) -> int:
    k = int(round(value / timestep))
    if k < 1 or abs(k * timestep - value) > 1e-9 * max(value, timestep):
        raise ConfigError(f"mujoco_record.{name}: must be a whole number of timesteps "
                          f"({timestep:g} s), got {value:g} s", field=name)
    return k


def start_state(params: SystemParams, trajectory: AbstractTrajectory, reference) -> SystemState:
    """The closed loop's start (no cable state): drones at `reference` at t = 0
    (positions, velocities, attitudes, body rates), the load at `trajectory`'s pose at
    t = 0 (world frame; body rates in body frames). The cables are then laid straight
    from each drone to its attachment point. For a trajectory that starts at rest
    (`Hover`, `HoverThenCircle`, `RestToRest`) they hang vertically: the static hover."""
    from ..studies.sweep import load_state

    d = jax.tree_util.tree_map(lambda x: x[0], sample_reference(reference, jnp.zeros(1)))
    drones = BodyState(pos=d.pos, vel=d.vel, quat=rot_to_quat(d.rot), omega=d.omega)
    return SystemState(drones=drones, load=load_state(trajectory, 0.0))


def closed_loop_reference(params: SystemParams, trajectory: AbstractTrajectory, duration: float,
                          reference_dt: float = 2e-3) -> SampledReference:
    """The drones' reference of udeslung's closed-loop records: the massless flatness map
    of `trajectory` (min-norm internal force), tabulated on [0, duration] every
    `reference_dt` s."""
    fm = FlatnessMap(params, trajectory, "min-norm")
    return SampledReference.tabulate(fm, 0.0, float(duration), reference_dt)


def mujoco_record(params: SystemParams, trajectory: AbstractTrajectory, *, duration: float,
                  links: int = 15, sample_dt: float = 0.01, timestep: float = 5e-4,
                  integrator: str = "Euler", gains: ControllerGains | None = None,
                  reference_dt: float = 2e-3, source: str = "<mujoco>") -> Dataset:
    """Fly `trajectory` closed loop in the MuJoCo scene (`build_scene`) and record it.

    **Arguments:**

    - `params`: the system (`cable_mass` > 0: the links have mass).
    - `trajectory`: the load's reference; the drones track its massless flatness
      reference (`closed_loop_reference`) with `GeometricController` (cable-weight
      feed-forward on), evaluated on the MuJoCo state every physics step and held
      over the step.
    - `duration` s (> 0); samples at 0, `sample_dt`, … up to `duration` (`sample_dt` a
      whole number of `timestep`s); `links` ≥ 1 per cable; `timestep` s and
      `integrator` (`INTEGRATORS`) of MuJoCo.
    - `gains`: `ControllerGains` (default `ControllerGains.default(params)`).
    - `source`: the record's name.

    Starts at `start_state` with the chains straight from drone to attachment point
    (at rest in a static hover for a trajectory that starts at rest).

    Returns a `Dataset` (world frame; body rates in body frames) with every body's
    state, the controller's `thrust`, `moment` at the samples, the measured end forces
    `tension_drone`, `tension_load`, the cable shape `cable_pos`, `cable_vel` (T, n,
    links − 1, 3) (the interior joints, drone end first; None for `links = 1`), the
    extras `reference_<field>` of the controller's reference, and in
    `meta["settings"]` the scene, solver and controller gains (`udeslung.ude.data.
    has_controller` is True). Raises `SolverError` if the state goes non-finite.
    """
    mujoco = _mujoco()
    links, timestep = _check_scene(params, links, timestep, integrator)
    duration = _positive("mujoco_record.duration", duration)
    sample_dt = _positive("mujoco_record.sample_dt", sample_dt)
    _positive("mujoco_record.reference_dt", reference_dt)
    if sample_dt > duration:
        raise ConfigError(f"mujoco_record.sample_dt: must be <= duration ({duration:g} s), got "
                          f"{sample_dt:g} s", field="sample_dt")
    if not isinstance(trajectory, AbstractTrajectory):
        raise ConfigError(f"mujoco_record.trajectory: expected a udeslung.control.trajectories trajectory, "
                          f"got {type(trajectory).__name__}", field="trajectory")
    every = _steps("sample_dt", sample_dt, timestep)
    samples = int(np.floor(duration / sample_dt + 1e-9)) + 1
    gains = ControllerGains.default(params) if gains is None else gains
    if not isinstance(gains, ControllerGains) or gains.kx.shape != (params.n,):
        raise ConfigError(f"mujoco_record.gains: expected ControllerGains for {params.n} drones",
                          field="gains")

    from ..studies.sweep import controller_record

    ref = closed_loop_reference(params, trajectory, duration, reference_dt)
    controller = GeometricController(ref, gains)
    step = _controller_step(controller, params)
    model = mujoco.MjModel.from_xml_string(build_scene(params, links, timestep=timestep,
                                                       integrator=integrator))
    data = mujoco.MjData(model)
    lay = _layout(mujoco, model, params.n, links)
    state0 = start_state(params, trajectory, ref)
    _set_state(mujoco, model, data, lay, params, state0.drones, state0.load)

    n, nq = params.n, model.nq
    load_drag = float(params.load_drag)
    bad_qacc = int(mujoco.mjtWarning.mjWARN_BADQACC)
    z = np.empty(nq + model.nv)
    out = {k: [] for k in ("x", "inputs", "on_drone", "on_load", "cable_pos", "cable_vel", "gap")}
    last = (samples - 1) * every
    for j in range(last + 1):
        t = j * timestep
        z[:nq], z[nq:] = data.qpos, data.qvel
        x = z[lay.gather]
        wrench, inputs = step(t, x)
        data.xfrc_applied[lay.drone_body] = np.asarray(wrench)
        data.xfrc_applied[lay.load_body, 0:3] = -load_drag * x[13 * n + 3:13 * n + 6]
        if j % every == 0:  # a sample: forces of this state under these inputs
            mujoco.mj_forward(model, data)
            m = _measure(mujoco, model, data, lay)
            unstable = data.warning[bad_qacc].number > 0  # MuJoCo resets an unstable simulation
            if unstable or not all(np.all(np.isfinite(v)) for v in (x, *m.values())):
                raise SolverError(f"mujoco_record: the simulation went unstable (non-finite accelerations) "
                                  f"by t = {t:g} s; try a smaller timestep, or a gentler trajectory (a link "
                                  "chain that has to push buckles)")
            out["x"].append(x.copy())
            out["inputs"].append(np.asarray(inputs))
            for key, v in m.items():
                out[key].append(v)
        if j < last:
            mujoco.mj_step(model, data)

    ts = np.arange(samples) * sample_dt
    x = np.stack(out["x"])
    drones = x[:, :13 * n].reshape(samples, n, 13)
    load = x[:, 13 * n:]
    inputs = np.stack(out["inputs"])
    extras, ctrl_settings = controller_record(ts, ref, gains)
    gap = np.stack(out["gap"])
    opt = model.opt
    settings = {
        "engine": "mujoco", "mujoco_version": mujoco.__version__, "links": links,
        "link_model": "uniform rods on ball joints, isotropic inertia m l^2/12 about the link's centre",
        "joint_damping": 0.0, "timestep": timestep, "integrator": integrator, "solver": "Newton",
        "solver_iterations": int(opt.iterations), "solver_tolerance": float(opt.tolerance),
        "loop_solref": [2.0 * timestep, 1.0], "loop_solimp": list(LOOP_SOLIMP),
        "loop_gap_max": float(np.max(gap)),
        "control": "GeometricController every physics step, zero-order hold over the step",
        "controller": "geometric SE(3) (Lee 2010)", "cable_weight_feedforward": True,
        "reference": f"massless flatness map (min-norm), tabulated every {reference_dt:g} s",
        "initial_chain": "straight from drone to attachment point (the static shape for vertical cables)",
        "end_forces": "drone end: m a - thrust - drag - gravity of the drone; load end: -efc_force of "
                      "the loop constraint",
        "duration": duration, "sample_dt": sample_dt, "trajectory": _settings_of(trajectory),
        **ctrl_settings,
    }
    k_inner = links - 1
    return Dataset(
        t=ts,
        drone_pos=drones[..., 0:3], drone_vel=drones[..., 3:6], drone_quat=_unit(drones[..., 6:10]),
        drone_omega=drones[..., 10:13],
        load_pos=load[:, 0:3], load_vel=load[:, 3:6], load_quat=_unit(load[:, 6:10]),
        load_omega=load[:, 10:13],
        thrust=inputs[..., 0], moment=inputs[..., 1:4],
        tension_drone=np.stack(out["on_drone"]), tension_load=np.stack(out["on_load"]),
        cable_pos=np.stack(out["cable_pos"]) if k_inner else None,
        cable_vel=np.stack(out["cable_vel"]) if k_inner else None,
        meta=make_meta(params, "mujoco", settings), extras=extras, source=source,
    )


def _unit(q):
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def udeslung_counterpart(params: SystemParams, trajectory: AbstractTrajectory, cable: AbstractCableModel,
                         *, duration: float, sample_dt: float = 0.01, gains: ControllerGains | None = None,
                         solver: SolverConfig = SolverConfig(method="rk4", dt=1e-3),
                         reference_dt: float = 2e-3):
    """The same closed loop as `mujoco_record` flown by udeslung (`simulate`): the same
    reference, gains and start (`start_state`, the cable model's `init_state`: bead
    chains straight from drone to attachment point); a `LumpedCable` starts
    pre-tensioned (`pretensioned_start`). Returns the `Solution` at the samples
    `0, sample_dt, …` (world frame)."""
    from ..cables.lumped import LumpedCable
    from ..dynamics import SlungLoadSystem, external_wrenches
    from ..scenarios import pretensioned_start
    from ..solve.simulate import simulate

    duration = _positive("udeslung_counterpart.duration", duration)
    sample_dt = _positive("udeslung_counterpart.sample_dt", sample_dt)
    ref = closed_loop_reference(params, trajectory, duration, reference_dt)
    gains = ControllerGains.default(params) if gains is None else gains
    system = SlungLoadSystem(params=params, cable=cable, inputs=GeometricController(ref, gains))
    s0 = start_state(params, trajectory, ref)
    state0 = SystemState(drones=s0.drones, load=s0.load, cable=cable.init_state(params, s0.drones, s0.load))
    if isinstance(cable, LumpedCable):
        thrust, moment = system.inputs(jnp.asarray(0.0), state0, params)
        state0 = pretensioned_start(params, cable, state0, external_wrenches(params, state0, thrust, moment))
    samples = int(np.floor(duration / sample_dt + 1e-9)) + 1
    ts = jnp.asarray(np.arange(samples) * sample_dt)
    return simulate(system, state0, ts, solver).raise_if_failed()


def agreement(ds: Dataset, sol) -> dict:
    """How closely a `Solution` (`udeslung_counterpart`) follows a record (`mujoco_record`)
    at the same samples: `drone_force`, `load_force`: RMS over samples and cables of the
    force-error norm over the RMS of the record's force norm (each end, world);
    `load_pos`: the largest load-position difference, m; `drone_pos`: the largest
    drone-position difference, m."""
    rel = lambda a, b: float(np.sqrt(np.mean(np.sum((a - b) ** 2, -1))) / np.sqrt(np.mean(np.sum(b**2, -1))))
    return {
        "drone_force": rel(np.asarray(sol.cable.on_drone), ds.tension_drone),
        "load_force": rel(np.asarray(sol.cable.on_load), ds.tension_load),
        "load_pos": float(np.max(np.linalg.norm(np.asarray(sol.states.load.pos) - ds.load_pos, axis=-1))),
        "drone_pos": float(np.max(np.linalg.norm(np.asarray(sol.states.drones.pos) - ds.drone_pos, axis=-1))),
    }
