"""The gradient-check figure: finite-difference error versus step.

Takes the JSON-ready dicts of `udeslung.gradcheck.check_gradients` (the report
`udeslung gradcheck` writes); no computation here.
"""

import math

from matplotlib.figure import Figure

from ._style import FORMATS, new_figure, save

__all__ = ["gradcheck_panels", "plot_fd_sweeps"]

_STYLE = {"forward": ("o", "tab:blue"), "central": ("s", "tab:orange"), "five_point": ("^", "tab:green")}
_SCHEME_NAME = {"forward": "forward differences (1st order)", "central": "central differences (2nd order)",
                "five_point": "five-point differences (4th order)"}
_DTYPE_LINE = {"float64": "-", "float32": "--"}
_DTYPE_FILL = {"float64": None, "float32": "none"}  # float32: hollow markers on dashed lines
# float32 wide and large under float64: where the two agree (truncation-dominated
# steps) the float32 rim shows around the float64 curve
_DTYPE_SIZE = {"float64": {"ms": 3.5, "lw": 1.0, "zorder": 3}, "float32": {"ms": 7.5, "lw": 2.2, "zorder": 2}}


def gradcheck_panels(report: dict) -> list[tuple[str, dict, list[dict]]]:
    """The `(title, fd_sweep, ad_rows)` panels of a gradcheck report (`report.json`):
    one per point and solver case that has a finite-difference sweep."""
    panels = []
    for pname, pt in report.get("points", {}).items():
        for cname, rep in pt.get("cases", {}).items():
            if rep.get("fd_sweep"):
                panels.append((f"{pname} parameters, {cname} solve", rep["fd_sweep"], rep.get("methods", [])))
    return panels


def plot_fd_sweeps(panels: list[tuple[str, dict, list[dict]]], path: str | None = None,
                   formats=FORMATS) -> list[str] | Figure:
    """One panel per `(title, fd_sweep, ad_rows)`: relative L2 error of each FD
    scheme against the reference versus the step h (log–log, dimensionless h in the
    flattened parameter space), float64 solid with filled markers and float32 dashed
    with hollow ones, the best step of each curve circled; automatic differentiation
    (reverse and forward mode, float64) as grey horizontal lines. `fd_sweep` is
    `report["fd_sweep"]`, `ad_rows` the report's method rows. With `path`, writes it
    as PNG and PDF (a `.png` suffix on `path` is dropped) and returns the paths; without,
    returns the `Figure`."""
    n = max(1, len(panels))
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = new_figure(5.2 * cols, 4.0 * rows + 0.6)
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, (title, sweep, ad_rows) in zip(axes.flat, panels, strict=False):
        for dname, by in sweep.items():
            for scheme, s in by.items():
                pts = [(h, e) for h, e in zip(s["steps"], s["rel_l2"], strict=True)
                       if e is not None and e > 0]
                if not pts:
                    continue
                marker, color = _STYLE.get(scheme, ("x", "k"))
                ax.loglog(*zip(*pts, strict=True), _DTYPE_LINE.get(dname, ":"), marker=marker,
                          mfc=_DTYPE_FILL.get(dname), color=color, **_DTYPE_SIZE.get(dname, {}),
                          label=f"{_SCHEME_NAME.get(scheme, scheme)}, {dname}")
                if s.get("best_step") is not None:
                    ax.loglog([s["best_step"]], [s["best_rel_l2"]], "o", ms=13, mfc="none", color=color,
                              zorder=4)
        for r in ad_rows:
            if r["kind"] in ("reverse", "forward") and r["dtype"] == "float64" and r["rel_l2"]:
                ax.axhline(max(r["rel_l2"], 1e-17), lw=0.8, ls=":", color="gray")
                ax.annotate(f"{r['name']} ({r['kind']}-mode AD, float64) {r['rel_l2']:.1e}",
                            (0.98, max(r["rel_l2"], 1e-17)),
                            xycoords=("axes fraction", "data"), fontsize=6, color="gray", va="bottom",
                            ha="right")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("finite-difference step h (absolute, per network parameter)")
        ax.set_ylabel("relative L2 error vs reference")
        ax.grid(True, which="both", alpha=0.3)
        ax.invert_xaxis()
    for ax in list(axes.flat)[len(panels):]:
        ax.axis("off")
    handles, labels = axes.flat[0].get_legend_handles_labels()
    if handles:
        from matplotlib.lines import Line2D

        handles.append(Line2D([], [], ls="none", marker="o", ms=9, mfc="none", color="k"))
        labels.append("the best step of each curve")
        fig.legend(handles, labels, loc="outside lower center", ncol=min(len(handles), 2 * cols), fontsize=8)
    return fig if path is None else save(fig, path, formats)
