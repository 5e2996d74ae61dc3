"""The figure of `udeslung fly`: the load's tracking error of every controller flown."""

import numpy as np
from matplotlib.figure import Figure

from ._style import FORMATS, line_style, new_figure, positive_or_nan, save
from .trajectories import BASELINE_COLOURS

__all__ = ["plot_tracking_errors"]


def plot_tracking_errors(t, flights, path=None, *, title: str = "", formats=FORMATS) -> list[str] | Figure:
    """The load's distance from its desired position over time for every controller,
    log scale.

    - `t` (T,) s; `flights`: `[(label, load_err (T,) m), …]` in the order flown.

    Each controller has its own colour and line style, the first the widest, so that
    two controllers that track alike (a learned feed-forward as good as the oracle's)
    both show.
    """
    if not flights:
        raise ValueError("plot_tracking_errors: no flights")
    fig = new_figure(7.5, 4.0)
    ax = fig.subplots()
    k = len(flights)
    for i, (label, err) in enumerate(flights):
        ax.plot(t, positive_or_nan(err), label=label, color=BASELINE_COLOURS[i % len(BASELINE_COLOURS)],
                lw=1.1 + 3.0 * (k - 1 - i) / max(k - 1, 1), ls=line_style(i), zorder=2 + i)
    if any(np.any(positive_or_nan(e) > 0) for _, e in flights):
        ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("load position error (m)")
    ax.set_title("load against its desired position, world frame, Euclidean", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.legend(fontsize=7, ncol=min(k, 4), loc="outside lower center")
    fig.suptitle(title or "tracking error in the truth simulator", fontsize=10)
    return fig if path is None else save(fig, path, formats)
