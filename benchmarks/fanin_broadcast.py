"""The fan-out half of ``benchmarks/fanin.py``: the learner's parameter publish to K subscribers.

The publisher is the learner's own path: the PUB socket made as :class:`learner.service.LearnerService`
makes it (``make_socket(PUB, bind, hwm=2)``, CURVE through :class:`learner.transport.security.LearnerAuth`)
and the message of :meth:`learner.run.state.Run.parameters_message` (one frame per weight tensor). It runs
in the benchmark process so that the instant of each publish is known exactly.

The subscribers run in one child process (``python -m benchmarks.fanin_broadcast --subscribe ...``), which
prints ``ready N`` once N of its connections have received a message and ``msg I BYTES T`` for every
message of at least ``--min-bytes`` (connection, payload bytes, ``time.monotonic()`` on completion; the
clock is system-wide on Linux, so it compares with the publisher's). Two kinds:

- ``zmq``: what an actor does: :func:`protocol.sockets.make_sub` (frame cap
  ``protocol.limits.PARAMETER_FRAME_BYTES``, CURVE with the actor key) and :func:`protocol.codec.decode`.
  libzmq delivers a multipart message only when its last frame has arrived, so each connection holds a
  whole copy of the parameters (232 MB for the 58M model): K of them must fit in memory.
- ``raw``: a minimal ZMTP 3.0 SUB over a plain TCP socket (NULL mechanism, no CURVE) that parses the frame
  headers and discards the bytes as they arrive, so K = 256 fits in memory; it counts exactly the payload
  bytes the ``zmq`` kind decodes.
"""
from __future__ import annotations

import argparse
import os
import queue
import selectors
import socket
import subprocess
import sys
import threading
import time
from typing import Any, Callable, Optional

if __name__ == "__main__":  # run as a script: the repository's packages are importable
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import zmq  # noqa: E402

from protocol.codec import decode, encode  # noqa: E402
from protocol.messages import Kind, Message  # noqa: E402
from protocol.sockets import make_socket, send  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARAMETER_HWM = 2  # LearnerService's params_pub high-water mark
# ZMTP 3.0 greeting (signature, version 3.0, NULL mechanism, as-server 0, filler) and the SUB's READY
_GREETING = b"\xff" + b"\x00" * 8 + b"\x7f" + b"\x03\x00" + b"NULL".ljust(20, b"\x00") + b"\x00" + b"\x00" * 31
_READY_BODY = b"\x05READY" + b"\x0bSocket-Type" + (3).to_bytes(4, "big") + b"SUB"
_HANDSHAKE = _GREETING + b"\x04" + bytes([len(_READY_BODY)]) + _READY_BODY
_SUBSCRIBE = b"\x00\x01\x01"  # a ZMTP 3.0 subscription message to every topic, sent after the peer's READY


def learner_run(cfg: dict[str, Any]) -> Any:
    """A fresh :class:`learner.run.state.Run` of run config ``cfg`` on the CPU: ``parameters_message()`` is
    what the learner publishes."""
    import torch
    import yaml

    from curricula.loader import parse_config
    from learner.run.state import Run

    rc = parse_config(yaml.safe_dump(cfg, sort_keys=False), "fanin")
    return Run("fanin", rc, None, torch.device("cpu"))


def payload_bytes(msg: Message) -> int:
    """Bytes of ``msg``'s frames as the codec puts them on the wire (header and arrays)."""
    return sum(memoryview(f).nbytes for f in encode(msg))


class Publisher:
    """The learner's parameter PUB socket bound at ``endpoint`` (CURVE server with ``keys``)."""

    def __init__(self, endpoint: str, keys: Optional[str] = None) -> None:
        from learner.transport.security import LearnerAuth

        self.endpoint = endpoint
        self.ctx = zmq.Context()
        self.auth = LearnerAuth(self.ctx, keys)
        self.sock = make_socket(self.ctx, zmq.PUB, endpoint, bind=True, hwm=PARAMETER_HWM, security=self.auth.security)

    def publish(self, msg: Message) -> None:
        """Send ``msg`` as ``LearnerService._publish`` does."""
        send(self.sock, msg)

    def close(self) -> None:
        """Close the socket, the authenticator and the context."""
        self.sock.close(0)
        self.auth.stop()
        self.ctx.term()


