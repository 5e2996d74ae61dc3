"""Regenerate every figure of a run folder (what `udeslung plot RUN_DIR` does).

Folder kinds (`folder_kind`):

- **train**: written by `udeslung train` (`model.json` + `config.json`). Figures:
  `loss` (history with stage boundaries); for each training record the open-loop
  rollout from the record's first state (`rollout` = trajectories, `error`,
  `relative` = relative motion and tensions, `ends` for cables with mass, `scene`),
  named without a prefix for the first record and `train_<record>_…` for the others;
  and for every `udeslung evaluate` JSON in the folder the same figures for its
  records at its horizon, `<json>_<record>_…` (`<json>_…` for a single record), plus
  `…baselines` where the evaluation reported a physics prior or baselines: the
  model's position error against theirs on the same windows.
- **sweep**: written by `udeslung sweep` (`summary.json` with `members`):
  `tension_vs_mass`, and for the heaviest member with a dataset, `member_<k>_ends`
  and `member_<k>_scene`.
- **fly**: written by `udeslung fly` (`config.json` with a `fly` table and
  `metrics.json`): `tracking_error`, the load's error of every controller flown,
  from its dataset (`<controller>.npz`) and the configured trajectory.
- **gradcheck**: a folder holding a `udeslung gradcheck` report (`*.json` with
  `points`): `<report>` (error versus step; `report.png` for `report.json`).
- **collection** (e.g. `udeslung reproduce`'s output): a folder whose sub-folders
  are run folders; each is plotted into the same sub-folder of the output.

All figures are PNG and/or PDF (`formats`). Rollouts are computed here with
`udeslung.ude.evaluation` (the definitions of `udeslung evaluate`); the drawing is
in the array-in modules of this package.
"""

import dataclasses
import json
import os
import re
from collections.abc import Callable

import numpy as np

from ..errors import DataError
from ._style import FORMATS, check_formats
from .scene import pick_instants, plot_scene
from .tensions import plot_end_tensions, plot_relative_motion, plot_tension_vs_mass
from .training import plot_loss
from .trajectories import plot_baseline_errors, plot_position_error, plot_trajectories

__all__ = ["KINDS", "MAX_DEPTH", "EvaluationFigures", "RecordFigureData", "RunFolderError",
           "evaluation_baselines", "folder_kind", "plot_folder",
           "plot_gradcheck", "plot_sweep", "plot_train_run", "record_figure_data", "record_figures",
           "train_figures"]

KINDS = ("train", "sweep", "gradcheck", "collection")


class RunFolderError(DataError):
    """A path that is not a folder `udeslung plot` can regenerate figures for."""


