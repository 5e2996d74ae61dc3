"""Checks of what a figure shows, by rendering it: every plotted series visible (not
fully covered by what is drawn over it) and every position or force axis spanning at
least its physical floor."""

import numpy as np

from udeslung.plots._style import DPI, FORCE_FLOOR_N, POSITION_FLOOR_M

MIN_PIXELS = 4
"""A series is visible where hiding it changes at least this many pixels."""

FLOORS = {"(m)": POSITION_FLOOR_M, "(N)": FORCE_FLOOR_N}
"""The smallest span of a linear axis whose label ends with the unit."""


def _has_data(artist) -> bool:
    """The artist draws something: a finite point, and for a line without markers two
    distinct ones (the path of a body at rest is a point, which no line shows)."""
    if hasattr(artist, "get_data_3d") or hasattr(artist, "get_xydata"):
        pts = (np.asarray(artist.get_data_3d(), dtype=float).T if hasattr(artist, "get_data_3d")
               else np.asarray(artist.get_xydata(), dtype=float).reshape(-1, 2))
        pts = pts[np.all(np.isfinite(pts), axis=-1)]
        if not len(pts):
            return False
        if str(artist.get_marker()).lower() in ("none", "", " "):
            return bool(np.any(np.ptp(pts, axis=0) > 0))
        return True
    offsets = getattr(artist, "_offsets3d", None)
    if offsets is not None:
        return bool(np.any(np.all(np.isfinite(np.asarray(offsets, dtype=float)), axis=0)))
    return True


def _name(k, ax, artist) -> str:
    label = artist.get_label()
    label = "" if label.startswith("_") else f" {label!r}"
    return f"axes {k} ({ax.get_ylabel() or ax.get_title()!r}): {type(artist).__name__}{label} " \
           f"colour {getattr(artist, 'get_color', lambda: '?')()}"


def hidden_series(fig, dpi: float = DPI) -> list[str]:
    """The series (lines, markers, scatter collections) of `fig` that no pixel shows,
    rendered at `dpi` without antialiasing (so that a series exactly under another one
    changes no pixel, where antialiased edges would blend). The layout is frozen after
    the first draw. Series without a finite point draw nothing and are not counted."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    canvas = FigureCanvasAgg(fig)
    fig.set_dpi(dpi)
    canvas.draw()  # the constrained layout, once
    fig.set_layout_engine("none")
    series = [(k, ax, a) for k, ax in enumerate(fig.axes) if ax.get_visible()
              for a in (*ax.lines, *ax.collections) if a.get_visible() and _has_data(a)]
    for _, _, a in series:
        a.set_antialiased(False)

    def render():
        canvas.draw()
        return np.asarray(canvas.buffer_rgba()).copy()

    base = render()
    hidden = []
    for k, ax, a in series:
        a.set_visible(False)
        changed = int(np.count_nonzero(np.any(render() != base, axis=-1)))
        a.set_visible(True)
        if changed < MIN_PIXELS:
            hidden.append(_name(k, ax, a) + f" (shows {changed} pixels)")
    return hidden


def narrow_axes(fig) -> list[str]:
    """Linear position (m) and force (N) axes spanning less than their floor (`FLOORS`);
    on 3-D axes x, y and z."""
    out = []
    for k, ax in enumerate(fig.axes):
        if not ax.get_visible() or (ax.name != "3d" and not ax.axison):
            continue
        axes = [("y", ax.get_ylabel(), ax.get_ylim(), ax.get_yscale())]
        if ax.name == "3d":
            axes += [("x", ax.get_xlabel(), ax.get_xlim(), "linear"),
                     ("z", ax.get_zlabel(), ax.get_zlim(), "linear")]
        for which, label, lim, scale in axes:
            floor = next((f for unit, f in FLOORS.items() if label.endswith(unit)), None)
            if floor is None or scale != "linear":
                continue
            span = abs(lim[1] - lim[0])
            if span < floor * (1 - 1e-9):
                out.append(f"axes {k}: {which} axis {label!r} spans {span:.3g}, "
                           f"less than its floor {floor:g}")
    return out