class RawSub:
    """One ZMTP 3.0 subscriber connection that counts payload bytes per message and keeps none of them."""

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.create_connection((host, port))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.sendall(_HANDSHAKE)
        self.sock.setblocking(False)
        self.skip = len(_GREETING)  # the peer's greeting
        self.head = bytearray()
        self.body_left = 0
        self.flags = 0
        self.msg_bytes = 0
        self.wire_bytes = 0
        self.subscribed = False

    def feed(self, view: memoryview) -> list[int]:
        """Consume received bytes; return the payload sizes of the messages they completed."""
        done, pos, n = [], 0, len(view)
        self.wire_bytes += n
        while pos < n:
            if self.skip:
                take = min(self.skip, n - pos)
                self.skip -= take
                pos += take
            elif self.body_left:
                take = min(self.body_left, n - pos)
                self.body_left -= take
                pos += take
                if not self.flags & 4:
                    self.msg_bytes += take
                if not self.body_left:
                    self._frame_end(done)
            else:
                need = 2 if not self.head or not self.head[0] & 2 else 9
                take = min(need - len(self.head), n - pos)
                self.head += view[pos:pos + take]
                pos += take
                need = 2 if not self.head[0] & 2 else 9
                if len(self.head) == need:
                    self.flags = self.head[0]
                    self.body_left = int.from_bytes(self.head[1:], "big")
                    self.head.clear()
                    if not self.body_left:
                        self._frame_end(done)
        return done

    def _frame_end(self, done: list[int]) -> None:
        if self.flags & 4 and not self.subscribed:  # the peer's READY: the handshake is over
            self.sock.setblocking(True)
            self.sock.sendall(_SUBSCRIBE)
            self.sock.setblocking(False)
            self.subscribed = True
        if not self.flags & 4 and not self.flags & 1:  # a message frame without MORE: the message is complete
            done.append(self.msg_bytes)
            self.msg_bytes = 0


def _report(out: Any, lock: threading.Lock, text: str) -> None:
    with lock:
        out.write(text + "\n")
        out.flush()


def subscribe_raw(endpoint: str, count: int, min_bytes: int) -> None:
    """``count`` :class:`RawSub` connections to ``endpoint`` in one epoll loop, reporting on stdout."""
    host, port = endpoint[len("tcp://"):].rsplit(":", 1)
    subs = [RawSub(host, int(port)) for _ in range(count)]
    sel = selectors.DefaultSelector()
    for i, s in enumerate(subs):
        sel.register(s.sock, selectors.EVENT_READ, i)
    buf = bytearray(4 << 20)
    view = memoryview(buf)
    heard: set[int] = set()
    lock = threading.Lock()
    while True:
        for key, _ev in sel.select():
            i = key.data
            try:
                n = subs[i].sock.recv_into(buf)
            except BlockingIOError:
                continue
            if not n:
                return  # the publisher went away
            for size in subs[i].feed(view[:n]):
                now = time.monotonic()
                if i not in heard:
                    heard.add(i)
                    _report(sys.stdout, lock, f"ready {len(heard)}")
                if size >= min_bytes:
                    _report(sys.stdout, lock, f"msg {i} {size} {now:.6f}")


def subscribe_zmq(endpoint: str, count: int, min_bytes: int, keys: Optional[str]) -> None:
    """``count`` actor-style SUB sockets (:func:`protocol.sockets.make_sub`) in one poll loop; decode each
    message as the actor does and report on stdout."""
    from protocol.auth import Security, load_client_keys
    from protocol.limits import PARAMETER_FRAME_BYTES
    from protocol.sockets import make_sub

    ctx = zmq.Context()
    sec = Security.client(load_client_keys(keys, "actor")) if keys else None
    socks = [make_sub(ctx, endpoint, security=sec, max_frame_bytes=PARAMETER_FRAME_BYTES) for _ in range(count)]
    poller = zmq.Poller()
    for s in socks:
        poller.register(s, zmq.POLLIN)
    index = {s: i for i, s in enumerate(socks)}
    heard: set[int] = set()
    lock = threading.Lock()
    while True:
        for sock, _ev in poller.poll(1000):
            frames = sock.recv_multipart(copy=False)
            now = time.monotonic()
            size = sum(f.buffer.nbytes for f in frames)
            decode(frames)  # what the actor's drain_latest does with it (arrays are views: no copy)
            del frames
            i = index[sock]
            if i not in heard:
                heard.add(i)
                _report(sys.stdout, lock, f"ready {len(heard)}")
            if size >= min_bytes:
                _report(sys.stdout, lock, f"msg {i} {size} {now:.6f}")