@dataclasses.dataclass(frozen=True)
class RecordFigureData:
    """Everything the per-record figures need, as NumPy arrays (world frame unless
    stated; T samples, n drones, W windows of H+1 samples).

    - `source`: the record's path. `t` (T,) s.
    - `load_pos` (T, 3), `drone_pos` (T, n, 3), `attach` (T, n, 3) m: recorded
      positions and attachment points p_i. `rel` (T, n, 3) m: `R_Lᵀ (x_i − p_i)`,
      load frame.
    - `tension_drone`, `tension_load` (T, n, 3) N: recorded cable forces (or None).
    - `beads` (T, n, N, 3) m: recorded bead positions of lumped cables (or None).
    - `pred_t` (W, H+1) s; `pred_load_pos` (W, H+1, 3), `pred_drone_pos`,
      `pred_attach`, `pred_rel` (W, H+1, n, 3) m: the model rollouts, each window
      started from the recorded state at its first sample.
    - `ok` (W,): window solved. `load_err` (W, H), `drone_err` (W, H, n) m: Euclidean
      position errors after each window's first sample.
    - `model_drone`, `model_load` (T, n, 3) N: the model's cable forces at the
      recorded states and inputs, or along its rollouts when `forces_along` is
      "rollout" (models with cable state). `massive`: the model has distinct cable ends.
    - `horizon_s`: window length, s (None: the whole record). `inputs`: drone inputs
      of the rollouts ("recorded": open loop).
    - `baselines`: `(label, load_err (W, H), drone_err (W, H, n))` of every model the
      model is judged against, on the same windows (its physics prior, the physics
      baselines of `udeslung evaluate --baseline`); empty where none was computed.
    """

    source: str
    t: np.ndarray
    load_pos: np.ndarray
    drone_pos: np.ndarray
    attach: np.ndarray
    rel: np.ndarray
    tension_drone: np.ndarray | None
    tension_load: np.ndarray | None
    beads: np.ndarray | None
    pred_t: np.ndarray
    pred_load_pos: np.ndarray
    pred_drone_pos: np.ndarray
    pred_attach: np.ndarray
    pred_rel: np.ndarray
    ok: np.ndarray
    load_err: np.ndarray
    drone_err: np.ndarray
    model_drone: np.ndarray
    model_load: np.ndarray
    massive: bool
    horizon_s: float | None
    inputs: str = "recorded"
    forces_along: str = "recorded states"
    baselines: tuple = ()

    @property
    def forces_along_words(self) -> str:
        return "recorded states" if self.forces_along == "recorded states" else "its own rollout"

    @property
    def ends_differ(self) -> bool:
        """The recorded drone-end and load-end force magnitudes differ (cables with
        mass), or the model has distinct ends."""
        if self.massive:
            return True
        if self.tension_drone is None:
            return False
        fd = np.linalg.norm(self.tension_drone, axis=-1)
        fl = np.linalg.norm(self.tension_load, axis=-1)
        return bool(np.max(np.abs(fd - fl)) > 1e-6 * max(float(np.max(fd)), 1e-12))


def _attach_and_rel(attach_body, load_pos, load_quat, drone_pos):
    """Attachment points (…, n, 3) world and `R_Lᵀ (x_i − p_i)` (…, n, 3) load frame,
    from `attach_body` (n, 3) (ρ_i, load frame), `load_pos` (…, 3), `load_quat`
    (…, 4) and `drone_pos` (…, n, 3)."""
    import jax

    from ..system.rotations import quat_to_rot

    rot = np.asarray(jax.jit(quat_to_rot)(np.asarray(load_quat)))  # (…, 3, 3), load body → world
    attach = load_pos[..., None, :] + np.einsum("...ij,nj->...ni", rot, attach_body)
    rel = np.einsum("...ji,...nj->...ni", rot, drone_pos - attach)
    return attach, rel


