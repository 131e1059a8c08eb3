"""Chaos benchmark: a ``dpnet run`` of a continual curriculum while actors and the learner are killed.

Drives ``dpnet run`` as a user would (``python -m deploy.cli run CONFIG --run-dir D``) and, during the run:

- SIGKILLs one actor process every ``--kill-every`` seconds (round robin over the actors, pids from
  ``D/supervisor.json``; the supervisor is expected to restart each one);
- SIGKILLs the learner ``--learner-kills`` times (default 2) at spread-out times. For a user "the learner
  was killed" means the learner process died without warning (the OOM killer, a ``kill -9``): the
  supervisor notices that its learner exited, stops the actors and exits with the learner's status, and
  the user continues the run with ``dpnet run --resume D``; that is what this script does.
  ``--learner-kill group`` instead SIGKILLs the supervisor's whole process group (supervisor, learner
  and actors at once: a power cut of the host), followed by the same resume;
- stops the learner with SIGSTOP for ``--stop-seconds`` (30) once, then SIGCONT (a frozen host: actors
  lose their heartbeat and must reconnect).

Events are spread over the first three quarters of the ``--minutes`` budget; each learner event waits
until the learner has reported training since the previous one. At the end of the budget a run still
going gets SIGINT (Ctrl-C: checkpoint, clean stop). Then it prints and writes
(``benchmarks/results/<--name>.json``):

- kills, stops, restarts (summed over every supervisor lifetime's ``supervisor.json``), resumes;
- unrolls sent / received / lost (sequence gaps and ``sent - received``) / fates, summed from each
  learner lifetime's ``accounting.json``, with the check ``received == sum of fates`` per sender; a
  SIGKILLed learner writes no ``accounting.json``, so for those lifetimes only the protocol totals of
  their last metrics record are shown;
- metric steps repeated or skipped across each resume (``metrics.jsonl`` ``perf/sps`` records, split by
  learner lifetime; the resume step from ``logs/learner.log``) and any field that marks resumed or
  superseded records;
- R_final (``results.json``) beside an undisturbed run's (``--baseline`` runs the same config first,
  reusing a finished baseline; ``--baseline-results FILE`` reuses one).

``--steps N`` scales the budget (``curriculum.steps_per_task`` and the step counts tied to it) in a copy of
the config written to the run directory. Everything started is in its own process group and is stopped
on exit, Ctrl-C or error. Traffic stays on loopback (``dpnet run`` picks a 127.0.0.1 address).

    python benchmarks/chaos.py --minutes 10 --baseline
    python benchmarks/chaos.py --minutes 2 --steps 200000 --checkpoint-every 15 --name chaos-short
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import re
import signal
import statistics
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Optional

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import yaml  # noqa: E402

from benchmarks.common import (QUICK_MINIHACK, RESULTS, Progress, bench_dir, interrupt_on_sigterm, paper_ewc,  # noqa: E402
                               parent_pid, pid_alive, read_json, read_metrics, run_main, save_results,
                               scaled_config, start_group, stop_group)

FATES = ("batched", "discarded", "dropped_lag", "dropped_task", "rejected", "leftover")
DPNET = [sys.executable, "-m", "deploy.cli"]


@dataclass
class Lifetime:
    """One supervisor (and so one learner) process of the run: started fresh or by ``--resume``."""

    index: int
    kind: str  # "start" | "resume"
    started: float  # time.time()
    pid: int = 0  # the supervisor's pid (= its process group)
    ended: Optional[float] = None
    returncode: Optional[int] = None
    end_cause: str = ""  # learner-kill | group-kill | finished | deadline | unexpected
    learner_pids: list = field(default_factory=list)
    supervisor: Optional[dict] = None  # its last supervisor.json
    accounting: Optional[dict] = None  # its accounting.json (None: the learner never wrote one)
    actor_kills: int = 0


@dataclass
class Event:
    """One disturbance."""

    t: float  # seconds since the chaos run started
    what: str  # kill-actor | kill-learner | kill-group | stop-learner | cont-learner
    pid: int
    detail: str = ""


class ChaosRun:
    """Runs ``dpnet run`` on ``config_path`` in ``run_dir`` and disturbs it on schedule."""

    def __init__(self, args: argparse.Namespace, config_path: str, run_dir: str) -> None:
        self.args, self.config_path, self.run_dir = args, config_path, run_dir
        self.proc: Optional[subprocess.Popen] = None
        self.lifetimes: list[Lifetime] = []
        self.events: list[Event] = []
        self.t0 = time.time()
        self.stopped_pid: Optional[int] = None
        self._actor_turn = 0
        self.unfired: list[str] = []

    # -- processes ---------------------------------------------------------------------------------
    def start(self, resume: bool) -> None:
        """Start ``dpnet run CONFIG --run-dir D`` or ``dpnet run --resume D`` in a new process group."""
        argv = DPNET + (["run", "--resume", self.run_dir] if resume else
                        ["run", self.config_path, "--run-dir", self.run_dir])
        lt = Lifetime(len(self.lifetimes), "resume" if resume else "start", time.time())
        self.proc = start_group(argv, os.path.join(self.run_dir, "..", os.path.basename(self.run_dir) + ".out"))
        lt.pid = self.proc.pid
        self.lifetimes.append(lt)
        print(f"  t={self.elapsed():6.1f}s  started {' '.join(argv[2:])} (pid {lt.pid})", flush=True)

    def elapsed(self) -> float:
        """Seconds since the chaos run started."""
        return time.time() - self.t0

    def supervisor_json(self) -> Optional[dict]:
        """The current supervisor's ``supervisor.json`` (only once it wrote this lifetime's)."""
        data = read_json(os.path.join(self.run_dir, "supervisor.json"))
        lt = self.lifetimes[-1]
        if not isinstance(data, dict) or self.proc is None:
            return None
        pids = data.get("learner", {}).get("pids", [])
        if not pids or parent_pid(int(pids[-1])) != self.proc.pid:
            return lt.supervisor  # still the previous lifetime's file (or its learner is gone)
        lt.supervisor = data
        lt.learner_pids = list(pids)
        return data

    def learner_pid(self) -> Optional[int]:
        """The current learner's pid if it is alive and a child of the current supervisor."""
        data = self.supervisor_json()
        if not data or self.proc is None:
            return None
        pid = int(data["learner"]["pids"][-1])
        return pid if pid_alive(pid) and parent_pid(pid) == self.proc.pid else None

    def trained_since(self, t: float) -> bool:
        """Whether the learner wrote a throughput record with steps after ``t`` (time.time())."""
        for rec in reversed(read_metrics(self.run_dir)):
            if rec.get("time", 0) <= t:
                return False
            if "perf/sps" in rec and (rec.get("perf/sps") or 0) > 0:
                return True
        return False

    def kill_actor(self) -> bool:
        """SIGKILL the next actor in turn (its newest pid, if alive and the supervisor's child)."""
        data = self.supervisor_json()
        if not data or self.proc is None:
            return False
        names = sorted(data.get("actors", {}))
        for _ in range(len(names)):
            name = names[self._actor_turn % len(names)]
            self._actor_turn += 1
            pids = data["actors"][name].get("pids", [])
            pid = int(pids[-1]) if pids else 0
            if pid and pid_alive(pid) and parent_pid(pid) == self.proc.pid:
                os.kill(pid, signal.SIGKILL)
                self.lifetimes[-1].actor_kills += 1
                self.events.append(Event(self.elapsed(), "kill-actor", pid, name))
                return True
        return False

    def kill_learner(self) -> bool:
        """SIGKILL the learner (``--learner-kill learner``) or the whole process group (``group``)."""
        pid = self.learner_pid()
        if pid is None or self.proc is None:
            return False
        if self.args.learner_kill == "group":
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.events.append(Event(self.elapsed(), "kill-group", self.proc.pid, f"learner {pid}"))
        else:
            os.kill(pid, signal.SIGKILL)
            self.events.append(Event(self.elapsed(), "kill-learner", pid))
        print(f"  t={self.elapsed():6.1f}s  SIGKILL learner {pid} ({self.args.learner_kill})", flush=True)
        return True

    def stop_learner(self) -> bool:
        """SIGSTOP the learner."""
        pid = self.learner_pid()
        if pid is None:
            return False
        os.kill(pid, signal.SIGSTOP)
        self.stopped_pid = pid
        self.events.append(Event(self.elapsed(), "stop-learner", pid))
        print(f"  t={self.elapsed():6.1f}s  SIGSTOP learner {pid} for {self.args.stop_seconds:g}s", flush=True)
        return True

    def cont_learner(self) -> None:
        """SIGCONT the stopped learner."""
        if self.stopped_pid is not None:
            try:
                os.kill(self.stopped_pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
            self.events.append(Event(self.elapsed(), "cont-learner", self.stopped_pid))
            print(f"  t={self.elapsed():6.1f}s  SIGCONT learner {self.stopped_pid}", flush=True)
            self.stopped_pid = None

    def end_lifetime(self, cause: str) -> None:
        """Record how the current supervisor ended and keep its accounting.json (if its learner wrote one)."""
        lt = self.lifetimes[-1]
        assert self.proc is not None
        lt.returncode, lt.ended = self.proc.returncode, time.time()
        lt.end_cause = cause
        final = read_json(os.path.join(self.run_dir, "supervisor.json"))  # rewritten as it exited
        if isinstance(final, dict) and lt.learner_pids and final.get("learner", {}).get("pids") == lt.learner_pids:
            lt.supervisor = final
        path = os.path.join(self.run_dir, "accounting.json")
        if os.path.exists(path) and os.path.getmtime(path) >= lt.started:
            lt.accounting = read_json(path)
        print(f"  t={self.elapsed():6.1f}s  supervisor {lt.pid} exited {lt.returncode} ({cause}); "
              f"accounting.json {'written' if lt.accounting else 'not written'}", flush=True)

    def close(self) -> None:
        """Stop everything still running (SIGCONT first: a stopped learner cannot exit)."""
        if self.stopped_pid is not None:
            self.cont_learner()
        if self.proc is not None:
            stop_group(self.proc)

    # -- the schedule ------------------------------------------------------------------------------
    def run(self) -> None:
        """Run and disturb until the run finishes or the budget ends (bounded in time and in restarts)."""
        a = self.args
        budget = 60.0 * a.minutes
        n = a.learner_kills
        plan = [(budget * (0.15 + 0.6 * (i + 0.5) / n), "kill") for i in range(n)]
        plan.append((budget * (0.45 if n != 1 else 0.3), "stop"))
        plan.sort()
        max_lifetimes = n + 3  # the kills' resumes, plus a few for unexpected exits
        next_actor_kill = a.kill_every
        last_event_end = time.time()
        cont_at: Optional[float] = None
        expecting_exit: Optional[str] = None
        exit_deadline = 0.0
        interrupted = False
        prog = Progress("chaos", budget, every_s=10.0, unit="s")
        self.start(resume=False)
        while True:
            assert self.proc is not None
            now_e = self.elapsed()
            prog.update(min(now_e, budget), self._progress_text())
            if cont_at is not None and time.time() >= cont_at:
                self.cont_learner()
                cont_at, last_event_end = None, time.time()
            rc = self.proc.poll()
            if rc is not None:  # the supervisor is gone
                if cont_at is not None:
                    cont_at, self.stopped_pid = None, None
                cause = expecting_exit or ("finished" if rc == 0 else "deadline" if interrupted else "unexpected")
                self.end_lifetime(cause)
                stop_group(self.proc, grace_s=2.0)  # nothing of it may linger
                expecting_exit = None
                if cause in ("finished", "deadline"):
                    break
                if len(self.lifetimes) >= max_lifetimes:
                    print("  giving up: too many supervisor exits", flush=True)
                    break
                if now_e >= budget - a.tail:  # a resume needs time to show where it continued
                    budget = now_e + a.tail
                    print(f"  extending the budget to {budget:.0f}s so that the resumed run trains a while",
                          flush=True)
                if not os.path.exists(os.path.join(self.run_dir, "checkpoints", "latest.pt")):
                    print("  no checkpoint to resume from yet: starting afresh is not a resume; stopping", flush=True)
                    break
                self.start(resume=True)
                last_event_end = time.time()
                continue
            if expecting_exit and time.time() > exit_deadline:
                print(f"  the supervisor did not exit {a.exit_wait:g}s after its learner was killed: stopping it",
                      flush=True)
                self.events.append(Event(now_e, "supervisor-hung", self.proc.pid))
                stop_group(self.proc)
                continue
            if now_e >= budget and not interrupted and not expecting_exit:
                print(f"  t={now_e:6.1f}s  budget over: SIGINT to the supervisor (Ctrl-C)", flush=True)
                self.cont_learner()
                cont_at = None
                self.proc.send_signal(signal.SIGINT)
                interrupted, exit_deadline = True, time.time() + a.exit_wait + 60
                continue
            if interrupted and time.time() > exit_deadline:
                print("  the run did not stop after SIGINT: stopping its process group", flush=True)
                stop_group(self.proc)
                continue
            if not interrupted and not expecting_exit and now_e >= next_actor_kill:
                if os.path.exists(os.path.join(self.run_dir, "endpoints.json")):
                    self.kill_actor()
                next_actor_kill = now_e + a.kill_every
            if plan and now_e >= 0.85 * budget:
                print(f"  t={now_e:6.1f}s  too late for the remaining learner events {[w for _t, w in plan]}",
                      flush=True)
                self.unfired += [w for _t, w in plan]
                plan = []
            if (plan and not interrupted and not expecting_exit and cont_at is None and now_e >= plan[0][0]
                    and time.time() - last_event_end >= a.min_gap and self.trained_since(last_event_end)):
                _t, what = plan.pop(0)
                if what == "kill":
                    if self.kill_learner():
                        expecting_exit = "group-kill" if a.learner_kill == "group" else "learner-kill"
                        exit_deadline = time.time() + a.exit_wait
                    else:
                        plan.insert(0, (_t, what))
                elif self.stop_learner():
                    cont_at = time.time() + a.stop_seconds
                else:
                    plan.insert(0, (_t, what))
            time.sleep(0.25)
        self.unfired += [w for _t, w in plan]
        if self.unfired:
            print(f"  planned learner event(s) that did not happen: {self.unfired}", flush=True)

    def _progress_text(self) -> str:
        recs = [r for r in read_metrics(self.run_dir)[-20:] if "perf/sps" in r]
        step = f"step {recs[-1]['step']:,}" if recs else "step ?"
        kills = sum(lt.actor_kills for lt in self.lifetimes)
        return f"{step} | lifetime {len(self.lifetimes)} | actor kills {kills} | events {len(self.events)}"


# -- reading the run back ---------------------------------------------------------------------------
def restarts_summary(lifetimes: list[Lifetime]) -> dict[str, Any]:
    """Restarts and exits per supervisor lifetime (each supervisor writes its own supervisor.json)."""
    per = []
    for lt in lifetimes:
        actors = (lt.supervisor or {}).get("actors", {})
        per.append({"lifetime": lt.index, "actor_kills": lt.actor_kills,
                    "restarts": sum(int(a.get("restarts", 0)) for a in actors.values()),
                    "exits": {n: a.get("exits", []) for n, a in actors.items()}})
    return {"total_restarts": sum(p["restarts"] for p in per), "total_actor_kills": sum(p["actor_kills"] for p in per),
            "per_lifetime": per}


def accounting_summary(lifetimes: list[Lifetime], records: list[dict[str, Any]]) -> dict[str, Any]:
    """Sum the unroll accounting over every lifetime that wrote one; check received == sum of fates."""
    tot = collections.Counter()
    bad, unknown_sent = [], 0
    per_lifetime = []
    for lt in lifetimes:
        acc = lt.accounting
        if not acc:
            last = _last_perf(records, lt)
            per_lifetime.append({"lifetime": lt.index, "accounting_json": False,
                                 "last_metrics_protocol": {k: v for k, v in (last or {}).items()
                                                           if k.startswith("protocol/")}})
            continue
        lt_tot = collections.Counter()
        for key, s in acc.get("senders", {}).items():
            fates = sum(int(s.get(f, 0)) for f in FATES)
            lt_tot["received"] += int(s.get("received", 0))
            for f in FATES:
                lt_tot[f] += int(s.get(f, 0))
            lt_tot["missing"] += int(s.get("missing", 0))
            if s.get("sent") is None:
                unknown_sent += 1
            else:
                lt_tot["sent"] += int(s["sent"])
                lt_tot["sent_minus_received"] += int(s["sent"]) - int(s.get("received", 0))
            if fates != int(s.get("received", 0)):
                bad.append({"lifetime": lt.index, "sender": key, "received": s.get("received"), "sum_of_fates": fates,
                            **{f: s.get(f) for f in FATES}})
        lt_tot["malformed"] = int(acc.get("malformed", 0))
        lt_tot["unrolls_other_run"] = int(acc.get("unrolls_other_run", 0))
        tot.update(lt_tot)
        per_lifetime.append({"lifetime": lt.index, "accounting_json": True, "senders": len(acc.get("senders", {})),
                             **dict(lt_tot)})
    lost = tot["missing"] + max(0, tot["sent_minus_received"])
    return {"sent_known": tot["sent"], "senders_without_sent_count": unknown_sent, "received": tot["received"],
            "lost": lost, "missing_seq": tot["missing"], "sent_minus_received": tot["sent_minus_received"],
            **{f: tot[f] for f in FATES}, "malformed": tot["malformed"], "unrolls_other_run": tot["unrolls_other_run"],
            "fates_add_up": not bad, "senders_not_adding_up": bad, "per_lifetime": per_lifetime,
            "lifetimes_without_accounting": [p["lifetime"] for p in per_lifetime if not p["accounting_json"]]}


def _in_lifetime(rec: dict[str, Any], lt: Lifetime) -> bool:
    t = rec.get("time", 0)
    return lt.started <= t <= (lt.ended if lt.ended is not None else float("inf"))


def _last_perf(records: list[dict[str, Any]], lt: Lifetime) -> Optional[dict[str, Any]]:
    perf = [r for r in records if "perf/sps" in r and _in_lifetime(r, lt)]
    return perf[-1] if perf else None


def resume_steps(run_dir: str) -> list[int]:
    """The step each resumed learner started from, in order (``resumed run ... at step N`` in learner.log)."""
    path = os.path.join(run_dir, "logs", "learner.log")
    out = []
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                m = re.search(r"resumed run \S+ from \S+ at step ([\d,]+)", line)
                if m:
                    out.append(int(m.group(1).replace(",", "")))
    except OSError:
        pass
    return out


def _read_jsonl(path: str) -> list[dict[str, Any]]:
    out = []
    try:
        with open(path, encoding="utf-8") as f:
            for line in f:
                try:
                    out.append(json.loads(line))
                except ValueError:
                    pass
    except OSError:
        pass
    return out


def step_analysis(records: list[dict[str, Any]], lifetimes: list[Lifetime], resumed_at: list[int],
                  run_dir: str) -> dict[str, Any]:
    """Repeated and skipped metric steps across resumes (``perf/sps`` records of ``metrics.jsonl``, split by
    lifetime), and what the learner cut on resume (``metrics.superseded.jsonl``: records a killed learner
    wrote after its last checkpoint, moved there by the resumed learner)."""
    perf = [r for r in records if "perf/sps" in r]
    by_lt = [[r["step"] for r in perf if _in_lifetime(r, lt)] for lt in lifetimes]
    increments = [b - a for steps in by_lt for a, b in zip(steps, steps[1:]) if b > a]
    typical = statistics.median(increments) if increments else 0
    resumes, backwards = [], []
    for i, steps in enumerate(by_lt):
        backwards += [{"lifetime": i, "from": a, "to": b} for a, b in zip(steps, steps[1:]) if b < a]
        if i == 0:
            continue
        prev = [s for steps_prev in by_lt[:i] for s in steps_prev]
        prev_max = max(prev) if prev else None
        k = sum(1 for lt in lifetimes[1:i + 1] if lt.kind == "resume") - 1
        start = resumed_at[k] if 0 <= k < len(resumed_at) else None
        entry: dict[str, Any] = {"lifetime": i, "resumed_at_step": start, "last_logged_step_before": prev_max,
                                 "first_logged_step_after": steps[0] if steps else None}
        if start is not None and prev_max is not None:
            entry["repeated_range"] = [start, prev_max] if prev_max > start else None
            entry["steps_retrained_at_least"] = max(0, prev_max - start)
            entry["superseded_records"] = sum(1 for s in by_lt[i - 1] if s > start)
            gap = start - prev_max
            entry["skipped_range"] = [prev_max, start] if typical and gap > 2 * typical else None
        if start is not None and steps and steps[0] < start:
            entry["logged_below_resume_step"] = steps[0]
        resumes.append(entry)
    counts = collections.Counter(r["step"] for r in perf)
    dup_values = sorted(s for s, c in counts.items() if c > 1)
    # the effective timeline: each lifetime's records up to where the next one resumed
    eff: list[int] = []
    for i, steps in enumerate(by_lt):
        cut = resumes[i]["resumed_at_step"] if i < len(resumes) and resumes[i]["resumed_at_step"] is not None else None
        eff += [s for s in steps if cut is None or s <= cut]
    eff.sort()
    missing = [[a, b] for a, b in zip(eff, eff[1:]) if typical and b - a > 3 * typical]
    superseded = _read_jsonl(os.path.join(run_dir, "metrics.superseded.jsonl"))
    sup_steps = [r.get("step") for r in superseded if "perf/sps" in r]
    markers = sorted({k for r in records for k in r if re.search(r"resum|supersed|replay|restor", k)})
    return {"perf_records": len(perf), "records_per_lifetime": [len(s) for s in by_lt],
            "typical_step_increment": typical, "resumes": resumes, "duplicate_step_values": len(dup_values),
            "duplicate_steps_sample": dup_values[:20], "missing_ranges": missing, "steps_going_backwards": backwards,
            "resume_marker_fields": markers, "superseded_file_records": len(superseded),
            "superseded_perf_steps": sup_steps[:50],
            "records_with_markers": sum(1 for r in records if any(k in r for k in markers))}


def stop_recovery(records: list[dict[str, Any]], events: list[Event], t0: float) -> list[dict[str, Any]]:
    """For each SIGSTOP/SIGCONT pair: when training was reported again and how many actors were alive."""
    out = []
    conts = [e for e in events if e.what == "cont-learner"]
    for c in conts:
        t_cont = t0 + c.t
        after = [r for r in records if "perf/sps" in r and r.get("time", 0) > t_cont]
        first_train = next((r for r in after if (r.get("perf/sps") or 0) > 0), None)
        out.append({"cont_at_s": round(c.t, 1),
                    "first_training_record_after_s": round(first_train["time"] - t_cont, 1) if first_train else None,
                    "actors_alive_then": first_train.get("actors/alive") if first_train else None,
                    "sps_then": first_train.get("perf/sps") if first_train else None})
    return out


def r_final(run_dir: str) -> Optional[float]:
    """R_final of a run directory's results.json (None if it has none)."""
    res = read_json(os.path.join(run_dir, "results.json"))
    return res.get("R_final") if isinstance(res, dict) else None


# -- the undisturbed baseline -------------------------------------------------------------------------
def baseline(args: argparse.Namespace, cfg: dict[str, Any], key: str) -> dict[str, Any]:
    """R_final of an undisturbed run of ``cfg``: from ``--baseline-results``, a saved baseline result, a
    finished baseline run directory, or a fresh run (``--baseline``); ``{}`` when none is asked for."""
    if args.baseline_results:
        data = read_json(args.baseline_results) or {}
        value = data.get("R_final", data.get("baseline", {}).get("R_final") if isinstance(data.get("baseline"), dict)
                         else None)
        return {"source": args.baseline_results, "R_final": value}
    saved = os.path.join(RESULTS, f"{key}.json")
    if os.path.exists(saved):
        data = read_json(saved) or {}
        if data.get("R_final") is not None or data.get("state") == "finished":
            print(f"  baseline: reusing {saved}", flush=True)
            return {"source": saved, **{k: data.get(k) for k in ("R_final", "state", "env_steps", "wall_s", "run_dir")}}
    if not args.baseline:
        return {}
    run_dir = os.path.join(bench_dir(), key)
    summary = read_json(os.path.join(run_dir, "summary.json")) or {}
    if summary.get("state") == "finished" and r_final(run_dir) is not None:
        print(f"  baseline: reusing the finished run {run_dir}", flush=True)
        wall = summary.get("wall_s")
    else:
        if os.path.isdir(run_dir):
            import shutil

            shutil.rmtree(run_dir)
        os.makedirs(run_dir)
        cfg_path = os.path.join(run_dir, "bench-config.yaml")
        with open(cfg_path, "w", encoding="utf-8") as f:
            yaml.safe_dump(cfg, f, sort_keys=False)
        print(f"  baseline: undisturbed run in {run_dir} (at most {args.minutes:g} min)", flush=True)
        proc = start_group(DPNET + ["run", cfg_path, "--run-dir", run_dir], run_dir + ".out")
        t0 = time.time()
        prog = Progress("baseline", 60.0 * args.minutes, unit="s")
        try:
            while proc.poll() is None and time.time() - t0 < 60.0 * args.minutes:
                recs = [r for r in read_metrics(run_dir)[-20:] if "perf/sps" in r]
                prog.update(time.time() - t0, f"step {recs[-1]['step']:,}" if recs else "")
                time.sleep(1.0)
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(120)
        finally:
            stop_group(proc)
        wall = time.time() - t0
        summary = read_json(os.path.join(run_dir, "summary.json")) or {}
    out = {"R_final": r_final(run_dir), "state": summary.get("state"), "env_steps": summary.get("env_steps"),
           "wall_s": wall, "run_dir": run_dir}
    save_results(key, out)
    return {"source": "fresh run", **out}


def parse_args() -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--config", default=None,
                   help="the run config (default: curricula/minihack-10-quick.yaml with Table S1's EWC from "
                        "minihack-10-paper.yaml, so that kills can land in the Fisher snapshots at task boundaries)")
    p.add_argument("--minutes", type=float, default=10.0, help="wall-time budget of the disturbed run")
    p.add_argument("--steps", type=int, default=None, help="scale the curriculum's total budget to N env steps")
    p.add_argument("--checkpoint-every", type=float, default=None,
                   help="override learner.checkpoint_every_s (default: the config's)")
    p.add_argument("--kill-every", type=float, default=10.0, help="seconds between actor SIGKILLs")
    p.add_argument("--learner-kills", type=int, default=2)
    p.add_argument("--learner-kill", choices=("learner", "group"), default="learner",
                   help="SIGKILL the learner process only, or the supervisor's whole process group")
    p.add_argument("--stop-seconds", type=float, default=30.0, help="how long the learner stays SIGSTOPped")
    p.add_argument("--min-gap", type=float, default=10.0, help="least seconds between learner events")
    p.add_argument("--exit-wait", type=float, default=40.0,
                   help="seconds the supervisor may take to exit after its learner was killed")
    p.add_argument("--tail", type=float, default=45.0,
                   help="seconds a run resumed near or after the end of the budget still gets")
    p.add_argument("--baseline", action="store_true", help="run the same config undisturbed first (reused if done)")
    p.add_argument("--baseline-results", default=None, help="a results JSON with the baseline's R_final")
    p.add_argument("--name", default="chaos", help="results file name (benchmarks/results/NAME.json)")
    a = p.parse_args()
    if a.learner_kills < 1 or a.minutes <= 0 or a.kill_every <= 0:
        p.error("--learner-kills must be >= 1, --minutes and --kill-every > 0")
    return a


