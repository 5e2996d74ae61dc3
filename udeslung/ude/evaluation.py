"""Evaluating a tension model on datasets: open-loop rollouts and tension errors.

- Trajectories: from the recorded state at the start of the record (or of every
  back-to-back window of `horizon` seconds) the UDE is integrated with the
  record's inputs: `inputs="recorded"` (not-a-knot cubic spline of the recorded
  thrust and moment, open loop) or `inputs="controller"` (the record's controller
  acting on the predicted state, closed loop; see `data.make_windows`).
  `load_position_rmse_m = sqrt(mean_t |x̂_L − x_L|²)` and
  `drone_position_rmse_m = sqrt(mean_{t,i} |x̂_i − x_i|²)` (3-D Euclidean errors,
  metres, world frame) over all saved samples after each window's first.
- Tensions (records with labels): the model's forces at the **recorded** states and
  inputs against the labels; `tension_drone_rel_rmse = sqrt(mean |F̂_d − F_d|²) /
  sqrt(mean |F_d|²)`, likewise at the load end. A cable model with its own state
  (beads, `init_state` not None) cannot be evaluated at recorded states, which hold
  no cable state: its forces are taken along its own rollouts instead (every saved
  sample of every window, the first included), at the predicted state and inputs —
  a stricter test, which includes the trajectory error.
- Failed or non-finite rollouts are counted and named (`failed_windows`) and left out
  of the figures. `compare_with_baselines` scores a model beside its physics prior and
  the massless cables on the same windows.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..data.dataset import Dataset
from ..dynamics import SlungLoadSystem, forces_and_accelerations
from ..errors import ConfigError
from ..solve.solvers import SolverConfig
from .data import Windows, make_samples, make_windows
from .losses import predict_forces, rollout, substeps_for
from .models import BEAD_CANDIDATES, TensionNetwork, with_dense

__all__ = ["BASELINE_MODELS", "BEAD_CANDIDATES", "MASSLESS_BASELINES", "baseline_model",
           "compare_with_baselines", "converged_beads", "evaluate_model", "is_stateful",
           "massless_lengths", "record_forces", "rollout_forces", "rollout_windows", "trajectory_errors",
           "window_indices"]


def _rollout_block(windows, model, solver, substeps):
    """`rollout` vmapped over a block of windows `(ts, target, inputs, params, cable)`."""
    def one(ts, target, inputs, p, cable):
        s0 = jax.tree_util.tree_map(lambda x: x[0], target)
        return rollout(model, p, ts, s0, inputs, solver, substeps, cable)

    return jax.vmap(one)(*windows)


_rollout_one_device = eqx.filter_jit(_rollout_block)


def rollout_windows(model: TensionNetwork, windows: Windows, solver: SolverConfig, substeps: int = 1,
                    devices=None):
    """Predicted states (B, H+1, …) and success flags (B,) for every window.

    `devices`: spread the windows over these devices, one block of ⌈B/D⌉ per device
    (`udeslung.distributed.map_members`, mesh axis `"members"`; the last block padded
    with copies of the last window, dropped from the result). None or one device: all
    on the default device. Compiled once per shape."""
    model = with_dense(model, "auto", windows=windows.ts.shape[0])
    parts = (windows.ts, windows.target, windows.inputs, windows.params, windows.cable)
    if devices is None or len(devices) < 2:
        return _rollout_one_device(parts, model, solver, substeps)
    from ..distributed import map_members, member_mesh

    b = windows.ts.shape[0]
    take = np.minimum(np.arange(len(devices) * -(-b // len(devices))), b - 1)
    padded = jax.tree_util.tree_map(lambda x: jnp.asarray(x)[take], parts)
    out = map_members(_rollout_block, member_mesh(devices))(padded, model, solver, substeps)
    return jax.tree_util.tree_map(lambda x: x[:b], out)


_predict_forces = eqx.filter_jit(predict_forces)


@eqx.filter_jit
def rollout_forces(model, windows: Windows, pred):
    """The model's cable forces along predicted states `pred` (B, H+1, …) of
    `windows`: `(on_drone, on_load)`, each (B, H+1, n, 3) N world."""

    def one(ts, states, inputs, p):
        system = SlungLoadSystem(params=p, cable=model, inputs=inputs)

        def at(t, state):
            _, _, cf, _ = forces_and_accelerations(t, state, system)
            return cf.on_drone, cf.on_load

        return jax.vmap(at)(ts, states)

    return jax.vmap(one)(windows.ts, pred, windows.inputs, windows.params)


def is_stateful(model, ds: Dataset) -> bool:
    """Whether `model` carries its own cable state (beads) on the record `ds`.

    Decided from the shape of `model.init_state` at the record's first sample
    (`jax.eval_shape`: traced abstractly, nothing compiled or run)."""

    def first_state():
        s = make_samples([ds])
        first = jax.tree_util.tree_map(lambda x: x[0], s)
        return model.init_state(first.params, first.state.drones, first.state.load)

    return jax.eval_shape(first_state) is not None


def window_indices(windows: Windows) -> np.ndarray:
    """Record sample index (B, H+1) of every saved sample of every window."""
    return np.asarray(windows.start)[:, None] + np.arange(windows.ts.shape[1])[None, :]


def record_forces(model, ds: Dataset, windows: Windows, pred):
    """The model's cable forces on the record `ds`: `(on_drone, on_load)`, each
    (T, n, 3) N world. Stateless models: at the recorded states and inputs.
    Stateful models: along the rollouts `pred` of `windows` (from
    `trajectory_errors`), placed at their sample indices (NaN where no window reaches)."""
    if not is_stateful(model, ds):
        d, lo = _predict_forces(model, make_samples([ds]))
        return np.asarray(d), np.asarray(lo)
    d, lo = (np.asarray(x) for x in rollout_forces(model, windows, pred))
    idx = window_indices(windows)
    out_d = np.full((ds.t.shape[0], ds.n, 3), np.nan)
    out_l = np.full_like(out_d, np.nan)
    out_d[idx], out_l[idx] = d, lo
    return out_d, out_l


def trajectory_errors(model, ds: Dataset, solver: SolverConfig, horizon_s: float | None = None,
                      inputs: str = "recorded", cable_shape: str = "auto", massless: str | None = None):
    """Squared position errors of one record: `(load (W, H), drone (W, H, n), ok (W,), pred,
    windows)`. `massless`: as in `evaluate_model`."""
    k = _horizon_samples(ds, horizon_s)
    w = make_windows([ds], k, k, inputs=inputs, cable_shape=cable_shape)
    if massless:
        w = _with_lengths(w, massless_lengths(ds, np.asarray(w.start), massless))
    sub = substeps_for(solver, float(np.median(np.diff(ds.t))))
    pred, ok = rollout_windows(model, w, solver, sub)
    el = np.sum((np.asarray(pred.load.pos) - np.asarray(w.target.load.pos))[:, 1:] ** 2, -1)
    ed = np.sum((np.asarray(pred.drones.pos) - np.asarray(w.target.drones.pos))[:, 1:] ** 2, -1)
    return el, ed, np.asarray(ok), pred, w


BASELINE_MODELS = ("elastic", "rigid", "chain", "lumped")
"""The physics baselines `baseline_model` builds."""
MASSLESS_BASELINES = ("elastic", "rigid")
"""The massless ones: evaluated with each window's cable length (`massless_lengths`)."""


