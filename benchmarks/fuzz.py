"""Fuzz benchmark: malformed traffic against the four sockets of a learner that is training.

Starts ``dpnet run`` of a small quick config (``curricula/minihack-room-quick.yaml``, budget ``--steps``,
large enough to outlast the fuzzing; the run is stopped with SIGINT afterwards), reads the learner's
endpoints from ``RUN_DIR/endpoints.json`` and sends ``--frames`` malformed messages to each port, built
on the fly from a seeded generator (the fuzzer holds one message at a time; the largest real frame it
builds is 1 MiB, "huge" sizes are only declared):

- control (ROUTER, port P) through DEALER sockets, a fresh one (a new peer identity) every 500 messages;
- trajectories (PULL, P+1) through a PUSH socket;
- parameters (PUB, P+2) and metrics (PUB, P+3). A PUB socket never reads messages: the only thing a
  subscriber sends upstream is subscription frames (``\\x01topic`` subscribe, ``\\x00topic``
  unsubscribe), which libzmq's PUB side parses and keeps in a topic trie per connection. So fuzzing a
  PUB means an XSUB sending random subscriptions and unsubscriptions (many distinct long topics: trie
  growth), frames that are neither (the PUB must drop them), empty frames and multipart runs; whatever
  the PUB publishes to us is drained and counted.

Every port also gets a share of raw TCP connections that send garbage instead of a ZMTP greeting (or a
valid greeting signature followed by garbage). The message mix: random bytes, empty frames, truncated
msgpack headers, valid headers with wrong versions / kinds / field types / dtypes / shapes, huge declared
sizes, many frames; on control, requests with wrongly typed meta (HELLO, HEARTBEAT, GOODBYE, SUBMIT with
bad YAML, CANCEL of unknown runs); on trajectories, plausible TRAJECTORY messages of the current run with
wrong arrays, from a few fixed and some random sender names (random names probe growth of the per-sender
accounting). Fake actors are never registered under the real actors' names.

Measured: crashes (after each port the learner's pid is alive and STATUS is answered, as ``dpnet status``
asks it; STATUS is also asked ten times during each port and its latency kept), learner RSS
(``/proc/PID/status`` VmRSS) before and after each port, SPS before / during / after (``perf/sps`` records
of ``metrics.jsonl`` in each window), the learner's own counters (STATUS ``protocol`` totals, the number
of actors it knows) before and after each port, and at the end ``accounting.json`` (malformed, senders,
``received == sum of fates``).

The first target is a plain-TCP learner (``dpnet run --insecure`` where ``dpnet run`` is CURVE by default).
``--curve``: when ``dpnet learner`` has a ``--keys`` flag, a second run is started with CURVE on (``dpnet run
--keys DIR`` with keys from ``dpnet keys generate`` if ``run`` takes ``--keys``, otherwise ``dpnet run``'s
own throw-away keys in ``RUN_DIR/keys``) and fuzzed by this script without keys, so every connection must
be refused at the CURVE handshake: a send that would block opens a fresh connection (a fresh handshake),
and nothing may reach the learner's counters; its STATUS checks use the admin keys. Without the flag it
says CURVE mode is not available and skips it. Traffic stays on loopback.

    python benchmarks/fuzz.py                      # 100,000 messages per port
    python benchmarks/fuzz.py --frames 2000 --name fuzz-short
"""
from __future__ import annotations

import argparse
import collections
import os
import random
import signal
import socket
import subprocess
import sys
import time
from typing import Any, Optional

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import msgpack  # noqa: E402
import yaml  # noqa: E402
import zmq  # noqa: E402

from benchmarks.common import (ROOT, Progress, bench_dir, interrupt_on_sigterm, learner_status, pid_alive,  # noqa: E402
                               read_json, read_metrics, rss_kb, run_main, save_results, scaled_config,
                               start_group, stop_group)

DPNET = [sys.executable, "-m", "deploy.cli"]
PORTS = ("control", "trajectories", "parameters", "metrics")
KIND_MAX = 14  # protocol.messages.Kind's largest value today; kinds above are unknown
FAKE_SENDERS = tuple(f"fuzz-{i}" for i in range(8))
Frames = list[bytes]


