"""benchmarks/locomotion_compare.py continues across sessions: a run left unfinished is resumed from its
checkpoint, a finished one is not trained again, a directory without a checkpoint starts afresh, and the
table covers every record in the results folder (tiny real MiniHack runs stand in for the Go1 arms: the
driver's training step is ``dpnet run`` whatever the task)."""
from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from benchmarks.locomotion_compare import load_records, run_state, table, train

pytestmark = pytest.mark.timeout(300)


def test_stale_fresh_finished_and_resumed_runs(tmp_path: Path, tiny_config) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(tiny_config("lc", 1, 3000))
    run_dir = tmp_path / "run"
    assert run_state(str(run_dir)) == "absent"
    run_dir.mkdir()
    (run_dir / "metrics.jsonl").write_text('{"step": 10}\n')  # killed before its first checkpoint
    assert run_state(str(run_dir)) == "stale"
    assert train(str(cfg), str(run_dir)) == "fresh"
    assert run_state(str(run_dir)) == "finished"
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] >= 3000
    assert all(json.loads(l)["step"] != 10 for l in (run_dir / "metrics.jsonl").read_text().splitlines())
    assert train(str(cfg), str(run_dir)) == "finished"  # not trained again

    # a run stopped midway (a session that ended) is continued from its checkpoint, not restarted
    cfg2, run2 = tmp_path / "c2.yaml", tmp_path / "run2"
    cfg2.write_text(tiny_config("lc2", 2, 20_000))
    log = tmp_path / "run2.log"
    with open(log, "w", encoding="utf-8") as out:  # a file, not a pipe nobody reads
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(cfg2), "--run-dir", str(run2)],
                                stdout=out, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + 120
    while not (run2 / "metrics.jsonl").exists():  # training; Ctrl-C then checkpoints and stops
        assert proc.poll() is None, log.read_text()[-3000:]
        assert time.monotonic() < deadline
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    proc.wait(90)
    summary = json.loads((run2 / "summary.json").read_text())
    if summary["state"] == "finished":
        pytest.skip("the run finished before it could be stopped (an unusually fast machine)")
    assert run_state(str(run2)) == "checkpointed"
    stopped_at = summary["env_steps"]
    assert train(str(cfg2), str(run2)) == "resumed"
    done = json.loads((run2 / "summary.json").read_text())
    assert done["state"] == "finished" and done["env_steps"] >= 20_000 > stopped_at


def test_the_table_covers_every_record_in_the_folder(tmp_path: Path) -> None:
    terrains = ("flat", "slope", "stairs", "gap", "climb", "hurdle", "tilted_ramp")
    for arm, seed, flat in (("parallel", 1, 2.0), ("dpnet-parallel", 1, 4.0), ("progressive", 1, 10.0),
                            ("progressive", 2, 8.0)):
        tlr = {t: (flat if t == "flat" else 0.0) for t in terrains}
        (tmp_path / f"{arm}-s{seed}.json").write_text(json.dumps(
            {"arm": arm, "seed": seed, "tlr": tlr, "avg_tlr": flat / 7, "curve": {"steps": [], "level": []}}))
    (tmp_path / "table1.json").write_text("{}")  # not a record
    records = load_records(str(tmp_path))
    assert sorted((r["arm"], r["seed"]) for r in records) == [("dpnet-parallel", 1), ("parallel", 1),
                                                             ("progressive", 1), ("progressive", 2)]
    md = table(records, str(tmp_path))  # no tlr/ folder: the records' own TLRs
    rows = {line.split("|")[1].strip(): line for line in md.splitlines()[2:] if line.startswith("|")}
    assert {name for name in rows if not name.endswith("(paper)")} == {"parallel", "dpnet-parallel", "progressive"}
    assert "| 2 | 9.0 ± 1.0 |" in rows["progressive"] and "| 1 | 4.0 |" in rows["dpnet-parallel"]
    assert "| 3.8 ± 0.3 |" in rows["Parallel (paper)"]  # the paper's Avg.TLR beside ours
    # a record's eval-tlr file, where there is one, is what the table reads (its robots per terrain too)
    (tmp_path / "tlr").mkdir()
    (tmp_path / "tlr" / "parallel-s1.json").write_text(json.dumps(
        {"agents": 250, "avg_tlr": 1.0, "terrains": {t: {"tlr": 7.0 if t == "flat" else 0.0} for t in terrains}}))
    md = table(records, str(tmp_path))
    assert "| parallel | 1 | 7.0 |" in md and "250 robots per terrain" in md


def test_stumble_adds_feet_stumble_to_every_tasks_reward(tmp_path: Path) -> None:
    """``--stumble W``: walking tasks get the walking defaults plus feet_stumble W, parkour tasks their listed
    weights plus it; without it the arm's rewards are untouched. The config still parses."""
    import yaml

    from actors.envs.quadruped.rewards import WALK_REWARD_WEIGHTS
    from benchmarks.locomotion_compare import scaled_config
    from curricula.loader import load_config

    plain = scaled_config("pretrain", 2, 1.0)
    cfg = scaled_config("pretrain", 2, 1.0, stumble=-0.5)
    for before, task in zip(plain["tasks"], cfg["tasks"]):
        weights = task["env_kwargs"]["reward_weights"]
        listed = (before.get("env_kwargs") or {}).get("reward_weights")
        if task["type"] == "walking":
            assert listed is None and weights == {**WALK_REWARD_WEIGHTS, "feet_stumble": -0.5}
        else:
            assert "feet_stumble" not in listed and weights == {**listed, "feet_stumble": -0.5}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg))
    assert len(load_config(str(path)).tasks) == 7