def baseline_model(name: str, ds: Dataset, solver: SolverConfig, beads: int = 2):
    """The physics baseline `name` (`BASELINE_MODELS`) for record `ds`: `(cable model,
    solver)`. `elastic`, `rigid`: the massless cables (`ElasticCable`, `RigidCable`; run
    them with `massless=name`, which sets each window's length); `chain`: `beads` beads
    per cable on inextensible links (`RigidChainCable`); `lumped`: `beads` spring beads
    (`LumpedCable`, the truth simulator's model), with RK4 at the step and inertia
    floor its axial modes need at the record's sample interval (`rk4_step_and_floor`).
    The chain and lumped cables take the record's cable mass and length. Raises
    `ConfigError` for an unknown name or a lumped cable RK4 cannot hold."""
    from ..cables import ElasticCable, LumpedCable, RigidCable, RigidChainCable
    from ..cables.lumped import rk4_step_and_floor

    if name == "elastic":
        return ElasticCable(), solver
    if name == "rigid":
        return RigidCable(), solver
    if name == "chain":
        return RigidChainCable(beads=beads), solver
    if name != "lumped":
        raise ConfigError(f"baseline: expected one of {list(BASELINE_MODELS)}, got {name!r}",
                          field="baseline")
    if solver.method != "rk4":
        return LumpedCable(beads=beads), solver
    step, floor = rk4_step_and_floor(ds.system_params(), beads, float(np.median(np.diff(ds.t))))
    return LumpedCable(beads=beads, min_bead_mass=jnp.asarray(floor)), SolverConfig(method="rk4", dt=step)