def record_figure_data(model, ds, solver, horizon_s: float | None = None,
                       inputs: str = "recorded", baselines=()) -> RecordFigureData:
    """Roll `model` (a `TensionNetwork` or any cable model) out on dataset `ds` (whole
    record, or back-to-back windows of `horizon_s` s) with `solver` and drone
    `inputs` ("recorded": open loop; "controller": the record's controller, closed
    loop), and evaluate its forces at the recorded states, or along its rollout for a
    model with cable state (the definitions of `udeslung.ude.evaluation`).

    `baselines`: `(label, build)` pairs, `build(ds) -> (cable model, solver, massless)`
    (`massless`: None, or `"elastic"`/`"rigid"` for a massless model whose length is
    set per window): each is rolled out on the same windows for `RecordFigureData.baselines`."""
    from ..ude.evaluation import is_stateful, record_forces, trajectory_errors

    el, ed, ok, pred, w = trajectory_errors(model, ds, solver, horizon_s, inputs)
    compared = []
    for label, build in baselines:
        bm, bs, massless = build(ds)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverged rollout is a gap
            bl, bd, bok, _, _ = trajectory_errors(bm, ds, bs, horizon_s, inputs, massless=massless)
            bl, bd = np.sqrt(bl), np.sqrt(bd)
        bl[~bok], bd[~bok] = np.nan, np.nan
        compared.append((label, bl, bd))
    rho = np.asarray(ds.system_params().attach)
    attach, rel = _attach_and_rel(rho, ds.load_pos, ds.load_quat, ds.drone_pos)
    p_load, p_quat = np.asarray(pred.load.pos), np.asarray(pred.load.quat)
    p_drone = np.asarray(pred.drones.pos)
    p_attach, p_rel = _attach_and_rel(rho, p_load, p_quat, p_drone)
    md, ml = record_forces(model, ds, w, pred)
    beads = ds.extras.get("cable_bead_pos")
    if beads is not None and beads.shape[:2] != (ds.t.shape[0], ds.n):
        beads = None
    spec = getattr(model, "spec", None)
    return RecordFigureData(
        source=ds.source, t=ds.t, load_pos=ds.load_pos, drone_pos=ds.drone_pos, attach=attach, rel=rel,
        tension_drone=ds.tension_drone, tension_load=ds.tension_load, beads=beads,
        pred_t=np.asarray(w.ts), pred_load_pos=p_load, pred_drone_pos=p_drone, pred_attach=p_attach,
        pred_rel=p_rel, ok=np.asarray(ok), load_err=np.sqrt(el), drone_err=np.sqrt(ed),
        model_drone=np.asarray(md), model_load=np.asarray(ml),
        massive=bool(spec is not None and spec.massive), horizon_s=horizon_s, inputs=inputs,
        forces_along="rollout" if is_stateful(model, ds) else "recorded states", baselines=tuple(compared))


def record_figures(d: RecordFigureData, out_dir: str, tag: str = "", *, title: str = "",
                   formats=FORMATS) -> list[str]:
    """The per-record figures of `d` into `out_dir`: `<tag>rollout`, `<tag>error`,
    `<tag>baselines` (where `d` holds baselines: the model's error against theirs),
    `<tag>relative`, `<tag>ends` (cables with mass only) and `<tag>scene`."""
    stem = lambda name: os.path.join(out_dir, f"{tag}{name}")
    how = "whole-record rollout" if d.horizon_s is None else f"rollouts over {d.horizon_s:g} s windows"
    failed = int(np.sum(~d.ok))
    loop = "open-loop" if d.inputs == "recorded" else f"closed-loop ({d.inputs} inputs)"
    head = (title or os.path.basename(d.source)) + f": {loop} {how}" + (
        f" ({failed} window(s) failed)" if failed else "")
    out = plot_trajectories(d.t, d.load_pos, d.drone_pos, stem("rollout"), pred_t=d.pred_t,
                            pred_load_pos=d.pred_load_pos, pred_drone_pos=d.pred_drone_pos,
                            title=head, formats=formats)
    out += plot_position_error(d.pred_t[:, 1:], d.load_err, d.drone_err, stem("error"),
                               title=f"{head}: position error (world frame)", formats=formats)
    if d.baselines:
        ok_err = lambda e: np.where(d.ok.reshape((-1,) + (1,) * (e.ndim - 1)), e, np.nan)
        out += plot_baseline_errors(d.pred_t[:, 1:], [("the model", ok_err(d.load_err), ok_err(d.drone_err)),
                                                      *d.baselines], stem("baselines"),
                                    title=f"{head}: the model against its baselines", formats=formats)
    norm = lambda f: None if f is None else np.linalg.norm(f, axis=-1)
    out += plot_relative_motion(d.t, d.rel, stem("relative"), tension=norm(d.tension_drone),
                                pred_t=d.pred_t, pred_rel=d.pred_rel, model_tension=norm(d.model_drone),
                                title=head, formats=formats)
    if d.ends_differ and d.tension_drone is not None:
        out += plot_end_tensions(d.t, norm(d.tension_drone), norm(d.tension_load), stem("ends"),
                                 model_t=d.t, model_drone_end=norm(d.model_drone),
                                 model_load_end=norm(d.model_load),
                                 title=(f"{title or os.path.basename(d.source)}: model at "
                                        f"{d.forces_along_words}"),
                                 formats=formats)
    idx = pick_instants(d.t, 4)
    pw, pk = _pred_at(d, idx)
    out += plot_scene(d.t[idx], d.load_pos[idx], d.attach[idx], d.drone_pos[idx], stem("scene"),
                      beads=None if d.beads is None else d.beads[idx], load_path=d.load_pos,
                      drone_path=d.drone_pos, pred_attach_pos=d.pred_attach[pw, pk],
                      pred_drone_pos=d.pred_drone_pos[pw, pk],
                      title=f"{title or os.path.basename(d.source)}: data (solid), model rollout (dashed)",
                      formats=formats)
    return out