# -- message generators -----------------------------------------------------------------------------
def _header(rng: random.Random, kind: int = 4, **over: Any) -> dict[str, Any]:
    """A well-formed header dict (protocol version 1), with ``over`` replacing fields."""
    h: dict[str, Any] = {"v": 1, "k": kind, "s": rng.choice(FAKE_SENDERS), "i": 0, "q": rng.randrange(1 << 20),
                         "p": 0, "m": {}, "a": []}
    h.update(over)
    return h


def _pack(h: Any) -> bytes:
    return msgpack.packb(h, use_bin_type=True)


def _randbytes(rng: random.Random, n: int) -> bytes:
    return rng.getrandbits(8 * n).to_bytes(n, "little") if n else b""


def _pack_deep_meta(h: dict[str, Any], depth: int) -> bytes:
    """``h`` packed with ``m = {"x": [[[...0...]]]}`` nested ``depth`` deep (msgpack's packer stops at ~500)."""
    items = [(k, v) for k, v in h.items() if k != "m"]
    out = bytes([0x80 | (len(items) + 1)])
    for k, v in items:
        out += _pack(k) + _pack(v)
    return out + _pack("m") + b"\x81" + _pack("x") + b"\x91" * depth + b"\x00"


def generic_malformed(rng: random.Random, kind: int) -> tuple[str, Frames]:
    """One malformed message of a category every port gets (``kind``: the port's expected kind)."""
    c = rng.randrange(14)
    if c == 0:
        n = rng.choice((1, 7, 64, 256, 4096)) if rng.random() < 0.95 else 65536
        return "random", [_randbytes(rng, rng.randrange(n + 1))]
    if c == 1:
        return "empty", [b""] * rng.choice((1, 2, 3))
    if c == 2:
        full = _pack(_header(rng, kind, m={"run": "x" * 40, "task": "t", "episodes": [{"r": 1.0}] * 4}))
        return "truncated", [full[:rng.randrange(1, len(full))]]
    if c == 3:
        return "bad-version", [_pack(_header(rng, kind, v=rng.choice((0, 2, 99, -1, 1 << 40, "1", None, 1.0))))]
    if c == 4:
        return "bad-kind", [_pack(_header(rng, rng.choice((0, KIND_MAX + 1, 255, -3, 1 << 62, "4", 4.0, None, [4]))))]
    if c == 5:
        field = rng.choice("sipqma")
        bad = rng.choice((None, 1.5, "x", [1, 2], {"a": 1}, True, -1 << 63, (1 << 64) - 1))
        return "bad-field", [_pack(_header(rng, kind, **{field: bad}))]
    if c == 6:
        dt = rng.choice(("|O", "<c16", ">f4", "V8", "<U4", "<M8[s]", "", "float32", "|S0", "<f4\x00"))
        return "bad-dtype", [_pack(_header(rng, kind, a=[["obs", dt, [4]]])), b"\x00" * 16]
    if c == 7:
        shape = rng.choice(([-1], [1.5], ["4"], [[2]], [1] * 9, None, 4, [True], [(1 << 64) - 1]))
        return "bad-shape", [_pack(_header(rng, kind, a=[["obs", "<f4", shape]])), b"\x00" * 16]
    if c == 8:
        shape = rng.choice(([1 << 40, 1 << 40], [1 << 31] * 3, [0, 1 << 62], [1 << 62, 0, 1 << 62], [1 << 33]))
        return "huge-size", [_pack(_header(rng, kind, a=[["obs", "<f8", shape]])), b"\x00" * 8]
    if c == 9:
        n = rng.choice((16, 100, 1000))
        schema = [[f"a{i}", "|u1", [1]] for i in range(n - 1 if rng.random() < 0.5 else n + 3)]
        return "many-frames", [_pack(_header(rng, kind, a=schema)), *([b"\x01"] * n)]
    if c == 10:
        return "size-mismatch", [_pack(_header(rng, kind, a=[["obs", "<f4", [4, 4]]])), b"\x00" * rng.choice((0, 63, 65))]
    if c == 11:
        if rng.random() < 0.3:
            return "deep-meta", [_pack_deep_meta(_header(rng, kind), rng.choice((100, 2000, 100_000)))]
        nasty = rng.choice(({str(i): i for i in range(5000)}, "x" * 200_000,
                            {"run": {"k": [None] * 1000}}, [[{}] * 100] * 100))
        return "nasty-meta", [_pack(_header(rng, kind, m=nasty if isinstance(nasty, dict) else {"x": nasty}))]
    if c == 12:  # msgpack extension / bin types, and a header that is not a map
        return "not-a-map", [rng.choice((_pack([1, 4, "s"]), _pack("hello"), _pack(None), b"\xc7\x01\x05x",
                                         _pack({b"v": 1, b"k": 4}), _pack({1: 1}), b"\xc4\x03abc"))]
    dup = [["obs", "|u1", [1]], ["obs", "|u1", [1]]]  # duplicate keys, and a huge real frame
    if rng.random() < 0.5:
        return "duplicate-keys", [_pack(_header(rng, kind, a=dup)), b"\x00", b"\x00"]
    return "big-frame", [_pack(_header(rng, kind, a=[["obs", "|u1", [1 << 20]]])), b"\x00" * ((1 << 20) - 1)]


