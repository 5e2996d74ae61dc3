"""Figure creation and saving shared by every plot module.

Figures are `matplotlib.figure.Figure` objects drawn with constrained layout and
rendered by the Agg (PNG) and PDF canvases; `matplotlib.pyplot` is never imported,
so there is no global figure state, no display and no interactive backend.
"""

import os

import numpy as np
from matplotlib.figure import Figure

from ..errors import ConfigError
from ..files import atomic_open

FORMATS = ("png", "pdf")
"""Formats `save` writes by default."""

DPI = 150
DATA = {"ls": "none", "marker": "o", "ms": 3.0, "mew": 0.0, "alpha": 0.6, "zorder": 2}
"""Recorded data: translucent points, under every line (where the points of two drones
coincide, both show through)."""
MODEL = {"ls": "-", "lw": 1.1, "zorder": 3}
"""Model prediction: lines, over the data."""
LINE_STYLES = ("-", (0, (5, 2)), (0, (1, 1.5)), (0, (6, 1.5, 1, 1.5)), (0, (3, 1.5)),
               (0, (8, 1.5, 1, 1.5, 1, 1.5)))
"""The line style of drone / cable i (`line_style`): where the lines of two drones
coincide (a level formation, a symmetric one), the later one's gaps show the earlier."""


def new_figure(width: float, height: float) -> Figure:
    """A figure of `width` × `height` inches with constrained layout (labels, titles
    and legends are never clipped)."""
    return Figure(figsize=(width, height), layout="constrained")


def colour(i: int) -> str:
    """Colour of drone / cable `i` (the same in every figure)."""
    return f"C{i % 10}"


def line_style(i: int):
    """Line style of drone / cable `i` (the same in every figure, `LINE_STYLES`)."""
    return LINE_STYLES[i % len(LINE_STYLES)]


def data_style(i: int, n: int) -> dict:
    """Style of the recorded points of drone / cable `i` of `n`: `DATA`, the first
    drone's points largest and the last's smallest, so that points of drones that
    coincide each keep a visible rim."""
    return {**DATA, "ms": DATA["ms"] + 2.4 * (n - 1 - i) / max(n - 1, 1)}


def model_style(i: int) -> dict:
    """Style of the model line of drone / cable `i`: `MODEL` with `line_style(i)`."""
    return {**MODEL, "ls": line_style(i)}


def check_formats(formats) -> tuple[str, ...]:
    """Normalised tuple of formats; `ConfigError` for anything but png and pdf."""
    out = tuple(dict.fromkeys(f.strip().lower().lstrip(".") for f in formats if f.strip()))
    bad = [f for f in out if f not in FORMATS]
    if not out or bad:
        raise ConfigError(f"formats: expected a comma list of {list(FORMATS)}, got {','.join(formats)!r}",
                          field="format")
    return out


def stem_of(path: str) -> str:
    """`path` without a `.png` / `.pdf` suffix."""
    root, ext = os.path.splitext(os.fspath(path))
    return root if ext.lower() in (".png", ".pdf") else os.fspath(path)


def save(fig: Figure, path_stem: str, formats=FORMATS) -> list[str]:
    """Write `fig` as `path_stem.png` and/or `path_stem.pdf` (a `.png`/`.pdf` suffix on
    `path_stem` is dropped), each atomically (`udeslung.files.atomic_open`); creates the
    folder. Returns the paths written."""
    stem = stem_of(path_stem)
    folder = os.path.dirname(os.path.abspath(stem))
    os.makedirs(folder, exist_ok=True)
    written = []
    for fmt in check_formats(formats):
        path = f"{stem}.{fmt}"
        with atomic_open(path, "wb") as f:  # a killed run never leaves a partial figure
            fig.savefig(f, format=fmt, dpi=DPI)
        written.append(path)
    return written


POSITION_FLOOR_M = 0.1
"""The smallest y-range of a position panel, m: a component that hardly moves is drawn
flat over 10 cm, not autoscaled until its last bits look like motion."""
FORCE_FLOOR_N = 0.1
"""The smallest y-range of a force panel, N."""


def span_at_least(ax, floor: float) -> None:
    """Widen the y-range of `ax` (linear scale) to at least `floor` about its centre,
    with no offset label: a near-constant series reads as constant."""
    lo, hi = ax.get_ylim()
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi - lo >= floor:
        return
    mid = 0.5 * (lo + hi)
    ax.set_ylim(mid - 0.5 * floor, mid + 0.5 * floor)
    ax.ticklabel_format(axis="y", useOffset=False)


def finite_or_nan(x) -> np.ndarray:
    """`x` as a float array with every non-finite value replaced by NaN (a gap)."""
    x = np.array(x, dtype=float)
    x[~np.isfinite(x)] = np.nan
    return x


def positive_or_nan(x) -> np.ndarray:
    """`x` with non-positive and non-finite values replaced by NaN (for log axes)."""
    x = finite_or_nan(x)
    x[~(x > 0)] = np.nan
    return x


def windows(t, y):
    """`t` (T,) or (W, H) and `y` (T, …) or (W, H, …) as lists of per-window arrays, so
    that windowed predictions are drawn as separate line pieces."""
    t = np.asarray(t, dtype=float)
    y = finite_or_nan(y)
    if t.ndim == 1:
        return [t], [y]
    return list(t), list(y)


def legend(fig: Figure, n: int, what: str = "cable", *, data: str | None = "data",
           model: str | None = "model") -> None:
    """A compact figure legend below the axes (never over the data): one colour and line
    style per drone / cable (`what i`), then the styles of data (points) and model
    (lines, in each drone's line style)."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color=colour(i), lw=1.8, ls=line_style(i), label=f"{what} {i + 1}")
               for i in range(n)]
    if data:
        handles.append(Line2D([], [], color="k", label=data, **{**DATA, "ms": 4.0}))
    if model:
        handles.append(Line2D([], [], color="k", label=model, **MODEL))
    fig.legend(handles=handles, fontsize=7, ncol=min(len(handles), 6), loc="outside lower center")
