"""A run that fails while training fails alone: its state and error are recorded, the learner keeps serving.

The failure is injected (a fault in ``Run.train`` of the first run after its first update: a bug cannot be
produced on demand); everything around it is real: the service on loopback, real unrolls over PUSH, the
next queued run training to its end, and ``serve()``'s exit code with ``exit_when_done``.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

import pytest

from curricula.loader import parse_config
from learner.run.state import Run
from protocol.sockets import send

pytestmark = pytest.mark.timeout(120)

T, E = 4, 2
CONFIG = """
name: {name}
seed: 3
tasks:
  - {{id: MiniHack-Room-Random-5x5-v0, name: room, type: room}}
env: {{observation: glyph-crop}}
actors: {{count: 0, envs_per_actor: 2, unroll_length: 4}}
learner: {{batch_size: 2, device: cpu, log_every_s: 3600, checkpoint_every_s: 3600}}
model: {{arch: cnn, channels: [4], hidden: [16]}}
curriculum: {{steps_per_task: 24}}
"""


def test_a_run_that_fails_in_training_is_recorded_and_the_next_one_runs(
        serve_learner: Callable[..., Any], wait_for: Callable[..., Any], make_trajectory: Callable[..., Any],
        monkeypatch: pytest.MonkeyPatch) -> None:
    real_train = Run.train

    def train(self: Run, batch: Any) -> Any:
        if self.cfg.name == "broken" and self.updates >= 1:
            raise RuntimeError("injected fault in the update")
        return real_train(self, batch)

    monkeypatch.setattr(Run, "train", train)
    lrn = serve_learner(push_hwm=100, exit_when_done=True, expected_exit=1)  # a run failed: serve() says so
    svc = lrn.svc
    broken = svc.submit(parse_config(CONFIG.format(name="broken"), "<broken>"))
    good = svc.submit(parse_config(CONFIG.format(name="good"), "<good>"))

    def feed(run_id: str, n: int) -> None:
        spec = svc.gate.spec
        for seq in range(n):
            send(lrn.push, make_trajectory(spec, E, run_id=run_id, task="room", sender="a", seq=seq, seed=seq,
                                           version=svc.gate.version).to_message())

    wait_for("the broken run", lambda: (c := lrn.current()) and c["run_id"] == broken)
    feed(broken, 3)
    wait_for("the good run", lambda: (c := lrn.current()) and c["run_id"] == good)
    status = lrn.status()  # the learner still answers
    failed = [f for f in status["finished"] if f["run_id"] == broken]
    assert failed and failed[0]["state"] == "failed" and "injected fault" in failed[0]["error"]
    summary = json.loads(Path(failed[0]["run_dir"], "summary.json").read_text())
    assert summary["state"] == "failed" and summary["error"] == "RuntimeError: injected fault in the update"
    assert summary["checkpoint"] is None  # the last good checkpoint is not overwritten by a failed state
    feed(good, 3)  # the next run trains to its end: 24 steps = 3 batches
    lrn.thread.join(timeout=60)
    assert not lrn.thread.is_alive() and lrn.exit_code == 1
    done = json.loads(Path(lrn.svc.finished[-1]["run_dir"], "summary.json").read_text())
    assert done["state"] == "finished" and done["env_steps"] == 24