def control_message(rng: random.Random, run_id: str) -> tuple[str, Frames]:
    """A malformed control-channel message (DEALER -> ROUTER)."""
    if rng.random() < 0.55:
        return generic_malformed(rng, rng.choice((1, 3, 8, 9, 10, 13)))
    c = rng.randrange(7)
    name = f"fuzz-{rng.randrange(1 << 30):x}"
    if c == 0:
        meta = {"role": rng.choice((5, None, "", "root", ["actor"], "actor" * 1000)), "name": rng.choice((name, 7, None))}
        return "hello-bad-meta", [_pack(_header(rng, 1, s=name, m=meta))]
    if c == 1:
        return "heartbeat-unknown", [_pack(_header(rng, 3, s=name, m={"x": rng.random()}))]
    if c == 2:
        meta = {"sent_by_run": rng.choice(({run_id: "many"}, [1, 2], {run_id: -5}, None, {run_id: (1 << 64) - 1}))}
        return "goodbye-bad", [_pack(_header(rng, 13, s=name, m=meta))]
    if c == 3:
        text = rng.choice(("{{{", "name: [", "tasks: 5", _randbytes(rng, 64).decode("latin-1"), 42, None,
                           "a: &a [*a]", "x: " + "[" * 500))
        return "submit-bad", [_pack(_header(rng, 8, s=name, m={"config": text, "source": rng.choice(("f.yaml", 3))}))]
    if c == 4:
        return "cancel-unknown", [_pack(_header(rng, 10, s=name, m={"run_id": rng.choice((f"{rng.getrandbits(48):012x}", 5, None))}))]
    if c == 5:  # kinds only the learner sends
        return "wrong-direction", [_pack(_header(rng, rng.choice((2, 5, 6, 7, 11, 12, 14)), s=name))]
    return "trajectory-on-control", trajectory_frames(rng, run_id)


def trajectory_frames(rng: random.Random, run_id: str, t: int = 20, b: int = 16) -> Frames:
    """A plausible TRAJECTORY of ``run_id`` with one thing wrong (array shapes, dtypes, values or meta)."""
    arrays: dict[str, tuple[str, list[int]]] = {
        "obs": ("<i2", [t + 1, b, 9, 9]), "actions": ("<i8", [t, b]), "behaviour_logp": ("<f4", [t, b]),
        "rewards": ("<f4", [t, b]), "terminated": ("|b1", [t, b]), "truncated": ("|b1", [t, b]),
        "trunc_obs": ("<i2", [0, 9, 9]), "trunc_index": ("<i8", [0])}
    what = rng.randrange(6)
    key = rng.choice(sorted(arrays))
    if what == 0:
        dt, shape = arrays[key]
        arrays[key] = (dt, [max(0, d + rng.choice((-1, 1, 7))) for d in shape])
    elif what == 1:
        arrays[key] = (rng.choice(("<f8", "|u1", "<i4", "|b1")), arrays[key][1])
    elif what == 2:
        del arrays[key]
    schema, frames = [], []
    for k, (dt, shape) in arrays.items():
        size = 1
        for d in shape:
            size *= d
        nbytes = size * int(dt[-1])
        schema.append([k, dt, shape])
        fill = b"\xff" if what == 3 else b"\x00"  # 3: out-of-range actions, NaN rewards, ...
        frames.append(fill * nbytes)
    meta: dict[str, Any] = {"run": run_id, "task": "Room-Random-5x5", "actor_id": 0, "episodes": []}
    if what == 4:
        meta[rng.choice(("run", "task", "actor_id", "episodes"))] = rng.choice((None, 3, "", [1], {"r": "x"}, "nope"))
    if what == 5:
        meta["episodes"] = rng.choice(([{"return": "x"}], [None] * 50, [{"return": 1e308, "length": -1}], "all"))
    sender = rng.choice(FAKE_SENDERS) if rng.random() < 0.8 else f"fuzz-{rng.randrange(1 << 30):x}"
    head = _pack(_header(rng, 4, s=sender, i=rng.choice((0, 1, -1, 1 << 40)), q=rng.choice((0, -1, rng.randrange(1 << 20))),
                         p=rng.choice((0, -1, 1 << 40)), m=meta, a=schema))
    return [head, *frames]