def _pred_at(d: RecordFigureData, idx):
    """(window, sample) indices of the prediction at record samples `idx`: the first
    window ending at or after each sample (at a window boundary, the end of the
    earlier window: a prediction, where the next window's start is the data)."""
    ends = d.pred_t[:, -1]
    pw = np.clip(np.searchsorted(ends, d.t[idx] - 1e-12, side="left"), 0, len(ends) - 1)
    pk = np.array([int(np.argmin(np.abs(d.pred_t[w] - d.t[i]))) for w, i in zip(pw, idx, strict=True)])
    return pw, pk


def _safe_name(path: str) -> str:
    base = os.path.splitext(os.path.basename(path))[0]
    return re.sub(r"[^A-Za-z0-9._-]+", "_", base)


@dataclasses.dataclass(frozen=True)
class EvaluationFigures:
    """One evaluation of a run's model to draw (what `udeslung evaluate` computed):
    figures `<name>_<record>_…` (`<name>_…` for a single record).

    - `datasets`: the records; `horizon_s`: window length, s (None: whole records);
      `solver`, `inputs`: as the evaluation ran.
    - `prior_only`: the evaluated model was the hybrid's physics prior alone
      (`evaluate --prior`), which is then what is drawn.
    - `baselines`: `(label, build)` pairs drawn beside the model
      (`record_figure_data`)."""

    name: str
    datasets: tuple
    horizon_s: float | None
    solver: object
    inputs: str = "recorded"
    prior_only: bool = False
    baselines: tuple = ()


def train_figures(out_dir: str, history: list[dict] | None, model, datasets, solver, *,
                  inputs: str = "recorded", evaluations=(), formats=FORMATS,
                  progress: Callable[[str], None] | None = None) -> list[str]:
    """Figures of a training run: `loss` from `history` (skipped if None or empty),
    the per-record figures of every record in `datasets` (whole-record rollouts with
    `inputs`; the first record without a prefix, the others `train_<record>_`), and
    of every `EvaluationFigures` in `evaluations`."""
    from ..ude.models import zero_correction

    say = progress or (lambda m: None)
    formats = check_formats(formats)
    out = []
    if history:
        out += plot_loss(history, os.path.join(out_dir, "loss"), formats=formats)
    jobs = [("" if k == 0 else f"train_{_safe_name(ds.source)}_", ds, None, solver, inputs, model, ())
            for k, ds in enumerate(datasets)]
    for ev in evaluations:
        em = zero_correction(model) if ev.prior_only else model
        jobs += [(f"{ev.name}_" if len(ev.datasets) == 1 else f"{ev.name}_{_safe_name(ds.source)}_", ds,
                  ev.horizon_s, ev.solver, ev.inputs, em, ev.baselines) for ds in ev.datasets]
    for k, (tag, ds, horizon, sv, inp, m, baselines) in enumerate(jobs, 1):
        say(f"plot: [{k}/{len(jobs)}] rolling out on {os.path.basename(ds.source)} "
            + ("(whole record)" if horizon is None else f"({horizon:g} s windows)")
            + (f" with {len(baselines)} baseline(s)" if baselines else "") + " ...")
        d = record_figure_data(m, ds, sv, horizon, inp, baselines)
        out += record_figures(d, out_dir, tag, title=os.path.basename(ds.source), formats=formats)
    return out


