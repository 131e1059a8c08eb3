"""The Go1 ids reach gymnasium through the installed ``gymnasium.envs`` entry point, cheaply and idempotently."""
from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import gymnasium as gym
import pytest

from actors.envs.quadruped import registration

# Gymnasium before 1.0 runs every "gymnasium.envs" entry point on `import gymnasium`, under the entry
# point's name as the id namespace; 1.x dropped that loader, so there the script runs the same steps.
# Either way no module of ours is imported before the entry point, and MuJoCo not before `make`.
# argv: the id for gymnasium.make, and "entry-point" (load it) or "module" (a "module:id" needs none).
MAKE_AND_STEP = r"""
import json, sys
import gymnasium
from gymnasium.envs import registration as reg
if sys.argv[2] == "entry-point" and not hasattr(reg, "load_plugin_envs"):
    assert not any(m == "actors" or m.startswith("actors.") for m in sys.modules)
    (ep,) = [e for e in __import__("importlib.metadata").metadata.entry_points(group="gymnasium.envs")
             if e.name == "dpnet"]
    with reg.namespace(ep.name):
        ep.load()()
assert "mujoco" not in sys.modules, "registration imported MuJoCo"
env = gymnasium.make(sys.argv[1])
obs, info = env.reset(seed=0)
obs2, reward, terminated, truncated, info = env.step(env.action_space.sample() * 0.0)
print(json.dumps({"obs": list(obs.shape), "inside": bool(env.observation_space.contains(obs2)),
                  "reward": float(reward), "done": bool(terminated or truncated)}))
env.close()
"""


def _installed_entry_point() -> metadata.EntryPoint:
    try:
        dist = metadata.distribution("dpnet")
    except metadata.PackageNotFoundError:
        pytest.skip("the dpnet distribution is not installed (pip install -e .)")
    eps = [e for e in dist.entry_points if e.group == "gymnasium.envs"]
    assert eps, "installed dpnet metadata lacks the gymnasium.envs entry point: rerun pip install -e ."
    return eps[0]


def _run(script: str, *args: str, cwd: Path) -> dict:
    proc = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, timeout=120,
                          cwd=cwd, check=False)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_entry_point_names_the_namespace_and_the_registration_function() -> None:
    ep = _installed_entry_point()
    assert ep.name == "dpnet" and ep.value == "actors.envs.quadruped.registration:register_envs"
    assert all(env_id.startswith(f"{ep.name}/") for env_id in registration.ENV_IDS)


def test_fresh_gymnasium_makes_and_steps_go1_from_the_entry_point(tmp_path: Path) -> None:
    _installed_entry_point()
    out = _run(MAKE_AND_STEP, "dpnet/Go1-Flat-v0", "entry-point", cwd=tmp_path)  # outside the checkout: the install's path
    assert out["obs"] == [921] and out["inside"] and out["reward"] == out["reward"] and not out["done"]


def test_gymnasium_module_prefix_form_needs_no_entry_point(tmp_path: Path) -> None:
    """gymnasium 1.x's own form, ``module:id``, imports the package (which registers) first."""
    out = _run(MAKE_AND_STEP, "actors.envs.quadruped:dpnet/Go1-Slope-v0", "module", cwd=tmp_path)
    assert out["obs"] == [921] and out["inside"]


def test_register_envs_is_idempotent() -> None:
    before = {env_id: gym.spec(env_id) for env_id in registration.ENV_IDS}
    registration.register_envs()
    registration.register_envs()
    assert {env_id: gym.spec(env_id) for env_id in registration.ENV_IDS} == before
    assert before["dpnet/Go1-Gap-v0"].kwargs == {"terrain": "gap"}
    assert before["dpnet/Go1-Gap-v0"].entry_point == registration.GYM_ENTRY_POINT


def test_package_names_load_lazily() -> None:
    from actors.envs import quadruped

    assert set(quadruped.__all__) == {"ENV_IDS", "register_envs", *quadruped._LAZY}
    for name in quadruped.__all__:
        assert getattr(quadruped, name) is not None, name