def massless_lengths(ds: Dataset, starts, kind: str) -> np.ndarray:
    """Cable lengths (W, n) m of a massless model for windows starting at sample
    indices `starts` (W,) of `ds`: a cable with mass sags, so its chord is shorter than
    its length L, where a massless elastic cable would carry nothing. `elastic`:
    `min(L, chord / (1 + T/EA))` (the rest length that spans the chord under the
    tension T, the mean recorded end-force magnitude at the window's start, 0 without
    labels); `rigid`: `min(L, chord)`; chord = |x_i − p_i| at the window's start."""
    from ..system.rotations import quat_to_rot

    p = ds.system_params()
    rot = np.asarray(quat_to_rot(ds.load_quat[starts]))  # (W, 3, 3) body → world
    attach = ds.load_pos[starts][:, None, :] + np.einsum("wij,nj->wni", rot, np.asarray(p.attach))
    chord = np.linalg.norm(ds.drone_pos[starts] - attach, axis=-1)  # (W, n)
    length = np.asarray(p.cable_length, float)[None, :]
    if kind == "elastic":
        tension = np.zeros_like(chord)
        if ds.has_tensions:
            tension = 0.5 * (np.linalg.norm(ds.tension_drone[starts], axis=-1)
                             + np.linalg.norm(ds.tension_load[starts], axis=-1))
        chord = chord / (1.0 + tension / np.asarray(p.cable_ea, float)[None, :])
    return np.minimum(length, chord)


def _with_lengths(tree, lengths):
    return eqx.tree_at(lambda x: x.params.cable_length, tree, jnp.asarray(lengths))


def _horizon_samples(ds: Dataset, horizon_s) -> int:
    T = ds.t.shape[0]
    if horizon_s is None:
        return T - 1
    dt = float(np.median(np.diff(ds.t)))
    k = int(round(horizon_s / dt))
    if k < 1:
        raise ConfigError(f"horizon: {horizon_s} s is shorter than one sample interval ({dt:.3g} s)",
                          field="horizon")
    return min(k, T - 1)


def _rel_or_none(err: float, ref: float) -> float | None:
    return float(np.sqrt(err / ref)) if ref > 0 and np.isfinite(err) else None


