"""udeslung: universal differential equations for cable tensions in multi-quadrotor
slung-load systems.

Importing udeslung enables JAX float64 (`jax_enable_x64`): the physics, the flatness
map and the gradient checks need double precision. Arrays are float64 unless a
function says otherwise.

On jaxlib 0.10 it also selects two XLA:CPU settings (`udeslung._xla`;
`UDESLUNG_XLA_DEFAULTS=off` keeps XLA's defaults): the elemental kernel emitter, which
compiles udeslung's programs in about three quarters of the time, and loops over one
trajectory compiled as one kernel each, which runs the solves and their reverse passes
2–3× faster (large batches under `vmap` somewhat slower). Import udeslung before JAX
starts its backend.
"""

from ._xla import apply_xla_defaults as _apply_xla_defaults

_apply_xla_defaults()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

from . import gradcheck as gradcheck  # noqa: E402
from . import ude as ude  # noqa: E402
from .cables import AbstractCableModel as AbstractCableModel  # noqa: E402
from .cables import CableForces as CableForces  # noqa: E402
from .cables import ElasticCable as ElasticCable  # noqa: E402
from .cables import LumpedCable as LumpedCable  # noqa: E402
from .cables import LumpedCableState as LumpedCableState  # noqa: E402
from .cables import RigidCable as RigidCable  # noqa: E402
from .cables import RigidChainCable as RigidChainCable  # noqa: E402
from .cables import rigid_tension_formula as rigid_tension_formula  # noqa: E402
from .cables.catenary import solve_catenary as solve_catenary  # noqa: E402
from .control import flatness as flatness  # noqa: E402
from .control import trajectories as trajectories  # noqa: E402
from .control.flatness import DroneReference as DroneReference  # noqa: E402
from .control.flatness import FlatnessMap as FlatnessMap  # noqa: E402
from .control.flatness import FlatSample as FlatSample  # noqa: E402
from .control.flatness import generate_dataset as generate_dataset  # noqa: E402
from .control.geometric import ControllerGains as ControllerGains  # noqa: E402
from .control.geometric import GeometricController as GeometricController  # noqa: E402
from .control.geometric import SampledReference as SampledReference  # noqa: E402
from .data import importing as importing  # noqa: E402
from .data.importing import ImportOptions as ImportOptions  # noqa: E402
from .data.importing import import_record as import_record  # noqa: E402
from .data.importing import load_params_file as load_params_file  # noqa: E402
from .dynamics import SlungLoadSystem as SlungLoadSystem  # noqa: E402
from .dynamics import evaluate as evaluate  # noqa: E402
from .dynamics import external_wrenches as external_wrenches  # noqa: E402
from .dynamics import gravity_energy as gravity_energy  # noqa: E402
from .dynamics import kinetic_energy as kinetic_energy  # noqa: E402
from .dynamics import momenta as momenta  # noqa: E402
from .dynamics import vector_field as vector_field  # noqa: E402
from .scenarios import hover as hover  # noqa: E402
from .scenarios import hover_tensions as hover_tensions  # noqa: E402
from .scenarios import lumped_hover as lumped_hover  # noqa: E402
from .solve.simulate import Solution as Solution  # noqa: E402
from .solve.simulate import SolverError as SolverError  # noqa: E402
from .solve.simulate import simulate as simulate  # noqa: E402
from .solve.simulate import simulate_fixed as simulate_fixed  # noqa: E402
from .solve.solvers import RK4 as RK4  # noqa: E402
from .solve.solvers import SolverConfig as SolverConfig  # noqa: E402
from .solve.solvers import StepGrid as StepGrid  # noqa: E402
from .solve.solvers import fixed_step_checkpoints as fixed_step_checkpoints  # noqa: E402
from .solve.solvers import flat_term as flat_term  # noqa: E402
from .solve.solvers import rk4_step as rk4_step  # noqa: E402
from .system import presets as presets  # noqa: E402
from .system import rotations as rotations  # noqa: E402
from .system.inputs import AbstractInputs as AbstractInputs  # noqa: E402
from .system.inputs import ConstantInputs as ConstantInputs  # noqa: E402
from .system.inputs import FunctionInputs as FunctionInputs  # noqa: E402
from .system.inputs import SampledInputs as SampledInputs  # noqa: E402
from .system.kinematics import Accelerations as Accelerations  # noqa: E402
from .system.kinematics import Wrenches as Wrenches  # noqa: E402
from .system.kinematics import attachment_points as attachment_points  # noqa: E402
from .system.params import SystemParams as SystemParams  # noqa: E402
from .system.params import wrench_map as wrench_map  # noqa: E402
from .system.presets import get_preset as get_preset  # noqa: E402
from .system.state import BodyState as BodyState  # noqa: E402
from .system.state import SystemState as SystemState  # noqa: E402

__version__ = "0.1.0"
