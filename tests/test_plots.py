"""Figures: `udeslung sweep` and `udeslung train` write theirs; `udeslung plot`
regenerates every figure of a folder holding a training run (with an evaluation), a
sweep and a gradcheck report; every figure labels its axes with units and draws
nothing outside itself; bad input exits 2 with one line; the plotted rollout is the
evaluated one and the plotted relative motion the network's own input."""

import json
import os
import re

import jax.numpy as jnp
import numpy as np
import pytest
from _figures import hidden_series, narrow_axes

import udeslung as u
from udeslung.cli import main
from udeslung.data.dataset import load_dataset

RECORD_FIGURES = ("rollout", "error", "relative", "scene")
PNG = b"\x89PNG\r\n\x1a\n"


def _assert_figures(folder, stems, formats=("png", "pdf")):
    for stem in stems:
        for fmt in formats:
            path = os.path.join(folder, f"{stem}.{fmt}")
            assert os.path.isfile(path), path
            with open(path, "rb") as f:
                head = f.read(8)
            assert head.startswith(PNG if fmt == "png" else b"%PDF-"), path
            assert os.path.getsize(path) > 1000, path


def _hover_sweep(params, trajectory, masses, *, duration, save_dt, beads, solver, batch, min_bead_mass,
                 threads, progress, devices=None, chunks=None, on_round=None, collect=True):
    """Stands in for `udeslung.studies.sweep.cable_mass_sweep` (whose closed-loop flatness
    reference and controller take most of a minute to compile): every member hovers
    at the massless hover thrust with lumped cables of its mass, RK4 at 1 ms, for
    `duration` s, all of them as one round (`on_round`). Returns a real `SweepResult`;
    `udeslung sweep` does the rest."""
    import equinox as eqx

    from udeslung.cables.lumped import LumpedCable, rk4_bead_mass_floor
    from udeslung.studies.sweep import SweepResult

    ts = np.arange(0.0, duration + 0.5 * save_dt, save_dt)
    cable = LumpedCable(beads=beads, min_bead_mass=rk4_bead_mass_floor(params, beads, 1e-3))
    s0, inputs, _ = u.hover(params, elastic=True)
    sols = []
    for m in masses:
        p = eqx.tree_at(lambda q: q.cable_mass, params, jnp.full((params.n,), float(m)))
        state0 = u.SystemState(drones=s0.drones, load=s0.load, cable=cable.init_state(p, s0.drones, s0.load))
        system = u.SlungLoadSystem(params=p, cable=cable, inputs=inputs)
        sols.append(u.simulate(system, state0, jnp.asarray(ts), u.SolverConfig(method="rk4", dt=1e-3)))
    cat = lambda f: np.stack([np.asarray(f(s)) for s in sols])
    body = ("pos", "vel", "quat", "omega")
    arrays = {**{f"drone_{k}": cat(lambda s, k=k: getattr(s.states.drones, k)) for k in body},
              **{f"load_{k}": cat(lambda s, k=k: getattr(s.states.load, k)) for k in body},
              "thrust": cat(lambda s: s.thrust), "moment": cat(lambda s: s.moment),
              "on_drone": cat(lambda s: s.cable.on_drone), "on_load": cat(lambda s: s.cable.on_load),
              "bead_pos": cat(lambda s: s.states.cable.pos), "bead_vel": cat(lambda s: s.states.cable.vel)}
    T = ts.shape[0]
    res = SweepResult(
        masses=np.asarray(masses, float), ts=ts, success=cat(lambda s: s.success), arrays=arrays,
        ref_drone_pos=np.broadcast_to(np.asarray(s0.drones.pos), (T, params.n, 3)),
        ref_load_pos=np.broadcast_to(np.asarray(s0.load.pos), (T, 3)), num_steps=cat(lambda s: s.num_steps),
        wall_s=1.0, params=params, settings={"cable_model": "lumped", "beads": beads, "test": "hover"})
    if on_round is not None:
        on_round(res)
    return res


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One folder `study/` holding a 2-member 0.2 s cable-mass sweep (0 and 0.1 kg
    cables, datasets written; hover instead of the closed-loop circle, see
    `_hover_sweep`), a tiny training run on the heavy member's record (direct, 2
    iterations) with an evaluation JSON, and a gradcheck report."""
    root = tmp_path_factory.mktemp("runs")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("UDESLUNG_CACHE", "off")  # no persistent compilation cache outside tmp
        mp.setattr("udeslung.studies.sweep.cable_mass_sweep", _hover_sweep)
        return _make_runs(root)


def _make_runs(root):
    study = root / "study"
    sweep = study / "sweep"
    assert main(["--quiet", "sweep", "--cable-mass", "0,0.1", "--duration", "0.2", "--dt", "0.02",
                 "--beads", "1", "--out", str(sweep)]) == 0
    data = sweep / "member_1.npz"
    cfg = root / "tiny.toml"
    cfg.write_text(f'seed = 0\n[data]\ntrain = ["{data}"]\n[model]\nwidth = 4\n'
                   '[training]\nmode = "direct"\niterations = 2\nvalidation = 0.0\n'
                   '[solver]\nmethod = "rk4"\ndt = 0.025\n')
    run = study / "train"
    assert main(["--quiet", "train", str(cfg), "--out", str(run)]) == 0
    # what `udeslung evaluate RUN --data member_1.npz --baseline rigid --baseline chain
    # --baseline-beads 1 --out RUN/check.json` writes, less the figures
    check = {"model": str(run), "solver": {"method": "rk4", "dt": 0.025}, "horizon_s": None,
             "inputs": "recorded", "records": [{"source": str(data)}], "load_position_rmse_m": 0.0,
             "baselines": {"rigid": {"model": "rigid"}, "chain": {"model": "chain", "beads": 1}}}
    (run / "check.json").write_text(json.dumps(check))
    gc = study / "gradcheck"
    gc.mkdir()
    fd = {"steps": [1e-2, 1e-4, 1e-6], "rel_l2": [1e-2, 1e-6, 1e-4], "best_step": 1e-4,
          "best_rel_l2": 1e-6}
    report = {"problem": {}, "points": {"random": {"cases": {"rk4": {
        "fd_sweep": {"float64": {"central": fd}},
        "methods": [{"name": "reverse", "kind": "reverse", "dtype": "float64", "rel_l2": 1e-12}]}}}}}
    (gc / "report.json").write_text(json.dumps(report))
    return {"root": root, "study": study, "data": data, "run": run, "sweep": sweep, "gradcheck": gc}


def test_sweep_and_train_write_their_figures(runs):
    _assert_figures(runs["sweep"], ("tension_vs_mass",))
    # cables with mass: the drone-end versus load-end figure too
    _assert_figures(runs["run"], ("loss", *RECORD_FIGURES, "ends"))


def test_plot_regenerates_every_figure_of_a_study(runs, tmp_path):
    out = tmp_path / "figs"
    assert main(["--quiet", "plot", str(runs["study"]), "--out", str(out), "--format", "png"]) == 0
    png = ("png",)
    _assert_figures(out / "train", ("loss", *RECORD_FIGURES, "ends",
                                    *(f"check_{f}" for f in (*RECORD_FIGURES, "ends", "baselines"))), png)
    _assert_figures(out / "sweep", ("tension_vs_mass", "member_1_ends", "member_1_scene"), png)
    _assert_figures(out / "gradcheck", ("report",), png)
    assert not any(f.endswith(".pdf") for _, _, files in os.walk(out) for f in files)


def test_plot_formats(runs, tmp_path):
    assert main(["--quiet", "plot", str(runs["gradcheck"]), "--out", str(tmp_path / "a")]) == 0
    assert sorted(os.listdir(tmp_path / "a")) == ["report.pdf", "report.png"]
    assert main(["--quiet", "plot", str(runs["gradcheck"]), "--out", str(tmp_path / "b"),
                 "--format", "PDF"]) == 0
    assert sorted(os.listdir(tmp_path / "b")) == ["report.pdf"]


def test_plotted_rollout_is_the_evaluated_one(runs):
    """The figure data reproduce the run's metrics (`udeslung.ude.evaluation`, the same
    rollout), start from the recorded state, and the plotted relative motion is the
    network's own input `features.relative_motion` (an independent implementation)."""
    from udeslung.plots.run import record_figure_data
    from udeslung.ude.features import relative_motion
    from udeslung.ude.serialization import load_model

    model, _ = load_model(runs["run"])
    ds = load_dataset(runs["data"])
    d = record_figure_data(model, ds, u.SolverConfig(method="rk4", dt=0.025))
    ev = json.loads((runs["run"] / "metrics.json").read_text())
    np.testing.assert_allclose(np.sqrt(np.mean(d.load_err**2)), ev["load_position_rmse_m"], rtol=1e-9)
    np.testing.assert_allclose(np.sqrt(np.mean(d.drone_err**2)), ev["drone_position_rmse_m"], rtol=1e-9)
    assert d.pred_t.shape == (1, 11) and d.ok.all() and d.ends_differ
    np.testing.assert_array_equal(d.pred_drone_pos[0, 0], ds.drone_pos[0])
    p = ds.system_params()
    for k in (0, 5, 10):
        state = u.data.dataset.initial_state(ds, k)
        ext = u.external_wrenches(p, state, jnp.asarray(ds.thrust[k]), jnp.asarray(ds.moment[k]))
        r, _, _ = relative_motion(p, state, ext)
        np.testing.assert_allclose(d.rel[k], np.asarray(r), rtol=0, atol=1e-12)


