"""Other physics engines for the same system, as optional extras.

- `mujoco_scene`: the slung-load system as a MuJoCo scene (cables as chains of rigid
  links on ball joints), flown by udeslung's geometric controller and recorded in
  udeslung's dataset format (`docs/engines.md`). Needs `pip install 'udeslung[mujoco]'`;
  `mujoco` is imported only when a scene is built.
"""

from .mujoco_scene import agreement as agreement
from .mujoco_scene import build_scene as build_scene
from .mujoco_scene import closed_loop_reference as closed_loop_reference
from .mujoco_scene import mujoco_record as mujoco_record
from .mujoco_scene import start_state as start_state
from .mujoco_scene import udeslung_counterpart as udeslung_counterpart

__all__ = ["agreement", "build_scene", "closed_loop_reference", "mujoco_record", "start_state",
           "udeslung_counterpart"]
