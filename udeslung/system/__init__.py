"""The rigid bodies: frames and rotations (`rotations`), the state (`state`), the
physical parameters and their presets (`params`, `presets`), the attachment kinematics
and the bodies' accelerations under given wrenches (`kinematics`), and the drones'
inputs (`inputs`). Frames: world (z up), each body's own; SI units throughout
(`docs/theory.md`)."""

from . import presets as presets
from . import rotations as rotations
from .inputs import AbstractInputs as AbstractInputs
from .inputs import ConstantInputs as ConstantInputs
from .inputs import FunctionInputs as FunctionInputs
from .inputs import SampledInputs as SampledInputs
from .kinematics import Accelerations as Accelerations
from .kinematics import Wrenches as Wrenches
from .kinematics import attachment_points as attachment_points
from .params import SystemParams as SystemParams
from .params import wrench_map as wrench_map
from .presets import get_preset as get_preset
from .state import BodyState as BodyState
from .state import SystemState as SystemState

__all__ = ["AbstractInputs", "Accelerations", "BodyState", "ConstantInputs", "FunctionInputs",
           "SampledInputs", "SystemParams", "SystemState", "Wrenches", "attachment_points", "get_preset",
           "presets", "rotations", "wrench_map"]