def evaluation_baselines(ev: dict, model, solver) -> tuple:
    """The `(label, build)` pairs of what an evaluation JSON (`udeslung evaluate`'s)
    reports beside the model: its physics prior (`prior`) and every physics baseline
    (`baselines`, with its bead count), each run with `solver`."""
    from ..ude.evaluation import BASELINE_MODELS, MASSLESS_BASELINES, baseline_model
    from ..ude.models import zero_correction

    out = []
    if isinstance(ev.get("prior"), dict) and not ev.get("prior_only"):
        prior = zero_correction(model)
        out.append(("physics prior alone (correction zero)", lambda ds: (prior, solver, None)))
    for name, summary in (ev.get("baselines") or {}).items():
        if name not in BASELINE_MODELS:
            continue
        beads = int(summary.get("beads", 2)) if isinstance(summary, dict) else 2
        count = f", {beads} bead{'s' if beads != 1 else ''}"
        label = f"{name} baseline" + (count if name in ("chain", "lumped") else " (massless)")
        massless = name if name in MASSLESS_BASELINES else None
        out.append((label, lambda ds, name=name, beads=beads, massless=massless:
                    (*baseline_model(name, ds, solver, beads), massless)))
    return tuple(out)


def _read_json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, json.JSONDecodeError, UnicodeDecodeError):
        return None


def _is_gradcheck(obj) -> bool:
    return isinstance(obj, dict) and isinstance(obj.get("points"), dict) and "problem" in obj


def _is_evaluation(obj) -> bool:
    return (isinstance(obj, dict) and isinstance(obj.get("records"), list)
            and isinstance(obj.get("model"), str) and isinstance(obj.get("solver"), dict))


MAX_DEPTH = 3
"""How deep `folder_kind` looks for run folders below a collection."""


def _listdir(path: str) -> list[str]:
    """Sorted entries of `path`; none for a folder that cannot be read."""
    try:
        return sorted(os.listdir(path))
    except OSError:
        return []


def folder_kind(path: str, _depth: int = 0) -> str | None:
    """`"train"`, `"fly"`, `"sweep"`, `"gradcheck"`, `"collection"` or None (see the module
    docstring). A collection has a run folder at most `MAX_DEPTH` levels down."""
    if not os.path.isdir(path):
        return None
    has = lambda f: os.path.isfile(os.path.join(path, f))
    if has("model.json") and has("config.json"):
        return "train"
    if has("config.json") and has("metrics.json") and isinstance(
            (_read_json(os.path.join(path, "config.json")) or {}).get("fly"), dict):
        return "fly"
    summary = _read_json(os.path.join(path, "summary.json")) if has("summary.json") else None
    if isinstance(summary, dict) and isinstance(summary.get("members"), list):
        return "sweep"
    if any(_is_gradcheck(_read_json(os.path.join(path, f))) for f in _listdir(path) if f.endswith(".json")):
        return "gradcheck"
    if _depth < MAX_DEPTH and any(folder_kind(os.path.join(path, s), _depth + 1)
                                  for s in _listdir(path) if os.path.isdir(os.path.join(path, s))):
        return "collection"
    return None


