"""``dpnet watch ADDR|RUN_DIR``: a live terminal dashboard of a learner, or the replay of a run directory.

``ADDR`` (``tcp://HOST:PORT`` or ``ipc://PATH``): subscribe to the learner's metrics PUB socket and,
every ``--status-every`` seconds, ask it for STATUS (run name, budget, curriculum, actors). A watcher
that joins late sees the records published from then on (PUB/SUB), plus the STATUS numbers at once.
A learner started with ``--keys`` needs ``--keys DIR`` here too (the admin pair and ``learner.key``);
without them every STATUS goes unanswered and the dashboard says the learner may require CURVE keys.

``RUN_DIR``: replay ``metrics.jsonl`` (and ``evaluations.json`` when recorded) to the run's final
state, then exit; with ``--follow``, keep reading what the learner appends until the run ends.

On a TTY the dashboard is drawn with rich (:mod:`deploy.watch_render`); otherwise, or with ``--plain``,
one line per record and per evaluation is printed. Ctrl-C ends it cleanly (exit code 0).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from typing import Any, Iterator, Optional, Sequence, TextIO

from deploy.report_data import load_tasks_and_schedule
from deploy.report_formats import evaluations_from_file
from deploy.watch_render import dashboard, eval_line, progress_line, task_table_lines
from deploy.watch_state import WatchState

# ("record", dict) | ("eval", Evaluation) | ("status", STATUS meta) | ("error", str) | ("idle", None) | ("end", None)
Event = tuple[str, Any]


class RunDirSource:
    """Records from a run directory: everything at once, then (``follow``) what gets appended."""

    def __init__(self, run_dir: str, follow: bool = False) -> None:
        self.run_dir, self.follow = run_dir, follow
        self.metrics = os.path.join(run_dir, "metrics.jsonl")
        self._pos, self._partial = 0, ""
        self._evals_seen = -1
        self._eval_mtime = 0.0

    def prime(self, state: WatchState) -> None:
        """Tasks, schedule and name from the run's config and summary."""
        state.set_run_info(*load_tasks_and_schedule(self.run_dir))
        state.name = os.path.basename(os.path.normpath(self.run_dir))
        summary = self._summary()
        if summary:
            state.name, state.run_id = str(summary.get("name", state.name)), str(summary.get("run_id", ""))

    def _summary(self) -> Optional[dict[str, Any]]:
        try:
            with open(os.path.join(self.run_dir, "summary.json"), encoding="utf-8") as f:
                return json.load(f)
        except (OSError, json.JSONDecodeError):
            return None

    def _new_records(self) -> list[dict[str, Any]]:
        try:
            with open(self.metrics, encoding="utf-8") as f:
                f.seek(self._pos)
                chunk = f.read()
                self._pos = f.tell()
        except FileNotFoundError:
            return []
        lines = (self._partial + chunk).split("\n")
        self._partial = lines.pop()  # an unfinished last line waits for the rest
        out = []
        for line in filter(str.strip, lines):
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:  # a damaged line: skip it, as read_jsonl does
                continue
        return out

    def _new_evaluations(self) -> list[Any]:
        path = os.path.join(self.run_dir, "evaluations.json")
        try:
            mtime = os.path.getmtime(path)
            if mtime == self._eval_mtime:
                return []
            with open(path, encoding="utf-8") as f:
                evals = evaluations_from_file(json.load(f))
            self._eval_mtime = mtime
        except (OSError, json.JSONDecodeError):
            return []
        new = [e for e in evals if e.step > self._evals_seen]
        if new:
            self._evals_seen = new[-1].step
        return new

    def events(self, state: WatchState, poll_s: float = 0.5) -> Iterator[Event]:
        """Yield events until the records are exhausted (or, following, until the run has finished)."""
        while True:
            finished = self._summary() is not None  # read first: records written before it are complete
            evals = self._new_evaluations()
            if evals or self._evals_seen >= 0:
                state.tracker = None  # evaluations.json is the authority
            merged: list[tuple[int, int, Event]] = [(int(r.get("step", 0)), 0, ("record", r))
                                                    for r in self._new_records()]
            merged += [(e.step, 1, ("eval", e)) for e in evals]
            for _, _, ev in sorted(merged, key=lambda x: (x[0], x[1])):
                yield ev
            if finished or not self.follow:
                if finished:
                    state.mark_finished(str((self._summary() or {}).get("state", "finished")))
                yield ("end", None)
                return
            time.sleep(poll_s)
            yield ("idle", None)  # lets the caller react (Ctrl-C, a deadline) while nothing new arrives

    def close(self) -> None:
        """Nothing to release."""