def main() -> int:
    """Baseline (optional), the disturbed run, the report."""
    args = parse_args()
    interrupt_on_sigterm()
    overrides = {"learner.checkpoint_every_s": args.checkpoint_every} if args.checkpoint_every else {}
    if args.config is None:
        args.config = QUICK_MINIHACK
        overrides["curriculum.regularizer"] = paper_ewc()
    cfg = scaled_config(args.config, args.steps, overrides)
    key = f"chaos-baseline-{cfg.get('name', 'run')}-{args.steps or 'full'}"
    if args.checkpoint_every:
        key += f"-ckpt{args.checkpoint_every:g}"
    base = baseline(args, cfg, key)
    run_dir = os.path.join(bench_dir(), f"{args.name}-{time.strftime('%Y%m%d-%H%M%S')}")
    os.makedirs(run_dir)
    cfg_path = os.path.join(run_dir, "bench-config.yaml")
    with open(cfg_path, "w", encoding="utf-8") as f:
        yaml.safe_dump(cfg, f, sort_keys=False)
    print(f"chaos: {cfg.get('name')} in {run_dir}, {args.minutes:g} min, steps {args.steps or 'as configured'}",
          flush=True)
    chaos = ChaosRun(args, cfg_path, run_dir)
    try:
        chaos.run()
    finally:
        chaos.close()
    records = read_metrics(run_dir)
    summary = read_json(os.path.join(run_dir, "summary.json")) or {}
    lts = chaos.lifetimes
    out = {
        "config": args.config, "steps": args.steps, "minutes": args.minutes, "run_dir": run_dir,
        "settings": {k: getattr(args, k) for k in ("kill_every", "learner_kills", "learner_kill", "stop_seconds",
                                                   "checkpoint_every")},
        "kills": {"actors": sum(1 for e in chaos.events if e.what == "kill-actor"),
                  "learner": sum(1 for e in chaos.events if e.what in ("kill-learner", "kill-group")),
                  "stops": sum(1 for e in chaos.events if e.what == "stop-learner"),
                  "planned_but_not_done": chaos.unfired},
        "resumes": sum(1 for lt in lts if lt.kind == "resume"),
        "restarts": restarts_summary(lts),
        "unrolls": accounting_summary(lts, records),
        "metric_steps": step_analysis(records, lts, resume_steps(run_dir), run_dir),
        "stop_recovery": stop_recovery(records, chaos.events, chaos.t0),
        "final": {"state": summary.get("state"), "env_steps": summary.get("env_steps"), "R_final": r_final(run_dir)},
        "baseline": base,
        "lifetimes": [{k: v for k, v in asdict(lt).items() if k not in ("accounting", "supervisor")} for lt in lts],
        "events": [asdict(e) for e in chaos.events],
    }
    print_report(out)
    print(f"wrote {save_results(args.name, out)}")
    return 0


