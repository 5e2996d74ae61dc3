"""Learned tension models: equinox MLPs embedded as cable models in the dynamics.

One `TensionNetwork` class covers the variants, chosen by a `ModelSpec`:

- `kind="massless"` (paper eqs. 4–5): one MLP shared by all cables maps the features
  of cable i (`features.py`: relative position, velocity and cable-free relative
  acceleration, load frame) to a force; force on the load = −(force on the drone).
- `kind="massive"`: the MLP has separate drone-end and load-end outputs, and the
  cable's mass and length as extra inputs, so one model covers a range of cables.
- `output="vector"`: the network's output is the free force 3-vector (load frame,
  in units of `force_scale`), as in the paper: outputs 0–2 are the force on the drone
  (rotated to world by `R_L`), and for `massive` outputs 3–5 the force on the load.
- `output="structured"`: force on drone `T q_i + c_d`, force on load `−T q_i + c_l`
  with `q_i` the unit vector drone → attachment point, `T ≥ 0` a magnitude along the
  cable and `c_d`, `c_l` learned corrections (massless: `c_l = −c_d`).
- **Hybrids**: `physics` names the network's physics prior, a cable model it holds
  (`TensionNetwork.prior`, built by `ModelSpec.prior`) and composes with through the
  cable protocol (`AbstractCableModel.corrected`): the prior's forces with the
  learned corrections `c_d`, `c_l` (and `ΔT`) applied. `physics="elastic"`:
  `T = soft₊(T_spring + ΔT_net)` with the known spring–damper law (`ElasticCable`).
  `physics="rigid"`: the rigid constraint tension is solved exactly (`RigidCable`)
  *with the learned corrections applied as known extra forces*, so the cables keep
  their length; the network learns only what the constraint does not give (sag,
  cable inertia, drag). `physics="chain"` (`kind="massive"` only): a cable *with mass
  and its own state*, `RigidChainCable` with `beads` beads per cable (bead positions
  and velocities join the state), the corrections acting while the link forces are
  solved. The beads start every window on the record's cable shape where it carries
  one (`state_from_nodes`), else on the chain's static shape between the measured
  ends (`cable_start = "static"`, `init_state`). `physics="none"` with `output="structured"`:
  `T = soft₊(force_scale·(1 + z₀))`.

`soft₊(x) = ε·log(1 + e^{x/ε})` with ε = 1 % of `force_scale` keeps T ≥ 0 and differs
from max(0, x) by ε·log(1 + e^{−|x|/ε}): below 1e-40 N for a cable taut at the force
scale (x ≫ ε), but ε·ln 2 ≈ 0.69 % of `force_scale` at x = 0, so where the spring–damper
law gives no tension (slack) the elastic hybrid keeps that much.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._validate import flag, integer, number
from ..cables._base import AbstractCableModel, CableForces, Correction, soft_plus
from ..cables.chain import STARTS, RigidChainCable
from ..cables.elastic import ElasticCable
from ..cables.rigid import RigidCable, cable_geometry
from ..errors import ConfigError
from ..system.kinematics import Wrenches
from ..system.rotations import matvec
from .features import Normalisation, cable_features

__all__ = ["ACTIVATIONS", "AT_REST", "BEAD_CANDIDATES", "BEAD_FEATURES", "BEAD_POSITION_SCALE",
           "BEAD_SPEED_SCALE", "DENSE", "ELEMENTWISE_MAX_WINDOWS", "KINDS", "ModelSpec", "OUTPUTS", "PHYSICS",
           "TensionNetwork", "apply_mlp", "bead_features", "num_parameters", "split", "trainable_filter",
           "with_dense", "zero_correction"]

KINDS = ("massless", "massive")
OUTPUTS = ("vector", "structured")
PHYSICS = ("none", "elastic", "rigid", "chain")
ACTIVATIONS = {"tanh": jnp.tanh, "softplus": jax.nn.softplus, "gelu": jax.nn.gelu,
               "swish": jax.nn.swish}


@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """Hyper-parameters of a tension network (validated on construction).

    - `kind`: `"massless"` | `"massive"`. `output`: `"vector"` | `"structured"`.
    - `physics`: `"none"` | `"elastic"` | `"rigid"` (needs `output="structured"`).
    - `width` (≥ 1), `depth` (hidden layers, ≥ 0), `activation` (tanh, softplus, gelu, swish).
    - `use_accel`: feed the cable-free relative acceleration (paper's 9 inputs).
    - `final_init`: scale of the last layer's initial weights (its bias starts at 0).
    - `rigid_alpha`: Baumgarte rate (1/s) for `physics="rigid"` and `"chain"`.
    - `beads` (≥ 1) and `min_bead_mass` (> 0 kg, bead inertia floor): the chain
      prior of `physics="chain"` (`RigidChainCable`); unused otherwise. `beads =
      "auto"` (or a list of candidate counts): chosen by convergence on the training
      data before training (`resolve_beads`: the fewest beads whose physics chain is
      within 25 % of the most beads' error, `udeslung.ude.evaluation.converged_beads`,
      among `BEAD_CANDIDATES` or the list).
    - `cable_start`: where the chain's beads start a window whose record carries no
      cable shape: `"static"` (the chain's static shape between the window's first
      drone and attachment positions) or `"straight"` (the chord).
    - `bead_correction`: a second network, shared by every bead of every cable, adds a
      learned force on each bead (`bead_features` → 3 outputs in units of
      `force_scale / beads`, load frame), acting on the cable's own dynamics
      (`Correction.on_beads`); `physics = "chain"` only.
    - `at_rest`: `"free"` or `"zero"` (hybrids): each correction is `g(x) − g(x₀)`,
      `x₀` the same inputs with the velocities relative to the ends set to zero (the
      drone relative to its attachment point; each bead relative to the velocity
      interpolated between the ends), so the corrections vanish on cables at rest
      relative to their ends, where the prior's statics hold (for a chain,
      `static_links`), and act on the cables' motion only.
    - `end_correction`: whether the first network corrects the end forces and the
      tension (the hybrids); False leaves a chain hybrid's corrections to the beads
      (its end forces then follow from the corrected bead dynamics).
    """

    kind: str = "massless"
    output: str = "vector"
    physics: str = "none"
    width: int = 20
    depth: int = 1
    activation: str = "tanh"
    use_accel: bool = True
    final_init: float = 1.0
    rigid_alpha: float = 10.0
    beads: int | str | tuple = 1
    min_bead_mass: float = 1e-3
    cable_start: str = "static"
    bead_correction: bool = False
    at_rest: str = "free"
    end_correction: bool = True

    def __post_init__(self):
        for name, allowed in (("kind", KINDS), ("output", OUTPUTS), ("physics", PHYSICS),
                              ("activation", tuple(ACTIVATIONS))):
            if getattr(self, name) not in allowed:
                raise ConfigError(f"model.{name}: expected one of {allowed}, got {getattr(self, name)!r}")
        if self.physics != "none" and self.output != "structured":
            raise ConfigError(f"model.output: physics={self.physics!r} needs output='structured'")
        integer("model.width", self.width, 1)
        integer("model.depth", self.depth, 0)
        number("model.final_init", self.final_init, at_least=0)
        number("model.rigid_alpha", self.rigid_alpha, above=0, unit=" 1/s")
        flag("model.use_accel", self.use_accel)
        if self.physics == "chain" and self.kind != "massive":
            raise ConfigError("model.kind: physics='chain' (a cable with mass) needs kind='massive', "
                             f"got {self.kind!r}")
        if isinstance(self.beads, list | tuple):
            object.__setattr__(self, "beads", tuple(self.beads))
            if not self.beads:
                raise ConfigError("model.beads: a list of candidate bead counts must not be empty")
            for b in self.beads:
                integer("model.beads", b, 1)
        elif self.beads != "auto":
            integer("model.beads", self.beads, 1)
        if self.choose_beads and self.physics != "chain":
            raise ConfigError(f"model.beads: {self.beads!r} (chosen by convergence) applies to physics = "
                              f"'chain', got physics = {self.physics!r}")
        flag("model.bead_correction", self.bead_correction)
        if self.bead_correction and self.physics != "chain":
            raise ConfigError(f"model.bead_correction: acts on a chain's beads; needs physics = 'chain', got "
                              f"{self.physics!r}")
        if self.at_rest not in AT_REST:
            raise ConfigError(f"model.at_rest: expected one of {AT_REST}, got {self.at_rest!r}")
        if self.at_rest == "zero" and self.physics == "none":
            raise ConfigError("model.at_rest: 'zero' makes the correction of a physics prior vanish at rest; "
                              "needs model.physics other than 'none'")
        flag("model.end_correction", self.end_correction)
        if not self.end_correction and not self.bead_correction:
            raise ConfigError("model.end_correction: false leaves nothing to learn without "
                              "model.bead_correction = true")
        if self.cable_start not in STARTS:
            raise ConfigError(f"model.cable_start: expected one of {STARTS}, got {self.cable_start!r}")
        number("model.min_bead_mass", self.min_bead_mass, above=0, unit=" kg")

    @property
    def massive(self) -> bool:
        return self.kind == "massive"

    @property
    def choose_beads(self) -> bool:
        """The bead count is to be chosen on the data (`beads` "auto" or a list)."""
        return self.beads == "auto" or isinstance(self.beads, tuple)

    @property
    def bead_candidates(self) -> tuple:
        """The counts `resolve_beads` chooses among."""
        return BEAD_CANDIDATES if self.beads == "auto" else tuple(self.beads)

    @property
    def stateful(self) -> bool:
        """Whether the model carries cable state (beads) in `SystemState.cable`."""
        return self.physics == "chain"

    def prior(self) -> AbstractCableModel | None:
        """The physics prior of a hybrid, a cable model (None for `physics="none"`)."""
        if self.physics == "rigid":
            return RigidCable(alpha=self.rigid_alpha)
        if self.physics == "elastic":
            return ElasticCable()
        if self.physics == "chain":
            if self.choose_beads:
                raise ConfigError(f"model.beads: {self.beads!r} is chosen on the data first "
                                  "(udeslung.ude.resolve_beads; training does it)")
            return RigidChainCable(beads=self.beads, alpha=self.rigid_alpha, min_bead_mass=self.min_bead_mass,
                                   start=self.cable_start)
        return None

    @property
    def in_size(self) -> int:
        return (9 if self.use_accel else 6) + (2 if self.massive else 0)

    @property
    def out_size(self) -> int:
        if self.output == "vector":
            return 6 if self.massive else 3
        return 1 + (6 if self.massive else 3)

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        if isinstance(self.beads, tuple):
            d["beads"] = list(self.beads)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "ModelSpec":
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - fields
        if unknown:
            raise ConfigError(f"model: unknown key(s) {sorted(unknown)}; allowed {sorted(fields)}")
        return cls(**d)


BEAD_CANDIDATES = (1, 2, 3, 4, 6, 8, 12, 16)
"""The bead counts `model.beads = "auto"` chooses among."""

DENSE = ("dot", "elementwise", "auto")
ELEMENTWISE_MAX_WINDOWS = 8


def apply_mlp(mlp: eqx.nn.MLP, x):
    """`jax.vmap(mlp)(x)` for inputs `x` (*b, in_size) → (*b, out_size), each layer
    computed as an elementwise product and a sum over its inputs rather than a matrix
    product (`TensionNetwork.dense = "elementwise"`).

    The same arithmetic to round-off. On CPU a matrix product of this size is a call
    into a library kernel that XLA does not fuse with the operations around it,
    whereas the product-and-sum fuses: for a small network in one trajectory the
    vector field and its VJP are cheaper this way. Under `vmap` over many
    trajectories it is the other way round: the matrix product then has rows enough
    to pay for its call (`docs/benchmarks.md`).
    MLPs with learnt (array-valued) activations or `scan=True` are applied with
    `jax.vmap(mlp)` as they are."""
    learnt = jax.tree_util.tree_leaves(eqx.filter((mlp.activation, mlp.final_activation), eqx.is_array))
    if mlp.scan or learnt or mlp.in_size == "scalar" or mlp.out_size == "scalar":
        return jax.vmap(mlp)(x)
    last = len(mlp.layers) - 1
    lead = (1,) * (x.ndim - 1)
    for i, layer in enumerate(mlp.layers):
        x = jnp.sum(layer.weight.reshape(lead + layer.weight.shape) * x[..., None, :], axis=-1)
        if layer.bias is not None:
            x = x + layer.bias.reshape(lead + layer.bias.shape)
        if i < last:
            x = mlp.activation(x)
        elif mlp.depth > 0:  # as eqx.nn.MLP: no final activation without hidden layers
            x = mlp.final_activation(x)
    return x


class TensionNetwork(AbstractCableModel):
    """A learned cable model (see the module docstring). Stateless except with
    `physics="chain"`, whose state is the prior's beads (`LumpedCableState`).

    - `mlp`: the trained network, `in_size → out_size`, applied to every cable.
    - `norm`: `Normalisation` of its inputs and unit of its outputs (not trained).
    - `spec`: `ModelSpec` (static).
    - `prior` (property): the hybrid's physics prior, a cable model (`spec.prior()`;
      None without one); its settings are the spec's, constants of the compiled program.
    """

    mlp: eqx.nn.MLP
    norm: Normalisation
    spec: ModelSpec = eqx.field(static=True)
    dense: str = eqx.field(static=True, default="dot")
    bead_mlp: eqx.nn.MLP | None = None

    def __init__(self, spec: ModelSpec, norm: Normalisation, *, key=None, mlp: eqx.nn.MLP | None = None,
                 dense: str = "dot", bead_mlp: eqx.nn.MLP | None = None):
        """A new network from PRNG `key`, or the given `mlp` (then `key` is not used).

        `dense`: how the layers are computed, the same numbers either way (to
        round-off): `"dot"` (matrix products, the default; best under `vmap` over
        many trajectories) or `"elementwise"` (`apply_mlp`; best on CPU for one
        trajectory at a time). `with_dense` switches an existing network."""
        if norm.mean.shape != (spec.in_size,):
            raise ConfigError(f"model.norm: expected {spec.in_size} features, got {norm.mean.shape}")
        if dense not in DENSE[:2]:
            raise ConfigError(f"model.dense: expected one of {DENSE[:2]}, got {dense!r}")
        if mlp is None:
            if key is None:
                raise ConfigError("TensionNetwork: needs a PRNG `key` (or an `mlp`)")
            mlp = eqx.nn.MLP(spec.in_size, spec.out_size, spec.width, spec.depth,
                             activation=ACTIVATIONS[spec.activation], key=key)
            last = mlp.layers[-1]
            mlp = eqx.tree_at(lambda m: (m.layers[-1].weight, m.layers[-1].bias), mlp,
                              (last.weight * spec.final_init, jnp.zeros_like(last.bias)))
        if spec.bead_correction and bead_mlp is None:
            if key is None:
                raise ConfigError("TensionNetwork: needs a PRNG `key` (or a `bead_mlp`)")
            bead_mlp = eqx.nn.MLP(BEAD_FEATURES, 3, spec.width, spec.depth,
                                  activation=ACTIVATIONS[spec.activation], key=jax.random.fold_in(key, 1))
            last = bead_mlp.layers[-1]
            bead_mlp = eqx.tree_at(lambda m: (m.layers[-1].weight, m.layers[-1].bias), bead_mlp,
                                   (last.weight * spec.final_init, jnp.zeros_like(last.bias)))
        self.mlp = mlp
        self.norm = norm
        self.spec = spec
        self.dense = dense
        self.bead_mlp = bead_mlp if spec.bead_correction else None

    @property
    def prior(self) -> AbstractCableModel | None:
        """The physics prior this network composes with (`ModelSpec.prior`)."""
        return self.spec.prior()

    def init_state(self, params, drones, load):
        """The prior's own state (the chain's beads, `ModelSpec.cable_start`), or
        None (stateless)."""
        return None if self.prior is None else self.prior.init_state(params, drones, load)

    def state_from_nodes(self, params, drones, load, node_pos, node_vel):
        """The prior's state on a measured cable shape (`AbstractCableModel.state_from_nodes`)."""
        return (None if self.prior is None
                else self.prior.state_from_nodes(params, drones, load, node_pos, node_vel))

    def kinetic_energy(self, params, state):
        """The prior's (its beads'); the learned corrections store no energy."""
        prior = self.prior
        return super().kinetic_energy(params, state) if prior is None else prior.kinetic_energy(params, state)

    def potential_energy(self, params, state):
        """The prior's (bead gravity, spring energy); the learned corrections store none."""
        prior = self.prior
        return (super().potential_energy(params, state) if prior is None
                else prior.potential_energy(params, state))

    def raw_outputs(self, params, state, ext):
        """Network outputs (n, out_size), dimensionless, for every cable."""
        x = cable_features(params, state, ext, use_accel=self.spec.use_accel,
                           cable_inputs=self.spec.massive)
        net = lambda x: apply_mlp(self.mlp, x) if self.dense == "elementwise" else jax.vmap(self.mlp)(x)
        z = net(self.norm(x))
        if self.spec.at_rest == "zero":  # minus the same cables at rest relative to their ends
            z = z - net(self.norm(x.at[:, 3:6].set(0.0)))
        return z

    def bead_forces(self, params, state):
        """The learned force on every bead, (n, N, 3) N world (`spec.bead_correction`),
        or None without a bead network. A function of the state alone: the drones' and
        beads' positions and velocities and the load's pose and velocities."""
        if self.bead_mlp is None:
            return None
        x = bead_features(params, state)
        zb = jax.vmap(jax.vmap(self.bead_mlp))(x)  # (n, N, 3) load frame
        if self.spec.at_rest == "zero":  # minus the same cable at rest relative to its ends
            # a product, not `.at[].set`: Taylor mode (the chain feed-forward) has no scatter rule
            zb = zb - jax.vmap(jax.vmap(self.bead_mlp))(x * _AT_REST_BEADS[None, None])
        return jnp.einsum("ij,nbj->nbi", state.load.rot, (self.norm.force_scale / self.spec.beads) * zb)

    def __call__(self, t, state, params, ext: Wrenches) -> CableForces:
        spec = self.spec
        s = self.norm.force_scale
        z = self.raw_outputs(params, state, ext)
        rot = state.load.rot
        to_world = lambda f: matvec(rot, f)
        if spec.output == "vector":
            on_drone = to_world(s * z[:, 0:3])
            on_load = to_world(s * z[:, 3:6]) if spec.massive else -on_drone
            tension = jnp.linalg.norm(on_drone, axis=-1)
            return CableForces(on_drone=on_drone, on_load=on_load, tension=tension)

        if not spec.end_correction:
            z = jnp.zeros_like(z)
        c_d = to_world(s * z[:, 1:4])
        c_l = to_world(s * z[:, 4:7]) if spec.massive else -c_d
        if self.prior is not None:
            on_beads = self.bead_forces(params, state)
            return self.prior.corrected(t, state, params, ext,
                                        Correction(on_drone=c_d, on_load=c_l, tension=s * z[:, 0],
                                                   smoothing=0.01 * s, on_beads=on_beads))
        _, _, _, q = cable_geometry(params, state)
        tension = soft_plus(s * (1.0 + z[:, 0]), 0.01 * s)
        return CableForces(on_drone=tension[:, None] * q + c_d, on_load=-tension[:, None] * q + c_l,
                           tension=tension)