class SocketSource:
    """Records from a learner's metrics PUB socket, plus periodic STATUS requests on its control socket."""

    def __init__(self, address: str, status_every_s: float = 5.0, status_timeout_s: float = 1.0,
                 keys: Optional[str] = None) -> None:
        import zmq

        from protocol.auth import Security, load_client_keys
        from protocol.endpoints import derive_endpoints
        from protocol.sockets import make_sub

        self.endpoints = derive_endpoints(address)
        self.status_every_s, self.status_timeout_s = status_every_s, status_timeout_s
        # keys: a directory with admin.key_secret and learner.key: CURVE on both sockets (AuthError if unusable)
        self.security = Security.client(load_client_keys(keys, "admin")) if keys else None
        self.ctx = zmq.Context()
        self.sub = make_sub(self.ctx, self.endpoints.metrics, hwm=1000, security=self.security)
        self._next_status = 0.0

    def prime(self, state: WatchState) -> None:
        """Nothing to read before the first event."""

    def _status(self) -> Event:
        from protocol.control import request
        from protocol.errors import ProtocolError, TransportError
        from protocol.messages import Kind, Message

        try:
            reply = request(self.endpoints.control, Message(Kind.STATUS), timeout_s=self.status_timeout_s,
                            ctx=self.ctx, security=self.security)
        except (TransportError, ProtocolError) as exc:
            hint = ("; are these the learner's keys?" if self.security is not None
                    else "; does it require CURVE keys? pass --keys DIR")
            return ("error", f"learner not answering STATUS ({str(exc).split(' (')[0]}{hint})")
        return ("status", reply.meta) if reply.kind == Kind.REPLY else ("error", str(reply.meta.get("error")))

    def events(self, state: WatchState, poll_s: float = 0.25) -> Iterator[Event]:
        """Yield records as they arrive and STATUS replies as they are due; runs until closed."""
        import zmq

        from protocol.errors import ProtocolError
        from protocol.messages import Kind
        from protocol.sockets import recv

        while True:
            if self.status_every_s > 0 and time.monotonic() >= self._next_status:
                self._next_status = time.monotonic() + self.status_every_s
                yield self._status()
            if self.sub.poll(int(poll_s * 1000), zmq.POLLIN):
                try:
                    msg = recv(self.sub, flags=zmq.NOBLOCK)
                except (zmq.Again, ProtocolError):
                    continue
                if msg.kind == Kind.METRICS and isinstance(msg.meta, dict):
                    yield ("record", dict(msg.meta))
            else:
                yield ("idle", None)

    def close(self) -> None:
        """Close every socket of the context without lingering (a Ctrl-C in the middle of a STATUS request
        can leave its socket open, and a plain ``term()`` would then wait for it forever)."""
        self.ctx.destroy(linger=0)


def _apply(state: WatchState, kind: str, payload: Any, out: Optional[TextIO]) -> None:
    """Fold an event into the state; in plain mode (``out``) print its line."""
    if kind == "record":
        ev = state.feed(payload)
        if out is not None:
            print(progress_line(state), file=out, flush=True)
            if ev is not None:
                print(eval_line(ev, state), file=out, flush=True)
    elif kind == "eval":
        state.add_evaluation(payload)
        if out is not None:
            print(eval_line(payload, state), file=out, flush=True)
    elif kind == "status":
        before = state.run_id
        state.apply_status(payload)
        if out is not None and state.run_id and state.run_id != before:
            budget = f"{state.total_steps:,} steps" if state.total_steps else "budget unknown"
            print(f"run {state.name} ({state.run_id}): {budget}, {len(state.tasks)} tasks", file=out, flush=True)
    elif kind == "error":
        state.learner_error = str(payload)
        if out is not None and not state.records:
            print(f"watch: {payload}", file=out, flush=True)


