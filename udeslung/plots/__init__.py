"""Figures (matplotlib; PNG and PDF): the presentation layer used by the CLI.

The library core never imports this package. Every `plot_*` function takes arrays or
plain data (shapes and units in its docstring) and a path stem: given one, it writes
`stem.png` / `stem.pdf` through `_style.save` and returns the paths written; without
one (`path=None`, the default) it writes nothing and returns the
`matplotlib.figure.Figure`, to show in a notebook or restyle (`save(fig, stem)` writes
it later). `run.plot_folder` regenerates every figure of a run folder (`udeslung plot
RUN_DIR`). Drones and cables are numbered 1 … n in every figure, as in the messages and
the import columns (`drone1_x`, docs/import.md): array index i is drone i + 1.
"""

from ._style import FORMATS as FORMATS
from ._style import save as save
from .flight import plot_tracking_errors as plot_tracking_errors
from .gradcheck import gradcheck_panels as gradcheck_panels
from .gradcheck import plot_fd_sweeps as plot_fd_sweeps
from .run import RunFolderError as RunFolderError
from .run import folder_kind as folder_kind
from .run import plot_folder as plot_folder
from .run import record_figure_data as record_figure_data
from .run import record_figures as record_figures
from .run import train_figures as train_figures
from .scene import plot_scene as plot_scene
from .tensions import plot_end_tensions as plot_end_tensions
from .tensions import plot_relative_motion as plot_relative_motion
from .tensions import plot_tension_vs_mass as plot_tension_vs_mass
from .training import plot_loss as plot_loss
from .trajectories import plot_baseline_errors as plot_baseline_errors
from .trajectories import plot_position_error as plot_position_error
from .trajectories import plot_trajectories as plot_trajectories

__all__ = ["FORMATS", "RunFolderError", "folder_kind", "gradcheck_panels", "plot_baseline_errors",
           "plot_end_tensions", "plot_fd_sweeps", "plot_folder", "plot_loss", "plot_position_error",
           "plot_relative_motion", "plot_scene", "plot_tension_vs_mass", "plot_tracking_errors",
           "plot_trajectories", "record_figure_data", "record_figures", "save", "train_figures"]
