"""Unitree Go1 locomotion tasks on MuJoCo terrains (paper Section 4 and Appendix B).

Public API:
- ``QuadrupedBatch(task, num_envs, difficulty, seed, ...)``: E robots stepped in lockstep (``batch.py``);
- ``make_quadruped(env_id, ...)`` / ``QuadrupedEnv`` / ``QuadrupedGymEnv``: single-robot envs (``env.py``),
  ids ``dpnet/Go1-{Flat,Slope,Stairs,Gap,Climb,Hurdle,TiltedRamp}-v0`` registered by ``register_envs()``;
- ``OBS_LAYOUT`` / ``OBS_SIZE`` / ``obs_layout()``: the observation vector (``observations.py``);
- ``terrain_level_reached``, ``evaluation_grid``, ``evaluate_tlr``: the TLR metric (``tlr.py``);
- ``build_terrain_map`` / ``make_tile``: the terrain generators (``terrain_map.py``, ``terrain_*.py``).

Importing this package registers the gymnasium ids and the ``dpnet/Go1-`` environment family (idempotent);
it sets no threads and starts no simulation.
"""

from __future__ import annotations

from .batch import QuadrupedBatch
from .config import QuadrupedConfig
from .env import ENV_IDS, QuadrupedEnv, QuadrupedGymEnv, make_quadruped
from .observations import OBS_LAYOUT, OBS_SIZE, obs_layout
from .registration import register_envs
from .robot import JOINT_NAMES, RobotConfig
from .terrain_map import PARKOUR_TERRAINS, TERRAINS, WALKING_TERRAINS, build_terrain_map, make_tile
from .tlr import TLRResult, evaluate_tlr, evaluation_grid, terrain_level_reached

__all__ = [
    "ENV_IDS", "JOINT_NAMES", "OBS_LAYOUT", "OBS_SIZE", "PARKOUR_TERRAINS", "TERRAINS", "WALKING_TERRAINS",
    "QuadrupedBatch", "QuadrupedConfig", "QuadrupedEnv", "QuadrupedGymEnv", "RobotConfig", "TLRResult",
    "build_terrain_map", "evaluate_tlr", "evaluation_grid", "make_quadruped", "make_tile", "obs_layout",
    "register_envs", "terrain_level_reached",
]

register_envs()