def plot_fly_run(run_dir: str, out_dir: str | None = None, formats=FORMATS,
                 progress: Callable[[str], None] | None = None) -> list[str]:
    """`tracking_error` of a `udeslung fly` folder: the load's distance from the
    configured trajectory in every controller's dataset (those missing are reported
    through `progress` and skipped)."""
    import jax

    from ..control.flight import FlyConfig
    from ..data.dataset import load_dataset
    from .flight import plot_tracking_errors

    say = progress or (lambda m: None)
    raw = dict(_read_json(os.path.join(run_dir, "config.json"))["fly"])
    raw["controllers"] = tuple(raw.get("controllers", ()))
    cfg = FlyConfig(**raw)
    traj = cfg.load_trajectory()
    curves, t = [], None
    for name in cfg.controllers:
        path = os.path.join(run_dir, f"{name}.npz")
        if not os.path.isfile(path):
            say(f"plot: {path} not found; {name} left out")
            continue
        ds = load_dataset(path)
        want = np.asarray(jax.jit(jax.vmap(traj.position))(ds.t))
        curves.append((name, np.linalg.norm(ds.load_pos - want, axis=-1)))
        t = ds.t
    if not curves:
        return []
    title = f"{cfg.trajectory}, {cfg.cable_mass:g} kg cables, {cfg.truth_beads}-bead {cfg.truth} truth"
    return plot_tracking_errors(t, curves, os.path.join(out_dir or run_dir, "tracking_error"), title=title,
                                formats=formats)


def plot_train_run(run_dir: str, out_dir: str | None = None, formats=FORMATS,
                   progress: Callable[[str], None] | None = None) -> list[str]:
    """All figures of a `udeslung train` run folder (see `train_figures`). Training
    and evaluation records that no longer exist are reported through `progress` and
    skipped."""
    from ..data.dataset import load_dataset
    from ..solve.solvers import SolverConfig
    from ..ude.config import load_run_config
    from ..ude.serialization import load_model

    say = progress or (lambda m: None)
    out_dir = out_dir or run_dir
    model, _ = load_model(run_dir)
    cfg = load_run_config(run_dir)[0]
    solver = cfg.solver
    history = _read_json(os.path.join(run_dir, "history.json"))
    if not isinstance(history, list):
        say(f"plot: {run_dir}: no readable history.json, no loss figure")
        history = None

    def records(paths, what):
        found = []
        for p in paths:
            if os.path.exists(p):
                found.append(load_dataset(p))
            else:
                say(f"plot: {what} record {p} not found: its figures are skipped")
        return found

    datasets = records(cfg.train, "training")
    evaluations = []
    for f in sorted(os.listdir(run_dir)):
        ev = _read_json(os.path.join(run_dir, f)) if f.endswith(".json") else None
        if _is_evaluation(ev):
            kw = {"method": "rk4", "dt": 0.01, **ev["solver"]}
            esolver = SolverConfig(**kw)
            eds = records([r["source"] for r in ev["records"]], f"evaluation ({f})")
            evaluations.append(EvaluationFigures(
                _safe_name(f), tuple(eds), ev.get("horizon_s"), esolver, ev.get("inputs", "recorded"),
                prior_only=bool(ev.get("prior_only")), baselines=evaluation_baselines(ev, model, esolver)))
    return train_figures(out_dir, history, model, datasets, solver, inputs=cfg.inputs,
                         evaluations=evaluations, formats=formats, progress=say)


