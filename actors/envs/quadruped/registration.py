"""The Go1 task ids and their registration with gymnasium and with the actors' environment-family hook.

Cheap on purpose: this module imports only gymnasium's registry (no MuJoCo, nothing of the simulation),
because it runs wherever the ids must be known before any robot is built: on ``import
actors.envs.quadruped``, from the ``gymnasium.envs`` entry point ``dpnet`` in ``pyproject.toml`` (gymnasium
before 1.0 calls every such entry point on ``import gymnasium``; 1.x dropped that plugin loader, where
``gymnasium.make("actors.envs.quadruped:dpnet/Go1-Flat-v0")`` imports the package first), and from the
config loader's id check. The environment classes load on the first ``gymnasium.make``.
"""

from __future__ import annotations

# The submodule, not ``gymnasium``: an entry point may run while ``gymnasium/__init__`` is still
# importing, when only ``gymnasium.envs.registration`` is complete.
from gymnasium.envs.registration import register, registry

ENV_PREFIX: str = "dpnet/Go1-"
#: gymnasium id -> terrain name
ENV_IDS: dict[str, str] = {
    "dpnet/Go1-Flat-v0": "flat", "dpnet/Go1-Slope-v0": "slope", "dpnet/Go1-Stairs-v0": "stairs",
    "dpnet/Go1-Gap-v0": "gap", "dpnet/Go1-Climb-v0": "climb", "dpnet/Go1-Hurdle-v0": "hurdle",
    "dpnet/Go1-TiltedRamp-v0": "tilted_ramp",
}
#: the observation presets a Go1 task takes (``make_quadruped``; the config loader checks ``env.observation``
#: against them without importing the simulation)
OBSERVATION_PRESETS: tuple[str, ...] = ("proprio-scandots",)
#: the gymnasium entry point of every id (imported by ``gymnasium.make``, not here)
GYM_ENTRY_POINT: str = "actors.envs.quadruped.env:QuadrupedGymEnv"
#: factory string for ``actors.envs.register_family`` (the same string in the static table is a no-op)
FAMILY_FACTORY: str = "actors.envs.quadruped:make_quadruped"


def register_envs() -> None:
    """Register every ``dpnet/Go1-*`` id with gymnasium and the ``dpnet/Go1-`` family; idempotent.

    Also the ``gymnasium.envs`` entry point: gymnasium's plugin loader calls it with no arguments.
    """
    for env_id, terrain in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=GYM_ENTRY_POINT, kwargs={"terrain": terrain}, disable_env_checker=True)
    from actors.envs import register_family  # the parent package; imported here to keep the order obvious

    register_family(ENV_PREFIX, FAMILY_FACTORY)
