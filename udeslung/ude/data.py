"""Training batches from datasets: trajectory windows (for the UDE loss) and tension
samples (for direct training). Everything here is host-side NumPy → JAX arrays with
a leading batch axis, ready for `vmap`.

A window's drone inputs are either the **recorded** thrust and moment (open loop,
`WindowInputs`) or the record's **controller** (`WindowController`: the geometric
controller of the truth simulator, fed back on the *predicted* state, with the
reference and gains stored in the record). Closed-loop records cannot be replayed
open loop over seconds (the replay error grows like the open-loop system, see
`docs/ude.md`); with the controller in the rollout they can.
"""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..control.flatness import DroneReference
from ..control.geometric import ControllerGains, GeometricController
from ..data.dataset import Dataset
from ..errors import ConfigError, DataError
from ..system.inputs import AbstractInputs, cubic_evaluate, spline_coefficients
from ..system.params import SystemParams
from ..system.state import BodyState, SystemState

__all__ = ["CABLE_SHAPES", "CHANNELS", "INPUTS", "Samples", "WindowController", "WindowInputs", "Windows",
           "check_compatible", "check_controller", "has_cable_shape", "has_controller", "make_samples",
           "make_windows", "record_states", "stack", "uses_cable_shape"]

_BODY = ("pos", "vel", "quat", "omega")
CHANNELS = tuple(f"{b}_{k}" for b in ("load", "drone") for k in _BODY)
"""State channels of a record: `load_pos`, …, `drone_omega` (dataset array names)."""


class WindowInputs(AbstractInputs):
    """Thrust and moment on one window: the record's not-a-knot cubic spline
    (`udeslung.system.inputs.spline_coefficients` of the **whole** record, sliced), so a
    window sees exactly the inputs a whole-record rollout sees."""

    ts: Float[Array, " H1"]
    coeffs: tuple

    def __call__(self, t, state, params):
        v = cubic_evaluate(self.ts, self.coeffs, t)
        return v[..., 0], v[..., 1:]


INPUTS = ("recorded", "controller")
CABLE_SHAPES = ("auto", "recorded", "none")
_REF_FIELDS = tuple(f.name for f in dataclasses.fields(DroneReference))


class _InterpolatedReference(eqx.Module):
    ts: Float[Array, " H1"]
    coeffs: tuple

    def drone_reference(self, t) -> DroneReference:
        return cubic_evaluate(self.ts, self.coeffs, t)


class WindowController(AbstractInputs):
    """Closed-loop inputs on one window: `GeometricController` (with cable-weight
    feed-forward) of the state it is given, tracking the record's drone reference
    (not-a-knot cubic spline of the recorded `reference_*` samples, whole record,
    sliced like `WindowInputs`) with the record's gains."""

    ts: Float[Array, " H1"]
    coeffs: tuple
    gains: ControllerGains

    def __call__(self, t, state, params):
        ref = _InterpolatedReference(self.ts, self.coeffs)
        return GeometricController(ref, self.gains)(t, state, params)


def has_controller(ds: Dataset) -> bool:
    """True if the record carries its controller (reference samples and gains)."""
    return (all(f"reference_{f}" in ds.extras for f in _REF_FIELDS)
            and "controller_gains" in ds.meta.get("settings", {}))


_REF_SHAPES = {"pos": (3,), "vel": (3,), "acc": (3,), "jerk": (3,), "rot": (3, 3), "omega": (3,),
               "alpha": (3,), "thrust": (), "moment": (3,)}
"""Per-sample, per-drone shape of each `reference_*` extra (docs/dataset.md)."""


