"""Studies built on the library: cable-mass sweeps of the truth simulator (`sweep`),
the gradient-check study of the paper's UDE (`gradcheck`) and the records of the
paper's study (`records`)."""

from .sweep import SweepResult as SweepResult
from .sweep import cable_mass_sweep as cable_mass_sweep
from .sweep import closed_loop_dataset as closed_loop_dataset
from .sweep import closed_loop_record as closed_loop_record

__all__ = ["SweepResult", "cable_mass_sweep", "closed_loop_dataset", "closed_loop_record"]
