"""udeslung: universal differential equations for the cable tensions of multi-quadrotor
slung-load systems, in JAX (equinox, diffrax, optax).

Importing udeslung enables JAX's float64 (`jax_enable_x64`): the physics, the flatness
map and the gradient checks need double precision, so arrays are float64 unless a
function says otherwise. It changes nothing else. `udeslung.configure()` (first thing
in a script or notebook; the `udeslung` command calls it) also selects the XLA:CPU
settings udeslung's programs run fastest with (`udeslung._setup`).

The layers, from the ground up (`docs/architecture.md`):

- `udeslung.system`: frames and rotations, states, parameters and presets, the
  attachment kinematics, the drones' inputs.
- `udeslung.cables`: the cable models behind one protocol (`AbstractCableModel`).
- `udeslung.dynamics`: the vector field of bodies and cables (`SlungLoadSystem`).
- `udeslung.scenarios`: exact equilibria and consistent starting states.
- `udeslung.solve`: solvers, the one integration kernel (`integrate`), `simulate`.
- `udeslung.control`: load trajectories, the flatness map, the geometric controller.
- `udeslung.data`: the dataset format and the importers of outside records.
- `udeslung.ude`: the learned tension networks, their losses, training, evaluation.
- `udeslung.gradcheck`: a generic gradient checker (reverse, forward, finite differences).
- `udeslung.studies`: cable-mass sweeps, the gradient-check study, the study's records.
- `udeslung.distributed`: a study's members over devices and processes (JAX's mesh
  and distributed runtime).

Every name below is also importable from its layer.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from . import cables as cables  # noqa: E402
from . import control as control  # noqa: E402
from . import data as data  # noqa: E402
from . import distributed as distributed  # noqa: E402
from . import gradcheck as gradcheck  # noqa: E402
from . import scenarios as scenarios  # noqa: E402
from . import solve as solve  # noqa: E402
from . import studies as studies  # noqa: E402
from . import system as system  # noqa: E402
from . import ude as ude  # noqa: E402
from ._setup import configure as configure  # noqa: E402
from .cables import AbstractCableModel as AbstractCableModel  # noqa: E402
from .cables import CableForces as CableForces  # noqa: E402
from .cables import ElasticCable as ElasticCable  # noqa: E402
from .cables import LumpedCable as LumpedCable  # noqa: E402
from .cables import LumpedCableState as LumpedCableState  # noqa: E402
from .cables import RigidCable as RigidCable  # noqa: E402
from .cables import RigidChainCable as RigidChainCable  # noqa: E402
from .cables import rigid_tension_formula as rigid_tension_formula  # noqa: E402
from .cables import solve_catenary as solve_catenary  # noqa: E402
from .control import ControllerGains as ControllerGains  # noqa: E402
from .control import DroneReference as DroneReference  # noqa: E402
from .control import FlatnessMap as FlatnessMap  # noqa: E402
from .control import FlatSample as FlatSample  # noqa: E402
from .control import GeometricController as GeometricController  # noqa: E402
from .control import SampledReference as SampledReference  # noqa: E402
from .control import flatness as flatness  # noqa: E402
from .control import generate_dataset as generate_dataset  # noqa: E402
from .control import trajectories as trajectories  # noqa: E402
from .data import Dataset as Dataset  # noqa: E402
from .data import DatasetError as DatasetError  # noqa: E402
from .data import ImportOptions as ImportOptions  # noqa: E402
from .data import dataset_from_solution as dataset_from_solution  # noqa: E402
from .data import import_record as import_record  # noqa: E402
from .data import importing as importing  # noqa: E402
from .data import initial_state as initial_state  # noqa: E402
from .data import load_dataset as load_dataset  # noqa: E402
from .data import load_params_file as load_params_file  # noqa: E402
from .data import make_meta as make_meta  # noqa: E402
from .data import save_dataset as save_dataset  # noqa: E402
from .dynamics import SlungLoadSystem as SlungLoadSystem  # noqa: E402
from .dynamics import external_wrenches as external_wrenches  # noqa: E402
from .dynamics import forces_and_accelerations as forces_and_accelerations  # noqa: E402
from .dynamics import gravity_energy as gravity_energy  # noqa: E402
from .dynamics import kinetic_energy as kinetic_energy  # noqa: E402
from .dynamics import momenta as momenta  # noqa: E402
from .dynamics import total_energy as total_energy  # noqa: E402
from .dynamics import vector_field as vector_field  # noqa: E402
from .errors import ClusterError as ClusterError  # noqa: E402
from .errors import ConfigError as ConfigError  # noqa: E402
from .errors import DataError as DataError  # noqa: E402
from .errors import DataWarning as DataWarning  # noqa: E402
from .errors import SolverError as SolverError  # noqa: E402
from .errors import UdeslungError as UdeslungError  # noqa: E402
from .scenarios import hanging_chains as hanging_chains  # noqa: E402
from .scenarios import hover as hover  # noqa: E402
from .scenarios import hover_tensions as hover_tensions  # noqa: E402
from .scenarios import lumped_hover as lumped_hover  # noqa: E402
from .scenarios import prestretched_start as prestretched_start  # noqa: E402
from .scenarios import pretensioned_start as pretensioned_start  # noqa: E402
from .solve import RK4 as RK4  # noqa: E402
from .solve import Integration as Integration  # noqa: E402
from .solve import Solution as Solution  # noqa: E402
from .solve import SolverConfig as SolverConfig  # noqa: E402
from .solve import integrate as integrate  # noqa: E402
from .solve import simulate as simulate  # noqa: E402
from .solve import simulate_batch as simulate_batch  # noqa: E402
from .system import AbstractInputs as AbstractInputs  # noqa: E402
from .system import Accelerations as Accelerations  # noqa: E402
from .system import BodyState as BodyState  # noqa: E402
from .system import ConstantInputs as ConstantInputs  # noqa: E402
from .system import FunctionInputs as FunctionInputs  # noqa: E402
from .system import SampledInputs as SampledInputs  # noqa: E402
from .system import SystemParams as SystemParams  # noqa: E402
from .system import SystemState as SystemState  # noqa: E402
from .system import Wrenches as Wrenches  # noqa: E402
from .system import attachment_points as attachment_points  # noqa: E402
from .system import get_preset as get_preset  # noqa: E402
from .system import presets as presets  # noqa: E402
from .system import rotations as rotations  # noqa: E402
from .system import wrench_map as wrench_map  # noqa: E402

__version__ = "0.1.0"

__all__ = sorted(name for name in dir() if not name.startswith("_"))