def trajectory_message(rng: random.Random, run_id: str) -> tuple[str, Frames]:
    """A malformed message for the trajectory PULL socket."""
    if rng.random() < 0.6:
        return generic_malformed(rng, 4)
    if rng.random() < 0.1:
        return "wrong-kind", [_pack(_header(rng, rng.choice((1, 3, 5, 7, 9, 13))))]
    return "bad-trajectory", trajectory_frames(rng, run_id)


def subscription_message(rng: random.Random) -> tuple[str, Frames]:
    """What an XSUB can send to a PUB: (un)subscriptions, and frames that are neither."""
    c = rng.randrange(6)
    topic = _randbytes(rng, rng.choice((0, 1, 8, 64, 255)))
    if c in (0, 1):
        return "subscribe", [b"\x01" + topic]
    if c == 2:
        return "unsubscribe", [b"\x00" + topic]
    if c == 3:
        return "not-a-subscription", [bytes([rng.randrange(2, 256)]) + topic]
    if c == 4:
        return "empty", [b""]
    return "multipart", [b"\x01" + topic, _randbytes(rng, 32), b""]


def raw_tcp_garbage(rng: random.Random, endpoint: str) -> str:
    """Open a plain TCP connection to ``endpoint`` and send garbage (or a ZMTP signature, then garbage)."""
    host, port = endpoint[len("tcp://"):].rsplit(":", 1)
    try:
        with socket.create_connection((host, int(port)), timeout=1.0) as s:
            if rng.random() < 0.5:
                s.sendall(b"\xff" + b"\x00" * 8 + b"\x7f" + bytes([3, rng.randrange(256)]) + _randbytes(rng, 200))
            else:
                s.sendall(_randbytes(rng, rng.randrange(1, 512)))
            s.settimeout(0.2)
            try:
                s.recv(64)
            except OSError:
                pass
        return "raw-tcp"
    except OSError:
        return "raw-tcp-refused"