def check_controller(ds: Dataset) -> None:
    """A record's controller arrays (docs/dataset.md, "Controller arrays"): every
    `reference_<f>` extra of shape (T, n, …) as `_REF_SHAPES` states, numeric and
    finite, and gains `ControllerGains` accepts. `DataError` naming the record, the
    array, what was found and what was expected."""
    from ..control.geometric import ControllerGains

    T, n = ds.t.shape[0], ds.n
    for f in _REF_FIELDS:
        a = np.asarray(ds.extras[f"reference_{f}"])
        want = (T, n, *_REF_SHAPES[f])
        if a.shape != want:
            raise DataError(f"{ds.source}: extra reference_{f}: expected shape {want} (T = {T} samples, "
                            f"n = {n} drones), got {a.shape}")
        if a.dtype.kind not in "fiu":
            raise DataError(f"{ds.source}: extra reference_{f}: expected numbers, got dtype {a.dtype}")
        bad = np.nonzero(~np.all(np.isfinite(a.reshape(T, -1)), axis=1))[0]
        if bad.size:
            raise DataError(f"{ds.source}: extra reference_{f}: non-finite values at sample {int(bad[0])} "
                            f"(t = {ds.t[bad[0]]:.6g} s)")
    g = ds.meta["settings"]["controller_gains"]
    missing = [k for k in ("kx", "kv", "kr", "komega") if not isinstance(g, dict) or k not in g]
    if missing:
        raise DataError(f"{ds.source}: meta settings.controller_gains: expected keys kx, kv, kr, komega, "
                        f"missing {', '.join(missing)}")
    try:
        ControllerGains(g["kx"], g["kv"], g["kr"], g["komega"], n=n)
    except (ConfigError, TypeError, ValueError) as e:
        raise DataError(f"{ds.source}: meta settings.controller_gains: {e}") from None


def _controller_parts(ds: Dataset, ri: int):
    if not has_controller(ds):
        raise DataError(f"data.inputs 'controller': record {ri} ({ds.source}) does not carry its "
                         "controller (extras reference_* and meta settings.controller_gains, written "
                         "by `udeslung sweep` / closed-loop generators); use inputs 'recorded'")
    check_controller(ds)
    per_field = {f: spline_coefficients(ds.t, ds.extras[f"reference_{f}"]) for f in _REF_FIELDS}
    coeffs = tuple(DroneReference(**{f: c[j] for f, c in per_field.items()}) for j in range(4))
    g = ds.meta["settings"]["controller_gains"]
    gains = ControllerGains(g["kx"], g["kv"], g["kr"], g["komega"], n=ds.n)
    return coeffs, gains


def record_states(ds: Dataset) -> SystemState:
    """All samples of a record as a `SystemState` with a leading T axis."""
    body = lambda pre: BodyState(**{k: jnp.asarray(getattr(ds, f"{pre}_{k}")) for k in _BODY})
    return SystemState(drones=body("drone"), load=body("load"))


def _input_coeffs(ds: Dataset):
    values = np.concatenate([ds.thrust[..., None], ds.moment], axis=-1)  # (T, n, 4)
    return spline_coefficients(ds.t, values)


def stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


class Windows(eqx.Module):
    """B trajectory windows of H+1 samples each (leading axis B on every leaf).

    - `ts`: (B, H+1) s. `target`: `SystemState` (B, H+1, …), recorded states; the
      rollout of window b starts from `target[b, 0]`.
    - `inputs`: `WindowInputs` or `WindowController` (B, …). `params`: `SystemParams` (B, …).
    - `record`, `start`: (B,) int: which record and sample index the window starts at.
    - `cable`: `(pos, vel)` (B, n, K, 3) m, m/s, world: the recorded cable shape at each
      window's start (the dataset's `cable_pos`, `cable_vel`), or None.
    - `tension`: `(on_drone, on_load)` (B, H+1, n, 3) N, world: the recorded end forces
      at every sample of each window, or None.
    """

    ts: Float[Array, "B H1"]
    target: SystemState
    inputs: WindowInputs | WindowController
    params: SystemParams
    record: Array
    start: Array
    cable: tuple | None = None
    tension: tuple | None = None

    @property
    def size(self) -> int:
        return self.ts.shape[0]

    def take(self, idx) -> "Windows":
        idx = jnp.asarray(idx)
        return jax.tree_util.tree_map(lambda x: x[idx], self)


