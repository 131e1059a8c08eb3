"""benchmarks/corridor_doors.py: the door glyphs are NetHack's, episodes are tallied, the split adds up."""
from __future__ import annotations

import numpy as np

from benchmarks.corridor_doors import door_glyphs, play, summarise


def test_door_glyphs_match_nle_screen_descriptions() -> None:
    from actors.envs.minihack_tasks import construct_env

    env = construct_env("MiniHack-Corridor-R2-v0", {}, ("glyphs", "screen_descriptions"))
    found: dict[str, set[int]] = {}
    try:
        for seed in range(40):
            obs, _ = env.reset(seed=seed)
            g, sd = obs["glyphs"], obs["screen_descriptions"]
            for y, x in zip(*np.nonzero(g)):
                text = bytes(sd[y, x]).rstrip(b"\0").decode()
                if text in ("doorway", "open door", "closed door"):
                    found.setdefault(text, set()).add(int(g[y, x]))
            if len(found) == 3:
                break
    finally:
        env.close()
    glyphs = door_glyphs()
    assert found.get("closed door") and found["closed door"] <= set(glyphs["closed"].tolist())
    assert found.get("doorway") and found["doorway"] <= set(glyphs["doorway"].tolist())
    if "open door" in found:
        assert found["open door"] <= set(glyphs["open"].tolist())


def test_play_and_summarise() -> None:
    rows = play("MiniHack-Room-5x5-v0", episodes=5, seed=3, progress=False)
    assert len(rows) == 5 and all(r["length"] >= 1 for r in rows)
    assert play("MiniHack-Room-5x5-v0", episodes=5, seed=3, progress=False) == rows  # the seed fixes the run
    s = summarise(rows)
    assert s["episodes_closed_seen"] + s["episodes_no_closed_seen"] == 5
    for r in rows:  # how it ended agrees with success; one count per step; the room's cells were seen
        assert r["end"] == "success" if r["success"] else r["end"] in ("death", "time limit")
        assert sum(r["actions"]) == r["length"] and r["cells_seen"] > 0
        assert not r["success"] or r["goal_seen"]
    assert sum(e["episodes"] for e in s["ends"].values()) == 5
    assert sum(e["episodes"] for e in s["start"].values()) == 5
    assert abs(sum(s["action_share"]) - 1.0) < 1e-9
    made = summarise([{"success": True, "length": 3, "closed_seen": True, "passage_seen": True},
                      {"success": False, "length": 9, "closed_seen": False, "passage_seen": False},
                      {"success": True, "length": 5, "closed_seen": False, "passage_seen": True}])
    assert made["success"] == 2 / 3 and made["success_closed_seen"] == 1.0 and made["success_no_closed_seen"] == 0.5
    assert made["closed_seen_share"] == 1 / 3 and made["mean_length"] == 17 / 3
    assert made["action_share"] == [] and all(e["episodes"] == 0 for e in made["ends"].values())  # older rows
    rows = [{"success": True, "length": 2, "end": "success", "closed_seen": False, "passage_seen": False,
             "goal_seen": True, "cells_seen": 10, "goal_at_start": True, "exit_at_start": False, "actions": [2, 0]},
            {"success": False, "length": 4, "end": "time limit", "closed_seen": True, "passage_seen": True,
             "goal_seen": False, "cells_seen": 30, "goal_at_start": False, "exit_at_start": True, "actions": [1, 3]},
            {"success": False, "length": 6, "end": "death", "closed_seen": False, "passage_seen": False,
             "goal_seen": True, "cells_seen": 20, "goal_at_start": False, "exit_at_start": False, "actions": [3, 3]}]
    made = summarise(rows)
    assert made["action_share"] == [0.5, 0.5]
    assert made["ends"]["time limit"] == {"episodes": 1, "share": 1 / 3, "goal_seen": 0.0, "cells_seen": 30.0,
                                          "mean_length": 4.0}
    assert made["ends"]["death"]["goal_seen"] == 1.0 and made["ends"]["success"]["cells_seen"] == 10.0
    assert [made["start"][k]["success"] for k in ("goal in view", "an exit in view, no goal", "neither")] == \
        [1.0, 0.0, 0.0]
    assert summarise([])["success"] is None


RUN_CONFIG = """
name: doors
tasks:
  - id: MiniHack-Room-5x5-v0
    type: room
env:
  observation: glyph-crop
model:
  arch: cnn
  core: {kind: lstm, hidden: 16}
"""


def test_play_policy_counts_each_envs_first_episodes(tmp_path) -> None:
    from benchmarks.corridor_doors import play_policy
    from tests.fresh_checkpoint import write_fresh_checkpoint

    write_fresh_checkpoint(tmp_path, RUN_CONFIG, version=1, env_steps=0)
    rows = play_policy(str(tmp_path), episodes=7, seed=2, envs=4)
    assert len(rows) == 8  # 2 per env: each env's first ceil(7 / 4) episodes
    assert play_policy(str(tmp_path), episodes=7, seed=2, envs=4) == rows  # the seed fixes the run
    assert all(r["length"] >= 1 and r["closed_seen"] is False for r in rows)  # a 5x5 room has no doors
    assert summarise(rows)["episodes"] == 8