def print_report(out: dict[str, Any]) -> None:
    """The figures, readable."""
    k, u, s, f = out["kills"], out["unrolls"], out["metric_steps"], out["final"]
    print("\n== chaos report ==")
    print(f"kills: {k['actors']} actors, {k['learner']} learner, {k['stops']} SIGSTOP"
          f"{'; not done: ' + ', '.join(k['planned_but_not_done']) if k['planned_but_not_done'] else ''}")
    r = out["restarts"]
    print(f"restarts (supervisor.json, all lifetimes): {r['total_restarts']} for {r['total_actor_kills']} actor kills;"
          f" resumes: {out['resumes']}")
    for p in r["per_lifetime"]:
        print(f"  lifetime {p['lifetime']}: {p['actor_kills']} kills, {p['restarts']} restarts, exits {p['exits']}")
    print(f"unrolls: sent {u['sent_known']:,} (+{u['senders_without_sent_count']} senders without a count) | received "
          f"{u['received']:,} | lost {u['lost']:,} (seq gaps {u['missing_seq']}, sent-received "
          f"{u['sent_minus_received']}) | " + " ".join(f"{x} {u[x]:,}" for x in FATES)
          + f" | malformed {u['malformed']}")
    print(f"  received == sum of fates for every sender: {u['fates_add_up']}")
    for b in u["senders_not_adding_up"]:
        print(f"    does not add up: {b}")
    for p in u["per_lifetime"]:
        if not p["accounting_json"]:
            print(f"  lifetime {p['lifetime']}: no accounting.json (learner killed); last metrics: "
                  f"{p['last_metrics_protocol']}")
    print(f"metric steps: {s['perf_records']} records {s['records_per_lifetime']}, typical increment "
          f"{s['typical_step_increment']}, duplicate step values {s['duplicate_step_values']}, missing ranges "
          f"{s['missing_ranges']}, going backwards {s['steps_going_backwards']}")
    for e in s["resumes"]:
        print(f"  resume: {e}")
    print(f"  fields marking resumed records: {s['resume_marker_fields'] or 'none'}; metrics.superseded.jsonl: "
          f"{s['superseded_file_records']} records (perf steps {s['superseded_perf_steps']})")
    for e in out["stop_recovery"]:
        print(f"SIGSTOP recovery: {e}")
    b = out["baseline"]
    print(f"final: {f['state']} at {f['env_steps']} steps, R_final {f['R_final']} | undisturbed R_final "
          f"{b.get('R_final') if b else 'n/a (no --baseline)'}")


if __name__ == "__main__":
    run_main(main)
