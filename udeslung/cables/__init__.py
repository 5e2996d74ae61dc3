"""Cable models: each returns the cable forces on drones and load (world frame)."""

from ._base import AbstractCableModel as AbstractCableModel
from ._base import CableForces as CableForces
from .catenary import solve_catenary as solve_catenary
from .chain import RigidChainCable as RigidChainCable
from .elastic import ElasticCable as ElasticCable
from .lumped import LumpedCable as LumpedCable
from .lumped import LumpedCableState as LumpedCableState
from .rigid import RigidCable as RigidCable
from .rigid import rigid_tension_formula as rigid_tension_formula

__all__ = ["AbstractCableModel", "CableForces", "ElasticCable", "LumpedCable", "LumpedCableState",
           "RigidCable", "RigidChainCable", "rigid_tension_formula", "solve_catenary"]
