"""Cable figures: relative attachment-point motion and tensions (paper Fig. 5, 8),
drone-end versus load-end tension for cables with mass, and tension against cable
mass from a sweep.

Arrays in, files out. Forces in newtons, lengths in metres, times in seconds. The
relative motion is the drone's centre of mass minus its attachment point on the
load, in the **load body frame** (`r_i = R_Lᵀ (x_i − p_i)`, the network's input).
"""

import numpy as np
from matplotlib.figure import Figure

from ..errors import DataError
from ._style import (
    FORCE_FLOOR_N,
    FORMATS,
    POSITION_FLOOR_M,
    colour,
    data_style,
    finite_or_nan,
    legend,
    model_style,
    new_figure,
    save,
    span_at_least,
    windows,
)

__all__ = ["plot_end_tensions", "plot_relative_motion", "plot_tension_vs_mass"]


def plot_relative_motion(t, rel, path=None, *, tension=None, pred_t=None, pred_rel=None,
                         model_tension=None, title: str = "", formats=FORMATS) -> list[str] | Figure:
    """Relative position x/y/z (three rows) and cable tension (bottom row), data as
    points and model as lines, one colour per cable.

    - `t` (T,) s; `rel` (T, n, 3) m, load frame (recorded states).
    - `tension` (T, n) N: recorded |force of cable i on drone i| (or None).
    - `pred_t` (T',) or (W, H+1) s, `pred_rel` (…, n, 3) m: the model rollout.
    - `model_tension` (T, n) N: the model's |force on drone i| at the recorded states.
    """
    t = np.asarray(t, dtype=float)
    rel = np.asarray(rel)
    n = rel.shape[1]
    fig = new_figure(7.5, 7.5)
    axes = fig.subplots(4, 1, sharex=True)
    if pred_t is not None:
        pt, pr = windows(pred_t, pred_rel)
    for c in range(3):
        ax = axes[c]
        for i in range(n):
            ax.plot(t, rel[:, i, c], color=colour(i), **data_style(i, n))
            if pred_t is not None:
                for tw, rw in zip(pt, pr, strict=True):
                    ax.plot(tw, rw[:, i, c], color=colour(i), **model_style(i))
        ax.set_ylabel(f"r {'xyz'[c]} (m)")
        ax.grid(True, alpha=0.3)
        span_at_least(ax, POSITION_FLOOR_M)
    ax = axes[3]
    for i in range(n):
        if tension is not None:
            ax.plot(t, finite_or_nan(tension)[:, i], color=colour(i), **data_style(i, n))
        if model_tension is not None:
            ax.plot(t, finite_or_nan(model_tension)[:, i], color=colour(i), **model_style(i))
    ax.set_ylabel("tension at drone (N)")
    ax.set_xlabel("t (s)")
    ax.grid(True, alpha=0.3)
    span_at_least(ax, FORCE_FLOOR_N)
    models = [m for m, on in (("model rollout (r)", pred_t is not None),
                              ("model at recorded states (tension)", model_tension is not None)) if on]
    legend(fig, n, model=", ".join(models) or None)
    fig.suptitle((title + "\n" if title else "")
                 + "drone minus attachment point (load frame) and cable tension", fontsize=10)
    return fig if path is None else save(fig, path, formats)


def plot_end_tensions(t, drone_end, load_end, path=None, *, model_t=None, model_drone_end=None,
                      model_load_end=None, title: str = "", formats=FORMATS) -> list[str] | Figure:
    """Drone-end and load-end force magnitudes of every cable and their difference
    (which is zero for a massless cable): data as points, model as lines.

    - `t` (T,) s; `drone_end`, `load_end` (T, n) N: |force of cable i on drone i|,
      |force of cable i on the load|.
    - `model_t` (T',) s with `model_drone_end`, `model_load_end` (T', n) N (optional).
    """
    t = np.asarray(t, dtype=float)
    fd, fl = finite_or_nan(drone_end), finite_or_nan(load_end)
    n = fd.shape[1]
    has_model = model_t is not None and model_drone_end is not None
    if has_model:
        mt = np.asarray(model_t, dtype=float)
        md, ml = finite_or_nan(model_drone_end), finite_or_nan(model_load_end)
    fig = new_figure(7.5, 7.0)
    axes = fig.subplots(3, 1, sharex=True)
    rows = [("drone-end tension (N)", fd, md if has_model else None),
            ("load-end tension (N)", fl, ml if has_model else None),
            ("drone end − load end (N)", fd - fl, (md - ml) if has_model else None)]
    for ax, (label, data, model) in zip(axes, rows, strict=True):
        for i in range(n):
            ax.plot(t, data[:, i], color=colour(i), **data_style(i, n))
            if model is not None:
                ax.plot(mt, model[:, i], color=colour(i), **model_style(i))
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        span_at_least(ax, FORCE_FLOOR_N)
    legend(fig, n, model="model" if has_model else None)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle((title + "\n" if title else "") + "cable force at both ends", fontsize=10)
    return fig if path is None else save(fig, path, formats)