def has_cable_shape(ds: Dataset) -> bool:
    """True if the record carries its cables' shape (`cable_pos` and `cable_vel`)."""
    return getattr(ds, "cable_pos", None) is not None and getattr(ds, "cable_vel", None) is not None


def uses_cable_shape(datasets: list[Dataset], cable_shape: str = "auto") -> bool:
    """Whether windows of `datasets` carry the recorded cable shape (`data.cable_shape`):
    `"auto"`: where every record has one with the same node count; `"recorded"`: every
    record must (else `DataError`); `"none"`: never."""
    if cable_shape not in CABLE_SHAPES:
        raise ConfigError(f"data.cable_shape: expected one of {CABLE_SHAPES}, got {cable_shape!r}")
    if cable_shape == "none" or not datasets:
        return False
    have = [has_cable_shape(ds) for ds in datasets]
    counts = {ds.cable_pos.shape[2] for ds, h in zip(datasets, have, strict=True) if h}
    if cable_shape == "recorded":
        missing = [ds.source for ds, h in zip(datasets, have, strict=True) if not h]
        if missing:
            raise DataError(f"data.cable_shape 'recorded': record(s) {missing} carry no cable_pos/cable_vel "
                            "arrays; use cable_shape 'auto' or 'none'")
        if len(counts) > 1:
            raise DataError(f"data.cable_shape 'recorded': records carry different node counts "
                            f"{sorted(counts)}; expected one")
    return all(have) and len(counts) == 1


def make_windows(datasets: list[Dataset], horizon_samples: int | None, stride: int | None = None,
                 inputs: str = "recorded", cable_shape: str = "auto", tensions: bool = False) -> Windows:
    """Windows of `horizon_samples` intervals starting every `stride` samples
    (default: `horizon_samples`, i.e. back to back) in every record; `None` means the
    whole record (all records must then have the same length). `inputs`:
    `"recorded"` (open loop) or `"controller"` (closed loop; every record must carry
    its controller, see `has_controller`). `cable_shape`: whether the windows carry
    the recorded cable shape at their starts (`uses_cable_shape`). `tensions`: carry
    the recorded end forces (every record must have them)."""
    if inputs not in INPUTS:
        raise ConfigError(f"data.inputs: expected one of {INPUTS}, got {inputs!r}")
    shape = uses_cable_shape(datasets, cable_shape)
    if tensions and not all(ds.has_tensions for ds in datasets):
        raise DataError("loss.force_weight: the end-force term needs tension labels; missing in "
                        f"{[ds.source for ds in datasets if not ds.has_tensions]}")
    parts = []
    for ri, ds in enumerate(datasets):
        T = ds.t.shape[0]
        h = T - 1 if horizon_samples is None else int(horizon_samples)
        if h < 1 or h > T - 1:
            raise ConfigError(f"training.horizon: {h} sample intervals does not fit record {ri} "
                             f"({ds.source}, {T} samples); allowed 1..{T - 1}")
        st = h if stride is None else int(stride)
        if st < 1:
            raise ConfigError(f"training.stride: must be >= 1 sample, got {st}")
        starts = np.arange(0, T - h, st)
        idx = starts[:, None] + np.arange(h + 1)[None, :]  # (W, h+1)
        states = jax.tree_util.tree_map(np.asarray, record_states(ds))
        params = ds.system_params()
        w = len(starts)
        sl = lambda c, idx=idx: c[idx[:, :-1]]
        if inputs == "recorded":
            win_inputs = WindowInputs(ts=ds.t[idx], coeffs=tuple(sl(c) for c in _input_coeffs(ds)))
        else:
            coeffs, gains = _controller_parts(ds, ri)
            win_inputs = WindowController(
                ts=ds.t[idx], coeffs=jax.tree_util.tree_map(sl, coeffs),
                gains=jax.tree_util.tree_map(lambda x, w=w: np.broadcast_to(np.asarray(x), (w, *x.shape)),
                                             gains))
        parts.append(dict(
            ts=ds.t[idx],
            target=jax.tree_util.tree_map(lambda x, idx=idx: x[idx], states),
            inputs=win_inputs,
            params=jax.tree_util.tree_map(lambda x, w=w: np.broadcast_to(np.asarray(x), (w, *x.shape)),
                                          params),
            record=np.full(w, ri), start=starts,
            cable=(ds.cable_pos[starts], ds.cable_vel[starts]) if shape else None,
            tension=(ds.tension_drone[idx], ds.tension_load[idx]) if tensions else None))
    if not parts:
        raise ConfigError("training data: no windows (records too short for the horizon)")
    cat = lambda *xs: jnp.asarray(np.concatenate(xs))
    joined = {k: None if parts[0][k] is None else jax.tree_util.tree_map(cat, *[p[k] for p in parts])
              for k in parts[0]}
    return Windows(**joined)


