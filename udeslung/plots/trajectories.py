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
    legend,
    new_figure,
    positive_or_nan,
    save,
    span_at_least,
    windows,
)

__all__ = ["plot_position_error", "plot_trajectories"]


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
            ax_d.plot(t, drone_pos[:, i, c], color=colour(i), **DATA)
        if has_pred:
            for tw, lw, dw in zip(pt, pl, pd, strict=True):
                ax_l.plot(tw, lw[:, c], color="k", **MODEL)
                for i in range(n):
                    ax_d.plot(tw, dw[:, i, c], color=colour(i), **MODEL)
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
    """Euclidean position error of the prediction over time, log scale.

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
        ax.plot(tw, positive_or_nan(lw), color="k", lw=1.4, label="load" if k == 0 else None)
        for i in range(n):
            ax.plot(tw, positive_or_nan(dw[:, i]), color=colour(i), lw=1.0,
                    label=f"drone {i + 1}" if k == 0 else None)
    if any(np.any(positive_or_nan(e) > 0) for e in (*pl, *pd)):
        ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("position error (m)")
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(fontsize=7, ncol=n + 1, loc="outside lower center")
    ax.set_title(title or "prediction error (world frame, Euclidean)", fontsize=9)
    return fig if path is None else save(fig, path, formats)