def plot_tension_vs_mass(members: list[dict], path=None, *, title: str = "", beads: int | None = None,
                         bead_floor: float | None = None, formats=FORMATS) -> list[str] | Figure:
    """Tension against cable mass from a sweep (`udeslung sweep`'s `summary.json`
    `members` rows: `cable_mass` kg, `success`, `drone_end_mean`/`_max`,
    `load_end_mean`/`_max` N over time and cables, `end_difference_mean` N,
    `drone_tracking_max`, `load_tracking_max` m). Failed members are marked on the
    mass axis and left out of the curves. `beads` per cable and `bead_floor` (kg, the
    simulator's bead inertia floor, `min_bead_mass`): where given, the end-difference
    panel says that a cable lighter than `beads × bead_floor` is simulated with that
    much inertia, which is why even a massless cable's ends differ there."""
    if not members:
        raise DataError("sweep summary: no members to plot")
    m = np.array([float(r["cable_mass"]) for r in members])
    ok = np.array([bool(r.get("success", True)) for r in members])
    order = np.argsort(m)
    m, ok = m[order], ok[order]
    col = lambda k: finite_or_nan([float(members[j].get(k, np.nan)) for j in order])
    fig = new_figure(7.0, 6.5)
    axes = fig.subplots(3, 1, sharex=True)
    # in every panel: maximum solid with triangles, mean dashed with circles; drone end
    # large hollow markers under the load end's small filled ones (equal ends both show)
    ax = axes[0]
    for key, lab, c, big in (("drone_end", "drone end", "C0", True), ("load_end", "load end", "C1", False)):
        marker = {"ms": 7, "mfc": "none", "mew": 1.2} if big else {"ms": 3.5}
        ax.plot(m[ok], col(f"{key}_max")[ok], "-", marker="^", color=c, label=f"{lab}, max", **marker)
        ax.plot(m[ok], col(f"{key}_mean")[ok], "--", marker="o", color=c, label=f"{lab}, mean", **marker)
    ax.set_ylabel("tension (N)")
    ax.legend(fontsize=7, ncol=2, loc="best")
    if any("end_difference_max" in r for r in members):
        axes[1].plot(m[ok], col("end_difference_max")[ok], "-", marker="^", ms=7, mfc="none", color="C2",
                     label="max |drone end − load end|")
    axes[1].plot(m[ok], col("end_difference_mean")[ok], "--", marker="o", ms=3.5, color="C2",
                 label="mean (drone end − load end)")
    axes[1].set_ylabel("end difference (N)")
    axes[1].legend(fontsize=7, loc="best")
    if beads and bead_floor:
        note = (f"bead inertia floor {bead_floor:.3g} kg × {beads} beads: a cable lighter than "
                f"{beads * bead_floor:.3g} kg\nmoves with that much inertia (its ends differ at 0 kg)")
        axes[1].text(0.01, 0.97, note, transform=axes[1].transAxes, fontsize=6.5, va="top", color="0.3")
    for key, lab, c, marker in (("load_tracking_max", "load", "k", {"ms": 7, "mfc": "none", "mew": 1.2}),
                                ("drone_tracking_max", "drones", "C3", {"ms": 3.5})):
        if any(key in r for r in members):
            axes[2].plot(m[ok], col(key)[ok], "-", marker="^", color=c, label=f"{lab}, max", **marker)
    axes[2].set_ylabel("tracking error (m)")
    axes[2].set_xlabel("cable mass per cable (kg)")
    if axes[2].get_legend_handles_labels()[0]:
        axes[2].legend(fontsize=7, loc="best")
    for ax, floor in zip(axes, (FORCE_FLOOR_N, FORCE_FLOOR_N, POSITION_FLOOR_M), strict=True):
        ax.grid(True, alpha=0.3)
        if not ok.all():
            ax.plot(m[~ok], np.zeros((~ok).sum()), "rx", ms=6,
                    label="failed" if ax is axes[0] else None)
        span_at_least(ax, floor)
    if not ok.all():
        axes[0].legend(fontsize=7, ncol=2, loc="best")
    fig.suptitle((title + "\n" if title else "") + "closed-loop lumped-cable sweep over cable mass",
                 fontsize=10)
    return fig if path is None else save(fig, path, formats)