class Samples(eqx.Module):
    """B recorded samples with their inputs and (optional) tension labels, for direct
    training and tension evaluation. `state` (B, …), `thrust` (B, n) N, `moment`
    (B, n, 3) N m body, `params` (B, …), `tension_drone`/`tension_load` (B, n, 3) N world."""

    t: Float[Array, " B"]
    state: SystemState
    thrust: Array
    moment: Array
    params: SystemParams
    tension_drone: Array | None
    tension_load: Array | None
    cable: tuple | None = None


def make_samples(datasets: list[Dataset], require_labels: bool = False,
                 cable_shape: str = "auto") -> Samples:
    """Every sample of `datasets`; `cable`: the recorded cable shape `(pos, vel)`
    (B, n, K, 3) where used (`uses_cable_shape`), else None."""
    ts, states, thrust, moment, params, td, tl = [], [], [], [], [], [], []
    labels = all(ds.has_tensions for ds in datasets)
    if require_labels and not labels:
        bad = [ds.source for ds in datasets if not ds.has_tensions]
        raise DataError(f"training.mode 'direct' needs tension labels; missing in {bad}")
    for ds in datasets:
        T = ds.t.shape[0]
        ts.append(ds.t)
        states.append(record_states(ds))
        thrust.append(ds.thrust)
        moment.append(ds.moment)
        p = ds.system_params()
        params.append(jax.tree_util.tree_map(lambda x, T=T: jnp.broadcast_to(x, (T, *x.shape)), p))
        if labels:
            td.append(ds.tension_drone)
            tl.append(ds.tension_load)
    cat = lambda xs: jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *xs)
    shape = uses_cable_shape(datasets, cable_shape)
    cable = ((jnp.asarray(np.concatenate([ds.cable_pos for ds in datasets])),
              jnp.asarray(np.concatenate([ds.cable_vel for ds in datasets]))) if shape else None)
    return Samples(t=jnp.asarray(np.concatenate(ts)), state=cat(states), cable=cable,
                   thrust=jnp.asarray(np.concatenate(thrust)), moment=jnp.asarray(np.concatenate(moment)),
                   params=cat(params),
                   tension_drone=jnp.asarray(np.concatenate(td)) if labels else None,
                   tension_load=jnp.asarray(np.concatenate(tl)) if labels else None)


def check_compatible(datasets: list[Dataset], n: int | None = None) -> int:
    """All records have the same number of drones (and `n` if given); returns it."""
    ns = {ds.n for ds in datasets}
    if len(ns) != 1:
        raise DataError(f"training data: records have different numbers of drones {sorted(ns)}")
    (m,) = ns
    if n is not None and m != n:
        raise DataError(f"dataset has n={m} drones but the model was trained for n={n}")
    return m
