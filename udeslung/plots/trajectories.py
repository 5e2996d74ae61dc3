"""Trajectory figures: positions of load and drones (paper Fig. 4) and the
prediction error over time.

Arrays in (NumPy or JAX), files out. Positions are world-frame metres, times
seconds. Predictions may be one rollout (`(T, …)` with times `(T,)`) or back-to-back
windows (`(W, H+1, …)` with times `(W, H+1)`), drawn as separate line pieces.
"""

import numpy as np
from matplotlib.figure import Figure

from ._style import (
    DATA,
    FORMATS,
    MODEL,
    POSITION_FLOOR_M,
    colour,
    data_style,
    legend,
    line_style,
    model_style,
    new_figure,
    positive_or_nan,
    save,
    span_at_least,
    windows,
)

__all__ = ["BASELINE_COLOURS", "plot_baseline_errors", "plot_position_error", "plot_trajectories"]


def plot_trajectories(t, load_pos, drone_pos, path=None, *, pred_t=None, pred_load_pos=None,
                      pred_drone_pos=None, title: str = "", formats=FORMATS) -> list[str] | Figure:
    """Load (left) and drone (right) positions per component x/y/z (rows): data as
    points, prediction as lines.

    - `t` (T,) s; `load_pos` (T, 3) m; `drone_pos` (T, n, 3) m (world frame).
    - `pred_t` (T',) or (W, H+1) s; `pred_load_pos` (…, 3) m; `pred_drone_pos` (…, n, 3) m.

    With `path`, writes `path.png` / `path.pdf` and returns the paths written; without,
    returns the `Figure` (the package docstring).
    """
    t = np.asarray(t, dtype=float)
    load_pos, drone_pos = np.asarray(load_pos), np.asarray(drone_pos)
    n = drone_pos.shape[1]
    fig = new_figure(9.0, 6.5)
    axes = fig.subplots(3, 2, sharex=True, squeeze=False)
    has_pred = pred_t is not None
    if has_pred:
        pt, pl = windows(pred_t, pred_load_pos)
        _, pd = windows(pred_t, pred_drone_pos)
    for c in range(3):
        ax_l, ax_d = axes[c]
        ax_l.plot(t, load_pos[:, c], color="k", **DATA)
        for i in range(n):
            ax_d.plot(t, drone_pos[:, i, c], color=colour(i), **data_style(i, n))
        if has_pred:
            for tw, lw, dw in zip(pt, pl, pd, strict=True):
                ax_l.plot(tw, lw[:, c], color="k", **MODEL)
                for i in range(n):
                    ax_d.plot(tw, dw[:, i, c], color=colour(i), **model_style(i))
        ax_l.set_ylabel(f"load {'xyz'[c]} (m)")
        ax_d.set_ylabel(f"drone {'xyz'[c]} (m)")
        for ax in (ax_l, ax_d):
            ax.grid(True, alpha=0.3)
            span_at_least(ax, POSITION_FLOOR_M)
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    axes[0, 0].set_title("load centre of mass (world frame)", fontsize=9)
    axes[0, 1].set_title("drone centres of mass (world frame)", fontsize=9)
    legend(fig, n, "drone", model="model rollout" if has_pred else None)
    if title:
        fig.suptitle(title, fontsize=10)
    return fig if path is None else save(fig, path, formats)


def plot_position_error(t, load_err, drone_err, path=None, *, title: str = "",
                        formats=FORMATS) -> list[str] | Figure:
    """Euclidean position error of the prediction over time, log scale: the load's as a
    wide black line under the drones' (one colour and line style each).

    - `t` (T,) or (W, H) s; `load_err` (T,) or (W, H) m (|x̂_L − x_L|);
      `drone_err` (T, n) or (W, H, n) m (|x̂_i − x_i|). Zero or non-finite errors
      (a failed window) leave gaps.
    """
    pt, pl = windows(t, load_err)
    _, pd = windows(t, drone_err)
    n = pd[0].shape[-1]
    fig = new_figure(7.5, 4.0)
    ax = fig.subplots()
    for k, (tw, lw, dw) in enumerate(zip(pt, pl, pd, strict=True)):
        ax.plot(tw, positive_or_nan(lw), color="k", lw=2.6, zorder=2, label="load" if k == 0 else None)
        for i in range(n):
            ax.plot(tw, positive_or_nan(dw[:, i]), color=colour(i), lw=1.1, ls=line_style(i), zorder=3,
                    label=f"drone {i + 1}" if k == 0 else None)
    _log_if_positive(ax, (*pl, *pd))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position error (m)")
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(fontsize=7, ncol=n + 1, loc="outside lower center")
    ax.set_title(title or "prediction error (world frame, Euclidean)", fontsize=9)
    return fig if path is None else save(fig, path, formats)


BASELINE_COLOURS = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink", "tab:gray")
"""Colours of the models a model is compared with (`plot_baseline_errors`), in order."""


def plot_baseline_errors(t, models, path=None, *, title: str = "", formats=FORMATS) -> list[str] | Figure:
    """Position error over time of a model and of the models it is judged against (its
    physics prior, massless and physics baselines) on the same windows, log scale: the
    load's (top) and the drones' root mean square over the drones (bottom).

    - `t` (T,) or (W, H) s, the times of the errors.
    - `models`: `[(label, load_err, drone_err), …]`, the model first, then its
      baselines; `load_err` (T,) or (W, H) m, `drone_err` (T, n) or (W, H, n) m, as in
      `plot_position_error`.

    The model is a thin black line on top; each baseline has its own colour and line
    style, the first the widest, so that a baseline equal to the model (a training run
    that kept its prior) or to another baseline still shows.
    """
    if not models:
        raise ValueError("plot_baseline_errors: no models")
    nb = len(models) - 1
    fig = new_figure(7.5, 5.5)
    axes = fig.subplots(2, 1, sharex=True)
    pieces = []
    for k, (label, load_err, drone_err) in enumerate(models):
        pt, pl = windows(t, load_err)
        _, pd = windows(t, drone_err)
        rms = [np.sqrt(np.mean(np.square(d), axis=-1)) for d in pd]
        if k == 0:
            style = {"color": "k", "lw": 1.1, "ls": "-", "zorder": 3 + nb}
        else:
            style = {"color": BASELINE_COLOURS[(k - 1) % len(BASELINE_COLOURS)],
                     "lw": 1.1 + 1.0 * (nb - k + 1), "ls": line_style(k), "zorder": 2 + k}
        for ax, errs in zip(axes, (pl, rms), strict=True):
            for j, (tw, e) in enumerate(zip(pt, errs, strict=True)):
                ax.plot(tw, positive_or_nan(e), label=label if j == 0 else None, **style)
            pieces += errs
    for ax, what in zip(axes, ("load", "drones (RMS over the drones)"), strict=True):
        _log_if_positive(ax, pieces)
        ax.set_ylabel(f"{what.split()[0]} position error (m)")
        ax.set_title(f"{what}, world frame, Euclidean", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].set_xlabel("t (s)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=7, ncol=min(len(labels), 4), loc="outside lower center")
    fig.suptitle(title or "prediction error: the model against its baselines", fontsize=10)
    return fig if path is None else save(fig, path, formats)


def _log_if_positive(ax, errors) -> None:
    if any(np.any(positive_or_nan(e) > 0) for e in errors):
        ax.set_yscale("log")
