"""`dpnet run`'s supervisor validates a config without the heavy stacks (issue 16: start-up): for a MiniHack
config it imports neither torch, NLE/MiniHack nor the Go1/MuJoCo stack before it starts the learner and the
actors, for a Go1 config not MiniHack/NLE; the ids it accepts without importing a family are registered
ones, a MiniHack id outside them still goes through the full check, and the actors are told to preload the
config's families and to wait for the learner's endpoints file."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from curricula.loader import check_tasks, known_without_import, parse_config

pytestmark = pytest.mark.timeout(300)

REPO = Path(__file__).resolve().parents[2]
HEAVY = ("torch", "mujoco", "nle", "minihack")
# Supervisor.run replaced by a probe: the modules the supervisor process holds when it would start the
# children, and the actors' command lines
PROBE = """
import json, sys
import deploy.supervisor as s
def probe(self):
    print(json.dumps({"modules": sorted(sys.modules), "actor": self.actors[0].argv if self.actors else []}))
    return 0
s.Supervisor.run = probe
from deploy.cli import main
sys.exit(main(["run", sys.argv[1], "--run-dir", sys.argv[2], "--insecure"]))
"""


def _supervisor(config: str, run_dir: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", PROBE, str(REPO / "curricula" / config), str(run_dir)],
                         capture_output=True, text=True, timeout=240, cwd=REPO)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def _top(modules: list[str]) -> set[str]:
    return {m.split(".")[0] for m in modules}


def test_a_minihack_config_imports_no_torch_nle_or_mujoco_in_the_supervisor(tmp_path: Path) -> None:
    got = _supervisor("minihack-room-quick.yaml", tmp_path / "run")
    assert not _top(got["modules"]) & set(HEAVY), sorted(_top(got["modules"]) & set(HEAVY))
    assert "actors.envs.quadruped" not in got["modules"]
    argv = got["actor"]
    assert argv[argv.index("--preload") + 1] == "minihack"
    assert argv[argv.index("--await-file") + 1] == str(tmp_path / "run" / "endpoints.json")


def test_a_go1_config_imports_no_minihack_or_mujoco_in_the_supervisor(tmp_path: Path) -> None:
    got = _supervisor("locomotion-quick.yaml", tmp_path / "run")
    assert not _top(got["modules"]) & set(HEAVY), sorted(_top(got["modules"]) & set(HEAVY))
    argv = got["actor"]
    assert argv[argv.index("--preload") + 1] == "quadruped"


def test_ids_known_without_import_are_registered() -> None:
    import gymnasium as gym

    from actors.envs.minihack_tasks import PAPER_TASKS, registered_minihack_ids
    from actors.envs.quadruped.registration import ENV_IDS, register_envs

    register_envs()
    assert set(PAPER_TASKS) <= set(registered_minihack_ids())
    assert all(i in gym.registry for i in ENV_IDS)
    assert all(known_without_import(i) for i in (*PAPER_TASKS, *ENV_IDS))
    assert not known_without_import("MiniHack-Room-5x5-v0") and not known_without_import("dpnet/Go1-Moon-v0")


def test_other_ids_still_get_the_full_check() -> None:
    check_tasks(parse_config("tasks:\n  - id: MiniHack-Room-5x5-v0\n"))  # registered, not a paper task
    from curricula.validate import ConfigError

    with pytest.raises(ConfigError, match=r"tasks\[0\].id: unknown task 'dpnet/Go1-Flatt-v0'; did you mean dpnet/Go1-Flat-v0"):
        check_tasks(parse_config("tasks:\n  - id: dpnet/Go1-Flatt-v0\n"), "x.yaml")


def test_env_families_of_a_task_set() -> None:
    from deploy.supervisor import env_families

    assert env_families(["MiniHack-Room-Random-5x5-v0", "MiniHack-Corridor-R2-v0"]) == ["minihack"]
    assert env_families(["dpnet/Go1-Flat-v0"]) == ["quadruped"]
    assert env_families(["Other-v0"]) == []
