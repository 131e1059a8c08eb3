"""The CPU-time ledger's accumulator and the actor fields the learner sums (protocol.cputime)."""
from __future__ import annotations

import time

from protocol.cputime import ACTOR_COMPONENTS, STATUS_PREFIX, CpuLedger, actors_record, clock


def _burn(seconds: float) -> None:
    end = clock() + seconds
    while clock() < end:
        pass


def test_lap_charges_this_threads_cpu_and_returns_the_next_start() -> None:
    led = CpuLedger(("a", "b"))
    c = clock()
    _burn(0.02)
    c = led.lap("a", c)
    time.sleep(0.05)  # a sleeping thread is not charged
    led.lap("b", c)
    assert led.seconds["a"] >= 0.02
    assert 0.0 <= led.seconds["b"] < 0.02


def test_status_adds_extra_seconds_and_the_process_clock() -> None:
    led = CpuLedger(ACTOR_COMPONENTS)
    led.add("env_step", 1.0)
    fields = led.status({"env_step": 0.5, "obs": 0.25})
    assert fields[f"{STATUS_PREFIX}env_step"] == 1.5 and fields[f"{STATUS_PREFIX}obs"] == 0.25
    assert fields[f"{STATUS_PREFIX}process"] > 0
    assert set(fields) == {f"{STATUS_PREFIX}{c}" for c in (*ACTOR_COMPONENTS, "process")}


def test_record_names_every_component_and_the_process() -> None:
    rec = CpuLedger(("x",)).record("cpu/learner/")
    assert set(rec) == {"cpu/learner/x_s", "cpu/learner/process_s"}


def test_actors_record_sums_the_rows_that_carry_a_ledger() -> None:
    a = {"name": "a", "steps": 100, **{f"{STATUS_PREFIX}{c}": 1.0 for c in (*ACTOR_COMPONENTS, "process")}}
    b = {**a, "name": "b", "steps": 50, f"{STATUS_PREFIX}inference": 3.0}
    old = {"name": "c", "steps": 999}  # an actor whose heartbeat had no ledger (older version)
    rec = actors_record([a, b, old])
    assert rec["cpu/actors/count"] == 2 and rec["cpu/actors/steps"] == 150
    assert rec["cpu/actors/inference_s"] == 4.0 and rec["cpu/actors/env_step_s"] == 2.0
    assert rec["cpu/actors/process_s"] == 2.0
