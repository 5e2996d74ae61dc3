"""Cable models: each returns the cable forces on drones and load (world frame)."""

from ._base import AbstractCableModel as AbstractCableModel
from ._base import CableForces as CableForces
from .chain import RigidChainCable as RigidChainCable
from .chain import hanging_chains as hanging_chains
from .chain import pretensioned_start as pretensioned_start
from .elastic import ElasticCable as ElasticCable
from .elastic import prestretched_start as prestretched_start
from .lumped import LumpedCable as LumpedCable
from .lumped import LumpedCableState as LumpedCableState
from .lumped import lumped_hover as lumped_hover
from .rigid import RigidCable as RigidCable
from .rigid import rigid_tension_formula as rigid_tension_formula