class SubscriberProcess:
    """The subscriber child process and a thread that reads its reports."""

    def __init__(self, endpoint: str, count: int, kind: str, min_bytes: int, keys: Optional[str] = None) -> None:
        argv = [sys.executable, "-m", "benchmarks.fanin_broadcast", "--subscribe", endpoint, "--count", str(count),
                "--kind", kind, "--min-bytes", str(min_bytes)]
        if keys:
            argv += ["--keys", keys]
        self.count = count
        self.proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, text=True, bufsize=1)
        self.ready = 0
        self.messages: "queue.Queue[tuple[int, int, float]]" = queue.Queue()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            parts = line.split()
            if parts and parts[0] == "ready":
                self.ready = int(parts[1])
            elif parts and parts[0] == "msg":
                self.messages.put((int(parts[1]), int(parts[2]), float(parts[3])))

    def stop(self) -> None:
        """Terminate the child and wait for it."""
        if self.proc.poll() is None:
            self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


def wait_ready(pub: Publisher, subs: SubscriberProcess, timeout_s: float = 120.0) -> float:
    """Publish small pings until every subscriber connection has received one; return the seconds it took."""
    ping = Message(Kind.PARAMETERS, sender="learner", meta={"ping": True})
    t0 = time.monotonic()
    while subs.ready < subs.count:
        if time.monotonic() - t0 > timeout_s or subs.proc.poll() is not None:
            raise RuntimeError(f"only {subs.ready} of {subs.count} subscribers connected within {timeout_s:.0f} s")
        pub.publish(ping)
        time.sleep(0.02)
    time.sleep(0.3)  # the last pings drain before the measured publish
    return time.monotonic() - t0


def broadcast(pub: Publisher, subs: SubscriberProcess, message: Callable[[], Message], timeout_s: float = 600.0,
              on_wait: Optional[Callable[[int], None]] = None) -> dict[str, Any]:
    """Publish ``message()`` once (made and sent as ``LearnerService._publish`` does) and wait until every
    subscriber has it.

    Returns ``{"first_s", "last_s", "median_s"}`` (from the publish call to each subscriber's full message),
    ``bytes_each`` (the distinct payload sizes received: one value, the message's, when all is well),
    ``complete`` (subscribers that received it) and ``publish_call_s`` (making and sending the message).
    ``on_wait(done)`` is called about once a second while waiting.
    """
    t0 = time.monotonic()
    pub.publish(message())
    t_call = time.monotonic() - t0
    times: dict[int, float] = {}
    sizes: set[int] = set()
    last_note = t0
    while len(times) < subs.count:
        try:
            i, size, t = subs.messages.get(timeout=0.2)
        except queue.Empty:
            now = time.monotonic()
            if now - t0 > timeout_s or subs.proc.poll() is not None:
                break
            if on_wait is not None and now - last_note >= 1.0:
                on_wait(len(times))
                last_note = now
            continue
        times[i] = t - t0
        sizes.add(size)
    ts = sorted(times.values())
    return {"first_s": ts[0] if ts else None, "last_s": ts[-1] if len(ts) == subs.count else None,
            "median_s": ts[len(ts) // 2] if ts else None, "bytes_each": sorted(sizes), "complete": len(ts),
            "publish_call_s": t_call}


def main() -> int:
    ap = argparse.ArgumentParser(description="fan-out subscribers (started by benchmarks/fanin.py)")
    ap.add_argument("--subscribe", required=True, metavar="ENDPOINT")
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--kind", choices=("raw", "zmq"), required=True)
    ap.add_argument("--min-bytes", type=int, default=1)
    ap.add_argument("--keys", default=None)
    args = ap.parse_args()
    if args.kind == "raw":
        if args.keys:
            ap.error("--kind raw speaks plain ZMTP only (no CURVE)")
        subscribe_raw(args.subscribe, args.count, args.min_bytes)
    else:
        subscribe_zmq(args.subscribe, args.count, args.min_bytes, args.keys)
    return 0


if __name__ == "__main__":
    sys.exit(main())
