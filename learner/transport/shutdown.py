"""Ending the actors' part of a run: SHUTDOWN on both channels, then their GOODBYEs into the accounting."""
from __future__ import annotations

import logging
import queue
import time
from typing import Any

import zmq

from learner.transport.accounting import Accounting
from learner.transport.control_server import ControlServer
from protocol.messages import Kind, Message
from protocol.sockets import send

log = logging.getLogger(__name__)


def record_goodbye(acc: Accounting, name: str, incarnation: int, meta: dict[str, Any]) -> None:
    """Record an actor's count of unrolls sent for the current run (``sent_by_run`` of its GOODBYE)."""
    by_run = meta.get("sent_by_run")
    if isinstance(by_run, dict) and acc.run_id is not None:
        sent = by_run.get(acc.run_id, 0)
        if isinstance(sent, int) and not isinstance(sent, bool):
            acc.goodbye(name, incarnation, sent)


def shutdown_actors(control: ControlServer, params_pub: zmq.Socket, acc: Accounting, wait_s: float = 5.0) -> None:
    """Tell every actor to exit (parameters PUB and control), then wait up to ``wait_s`` for their GOODBYEs."""
    expected = set(control.alive_names())
    try:
        send(params_pub, Message(Kind.SHUTDOWN, sender="learner"))
    except zmq.ZMQError:
        pass
    control.broadcast(lambda name: Message(Kind.SHUTDOWN, sender="learner"))
    deadline = time.monotonic() + wait_s
    while expected and time.monotonic() < deadline:
        try:
            name, inc, meta = control.goodbyes.get(timeout=0.1)
        except queue.Empty:
            continue
        expected.discard(name)
        record_goodbye(acc, name, inc, meta)
    while True:  # goodbyes that raced in
        try:
            name, inc, meta = control.goodbyes.get_nowait()
        except queue.Empty:
            break
        record_goodbye(acc, name, inc, meta)
    if expected:
        log.warning("actors that did not say goodbye: %s", sorted(expected))
