"""On resume metrics.jsonl is cut back to what was written before the checkpoint (learner.run.resume)."""
from __future__ import annotations

import json
from pathlib import Path

from learner.run.metrics import JsonlSink, MultiSink, read_jsonl
from learner.run.resume import SUPERSEDED, boundary_reason, rewind_metrics


def test_rewind_to_the_checkpoints_mark(tmp_path: Path) -> None:
    sinks = MultiSink([JsonlSink(str(tmp_path / "metrics.jsonl"))])
    for step in (0, 100, 200):
        sinks.write(step, {"perf/updates": step // 100})
    mark = sinks.mark()  # what a checkpoint at step 200 records
    sinks.write(150, {"eval/avg_return": 0.5})  # an evaluation closed after the checkpoint: at its round's step
    for step in (300, 400):
        sinks.write(step, {"perf/updates": step // 100})
    sinks.close()
    with open(tmp_path / "metrics.jsonl", "a", encoding="utf-8") as f:
        f.write('{"step": 500, "perf/upd')  # the killed learner's last line, cut short

    assert rewind_metrics(str(tmp_path), mark, 200) == 4
    assert [r["step"] for r in read_jsonl(str(tmp_path / "metrics.jsonl"))] == [0, 100, 200]
    superseded = (tmp_path / SUPERSEDED).read_text().splitlines()
    assert [json.loads(x)["step"] for x in superseded[:3]] == [150, 300, 400] and len(superseded) == 4
    assert rewind_metrics(str(tmp_path), mark, 200) == 0  # a second resume from the same checkpoint: nothing to cut
    sinks = MultiSink([JsonlSink(str(tmp_path / "metrics.jsonl"))])  # the resumed learner appends
    sinks.write(240, {"perf/updates": 3})
    sinks.close()
    assert [r["step"] for r in read_jsonl(str(tmp_path / "metrics.jsonl"))] == [0, 100, 200, 240]


def test_rewind_without_a_mark_keeps_steps_up_to_the_checkpoint(tmp_path: Path) -> None:
    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps({"step": s}) + "\n" for s in (0, 50, 120, 80)))
    assert rewind_metrics(str(tmp_path), None, 100) == 1
    assert [r["step"] for r in read_jsonl(str(tmp_path / "metrics.jsonl"))] == [0, 50, 80]
    assert rewind_metrics(str(tmp_path / "absent"), None, 100) == 0


def test_boundaries_that_checkpoint() -> None:
    from curricula.schedule import EvalDue, TaskBoundary

    mid = TaskBoundary(at_step=10, index=0, finished=("a",), started=("b",))
    last = TaskBoundary(at_step=20, index=1, finished=("b",), started=())
    assert boundary_reason([mid, EvalDue(10)]) == "task boundary"
    assert boundary_reason([last]) is None and boundary_reason([EvalDue(5)]) is None
