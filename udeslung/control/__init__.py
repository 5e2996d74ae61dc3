"""References and control: load trajectories (`trajectories`), the differential-flatness
map from a load trajectory to drone references, inputs and tensions (`flatness`), the
same through cables with mass (`chain_flatness`), the geometric controller that flies
the drones along them (`geometric`), and flights in a truth simulator (`flight`)."""

from . import chain_flatness as chain_flatness
from . import flatness as flatness
from . import flight as flight
from . import trajectories as trajectories
from .chain_flatness import ChainFlatnessMap as ChainFlatnessMap
from .chain_flatness import ChainSample as ChainSample
from .flatness import DroneReference as DroneReference
from .flatness import FlatnessMap as FlatnessMap
from .flatness import FlatSample as FlatSample
from .flatness import generate_dataset as generate_dataset
from .flight import FlyConfig as FlyConfig
from .flight import fly as fly
from .geometric import ControllerGains as ControllerGains
from .geometric import GeometricController as GeometricController
from .geometric import SampledReference as SampledReference

__all__ = ["ChainFlatnessMap", "ChainSample", "ControllerGains", "DroneReference", "FlatSample",
           "FlatnessMap", "FlyConfig", "GeometricController", "SampledReference", "chain_flatness",
           "flatness", "flight", "fly", "generate_dataset", "trajectories"]