def test_windowed_predictions(tmp_path):
    """Back-to-back windows (one failed: NaN) are drawn as pieces; the scene takes a
    window boundary's prediction from the window that ends there."""
    from udeslung.plots import plot_position_error, plot_trajectories
    from udeslung.plots.run import _pred_at

    t = np.linspace(0.0, 1.0, 11)
    load = np.stack([np.cos(t), np.sin(t), 0 * t], -1)
    drones = load[:, None, :] + np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]])[None]
    wt = np.stack([t[0:6], t[5:11]])  # (2, 6)
    pl = np.stack([load[0:6], load[5:11]]) + 1e-3
    pl[1, 3:] = np.nan
    pd = np.stack([drones[0:6], drones[5:11]]) + 1e-3
    plot_trajectories(t, load, drones, tmp_path / "traj", pred_t=wt, pred_load_pos=pl, pred_drone_pos=pd,
                      formats=("png",))
    err = np.full((2, 5), 1e-3)
    err[1, 2:] = np.nan
    plot_position_error(wt[:, 1:], err, np.full((2, 5, 2), 2e-3), tmp_path / "err", formats=("png",))
    plot_position_error(wt[:, 1:], np.zeros((2, 5)), np.zeros((2, 5, 2)), tmp_path / "zero", formats=("png",))
    _assert_figures(tmp_path, ("traj", "err", "zero"), formats=("png",))

    class D:
        pred_t = wt

    D.t = t
    w, k = _pred_at(D, np.array([0, 3, 5, 8, 10]))
    np.testing.assert_array_equal(w, [0, 0, 0, 1, 1])
    np.testing.assert_array_equal(k, [0, 3, 5, 3, 5])


