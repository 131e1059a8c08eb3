"""Registration of the Go1 tasks with gymnasium and with the actors' environment-family hook."""

from __future__ import annotations

import gymnasium as gym

from .env import ENV_IDS, ENV_PREFIX

#: factory string for ``actors.envs.register_family`` (the same string in the static table is a no-op)
FAMILY_FACTORY: str = "actors.envs.quadruped:make_quadruped"


def register_envs() -> None:
    """Register every ``dpnet/Go1-*`` id with gymnasium and the ``dpnet/Go1-`` family; idempotent."""
    for env_id, terrain in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="actors.envs.quadruped.env:QuadrupedGymEnv",
                kwargs={"terrain": terrain},
                disable_env_checker=True,
            )
    from actors.envs import register_family  # the parent package; imported here to keep the order obvious

    register_family(ENV_PREFIX, FAMILY_FACTORY)
