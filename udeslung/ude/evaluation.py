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
  sqrt(mean |F_d|²)`, likewise at the load end.
"""

import equinox as eqx
import jax
import numpy as np

from ..dataset import Dataset
from ..solvers import SolverConfig
from .data import Windows, make_samples, make_windows
from .losses import predict_forces, rollout, substeps_for
from .models import TensionNetwork


@eqx.filter_jit
def rollout_windows(model: TensionNetwork, windows: Windows, solver: SolverConfig, substeps: int = 1):
    """Predicted states (B, H+1, …) and success flags (B,) for every window."""

    def one(ts, target, inputs, p):
        s0 = jax.tree_util.tree_map(lambda x: x[0], target)
        return rollout(model, p, ts, s0, inputs, solver, substeps)

    return jax.vmap(one)(windows.ts, windows.target, windows.inputs, windows.params)


_predict_forces = eqx.filter_jit(predict_forces)


def trajectory_errors(model, ds: Dataset, solver: SolverConfig, horizon_s: float | None = None,
                      inputs: str = "recorded"):
    """Squared position errors of one record: `(load (W, H), drone (W, H, n), ok (W,), pred)`."""
    T = ds.t.shape[0]
    if horizon_s is None:
        k = T - 1
    else:
        dt = float(np.median(np.diff(ds.t)))
        k = int(round(horizon_s / dt))
        if k < 1:
            raise ValueError(f"--horizon: {horizon_s} s is shorter than one sample interval ({dt:.3g} s)")
        k = min(k, T - 1)
    w = make_windows([ds], k, k, inputs=inputs)
    sub = substeps_for(solver, float(np.median(np.diff(ds.t))))
    pred, ok = rollout_windows(model, w, solver, sub)
    el = np.sum((np.asarray(pred.load.pos) - np.asarray(w.target.load.pos))[:, 1:] ** 2, -1)
    ed = np.sum((np.asarray(pred.drones.pos) - np.asarray(w.target.drones.pos))[:, 1:] ** 2, -1)
    return el, ed, np.asarray(ok), pred, w


def tension_errors(model, datasets: list[Dataset]):
    lab = [ds for ds in datasets if ds.has_tensions]
    if not lab:
        return None
    s = make_samples(lab)
    d, lo = _predict_forces(model, s)
    rel = lambda p, t: float(np.sqrt(np.mean(np.sum((np.asarray(p) - np.asarray(t)) ** 2, -1))
                                     / np.mean(np.sum(np.asarray(t) ** 2, -1))))
    return {"tension_drone_rel_rmse": rel(d, s.tension_drone),
            "tension_load_rel_rmse": rel(lo, s.tension_load)}


def evaluate_model(model: TensionNetwork, datasets: list[Dataset], solver: SolverConfig,
                   horizon_s: float | None = None, inputs: str = "recorded") -> dict:
    """Figures over all `datasets` (see the module docstring), plus per record."""
    el_all, ed_all, per, failed = [], [], [], []
    for i, ds in enumerate(datasets):
        el, ed, ok, _, w = trajectory_errors(model, ds, solver, horizon_s, inputs)
        for b in np.nonzero(~ok)[0]:
            failed.append(f"record {i} ('{ds.source}') window from t = {ds.t[int(w.start[b])]:.4g} s")
        el_all.append(el.ravel())
        ed_all.append(ed.ravel())
        rec = {"source": ds.source, "windows": int(el.shape[0]),
               "load_position_rmse_m": _rmse(el), "drone_position_rmse_m": _rmse(ed),
               "load_position_max_m": float(np.sqrt(np.max(el))) if np.all(np.isfinite(el)) else None}
        te = tension_errors(model, [ds])
        if te:
            rec.update(te)
        per.append(rec)
    out = {"load_position_rmse_m": _rmse(np.concatenate(el_all)),
           "drone_position_rmse_m": _rmse(np.concatenate(ed_all)),
           "horizon_s": horizon_s, "inputs": inputs, "records": per, "failed_windows": failed}
    te = tension_errors(model, datasets)
    out.update(te or {"tension_drone_rel_rmse": None, "tension_load_rel_rmse": None})
    return out


def _rmse(sq):
    sq = np.asarray(sq)
    if not np.all(np.isfinite(sq)):
        return None
    return float(np.sqrt(np.mean(sq)))


def physics_baseline(datasets, cable, solver, horizon_s=None, inputs: str = "recorded") -> dict:
    """The same figures for a physics cable model (e.g. massless `ElasticCable`)."""
    return evaluate_model(cable, datasets, solver, horizon_s, inputs)