# -- one port ------------------------------------------------------------------------------------------
class PortFuzzer:
    """Sends ``frames`` messages to one learner endpoint; checks STATUS ten times on the way."""

    def __init__(self, port: str, endpoint: str, control: str, run_id: str, frames: int, seed: int,
                 max_seconds: float, status_security: Any = None, refused_expected: bool = False) -> None:
        self.port, self.endpoint, self.control, self.run_id = port, endpoint, control, run_id
        self.frames, self.max_seconds, self.status_security = frames, max_seconds, status_security
        self.rng = random.Random(f"{seed}-{port}")
        self.ctx = zmq.Context()
        self.sock: Optional[zmq.Socket] = None
        self.categories: collections.Counter = collections.Counter()
        self.sent = self.frames_sent = self.timeouts = self.replies = self.reply_bytes = 0
        self.status: list[dict[str, Any]] = []
        self.linger_ms = 0 if refused_expected else 10_000
        self.refused_expected = refused_expected

    def _socket(self) -> zmq.Socket:
        kind = {"control": zmq.DEALER, "trajectories": zmq.PUSH}.get(self.port, zmq.XSUB)
        s = self.ctx.socket(kind)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.SNDTIMEO, 0 if self.refused_expected else 2000)
        s.setsockopt(zmq.SNDHWM, 1000)
        s.setsockopt(zmq.RCVHWM, 100)
        s.connect(self.endpoint)
        return s

    def _message(self) -> tuple[str, Frames]:
        if self.port == "control":
            return control_message(self.rng, self.run_id)
        if self.port == "trajectories":
            return trajectory_message(self.rng, self.run_id)
        return subscription_message(self.rng)

    def _drain(self) -> None:
        assert self.sock is not None
        if self.port == "trajectories":
            return
        while True:
            try:
                parts = self.sock.recv_multipart(zmq.NOBLOCK, copy=False)
            except zmq.Again:
                return
            self.replies += 1
            self.reply_bytes += sum(len(p.buffer) for p in parts)

    def check_status(self) -> dict[str, Any]:
        """STATUS now: answered?, latency, and the counters it carries."""
        meta, latency, err = learner_status(self.control, 10.0, self.status_security)
        rec = {"at_message": self.sent, "answered": meta is not None, "latency_s": round(latency, 3), "error": err}
        if meta is not None:
            rec["protocol"] = meta.get("protocol")
            rec["actors_known"] = len(meta.get("actors", []))
        self.status.append(rec)
        return rec

    def run(self) -> dict[str, Any]:
        """Fuzz until ``frames`` messages are sent or ``max_seconds`` pass."""
        t0 = time.monotonic()
        every = max(1, self.frames // 10)
        prog = Progress(f"fuzz {self.port}", self.frames, every_s=10.0)
        try:
            self.sock = self._socket()
            while self.sent < self.frames and time.monotonic() - t0 < self.max_seconds:
                if self.port == "control" and self.sent and self.sent % 500 == 0:
                    self.sock.close(linger=self.linger_ms)
                    self.sock = self._socket()  # a new identity: a new peer for the ROUTER
                if self.rng.random() < 0.005:
                    cat = raw_tcp_garbage(self.rng, self.endpoint)
                    frames: Frames = []
                else:
                    cat, frames = self._message()
                self.categories[cat] += 1
                if frames:
                    try:
                        self.sock.send_multipart(frames)
                        self.frames_sent += len(frames)
                    except zmq.Again:
                        self.timeouts += 1
                        if self.refused_expected:  # nothing gets through: a fresh connection, a fresh handshake
                            self.sock.close(0)
                            self.sock = self._socket()
                self.sent += 1
                self._drain()
                if self.sent % every == 0:
                    self.check_status()
                prog.update(self.sent, f"{self.timeouts} send timeouts, {self.replies} replies")
        finally:
            if self.sock is not None:  # deliver what is still queued (bounded), or the count above is wrong
                self.sock.close(linger=self.linger_ms)
            self.ctx.term()
        wall = time.monotonic() - t0
        return {"messages": self.sent, "frames": self.frames_sent, "wall_s": round(wall, 2),
                "rate_per_s": round(self.sent / max(1e-9, wall), 1), "send_timeouts": self.timeouts,
                "replies": self.replies, "reply_bytes": self.reply_bytes, "categories": dict(self.categories),
                "status_during": self.status, "complete": self.sent >= self.frames}


# -- the learner under test ------------------------------------------------------------------------------
class Target:
    """A ``dpnet run`` being fuzzed: its process group, run directory and learner."""

    def __init__(self, run_dir: str, cfg: dict[str, Any], curve: bool, flags: dict[str, bool]) -> None:
        self.run_dir, self.curve, self.cfg, self.flags = run_dir, curve, cfg, flags
        self.keys: Optional[str] = None
        os.makedirs(run_dir, exist_ok=True)
        self.cfg_path = os.path.join(run_dir, "bench-config.yaml")
        with open(self.cfg_path, "w", encoding="utf-8") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
        self.proc: Optional[subprocess.Popen] = None
        self.endpoints: dict[str, str] = {}
        self.pid = 0
        self.security: Any = None

    def start(self, timeout_s: float = 180.0) -> None:
        """Start the run and wait until the learner is bound, its actors train and it answers STATUS."""
        argv = DPNET + ["run", self.cfg_path, "--run-dir", self.run_dir]
        if self.curve and self.flags["run_keys"]:
            self.keys = os.path.join(self.run_dir, "keys")
            r = subprocess.run(DPNET + ["keys", "generate", self.keys], check=False, cwd=ROOT, capture_output=True,
                               text=True, timeout=60)
            if r.returncode != 0:
                raise RuntimeError(f"dpnet keys generate failed: {r.stderr.strip()}")
            argv += ["--keys", self.keys]
        elif self.curve:  # `dpnet run` makes throw-away keys in RUN_DIR/keys by default
            self.keys = os.path.join(self.run_dir, "keys")
        elif self.flags["run_insecure"]:
            argv.append("--insecure")  # the plain-TCP learner
        self.proc = start_group(argv, self.run_dir + ".out")
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and self.proc.poll() is None:
            if self.keys and self.security is None:
                if not os.path.exists(os.path.join(self.keys, "admin.key_secret")):
                    time.sleep(0.5)
                    continue
                from protocol.auth import Security, load_client_keys

                self.security = Security.client(load_client_keys(self.keys, "admin"))
            eps = read_json(os.path.join(self.run_dir, "endpoints.json"))
            sup = read_json(os.path.join(self.run_dir, "supervisor.json"))
            recs = [r for r in read_metrics(self.run_dir) if (r.get("perf/sps") or 0) > 0]
            if isinstance(eps, dict) and isinstance(sup, dict) and recs:
                self.endpoints, self.pid = eps, int(sup["learner"]["pids"][-1])
                meta, _lat, err = learner_status(eps["control"], 10.0, self.security)
                if meta is not None and meta.get("current"):
                    self.run_id = meta["current"]["run_id"]
                    return
            time.sleep(1.0)
        raise RuntimeError(f"the learner in {self.run_dir} did not start training within {timeout_s:g}s "
                           f"(see {self.run_dir}.out)")

    @property
    def log_every_s(self) -> float:
        """The run's metrics interval (``learner.log_every_s``, default 10 s)."""
        return float((self.cfg.get("learner") or {}).get("log_every_s", 10.0))

    def log_bytes(self) -> int:
        """Size of the learner's log file."""
        try:
            return os.path.getsize(os.path.join(self.run_dir, "logs", "learner.log"))
        except OSError:
            return 0

    def alive(self) -> bool:
        """Whether the learner process is still there."""
        return bool(self.pid) and pid_alive(self.pid)

    def sps(self, t_from: float, t_to: float) -> dict[str, Any]:
        """``perf/sps`` of the metrics records written between two time.time() values."""
        vals = [r["perf/sps"] for r in read_metrics(self.run_dir)
                if "perf/sps" in r and t_from <= r.get("time", 0) <= t_to and r["perf/sps"] is not None]
        return {"records": len(vals), "mean": round(sum(vals) / len(vals), 1) if vals else None,
                "min": round(min(vals), 1) if vals else None}

    def last_metrics(self) -> dict[str, Any]:
        """The newest ``perf/sps`` record."""
        recs = [r for r in read_metrics(self.run_dir) if "perf/sps" in r]
        return recs[-1] if recs else {}

    def stop(self) -> dict[str, Any]:
        """Ctrl-C the run (checkpoint, accounting), wait for it, then make sure nothing is left."""
        if self.proc is None:
            return {}
        try:
            if self.proc.poll() is None:
                self.proc.send_signal(signal.SIGINT)
                try:
                    self.proc.wait(90)
                except subprocess.TimeoutExpired:
                    pass
            rc = self.proc.poll()
        finally:
            stop_group(self.proc)
        return {"returncode": rc, "accounting": read_json(os.path.join(self.run_dir, "accounting.json")),
                "summary": read_json(os.path.join(self.run_dir, "summary.json"))}


def wait(seconds: float, label: str, target: Target) -> None:
    """Sleep ``seconds`` (bounded), printing a line every 10 s."""
    t0 = time.monotonic()
    prog = Progress(label, seconds, unit="s")
    while time.monotonic() - t0 < seconds:
        time.sleep(max(0.0, min(1.0, seconds - (time.monotonic() - t0))))
        last = target.last_metrics()
        prog.update(time.monotonic() - t0, f"step {last.get('step', 0):,} SPS {last.get('perf/sps', 0):.0f}")


def fuzz_target(args: argparse.Namespace, target: Target, label: str) -> dict[str, Any]:
    """Warm-up window, every port in turn (with a settling pause), the after window; returns the figures."""
    out: dict[str, Any] = {"label": label, "endpoints": target.endpoints, "learner_pid": target.pid, "ports": {}}
    wait(args.window, f"{label}: before", target)
    t_before = time.time()
    out["sps_before"] = target.sps(t_before - args.window, t_before)
    out["rss_kb_before"] = rss_kb(target.pid)
    meta0, lat0, _e = learner_status(target.endpoints["control"], 10.0, target.security)
    out["status_before"] = {"latency_s": round(lat0, 3), "protocol": (meta0 or {}).get("protocol"),
                            "actors_known": len((meta0 or {}).get("actors", []))}
    print(f"[{label}] before: SPS {out['sps_before']} RSS {out['rss_kb_before']} KiB", flush=True)
    for port in args.ports:
        rss0, log0 = rss_kb(target.pid), target.log_bytes()
        t0 = time.time()
        fz = PortFuzzer(port, target.endpoints[port], target.endpoints["control"], target.run_id, args.frames,
                        args.seed, args.max_seconds_per_port, target.security, refused_expected=target.curve)
        pre = fz.check_status()  # the counters at the start of this port
        fz.status.clear()
        res = fz.run()
        t1 = time.time()
        time.sleep(args.settle)  # queued malformed traffic is still being read
        res["sps_during"] = target.sps(t0, t1 + args.settle + target.log_every_s)  # a record covers the interval before it
        res["learner_alive"] = target.alive()
        after = fz.check_status() if res["learner_alive"] else {"answered": False, "error": "learner process gone"}
        res["status_after"] = after
        res["rss_kb_before"], res["rss_kb_after"] = rss0, rss_kb(target.pid)
        res["learner_log_bytes_added"] = target.log_bytes() - log0
        p0 = pre.get("protocol") or {}
        res["learner_counters_delta"] = ({k: v - p0.get(k, 0) for k, v in (after.get("protocol") or {}).items()}
                                         if after.get("protocol") else None)
        res["crashed"] = not (res["learner_alive"] and after.get("answered"))
        out["ports"][port] = res
        lat = [s["latency_s"] for s in res["status_during"] if s["answered"]]
        print(f"[{label}] {port}: {res['messages']:,} messages ({res['frames']:,} frames) in {res['wall_s']}s, "
              f"{res['send_timeouts']} send timeouts | learner {'alive' if res['learner_alive'] else 'DEAD'}, STATUS "
              f"{'answered' if after.get('answered') else 'NOT answered: ' + str(after.get('error'))} | STATUS during: "
              f"{len(lat)}/{len(res['status_during'])} answered, max {max(lat) if lat else None}s | RSS {rss0} -> "
              f"{res['rss_kb_after']} KiB | SPS during {res['sps_during']['mean']} | actors known "
              f"{after.get('actors_known')} | learner.log +{res['learner_log_bytes_added']:,} B | counters "
              f"{res['learner_counters_delta']}", flush=True)
        if res["crashed"]:
            break
    wait(args.window, f"{label}: after", target)
    t_after = time.time()
    out["sps_after"] = target.sps(t_after - args.window, t_after)
    out["rss_kb_after"] = rss_kb(target.pid)
    out["actors_alive_after"] = target.last_metrics().get("actors/alive")
    print(f"[{label}] after: SPS {out['sps_after']} RSS {out['rss_kb_after']} KiB, actors alive "
          f"{out['actors_alive_after']}", flush=True)
    return out


def check_accounting(acc: Optional[dict[str, Any]]) -> dict[str, Any]:
    """Malformed count, senders (real and fuzz), and whether received == sum of fates for each."""
    if not acc:
        return {"accounting_json": False}
    fates = ("batched", "discarded", "dropped_lag", "dropped_task", "rejected", "leftover")
    bad = {k: s for k, s in acc.get("senders", {}).items() if sum(int(s.get(f, 0)) for f in fates) != s.get("received")}
    fuzz = {k: s for k, s in acc.get("senders", {}).items() if k.startswith("fuzz-")}
    return {"accounting_json": True, "malformed": acc.get("malformed"), "unrolls_other_run": acc.get("unrolls_other_run"),
            "senders": len(acc.get("senders", {})), "fuzz_senders": len(fuzz),
            "fuzz_received": sum(int(s.get("received", 0)) for s in fuzz.values()),
            "fuzz_rejected": sum(int(s.get("rejected", 0)) for s in fuzz.values()),
            "fuzz_batched": sum(int(s.get("batched", 0)) for s in fuzz.values()),
            "fates_add_up": not bad, "not_adding_up": bad}


def cli_flags() -> dict[str, bool]:
    """Which CURVE flags this checkout's CLI has: ``dpnet learner --keys``, ``dpnet run --keys`` and
    ``dpnet run --insecure`` (present when ``dpnet run`` is CURVE by default, with throw-away keys)."""
    helps = {}
    for sub in ("run", "learner"):
        r = subprocess.run(DPNET + [sub, "--help"], check=False, cwd=ROOT, capture_output=True, text=True, timeout=60)
        helps[sub] = r.stdout
    return {"learner_keys": "--keys" in helps["learner"], "run_keys": "--keys" in helps["run"],
            "run_insecure": "--insecure" in helps["run"]}


def one_target(args: argparse.Namespace, cfg: dict[str, Any], label: str, curve: bool,
               flags: dict[str, bool]) -> dict[str, Any]:
    """Start a run (plain TCP, or CURVE with the fuzzer holding no keys), fuzz it, stop it; the figures."""
    run_dir = os.path.join(bench_dir(), f"{args.name}-{label}-{time.strftime('%Y%m%d-%H%M%S')}")
    target = Target(run_dir, cfg, curve, flags)
    try:
        print(f"[{label}] starting dpnet run in {run_dir}", flush=True)
        target.start()
        out = fuzz_target(args, target, label)
    finally:
        end = target.stop()
    out["run_dir"] = run_dir
    out["returncode"] = end.get("returncode")
    out["final_state"] = (end.get("summary") or {}).get("state")
    out["accounting"] = acc = check_accounting(end.get("accounting"))
    traj = out["ports"].get("trajectories")
    if traj and acc.get("accounting_json") and not curve:
        zmq_msgs = traj["messages"] - traj["categories"].get("raw-tcp", 0) - traj["categories"].get("raw-tcp-refused", 0) \
            - traj["send_timeouts"]
        counted = acc["malformed"] + acc["unrolls_other_run"] + acc["fuzz_received"]
        acc["trajectory_messages_sent"], acc["trajectory_messages_counted"] = zmq_msgs, counted
        # a raw TCP connection that does not start with the ZMTP signature is read as ZMTP/1.0 framing, so
        # its garbage can arrive as (malformed) messages: up to a few per raw connection may be extra
        acc["raw_tcp_connections"] = traj["categories"].get("raw-tcp", 0)
        acc["every_trajectory_message_counted"] = counted >= zmq_msgs
    print(f"[{label}] stopped: exit {out['returncode']}, state {out['final_state']}, accounting {out['accounting']}",
          flush=True)
    return out


def parse_args() -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=os.path.join(ROOT, "curricula", "minihack-room-quick.yaml"))
    p.add_argument("--steps", type=int, default=20_000_000, help="run budget (the run is stopped after fuzzing)")
    p.add_argument("--frames", type=int, default=100_000, help="malformed messages per port")
    p.add_argument("--ports", default=",".join(PORTS), help="comma-separated subset of " + ",".join(PORTS))
    p.add_argument("--window", type=float, default=30.0, help="seconds of SPS before and after fuzzing")
    p.add_argument("--settle", type=float, default=3.0, help="seconds after each port before checking")
    p.add_argument("--max-seconds-per-port", type=float, default=600.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--curve", action="store_true", help="also fuzz a learner with CURVE keys (needs --keys)")
    p.add_argument("--name", default="fuzz", help="results file name (benchmarks/results/NAME.json)")
    a = p.parse_args()
    a.ports = [x for x in a.ports.split(",") if x]
    if not a.ports or any(x not in PORTS for x in a.ports) or a.frames < 1:
        p.error(f"--ports must name some of {PORTS}; --frames >= 1")
    return a


def main() -> int:
    """Fuzz a plain learner, then (``--curve``) a CURVE one; print and write the figures."""
    args = parse_args()
    interrupt_on_sigterm()
    cfg = scaled_config(args.config, args.steps)
    out: dict[str, Any] = {"config": args.config, "steps": args.steps, "frames_per_port": args.frames,
                           "seed": args.seed, "ports": args.ports}
    flags = out["cli_flags"] = cli_flags()
    if not flags["run_insecure"] and flags["run_keys"]:
        print("note: this `dpnet run` has --keys but no --insecure; the plain target runs without keys", flush=True)
    out["plain"] = one_target(args, cfg, "plain", False, flags)
    if args.curve:
        if flags["learner_keys"] and (flags["run_keys"] or flags["run_insecure"]):
            out["curve"] = one_target(args, cfg, "curve", True, flags)
        else:
            print("CURVE mode is not available: `dpnet learner` has no --keys flag (or `dpnet run` cannot start a "
                  "CURVE learner) yet; skipped", flush=True)
            out["curve"] = {"skipped": "no --keys flag in dpnet learner / no CURVE dpnet run"}
    crashed = [f"{k}:{p}" for k in ("plain", "curve") if isinstance(out.get(k), dict)
               for p, r in out[k].get("ports", {}).items() if r.get("crashed")]
    out["crashes"] = crashed
    print(f"crashes: {crashed or 'none'}")
    print(f"wrote {save_results(args.name, out)}")
    return 1 if crashed else 0


if __name__ == "__main__":
    run_main(main)
