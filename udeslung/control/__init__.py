"""References and control: load trajectories (`trajectories`), the differential-flatness
map from a load trajectory to drone references, inputs and tensions (`flatness`), and
the geometric controller that flies the drones along them (`geometric`)."""

from . import flatness as flatness
from . import trajectories as trajectories
from .flatness import DroneReference as DroneReference
from .flatness import FlatnessMap as FlatnessMap
from .flatness import FlatSample as FlatSample
from .flatness import generate_dataset as generate_dataset
from .geometric import ControllerGains as ControllerGains
from .geometric import GeometricController as GeometricController
from .geometric import SampledReference as SampledReference

__all__ = ["ControllerGains", "DroneReference", "FlatSample", "FlatnessMap", "GeometricController",
           "SampledReference", "flatness", "generate_dataset", "trajectories"]