def evaluate_model(model, datasets: list[Dataset], solver: SolverConfig | None,
                   horizon_s: float | None = None, inputs: str = "recorded", cable_shape: str = "auto",
                   massless: str | None = None, build=None, devices=None) -> dict:
    """Figures over all `datasets` (see the module docstring), plus per record, on
    back-to-back windows of `horizon_s` (None: whole records). Failed or non-finite
    rollouts are counted (`windows`, `failed`), named (`failed_windows`) and left out
    of the figures, never averaged in as NaN.

    `model`: a cable model (a `TensionNetwork` or any `AbstractCableModel`), run with
    `solver`; or `build(ds) -> (model, solver)` for a model and solver per record (then
    `model` and `solver` are not used). `cable_shape`: where a model with beads starts
    each window (`data.uses_cable_shape`). `massless`: `"elastic"` / `"rigid"` for a
    massless model whose cable length is set per window (`massless_lengths`). `devices`:
    the windows of each record spread over these devices (`rollout_windows`)."""
    if build is None:
        build = lambda ds: (model, solver)
    forces_at = _predict_forces
    per, failed, el_all, ed_all = [], [], [], []
    sums = np.zeros(4)  # Σ|err_d|², Σ|F_d|², Σ|err_l|², Σ|F_l|²
    total = 0
    stateful = False
    for i, ds in enumerate(datasets):
        m, sv = build(ds)
        stateful = is_stateful(m, ds)
        k = _horizon_samples(ds, horizon_s)
        w = make_windows([ds], k, k, inputs=inputs, cable_shape=cable_shape)
        starts = np.asarray(w.start)
        if massless:
            w = _with_lengths(w, massless_lengths(ds, starts, massless))
        pred, ok = rollout_windows(m, w, sv, substeps_for(sv, float(np.median(np.diff(ds.t)))), devices)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged rollout is counted below
            el = np.sum((np.asarray(pred.load.pos) - np.asarray(w.target.load.pos))[:, 1:] ** 2, -1)
            ed = np.sum((np.asarray(pred.drones.pos) - np.asarray(w.target.drones.pos))[:, 1:] ** 2, -1)
        ok = np.asarray(ok) & np.all(np.isfinite(el), axis=1) & np.all(np.isfinite(ed), axis=(1, 2))
        total += ok.size
        for b in np.nonzero(~ok)[0]:
            t0, t1 = ds.t[starts[b]], ds.t[starts[b] + k]
            failed.append(f"record {i} ('{ds.source}') window t = {t0:.4g}…{t1:.4g} s")
        el_all.append(el[ok].ravel())
        ed_all.append(ed[ok].ravel())
        rec = {"source": ds.source, "windows": int(ok.size), "failed": int(np.sum(~ok)),
               "load_position_rmse_m": _rmse(el[ok]), "drone_position_rmse_m": _rmse(ed[ok]),
               "load_position_max_m": float(np.sqrt(np.max(el[ok]))) if ok.any() else None}
        if ds.has_tensions and stateful:
            d, lo = (np.asarray(x) for x in rollout_forces(m, w, pred))
            idx = window_indices(w)[ok]
            d, lo = d[ok], lo[ok]
            td, tl = ds.tension_drone[idx], ds.tension_load[idx]
        elif ds.has_tensions:
            s = make_samples([ds])
            if massless:
                lengths = massless_lengths(ds, starts, massless)
                s = _with_lengths(s, lengths[np.minimum(np.arange(ds.t.shape[0]) // k, starts.size - 1)])
            d, lo = (np.asarray(x) for x in forces_at(m, s))
            td, tl = ds.tension_drone, ds.tension_load
        if ds.has_tensions:
            s4 = np.array([np.sum((d - td) ** 2), np.sum(td**2), np.sum((lo - tl) ** 2), np.sum(tl**2)])
            sums += s4
            rec.update({"tension_drone_rel_rmse": _rel_or_none(s4[0], s4[1]),
                        "tension_load_rel_rmse": _rel_or_none(s4[2], s4[3])})
        per.append(rec)
    return {"load_position_rmse_m": _rmse(np.concatenate(el_all)),
            "drone_position_rmse_m": _rmse(np.concatenate(ed_all)),
            "tension_drone_rel_rmse": _rel_or_none(sums[0], sums[1]),
            "tension_load_rel_rmse": _rel_or_none(sums[2], sums[3]),
            "horizon_s": horizon_s, "inputs": inputs, "records": per, "windows": int(total),
            "failed": len(failed), "failed_windows": failed,
            "tensions_along": "rollout" if stateful else "recorded states"}


def _rmse(sq):
    sq = np.asarray(sq)
    if not sq.size or not np.all(np.isfinite(sq)):
        return None
    return float(np.sqrt(np.mean(sq)))


def compare_with_baselines(model: TensionNetwork, datasets: list[Dataset], solver: SolverConfig,
                           horizons, inputs: str = "recorded", cable_shape: str = "auto",
                           baselines: dict | None = None) -> dict:
    """`evaluate_model` of `model`, of its physics prior alone (hybrids: the correction
    zero, `zero_correction`) and of the massless rigid cables (`RigidCable`), plus any
    `baselines` (name → cable model), on the same windows of `datasets` at every horizon
    of `horizons` (s, or "full"/None for whole records). Returns
    `{horizon label: {name: figures}}`; the labels are `"1 s"`-style or `"full"`."""
    from ..cables.rigid import RigidCable
    from .models import zero_correction

    models = {"model": model}
    if isinstance(model, TensionNetwork) and model.spec.physics != "none":
        models["prior"] = zero_correction(model)
    models["massless"] = RigidCable()
    models.update(baselines or {})
    out = {}
    for h in horizons:
        hs = None if h in (None, "full") else float(h)
        label = "full" if hs is None else f"{hs:g} s"
        out[label] = {name: evaluate_model(m, datasets, solver, hs, inputs, cable_shape)
                      for name, m in models.items()}
    return out




def converged_beads(datasets: list[Dataset], solver: SolverConfig, horizon_s: float | None = 1.0, *,
                    candidates=BEAD_CANDIDATES, rtol: float = 0.25, inputs: str = "recorded",
                    cable_shape: str = "auto", min_bead_mass: float = 1e-4) -> dict:
    """The bead count of the physics chain (`RigidChainCable`) chosen by convergence on
    the data: the fewest of `candidates` whose error on `datasets` (windows of
    `horizon_s`) is within `rtol` of the most beads' error, in every figure that the
    records carry (load and drone position RMSE; drone- and load-end force with
    tensions), each floored at 1 % of its value at one bead (round-off and the
    records' own resolution bound what more beads can gain).

    Returns `{"beads": N, "rtol": rtol, "errors": {count: figures}}` (figures as
    `evaluate_model`'s). Every candidate is solved with `solver`; choose candidates
    whose RK4 step `solver.dt` resolves (a chain of inextensible links has no axial
    modes to bound it)."""
    from ..cables.chain import RigidChainCable

    cands = sorted({int(c) for c in candidates})
    if not cands or cands[0] < 1:
        raise ConfigError(f"converged_beads: candidates must be bead counts >= 1, got {candidates!r}")
    if not (isinstance(rtol, int | float) and rtol > 0):
        raise ConfigError(f"converged_beads: rtol must be a number > 0, got {rtol!r}")
    keys = ("load_position_rmse_m", "drone_position_rmse_m", "tension_drone_rel_rmse",
            "tension_load_rel_rmse")
    errors = {}
    for n in cands:
        fig = evaluate_model(RigidChainCable(beads=n, min_bead_mass=min_bead_mass), datasets, solver,
                             horizon_s, inputs, cable_shape)
        errors[n] = {k: fig[k] for k in keys + ("failed",)}
    best = errors[cands[-1]]
    first = errors[cands[0]]

    def converged(e):
        if e["failed"]:
            return False
        for k in keys:
            if best[k] is None or e[k] is None:
                if best[k] is not None:
                    return False
                continue
            floor = 0.01 * (first[k] or 0.0)
            if e[k] > (1 + rtol) * max(best[k], floor):
                return False
        return True

    beads = next(n for n in cands if converged(errors[n]))
    return {"beads": beads, "rtol": rtol, "horizon_s": horizon_s, "errors": errors}
