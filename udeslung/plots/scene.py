"""A 3-D view of the system at a few instants: drones as markers, cables as lines
(through their beads when the record has them), the load as the polygon through its
attachment points, and the paths of load and drones.

Arrays in (world frame, metres, z up), file out. Axes have equal scale.
"""

import numpy as np
from matplotlib.figure import Figure

from ._style import FORMATS, POSITION_FLOOR_M, colour, finite_or_nan, new_figure, save

__all__ = ["MODEL_GREY", "PATH_MIN", "pick_instants", "plot_scene"]

MODEL_GREY = "0.15"
"""The model's state in the scene: dark grey dashed cables and crosses, over the
coloured data (a model that matches the data still shows)."""


def pick_instants(t, count: int = 4) -> np.ndarray:
    """Indices of `count` samples of `t` (T,) at fractions 1/count, 2/count, …, 1 of the
    record (the last sample included, the first, where a rollout equals the data,
    not; fewer if T is small)."""
    T = np.asarray(t).shape[0]
    count = max(1, min(count, T - 1))
    return np.unique(np.round(np.arange(1, count + 1) / count * (T - 1)).astype(int))


PATH_MIN = 0.03
"""A path whose extent is less than this fraction of the view in every direction (a
body at rest, or nearly) is not drawn: it would lie under the body's own markers."""


def _moves(path, view: float) -> bool:
    p = path[np.all(np.isfinite(path), axis=-1)]
    return bool(len(p) and np.max(np.ptp(p, axis=0)) >= PATH_MIN * view)


def plot_scene(times, load_pos, attach_pos, drone_pos, path=None, *, beads=None, load_path=None,
               drone_path=None, pred_attach_pos=None, pred_drone_pos=None, title: str = "",
               formats=FORMATS) -> list[str] | Figure:
    """The system at K instants in one 3-D view.

    - `times` (K,) s (labels); `load_pos` (K, 3) m; `attach_pos` (K, n, 3) m (the
      attachment points p_i, world); `drone_pos` (K, n, 3) m.
    - `beads` (K, n, N, 3) m: interior cable nodes (lumped cables), or None for
      straight cables.
    - `load_path` (T, 3), `drone_path` (T, n, 3) m: whole paths, drawn thin (not
      those of a body at rest, `PATH_MIN`).
    - `pred_attach_pos`, `pred_drone_pos` (K, n, 3) m: the model's state at the same
      instants, drawn dark grey and dashed, drones as crosses (optional).
    """
    times = np.asarray(times, dtype=float)
    load_pos, attach, drones = (finite_or_nan(a) for a in (load_pos, attach_pos, drone_pos))
    K, n = drones.shape[:2]
    fig = new_figure(7.5, 6.5)
    ax = fig.add_subplot(projection="3d")
    pts = [load_pos.reshape(-1, 3), attach.reshape(-1, 3), drones.reshape(-1, 3)]
    known = np.concatenate(pts + [finite_or_nan(p).reshape(-1, 3) for p in (load_path, drone_path)
                                  if p is not None])
    known = known[np.all(np.isfinite(known), axis=1)]
    view = float(np.max(np.ptp(known, axis=0))) if len(known) else 0.0
    if load_path is not None:
        lp = finite_or_nan(load_path)
        if _moves(lp, view):
            ax.plot(lp[:, 0], lp[:, 1], lp[:, 2], color="k", lw=0.6, alpha=0.5, label="load path")
        pts.append(lp)
    if drone_path is not None:
        dp = finite_or_nan(drone_path)
        for i in range(n):
            if _moves(dp[:, i], view):
                ax.plot(dp[:, i, 0], dp[:, i, 1], dp[:, i, 2], color=colour(i), lw=0.5, alpha=0.4)
        pts.append(dp.reshape(-1, 3))
    for k in range(K):
        ring = np.concatenate([attach[k], attach[k][:1]]) if n > 2 else attach[k]
        ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color="k", lw=1.6,
                label="load (attachment polygon)" if k == 0 else None)
        ax.scatter(*load_pos[k], color="k", s=12, marker="s")
        ax.text(*load_pos[k], f"  t = {times[k]:.2f} s", fontsize=7)
        for i in range(n):
            line = [attach[k, i]]
            if beads is not None:
                line += list(finite_or_nan(beads)[k, i][::-1])
            line.append(drones[k, i])
            line = np.asarray(line)
            ax.plot(line[:, 0], line[:, 1], line[:, 2], color=colour(i), lw=1.0,
                    marker="." if beads is not None else None, ms=3)
            ax.scatter(*drones[k, i], color=colour(i), s=28, marker="o", depthshade=False,
                       label=f"drone {i + 1}" if k == 0 else None)
        if pred_drone_pos is not None and pred_attach_pos is not None:
            pa, pd = finite_or_nan(pred_attach_pos), finite_or_nan(pred_drone_pos)
            ring = np.concatenate([pa[k], pa[k][:1]]) if n > 2 else pa[k]
            ax.plot(ring[:, 0], ring[:, 1], ring[:, 2], color=MODEL_GREY, lw=0.9, ls="--", zorder=4,
                    label="model rollout" if k == 0 else None)
            for i in range(n):
                seg = np.stack([pa[k, i], pd[k, i]])
                ax.plot(seg[:, 0], seg[:, 1], seg[:, 2], color=MODEL_GREY, lw=0.8, ls="--", zorder=4)
                ax.scatter(*pd[k, i], color=MODEL_GREY, s=18, marker="x", depthshade=False, zorder=5)
            pts += [pa.reshape(-1, 3), pd.reshape(-1, 3)]
    allp = np.concatenate(pts)
    allp = allp[np.all(np.isfinite(allp), axis=1)]
    lo, hi = allp.min(0), allp.max(0)
    centre, half = 0.5 * (lo + hi), 0.5 * max(float(np.max(hi - lo)) * 1.05, POSITION_FLOOR_M)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title((title + "\n" if title else "") + "world frame, z up, equal axis scale", fontsize=9)
    return fig if path is None else save(fig, path, formats)