def test_without_a_path_a_plot_returns_its_figure_and_writes_nothing(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from udeslung.plots import plot_loss, plot_position_error, plot_trajectories, save

    monkeypatch.chdir(tmp_path)
    t = np.linspace(0.0, 1.0, 11)
    load = np.stack([np.cos(t), np.sin(t), 0 * t], -1)
    drones = load[:, None, :] + np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]])[None]
    hist = [{"iteration": i, "loss": 1.0 / (i + 1), "phase": "direct", "stage": -1, "horizon_s": 0.0}
            for i in range(3)]
    figs = [plot_loss(hist), plot_trajectories(t, load, drones),
            plot_position_error(t[None, 1:], np.full((1, 10), 1e-3), np.full((1, 10, 2), 2e-3))]
    assert all(isinstance(f, Figure) and f.axes for f in figs)
    assert os.listdir(tmp_path) == []
    # drones numbered 1 … n, as in the messages and the import columns
    labels = [t.get_text() for f in figs[1:] for lg in f.legends for t in lg.get_texts()]
    assert {"drone 1", "drone 2"} <= set(labels) and "drone 0" not in labels, labels
    assert save(figs[0], str(tmp_path / "later"), ("png",)) == [str(tmp_path / "later.png")]


def test_a_near_constant_panel_spans_its_physical_floor_and_a_moving_one_its_motion():
    from udeslung.plots import plot_end_tensions, plot_trajectories
    from udeslung.plots._style import FORCE_FLOOR_N, POSITION_FLOOR_M

    t = np.linspace(0.0, 1.0, 11)
    load = np.stack([np.cos(t), np.sin(t), 1e-11 * np.sin(40 * t)], -1)  # z: rounding jitter only
    drones = load[:, None, :] + np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0]])[None]
    axes = plot_trajectories(t, load, drones).axes[:6]
    spans = [np.ptp(ax.get_ylim()) for ax in axes]
    assert min(spans) >= POSITION_FLOOR_M * (1 - 1e-9), spans
    z_load = axes[4]  # row z, load column
    assert np.ptp(z_load.get_ylim()) == pytest.approx(POSITION_FLOOR_M)
    assert not z_load.yaxis.get_major_formatter().get_useOffset()  # no "1e-11 + ..." label
    assert 0.4 < np.ptp(axes[0].get_ylim()) < 1.0  # load x moves 0.46 m: its own range
    force = np.full((11, 2), 2.0) + 1e-12 * np.arange(11)[:, None]
    diff = plot_end_tensions(t, force, force).axes[2]  # drone end − load end: zero
    assert FORCE_FLOOR_N * (1 - 1e-9) <= np.ptp(diff.get_ylim()) <= 2 * FORCE_FLOOR_N
    drone_end = plot_end_tensions(t, force, force).axes[0]  # 2 N with 1e-11 N of rounding
    assert np.ptp(drone_end.get_ylim()) == pytest.approx(FORCE_FLOOR_N)