def plot_sweep(run_dir: str, out_dir: str | None = None, formats=FORMATS,
               progress: Callable[[str], None] | None = None) -> list[str]:
    """Figures of a `udeslung sweep` folder (see the module docstring)."""
    from ..data.dataset import load_dataset

    out_dir = out_dir or run_dir
    summary = _read_json(os.path.join(run_dir, "summary.json"))
    members = summary["members"]
    preset = summary.get("preset", "")
    settings = summary.get("settings", {})
    traj = settings.get("trajectory", {}).get("type", "")
    title = ", ".join(x for x in (f"the {preset} preset" if preset else "",
                                  f"{traj.lower()} trajectory" if traj else "") if x)
    out = plot_tension_vs_mass(members, os.path.join(out_dir, "tension_vs_mass"), title=title,
                               beads=settings.get("beads"), bead_floor=settings.get("min_bead_mass"),
                               formats=formats)
    with_data = [(float(r["cable_mass"]), k, r["dataset"]) for k, r in enumerate(members)
                 if r.get("success") and r.get("dataset")
                 and os.path.exists(os.path.join(run_dir, r["dataset"]))]
    if with_data:
        mass, k, name = max(with_data)
        ds = load_dataset(os.path.join(run_dir, name))
        norm = lambda f: np.linalg.norm(f, axis=-1)
        head = f"sweep member {k}, cable mass {mass:g} kg"
        out += plot_end_tensions(ds.t, norm(ds.tension_drone), norm(ds.tension_load),
                                 os.path.join(out_dir, f"member_{k}_ends"), title=head, formats=formats)
        idx = pick_instants(ds.t, 4)
        attach, _ = _attach_and_rel(np.asarray(ds.system_params().attach), ds.load_pos, ds.load_quat,
                                    ds.drone_pos)
        beads = ds.extras.get("cable_bead_pos")
        out += plot_scene(ds.t[idx], ds.load_pos[idx], attach[idx], ds.drone_pos[idx],
                          os.path.join(out_dir, f"member_{k}_scene"),
                          beads=None if beads is None else beads[idx], load_path=ds.load_pos,
                          drone_path=ds.drone_pos, title=head, formats=formats)
    return out


def plot_gradcheck(run_dir: str, out_dir: str | None = None, formats=FORMATS,
                   progress: Callable[[str], None] | None = None) -> list[str]:
    """The error-versus-step figure of every gradcheck report (`*.json`) in `run_dir`,
    named after the report (`report.json` → `report.png`, `report.pdf`)."""
    from .gradcheck import gradcheck_panels, plot_fd_sweeps

    out_dir = out_dir or run_dir
    out = []
    for f in sorted(os.listdir(run_dir)):
        rep = _read_json(os.path.join(run_dir, f)) if f.endswith(".json") else None
        if _is_gradcheck(rep):
            panels = gradcheck_panels(rep)
            if panels:
                out += plot_fd_sweeps(panels, os.path.join(out_dir, f[:-5]), formats=formats)
            elif progress:
                progress(f"plot: {f}: no finite-difference sweep in the report, no figure")
    return out


def plot_folder(run_dir: str, out_dir: str | None = None, formats=FORMATS,
                progress: Callable[[str], None] | None = None) -> list[str]:
    """Regenerate every figure of `run_dir` into `out_dir` (default: `run_dir`),
    recursing into the run folders of a collection. Returns the paths written.
    Raises `RunFolderError` if `run_dir` is not a folder of a known kind."""
    formats = check_formats(formats)
    if not os.path.exists(run_dir):
        raise RunFolderError(f"RUN_DIR {run_dir}: not found")
    if not os.path.isdir(run_dir):
        raise RunFolderError(f"RUN_DIR {run_dir}: not a folder")
    kind = folder_kind(run_dir)
    if kind is None:
        raise RunFolderError(
            f"RUN_DIR {run_dir}: not a run folder (expected a `udeslung train` run with model.json and "
            "config.json, a `udeslung fly` or `udeslung sweep` folder, a gradcheck report, or a folder "
            "of those such as `udeslung reproduce`'s output)")
    out_dir = out_dir or run_dir
    say = progress or (lambda m: None)
    if kind == "collection":
        out = []
        for s in _listdir(run_dir):
            sub = os.path.join(run_dir, s)
            if os.path.isdir(sub) and folder_kind(sub):
                out += plot_folder(sub, os.path.join(out_dir, s), formats, progress)
        return out
    say(f"plot: {run_dir} ({kind} run)")
    fn = {"train": plot_train_run, "fly": plot_fly_run, "sweep": plot_sweep,
          "gradcheck": plot_gradcheck}[kind]
    return fn(run_dir, out_dir, formats, progress)
