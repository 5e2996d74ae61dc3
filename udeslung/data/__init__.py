"""Data: the dataset format, one record per `.npz` (`dataset`), and the importers of
outside records, CSV, HDF5 and NumPy logs of other simulators and flights (`importing`)."""

from . import importing as importing
from .dataset import Dataset as Dataset
from .dataset import DatasetError as DatasetError
from .dataset import dataset_from_solution as dataset_from_solution
from .dataset import initial_state as initial_state
from .dataset import load_dataset as load_dataset
from .dataset import make_meta as make_meta
from .dataset import save_dataset as save_dataset
from .importing import ImportOptions as ImportOptions
from .importing import import_record as import_record
from .importing import load_params_file as load_params_file

__all__ = ["Dataset", "DatasetError", "ImportOptions", "dataset_from_solution", "import_record", "importing",
           "initial_state", "load_dataset", "load_params_file", "make_meta", "save_dataset"]
