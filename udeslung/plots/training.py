"""Training figures: the loss history with its phase and curriculum-stage boundaries
(paper Fig. 6, 7)."""

import numpy as np
from matplotlib.figure import Figure

from ..errors import DataError
from ._style import FORMATS, new_figure, positive_or_nan, save

__all__ = ["plot_loss", "stage_label"]


def stage_label(phase: str, stage: int, horizon_s: float) -> str:
    """`direct` or `UDE stage k, horizon h s` for one history entry."""
    if phase == "direct":
        return "direct (tension labels)"
    return f"UDE stage {stage}, horizon {horizon_s:.3g} s"


def plot_loss(history: list[dict], path=None, *, title: str = "", formats=FORMATS) -> list[str] | Figure:
    """Loss against iteration (log scale), one colour per phase / curriculum stage,
    dashed vertical lines where a new stage starts.

    `history`: `history.json` of a training run, entries with `iteration`, `loss`
    (dimensionless: the normalised loss of `udeslung.ude.losses`), `phase`
    ("direct" | "ude"), `stage` (curriculum index, −1 for direct) and `horizon_s`.
    Non-finite losses (a skipped batch) leave gaps.
    """
    if not history:
        raise DataError("history: no iterations to plot")
    it = np.array([int(h["iteration"]) for h in history])
    loss = positive_or_nan([float(h["loss"]) if h["loss"] is not None else np.nan for h in history])
    keys = [(h.get("phase", "ude"), int(h.get("stage", 0)), float(h.get("horizon_s", 0.0)))
            for h in history]
    fig = new_figure(7.0, 4.0)
    ax = fig.subplots()
    starts = []
    for c, key in enumerate(dict.fromkeys(keys)):
        m = np.array([k == key for k in keys])
        ax.plot(it[m], loss[m], ".-", ms=2.5, lw=0.9, color=f"C{c}", label=stage_label(*key))
        starts.append(int(it[m][0]))
    for s in starts[1:]:
        ax.axvline(s - 0.5, color="gray", ls="--", lw=0.8)
    if np.any(np.isfinite(loss)):
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("loss (normalised, dimensionless)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    final = loss[np.isfinite(loss)]
    ax.set_title(title or (f"loss history: {len(history)} iterations"
                           + (f", final {final[-1]:.3g}" if final.size else "")), fontsize=9)
    return fig if path is None else save(fig, path, formats)
