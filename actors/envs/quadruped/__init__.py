"""Unitree Go1 locomotion tasks on MuJoCo terrains (paper Section 4 and Appendix B).

Public API:
- ``QuadrupedBatch(task, num_envs, difficulty, seed, ...)``: E robots stepped in lockstep (``batch.py``);
- ``make_quadruped(env_id, ...)`` / ``QuadrupedEnv`` / ``QuadrupedGymEnv``: single-robot envs (``env.py``),
  ids ``dpnet/Go1-{Flat,Slope,Stairs,Gap,Climb,Hurdle,TiltedRamp}-v0`` registered by ``register_envs()``;
- ``OBS_LAYOUT`` / ``OBS_SIZE`` / ``obs_layout()``: the observation vector (``observations.py``);
- ``terrain_level_reached``, ``evaluation_grid``, ``evaluate_tlr``: the TLR metric (``tlr.py``);
- ``build_terrain_map`` / ``make_tile``: the terrain generators (``terrain_map.py``, ``terrain_*.py``).

Importing this package registers the gymnasium ids and the ``dpnet/Go1-`` environment family (idempotent);
it sets no threads, starts no simulation and does not import MuJoCo: the names above load from their
modules on first use, so the registration (also a ``gymnasium.envs`` entry point) stays cheap.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from .registration import ENV_IDS, register_envs

if TYPE_CHECKING:
    from .batch import QuadrupedBatch
    from .config import QuadrupedConfig
    from .env import QuadrupedEnv, QuadrupedGymEnv, make_quadruped
    from .observations import OBS_LAYOUT, OBS_SIZE, obs_layout
    from .robot import JOINT_NAMES, RobotConfig
    from .terrain_map import PARKOUR_TERRAINS, TERRAINS, WALKING_TERRAINS, build_terrain_map, make_tile
    from .tlr import TLRResult, evaluate_tlr, evaluation_grid, terrain_level_reached

#: public name -> the submodule that defines it (imported on first access, PEP 562)
_LAZY: dict[str, str] = {
    "QuadrupedBatch": "batch", "QuadrupedConfig": "config",
    **dict.fromkeys(("QuadrupedEnv", "QuadrupedGymEnv", "make_quadruped"), "env"),
    **dict.fromkeys(("OBS_LAYOUT", "OBS_SIZE", "obs_layout"), "observations"),
    **dict.fromkeys(("JOINT_NAMES", "RobotConfig"), "robot"),
    **dict.fromkeys(("PARKOUR_TERRAINS", "TERRAINS", "WALKING_TERRAINS", "build_terrain_map", "make_tile"),
                    "terrain_map"),
    **dict.fromkeys(("TLRResult", "evaluate_tlr", "evaluation_grid", "terrain_level_reached"), "tlr"),
}

__all__ = [
    "ENV_IDS", "JOINT_NAMES", "OBS_LAYOUT", "OBS_SIZE", "PARKOUR_TERRAINS", "TERRAINS", "WALKING_TERRAINS",
    "QuadrupedBatch", "QuadrupedConfig", "QuadrupedEnv", "QuadrupedGymEnv", "RobotConfig", "TLRResult",
    "build_terrain_map", "evaluate_tlr", "evaluation_grid", "make_quadruped", "make_tile", "obs_layout",
    "register_envs", "terrain_level_reached",
]


def __getattr__(name: str) -> Any:
    """Load a public name from its submodule on first access (keeps ``import`` free of MuJoCo)."""
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The module's names, the lazy ones included."""
    return sorted(set(globals()) | set(_LAZY))


register_envs()
