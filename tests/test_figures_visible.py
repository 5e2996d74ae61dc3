"""Every figure shows every series it plots, on the data where series coincide: drones
at one height or on one line, a perfect model over its data, a baseline equal to the
model, float32 equal to float64. And no position or force axis spans less than its
physical floor. One test per plot function, through `udeslung.plots`."""

import numpy as np
import pytest
from _figures import hidden_series, narrow_axes

import udeslung.plots as P

T, N = 61, 3
t = np.linspace(0.0, 3.0, T)
LOAD = np.stack([np.cos(t), np.sin(t), np.zeros(T)], -1)
# level drones, 2 and 3 always at the same x (a symmetric formation)
OFFSETS = np.array([[0.5, 0.0, 1.0], [-0.25, 0.43, 1.0], [-0.25, -0.43, 1.0]])
DRONES = LOAD[:, None, :] + OFFSETS[None]
WINDOWS = t[:60].reshape(2, 30)  # two back-to-back windows (times of their samples)


def _windowed(x):
    return x[:60].reshape(2, 30, *x.shape[1:])


def _trajectories():
    return P.plot_trajectories(t, LOAD, DRONES, pred_t=WINDOWS, pred_load_pos=_windowed(LOAD),
                               pred_drone_pos=_windowed(DRONES))


def _error():
    err = 1e-3 * np.exp(WINDOWS[:, 1:] - WINDOWS[:, :1])  # the load's error is every drone's
    return P.plot_position_error(WINDOWS[:, 1:], err, np.repeat(err[..., None], N, -1))


def _error_with_baselines():
    err = 1e-3 * np.exp(WINDOWS[:, 1:] - WINDOWS[:, :1])
    drone = np.repeat(err[..., None], N, -1)
    # the prior equals the model (training kept the prior), the massless model is worse
    return P.plot_baseline_errors(WINDOWS[:, 1:], [("the model", err, drone), ("prior alone", err, drone),
                                                   ("chain, 2 beads", err, drone),
                                                   ("massless rigid", 10 * err, 10 * drone)])


def _relative():
    rel = np.repeat((OFFSETS[0] + 0.01 * np.sin(t)[:, None])[:, None, :], N, 1)  # every cable alike
    tension = np.full((T, N), 1.9) + 0.01 * np.sin(3 * t)[:, None]
    return P.plot_relative_motion(t, rel, tension=tension, pred_t=WINDOWS, pred_rel=_windowed(rel),
                                  model_tension=tension)


def _ends():
    f = np.full((T, N), 1.9) + 0.05 * np.sin(3 * t)[:, None]  # massless: both ends alike, every cable alike
    return P.plot_end_tensions(t, f, f, model_t=t, model_drone_end=f, model_load_end=f)


def _tension_vs_mass():
    rows = [{"cable_mass": m, "success": True, "drone_end_mean": 2.0 + 10 * m, "drone_end_max": 2.0 + 10 * m,
             "load_end_mean": 2.0 + 10 * m, "load_end_max": 2.0 + 10 * m, "end_difference_mean": 0.0,
             "end_difference_max": 0.0, "load_tracking_max": 0.1, "drone_tracking_max": 0.1}
            for m in (0.0, 0.1, 0.2)]  # hovers: mean = max, drone end = load end; tracking alike
    return P.plot_tension_vs_mass(rows, beads=2, bead_floor=0.01)


def _loss():
    hist = [{"iteration": i, "loss": 1.0 / (i + 1), "phase": "direct" if i < 5 else "ude",
             "stage": -1 if i < 5 else 0, "horizon_s": 0.0 if i < 5 else 0.5} for i in range(10)]
    return P.plot_loss(hist)


def _scene():
    idx = np.array([15, 30, 45, 60])
    attach = LOAD[:, None, :] + 0.1 * OFFSETS[None] * np.array([1.0, 1.0, 0.0])
    along = np.linspace(0.3, 0.7, 2)[None, None, :, None]
    beads = attach[:, :, None, :] + along * (DRONES - attach)[:, :, None]
    return P.plot_scene(t[idx], LOAD[idx], attach[idx], DRONES[idx], beads=beads[idx], load_path=LOAD,
                        drone_path=DRONES, pred_attach_pos=attach[idx], pred_drone_pos=DRONES[idx])


def _gradcheck():
    curve = {"steps": [1e-1, 1e-2, 1e-3], "rel_l2": [1e-1, 1e-2, 1e-3], "best_step": 1e-3,
             "best_rel_l2": 1e-3}
    report = {"points": {"random": {"cases": {"rk4": {
        "fd_sweep": {"float64": {"forward": curve, "central": dict(curve)},  # truncation-dominated: alike
                     "float32": {"forward": dict(curve)}},
        "methods": [{"name": "reverse", "kind": "reverse", "dtype": "float64", "rel_l2": 1e-14}]}}}}}
    return P.plot_fd_sweeps(P.gradcheck_panels(report))


def _tracking():
    err = 1e-2 * (1.1 + np.sin(t))  # the learned feed-forward as good as the oracle's
    return P.plot_tracking_errors(t, [("massless", 30 * err), ("physics chain", 2 * err), ("learned", err),
                                      ("oracle", err)])


FIGURES = {"trajectories": _trajectories, "position_error": _error,
           "baseline_errors": _error_with_baselines, "relative_motion": _relative,
           "end_tensions": _ends, "tension_vs_mass": _tension_vs_mass, "loss": _loss, "scene": _scene,
           "fd_sweeps": _gradcheck, "tracking_errors": _tracking}


@pytest.mark.parametrize("name", sorted(FIGURES))
def test_every_series_is_visible_where_series_coincide(name):
    fig = FIGURES[name]()
    assert not hidden_series(fig), hidden_series(fig)
    assert not narrow_axes(fig), narrow_axes(fig)


def test_the_check_sees_a_covered_series_and_a_narrow_axis():
    from udeslung.plots._style import new_figure

    fig = new_figure(4, 3)
    ax = fig.subplots()
    ax.plot(t, np.sin(t), color="C0", lw=1.0)
    ax.plot(t, np.sin(t), color="C1", lw=2.0)  # wider, drawn over the first: it covers it
    ax.plot(t, np.cos(t), color="C2", lw=1.0)
    ax.set_ylabel("x (m)")
    ax.set_ylim(0.0, 0.05)
    hidden = hidden_series(fig)
    assert len(hidden) == 1 and "C0" in hidden[0], hidden
    assert narrow_axes(fig) == ["axes 0: y axis 'x (m)' spans 0.05, less than its floor 0.1"]