def _on_sigint(flag: threading.Event) -> Any:
    """Make SIGINT set ``flag`` (main thread only); returns the previous handler, or None if not installed."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, lambda _sig, _frame: flag.set())


def watch(target: str, out: Optional[TextIO] = None, plain: Optional[bool] = None, follow: bool = False,
          duration_s: Optional[float] = None, max_records: Optional[int] = None, status_every_s: float = 5.0,
          refresh_hz: float = 4.0, keys: Optional[str] = None) -> int:
    """Watch ``target`` (an address or a run directory) until it ends, a limit is hit, or Ctrl-C.

    ``out`` defaults to ``sys.stdout``. Returns the exit code: 0, or 2 when ``target`` is neither an
    existing directory nor an address.
    """
    from rich.console import Console
    from rich.live import Live

    out = out if out is not None else sys.stdout
    if os.path.isdir(target):
        source: Any = RunDirSource(target, follow)
    elif target.startswith(("tcp://", "ipc://")):
        from protocol.errors import TransportError

        try:
            source = SocketSource(target, status_every_s, keys=keys)
        except (ValueError, TransportError) as exc:  # a bad address, or unusable --keys
            print(f"dpnet watch: error: {exc}", file=sys.stderr)
            return 2
    else:
        print(f"dpnet watch: error: {target!r} is neither a run directory nor tcp://HOST:PORT / ipc://PATH",
              file=sys.stderr)
        return 2
    plain = plain if plain is not None else not out.isatty()
    state = WatchState(target)
    deadline = time.monotonic() + duration_s if duration_s else None
    console = Console(file=out)
    live = None if plain else Live(dashboard(state), console=console, refresh_per_second=refresh_hz)
    # Ctrl-C sets a flag that the loop reads between events (every poll, <= 0.25 s) rather than raising
    # KeyboardInterrupt wherever the main thread happens to be (inside rich's renderer or a zmq call)
    interrupted = threading.Event()
    previous = _on_sigint(interrupted)
    try:
        source.prime(state)
        if plain:
            print(f"watching {target}", file=out, flush=True)
        elif live is not None:
            live.start()
        for kind, payload in source.events(state):
            if interrupted.is_set():
                break
            if kind == "end":
                break
            _apply(state, kind, payload, out if plain else None)
            if live is not None:
                live.update(dashboard(state))
            if (max_records and state.records >= max_records) or (deadline and time.monotonic() >= deadline):
                break
    except KeyboardInterrupt:
        interrupted.set()
    finally:
        if interrupted.is_set():
            state.state_text = "stopped (Ctrl-C)"
        source.close()
        if live is not None:
            live.update(dashboard(state))
            live.stop()
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
    if plain:
        for line in task_table_lines(state):
            print(line, file=out)
        print(f"watch: {state.state_text} after {state.records} records", file=out, flush=True)
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    """`dpnet watch`."""
    return watch(args.target, plain=True if args.plain else None, follow=args.follow, duration_s=args.duration,
                 max_records=args.max_records, status_every_s=args.status_every, refresh_hz=args.refresh,
                 keys=args.keys)


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dpnet watch`` on ``subparsers``."""
    from deploy.subcommand import float_from, int_in, positive_float

    p = subparsers.add_parser("watch", help="live dashboard of a learner (ADDR) or replay of a run directory")
    p.add_argument("target", metavar="ADDR|RUN_DIR", help="tcp://HOST:PORT / ipc://PATH of a learner, or a run directory")
    p.add_argument("--plain", action="store_true", help="print plain lines even on a terminal")
    p.add_argument("--follow", action="store_true", help="RUN_DIR: keep reading new records until the run ends")
    p.add_argument("--duration", type=positive_float, default=None, metavar="S", help="stop after S seconds")
    p.add_argument("--max-records", type=int_in(1), default=None, metavar="N", help="stop after N metric records")
    p.add_argument("--status-every", type=float_from(0.0, inclusive=True), default=5.0, metavar="S",
                   help="ADDR: ask the learner for STATUS every S seconds (0: never; default %(default)s)")
    p.add_argument("--refresh", type=positive_float, default=4.0, metavar="HZ", help="dashboard redraws per second")
    p.add_argument("--keys", default=None, metavar="DIR",
                   help="ADDR: CURVE keys (admin.key_secret and learner.key in DIR) of a learner started with --keys")
    p.set_defaults(fn=cmd_watch)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m deploy.watch ADDR|RUN_DIR [options]``."""
    from deploy.subcommand import run_subcommand

    return run_subcommand("watch", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