BEAD_FEATURES = 11
_AT_REST_BEADS = (np.arange(BEAD_FEATURES) // 3 != 1).astype(float)  # velocity features (3:6) set to 0
AT_REST = ("free", "zero")
BEAD_POSITION_SCALE = 0.1
"""Bead offsets from the chord are divided by this fraction of the cable length."""
BEAD_SPEED_SCALE = 0.5
"""m/s: bead velocities relative to the ends' interpolated velocity are divided by it."""


def bead_features(params, state):
    """Inputs (n, N, 11) of the bead-correction network, load frame: each bead's offset
    from its station on the chord drone → attachment point (over `BEAD_POSITION_SCALE`
    · L), its velocity relative to the velocity interpolated linearly between the
    ends (over `BEAD_SPEED_SCALE` m/s), the chord over L, the cable's mass (kg) and
    length (m)."""
    from ..system.kinematics import attachment_points

    beads = state.cable
    n, nb = beads.pos.shape[0], beads.pos.shape[1]
    p, pdot = attachment_points(params, state.load)
    x, v = state.drones.pos, state.drones.vel
    frac = ((jnp.arange(nb, dtype=p.dtype) + 0.5) / nb)[None, :, None]
    length = params.cable_length[:, None, None]
    station = x[:, None] + frac * (p - x)[:, None]
    vel = v[:, None] + frac * (pdot - v)[:, None]
    to_load = lambda w: jnp.einsum("ji,nbj->nbi", state.load.rot, w)  # world → load frame (Rᵀ w)
    chord = jnp.broadcast_to(((p - x) / params.cable_length[:, None])[:, None], (n, nb, 3))
    extra = jnp.broadcast_to(jnp.stack([params.cable_mass, params.cable_length], -1)[:, None], (n, nb, 2))
    return jnp.concatenate([to_load(beads.pos - station) / (BEAD_POSITION_SCALE * length),
                            to_load(beads.vel - vel) / BEAD_SPEED_SCALE, to_load(chord), extra], axis=-1)


def with_dense(model, dense: str, windows: int | None = None):
    """`model` with its layers computed as `dense` says (`TensionNetwork.dense`);
    other cable models are returned as they are. `dense="auto"`: `"elementwise"`
    for at most `ELEMENTWISE_MAX_WINDOWS` trajectories evaluated together (`windows`,
    the size of the batch the caller vmaps over), else `"dot"`."""
    if dense not in DENSE:
        raise ConfigError(f"dense: expected one of {DENSE}, got {dense!r}")
    if dense == "auto":
        if windows is None:
            raise ConfigError("with_dense: dense='auto' needs the number of windows")
        dense = "elementwise" if windows <= ELEMENTWISE_MAX_WINDOWS else "dot"
    if not isinstance(model, TensionNetwork) or model.dense == dense:
        return model
    return dataclasses.replace(model, dense=dense)


def trainable_filter(model: TensionNetwork):
    """Filter spec (PyTree of bools): True for the MLP's arrays, False for the
    normalisation. Use with `eqx.partition(model, trainable_filter(model))`."""
    spec = jax.tree_util.tree_map(eqx.is_inexact_array, model)
    return eqx.tree_at(lambda m: m.norm, spec,
                       replace=jax.tree_util.tree_map(lambda _: False, model.norm))


def split(model: TensionNetwork):
    """`(params, static)`: the trainable arrays and everything else."""
    return eqx.partition(model, trainable_filter(model))


def num_parameters(model: TensionNetwork) -> int:
    params, _ = split(model)
    return int(sum(x.size for x in jax.tree_util.tree_leaves(params)))


def zero_correction(model: TensionNetwork) -> TensionNetwork:
    """The model with every trainable array set to zero. For the hybrids
    (`physics` ≠ "none") this is the physics prior alone: the corrections vanish.
    `elastic` then equals `ElasticCable` to 1e-40 N on cables taut at the force scale;
    where the spring–damper law gives zero, the softplus smoothing leaves
    ε·ln 2 ≈ 0.69 % of `force_scale` (module docstring)."""
    params, static = split(model)
    return eqx.combine(jax.tree_util.tree_map(jnp.zeros_like, params), static)
