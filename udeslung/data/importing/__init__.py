"""Import external records (other simulators, motion-capture flights) into the dataset
format (`udeslung.data.dataset`). See `docs/import.md`.

Pipeline: read the sources into arrays on their own timestamps (SI units), check them
(finite, strictly increasing timestamps, unit quaternions, shapes for n drones),
convert frames (ENU/NED world, FLU/FRD body, world→body angular velocity), derive
missing velocities on request, resample onto one time base (not-a-knot cubic spline
or linear for vectors, SLERP for quaternions), and validate the resulting `Dataset`.
"""

import os

from ...errors import ConfigError
from ...system.params import SystemParams
from ..dataset import Dataset
from ._assemble import Channel as Channel
from ._assemble import assemble as assemble
from ._conventions import UNITS as UNITS
from ._conventions import convert_frames as convert_frames
from ._csv import column_names as column_names
from ._csv import read_csv as read_csv
from ._mapped import MappingEntry as MappingEntry
from ._mapped import parse_mapping as parse_mapping
from ._mapped import read_mapped as read_mapped
from ._options import ImportOptions as ImportOptions
from ._options import load_params_file as load_params_file
from ._options import params_from_config as params_from_config
from ._signal import omega_from_quats as omega_from_quats
from ._signal import resample_cubic as resample_cubic
from ._signal import resample_linear as resample_linear
from ._signal import slerp as slerp
from ._signal import smooth_derivative as smooth_derivative

__all__ = ["Channel", "FORMATS", "ImportOptions", "MappingEntry", "UNITS", "assemble", "column_names",
           "convert_frames", "import_record", "load_params_file", "omega_from_quats", "params_from_config",
           "parse_mapping", "read_csv", "read_mapped", "resample_cubic", "resample_linear", "slerp",
           "smooth_derivative"]

FORMATS = ("csv", "npz", "hdf5")


def import_record(fmt: str, sources, params: SystemParams | str | os.PathLike,
                  options: ImportOptions = ImportOptions(), mapping=None) -> Dataset:
    """Convert external record files into one validated `Dataset`.

    **Arguments:**

    - `fmt`: "csv" (the column layout of `docs/import.md`), "npz" or "hdf5" (with
      `mapping`).
    - `sources`: one path or a list of paths. Their arrays may have different
      timestamps; they are resampled onto one time base (`options.dt`, or the first
      source's timestamps), over the span they all cover.
    - `params`: `SystemParams`, or a `.json`/`.toml` params file (`load_params_file`).
    - `options`: `ImportOptions` (frames, interpolation, differentiator).
    - `mapping`: npz/hdf5 only: a dict or a `.toml`/`.json` mapping file (source key →
      dataset array, with units, quaternion order and angular-velocity frame).

    Raises `DatasetError` (a ValueError) naming the file, array or column and the
    allowed values for bad input.
    """
    if fmt not in FORMATS:
        raise ConfigError(f"import: unknown format {fmt!r}; allowed {list(FORMATS)}")
    if not isinstance(options, ImportOptions):
        raise TypeError(f"options must be an ImportOptions, got {type(options).__name__}")
    if isinstance(sources, str | os.PathLike):
        sources = [sources]
    paths = [os.fspath(s) for s in sources]
    if not paths:
        raise ConfigError("import: no source files given")
    if not isinstance(params, SystemParams):
        params = load_params_file(params)
    if fmt == "csv":
        if mapping is not None:
            raise ConfigError("import: a mapping applies to npz and hdf5 sources; the CSV layout is fixed")
        channels = [c for p in paths for c in read_csv(p, params.n, options.ignore_unknown,
                                                       options.omega_frame)]
    else:
        if mapping is None:
            raise ConfigError(f"import: format {fmt} needs a key mapping ('mapping': the source keys of the "
                              "dataset's arrays, a TOML or JSON file)", field="mapping")
        channels = read_mapped(paths, mapping, fmt, options.quat_order, options.omega_frame)
    settings = {"format": fmt, "sources": [os.path.basename(p) for p in paths]}
    if mapping is not None and not isinstance(mapping, dict):
        settings["mapping"] = os.path.basename(os.fspath(mapping))
    return assemble(channels, params, options, settings, source=", ".join(paths))