def test_the_sweep_figure_explains_the_massless_members_end_difference():
    from udeslung.plots import plot_tension_vs_mass

    members = [{"cable_mass": m, "success": True, "drone_end_mean": 3.0 + m, "drone_end_max": 3.5 + m,
                "load_end_mean": 3.0, "load_end_max": 3.5, "end_difference_mean": 0.2 + 9 * m}
               for m in (0.0, 0.1)]
    fig = plot_tension_vs_mass(members, beads=2, bead_floor=0.05, title="the seed preset, circle trajectory")
    notes = [t.get_text() for t in fig.axes[1].texts]
    assert len(notes) == 1 and "0.05 kg × 2 beads" in notes[0] and "lighter than 0.1 kg" in notes[0]
    assert not plot_tension_vs_mass(members).axes[1].texts  # without the floor, no claim


def test_the_gradient_check_figure_tells_its_curves_apart():
    from udeslung.plots import gradcheck_panels, plot_fd_sweeps

    curve = lambda e: {"steps": [1e-2, 1e-4, 1e-6], "rel_l2": e, "best_step": 1e-4, "best_rel_l2": e[1]}
    report = {"points": {"random": {"cases": {"rk4": {
        "fd_sweep": {"float64": {"forward": curve([1e-2, 1e-4, 1e-3]), "central": curve([1e-4, 1e-8, 1e-6])},
                     "float32": {"forward": curve([1e-2, 1e-3, 1e-1])}},
        "methods": [{"name": "reverse", "kind": "reverse", "dtype": "float64", "rel_l2": 1e-14}]}}}}}
    fig = plot_fd_sweeps(gradcheck_panels(report))
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["forward differences (1st order), float64", "central differences (2nd order), float64",
                      "forward differences (1st order), float32", "the best step of each curve"]
    ax = fig.axes[0]
    assert ax.get_title() == "random parameters, rk4 solve"
    assert [t.get_text() for t in ax.texts] == ["reverse (reverse-mode AD, float64) 1.0e-14"]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    f64, f32 = lines[labels[0]], lines[labels[2]]
    assert f64.get_linestyle() != f32.get_linestyle() and f32.get_markerfacecolor() == "none"


