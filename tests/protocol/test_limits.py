"""Frame caps from a run's shapes, the rate-limited reject log, and the actor registry's eviction order."""
from __future__ import annotations

import logging
import time
from types import SimpleNamespace

import numpy as np
import zmq

from learner.transport.ratelog import RateLimitedLog
from learner.transport.registry import oldest_evictable, prune
from protocol.codec import encode
from protocol.endpoints import free_tcp_base
from protocol.limits import CONTROL_FRAME_BYTES, IDLE_FRAME_BYTES, MIN_ENVS, bind_retrying, trajectory_frame_cap
from protocol.messages import MAX_HEADER_BYTES
from protocol.sockets import make_socket
from protocol.trajectory import TrajectorySpec


def test_the_trajectory_cap_fits_a_real_unroll_with_headroom_and_refuses_600_mb(make_trajectory) -> None:
    spec = TrajectorySpec(20, (9, 9), np.dtype(np.int16), "categorical", 8)
    cap = trajectory_frame_cap(spec, envs_per_actor=16)
    biggest = max(len(memoryview(f)) if not hasattr(f, "nbytes") else f.nbytes
                  for f in encode(make_trajectory(spec, MIN_ENVS).to_message()))
    assert biggest <= cap < 600 * 2**20
    pixels = TrajectorySpec(20, (84, 84, 3), np.dtype(np.uint8), "categorical", 8)
    assert trajectory_frame_cap(pixels, 16) >= 21 * 8 * 16 * 84 * 84 * 3  # 8x the envs of the run
    assert CONTROL_FRAME_BYTES > MAX_HEADER_BYTES and IDLE_FRAME_BYTES < 600 * 2**20


def test_a_re_made_socket_applies_a_new_cap_to_its_reconnecting_peers() -> None:
    ctx = zmq.Context()
    endpoint = free_tcp_base()
    try:
        pull = make_socket(ctx, zmq.PULL, endpoint, bind=True, max_frame_bytes=100)
        push = make_socket(ctx, zmq.PUSH, endpoint, bind=False)
        push.send(b"x" * 1000)
        assert not pull.poll(500)  # over the cap: the peer is dropped, the frame never arrives
        pull.close(0)
        pull = bind_retrying(lambda: make_socket(ctx, zmq.PULL, endpoint, bind=True, max_frame_bytes=10_000))
        time.sleep(0.3)  # the peer reconnects to the new socket
        push.send(b"x" * 1000)
        assert pull.poll(5000) and len(pull.recv()) == 1000
    finally:
        ctx.destroy(linger=0)


def test_a_flood_of_rejects_is_a_handful_of_lines_with_counts(caplog) -> None:
    logger = logging.getLogger("test.ratelog")
    rl = RateLimitedLog(logger, period_s=0.2)
    with caplog.at_level(logging.WARNING, logger="test.ratelog"):
        t0 = time.monotonic()
        for i in range(10_000):
            rl.reject("malformed control messages", f"bad frame {i}")
        time.sleep(0.25)
        rl.flush()
        span = time.monotonic() - t0
    lines = [r.getMessage() for r in caplog.records]
    assert 2 <= len(lines) <= 2 + span / 0.2, lines
    assert lines[0] == "rejected malformed control messages: bad frame 0"
    counted = sum(int(line.split()[1]) for line in lines[1:])
    assert counted == 9_999 and lines[-1].endswith("bad frame 9999"), lines
    assert " in the last " in lines[-1]


def _rec(gone: bool = False, heard: bool = True, last_seen: float = 100.0) -> SimpleNamespace:
    return SimpleNamespace(gone=gone, heard=heard, last_seen=last_seen)


def test_eviction_takes_the_oldest_gone_unheard_or_dead_record_never_a_live_one() -> None:
    actors = {"live": _rec(), "unheard": _rec(heard=False), "dead": _rec(last_seen=0.0)}
    assert oldest_evictable(actors, now=101.0, liveness_s=5.0) == "unheard"
    assert oldest_evictable({"live": _rec(), "dead": _rec(last_seen=0.0)}, 101.0, 5.0) == "dead"
    assert oldest_evictable({"live": _rec()}, 101.0, 5.0) is None
    assert prune(actors, 101.0, 5.0) == ["dead"] and set(actors) == {"live", "unheard"}