def test_loss_figure_with_stages_and_a_skipped_batch(tmp_path):
    from udeslung.plots import plot_loss

    hist = ([{"iteration": i, "loss": 1.0 / (i + 1), "phase": "direct", "stage": -1, "horizon_s": 0.0}
             for i in range(3)]
            + [{"iteration": 3 + i, "loss": float("nan") if i == 1 else 0.1 / (i + 1), "phase": "ude",
                "stage": s, "horizon_s": h} for i, (s, h) in enumerate([(0, 0.1), (0, 0.1), (1, 0.5)])])
    written = plot_loss(hist, tmp_path / "loss")
    assert sorted(os.path.basename(w) for w in written) == ["loss.pdf", "loss.png"]
    with pytest.raises(ValueError, match="history"):
        plot_loss([], tmp_path / "empty")


@pytest.mark.parametrize("case", ["missing", "empty", "file", "format"])
def test_bad_run_dir_exits_2_with_one_line(case, runs, tmp_path, capsys):
    args = {"missing": [str(tmp_path / "nope")], "empty": [str(tmp_path)],
            "file": [str(runs["data"])], "format": [str(runs["gradcheck"]), "--format", "svg"]}[case]
    assert main(["plot", *args]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert err.startswith("udeslung plot: error: ")
    assert {"missing": "not found", "empty": "not a run folder", "file": "not a folder",
            "format": "--format"}[case] in err


DIMENSIONLESS = {"iteration", "relative L2 error vs reference"}
"""Axis labels without a unit in parentheses: counts and ratios."""


def _figure_problems(fig) -> list[str]:
    """Every axis labelled (a 2-D axes may leave its x label to an axes it shares x
    with), every label with a unit in parentheses or in `DIMENSIONLESS`, nothing
    drawn outside the figure (measured after a draw, which runs the constrained layout),
    every position and force axis at least its physical floor wide, and every series
    visible (`_figures`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig).draw()
    renderer = fig.canvas.get_renderer()
    problems = []
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible():
            continue
        three_d = ax.name == "3d"
        if not three_d and not ax.axison:
            continue
        labels = {"y": ax.get_ylabel(), **({"x": ax.get_xlabel(), "z": ax.get_zlabel()} if three_d else {})}
        if not three_d:
            sharing = [ax, *ax.get_shared_x_axes().get_siblings(ax)]
            labels["x"] = next((a.get_xlabel() for a in sharing if a.get_xlabel()), "")
        for axis, label in labels.items():
            if not label:
                problems.append(f"axes {k}: no {axis} label")
            elif not re.search(r"\(.+\)", label) and label not in DIMENSIONLESS:
                problems.append(f"axes {k}: {axis} label {label!r} has no unit")
    box = fig.get_tightbbox(renderer)  # inches
    w, h = fig.get_size_inches()
    tol = 1.0 / fig.dpi
    if box.x0 < -tol or box.y0 < -tol or box.x1 > w + tol or box.y1 > h + tol:
        problems.append(f"drawn outside the figure: {box.bounds} in a {w} x {h} in figure")
    return problems + narrow_axes(fig) + hidden_series(fig, dpi=fig.dpi)


def test_every_figure_labels_its_axes_with_units_and_draws_nothing_outside(runs, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    savefig = Figure.savefig
    checked = {}

    def checking_savefig(fig, path, *args, **kwargs):
        # figures are written atomically: into a file `.NAME.XXXX.tmp`, renamed to NAME
        name = os.path.basename(getattr(path, "name", path))
        name = re.sub(r"^\.(.+)\.[^.]+\.tmp$", r"\1", name)
        written = savefig(fig, path, *args, **kwargs)
        checked[name] = _figure_problems(fig)  # after: the visibility check re-renders the figure
        return written

    monkeypatch.setattr(Figure, "savefig", checking_savefig)
    out = tmp_path / "figs"
    assert main(["--quiet", "plot", str(runs["study"]), "--out", str(out), "--format", "png"]) == 0
    stems = {name.rsplit(".", 1)[0] for name in checked}
    assert {"loss", *RECORD_FIGURES, "ends", "tension_vs_mass", "report", "check_baselines"} <= stems, \
        sorted(stems)
    bad = {name: p for name, p in checked.items() if p}
    assert not bad, bad
