"""The CPU-time ledger of a benchmark run: CPU seconds per 1,000 env steps, per component and per process.

Two sources, over the same window of wall-clock time:

- **/proc**, for any system: :class:`ProcTree` samples the CPU clocks (``utime + stime``) of every process
  under a root pid, and of their threads grouped by name (``ZMQbg/*`` is ZeroMQ's I/O thread), every
  time :meth:`ProcTree.sample` is called; :meth:`ProcTree.cpu_between` gives each process's CPU seconds
  between two times (linear between samples). A role (``learner``, ``actor``, ``rollout``...) is given to
  every process by the caller's ``classify`` of its pid and command line, when the figures are read (so
  it may be set once the system has said which process is which).
- **dpnet's own timers** (:mod:`protocol.cputime`): the metrics records carry the learner's and the actors'
  cumulative CPU seconds per component and per process; :func:`dpnet_ledger` takes the difference between
  two records. What no timer covers is ``other`` (process CPU minus its components).

Normalisation: the learner's side per 1,000 env steps it trained on (the records' ``step``, what SPS
counts), the actors' side per 1,000 env steps they report having sent (their heartbeats); /proc figures
per 1,000 trained steps. :func:`draw` puts the ledgers side by side as stacked bars.
"""
from __future__ import annotations

import os
import time
from typing import Any, Callable, Iterable, Mapping, Optional, Sequence

import numpy as np

from protocol.cputime import ACTOR_COMPONENTS, LEARNER_COMPONENTS

TICK = os.sysconf("SC_CLK_TCK")


def _stat_fields(path: str) -> Optional[tuple[str, list[str]]]:
    """``(comm, fields after comm)`` of a /proc stat file, or None if it is gone."""
    try:
        with open(path, encoding="utf-8") as f:
            text = f.read()
    except OSError:
        return None
    head, _, rest = text.rpartition(")")
    return head.partition("(")[2], rest.split()


def thread_group(comm: str) -> str:
    """The group a thread's name falls in: ``zmq_io`` for ZeroMQ's background threads, else ``python``."""
    return "zmq_io" if comm.startswith("ZMQbg") else "python"


class ProcTree:
    """Periodic samples of the CPU clocks of a process tree (see the module docstring)."""

    def __init__(self, root: int, classify: Callable[[int, str], str]) -> None:
        self.root, self.classify = root, classify
        self.cmdlines: dict[int, str] = {}
        self.samples: list[tuple[float, dict[int, dict[str, Any]]]] = []

    def _children(self, pid: int) -> list[int]:
        out: list[int] = []
        try:
            for tid in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{tid}/children", encoding="utf-8") as f:
                    out += [int(c) for c in f.read().split()]
        except OSError:
            pass
        return out

    def _note_cmdline(self, pid: int) -> None:
        # read at every sample, not once: a process seen between fork and exec still shows its parent's
        # command line (the root: the benchmark's; a child: the supervisor's), which would misname its role
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                text = f.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            text = ""
        if text or pid not in self.cmdlines:
            self.cmdlines[pid] = text

    def role(self, pid: int) -> str:
        """The role ``classify`` gives process ``pid`` now."""
        return self.classify(pid, self.cmdlines.get(pid, ""))

    def sample(self) -> None:
        """Read every live process of the tree now: its CPU seconds and its threads' by group."""
        now, procs, todo = time.time(), {}, [self.root]
        while todo:
            pid = todo.pop()
            stat = _stat_fields(f"/proc/{pid}/stat")
            if stat is None or stat[1][0] == "Z":
                continue
            threads: dict[str, float] = {}
            try:
                tids = os.listdir(f"/proc/{pid}/task")
            except OSError:
                tids = []
            for tid in tids:
                ts = _stat_fields(f"/proc/{pid}/task/{tid}/stat")
                if ts is not None:
                    group = thread_group(ts[0])
                    threads[group] = threads.get(group, 0.0) + (int(ts[1][11]) + int(ts[1][12])) / TICK
            self._note_cmdline(pid)
            procs[pid] = {"cpu_s": (int(stat[1][11]) + int(stat[1][12])) / TICK, "threads": threads}
            todo += self._children(pid)
        self.samples.append((now, procs))

    def _series(self, pid: int, key: Callable[[dict[str, Any]], float]) -> tuple[np.ndarray, np.ndarray]:
        ts = [(t, key(p[pid])) for t, p in self.samples if pid in p]
        return np.array([t for t, _ in ts]), np.array([v for _, v in ts])

    def cpu_between(self, t0: float, t1: float) -> dict[int, dict[str, Any]]:
        """Per process ``{"role", "cpu_s", "threads": {group: s}}``: CPU seconds spent between ``t0`` and
        ``t1`` (linear between samples; 0 before a process was first seen, its last value after)."""
        pids = {pid for _t, p in self.samples for pid in p}
        out = {}
        for pid in sorted(pids):
            t, v = self._series(pid, lambda p: p["cpu_s"])
            at = lambda x, t=t, v=v: float(np.interp(x, t, v, left=0.0, right=v[-1]))  # noqa: E731
            groups = {g for _t, p in self.samples if pid in p for g in p[pid]["threads"]}
            threads = {}
            for g in sorted(groups):
                tg, vg = self._series(pid, lambda p, g=g: p["threads"].get(g, 0.0))
                threads[g] = float(np.interp(t1, tg, vg, left=0.0, right=vg[-1]) -
                                   np.interp(t0, tg, vg, left=0.0, right=vg[-1]))
            out[pid] = {"role": self.role(pid), "cpu_s": at(t1) - at(t0), "threads": threads}
        return out

    def by_role(self, t0: float, t1: float) -> dict[str, dict[str, float]]:
        """:meth:`cpu_between` summed per role: ``{role: {"cpu_s", "processes", "zmq_io_s"}}``."""
        out: dict[str, dict[str, float]] = {}
        for p in self.cpu_between(t0, t1).values():
            r = out.setdefault(p["role"], {"cpu_s": 0.0, "processes": 0, "zmq_io_s": 0.0})
            r["cpu_s"] += p["cpu_s"]
            r["processes"] += 1
            r["zmq_io_s"] += p["threads"].get("zmq_io", 0.0)
        return out


def dpnet_role(_pid: int, cmdline: str) -> str:
    """The role of a process of `dpnet run` from its command line."""
    words = cmdline.split()
    if "deploy.cli" in words:
        after = words[words.index("deploy.cli") + 1:]
        if after and after[0] in ("learner", "actor"):
            return after[0]
        if after and after[0] == "run":
            return "supervisor"
    return "other"


def per_1k(seconds: float, steps: float) -> float:
    """CPU seconds per 1,000 env steps (0 when no steps were made)."""
    return 1000.0 * seconds / steps if steps > 0 else 0.0


def ledger_records(metrics: Sequence[Mapping[str, Any]], actors: int) -> list[Mapping[str, Any]]:
    """The records a dpnet ledger window may start and end on, in order: periodic records (not the closing
    one, whose ``perf/sps`` is 0) that carry the ledger, with all ``actors`` actors reporting and both sides
    under way (trained steps, and steps the actors sent: a component is charged when its call returns, so a
    window must not start inside the first, one-off slow calls such as the first policy forward)."""
    return [r for r in metrics if "cpu/learner/process_s" in r and r.get("perf/sps", 0) > 0
            and r.get("cpu/actors/count", 0) >= actors and r.get("step", 0) > 0 and r.get("cpu/actors/steps", 0) > 0]


def _side(first: Mapping[str, Any], last: Mapping[str, Any], prefix: str, components: Iterable[str],
          steps: float) -> dict[str, Any]:
    """One side of the dpnet ledger: per-1k figures of each component, ``other`` and the process."""
    delta = {c: float(last[f"{prefix}{c}_s"]) - float(first[f"{prefix}{c}_s"]) for c in components}
    process = float(last[f"{prefix}process_s"]) - float(first[f"{prefix}process_s"])
    covered = sum(delta.values())
    return {"cpu_s": {**delta, "other": max(0.0, process - covered), "process": process},
            "per_1k_steps": {**{c: per_1k(v, steps) for c, v in delta.items()},
                             "other": per_1k(max(0.0, process - covered), steps), "process": per_1k(process, steps)},
            "steps": steps, "covered_fraction": covered / process if process > 0 else 0.0}


def dpnet_ledger(metrics: Sequence[Mapping[str, Any]], actors: int,
                 tree: Optional[ProcTree] = None) -> Optional[dict[str, Any]]:
    """The ledger of a dpnet run between its first usable record (:func:`ledger_records`) and the last one
    whose actors' figures moved on from it; None if there is no such pair. With ``tree``, /proc figures per
    role over the same wall-clock window."""
    recs = ledger_records(metrics, actors)
    if not recs:
        return None
    a = recs[0]
    # the actors' figures change only when a heartbeat lands (once a second): the window ends on the last
    # record that carries a newer one, so the actor side never divides by zero steps
    moved = [r for r in recs[1:] if r["cpu/actors/steps"] > a["cpu/actors/steps"]]
    if not moved:
        return None
    b = moved[-1]
    trained = float(b["step"] - a["step"])
    actor_steps = float(b["cpu/actors/steps"] - a["cpu/actors/steps"])
    out: dict[str, Any] = {
        "window": {"t0": a["time"], "t1": b["time"], "seconds": b["time"] - a["time"], "trained_steps": trained,
                   "actor_steps": actor_steps, "records": len(recs),
                   "actor_restarts": b.get("actors/restarts", 0) - a.get("actors/restarts", 0)},
        "actor": _side(a, b, "cpu/actors/", ACTOR_COMPONENTS, actor_steps),
        "learner": _side(a, b, "cpu/learner/", LEARNER_COMPONENTS, trained),
    }
    if tree is not None:
        out["proc"] = proc_section(tree, a["time"], b["time"], trained)
    return out


def proc_section(tree: ProcTree, t0: float, t1: float, steps: float) -> dict[str, Any]:
    """/proc CPU seconds per role between ``t0`` and ``t1``, their per-1k-step figures and the cores each role
    kept busy on average (``cores``: CPU seconds / wall seconds; below its process count, it waited)."""
    roles = tree.by_role(t0, t1)
    return {"cpu_s": {r: v["cpu_s"] for r, v in roles.items()},
            "cores": {r: v["cpu_s"] / (t1 - t0) if t1 > t0 else 0.0 for r, v in roles.items()},
            "zmq_io_s": {r: v["zmq_io_s"] for r, v in roles.items()},
            "processes": {r: v["processes"] for r, v in roles.items()},
            "per_1k_steps": {r: per_1k(v["cpu_s"], steps) for r, v in roles.items()},
            "total_per_1k_steps": per_1k(sum(v["cpu_s"] for v in roles.values()), steps),
            "seconds": t1 - t0, "steps": steps}


def peer_role(workers: Mapping[str, int], main: int) -> Callable[[int, str], str]:
    """A ``classify`` for Sample Factory's processes from the peer's ``pids`` line (``rollout_proc0`` ->
    ``rollout``, ``inference_proc0-0`` -> ``inference``, ``learner_proc0`` -> ``learner``; its own process is
    ``runner``; anything else, e.g. the process that probes the env's spaces, ``other``)."""
    by_pid = {pid: name.split("_proc")[0] for name, pid in workers.items()}

    def classify(pid: int, _cmdline: str) -> str:
        return "runner" if pid == main else by_pid.get(pid, "other")
    return classify


def bars(ledger: Mapping[str, Any], system: str) -> dict[str, float]:
    """The stacked-bar segments of one ledger, CPU seconds per 1,000 steps, bottom to top.

    ``dpnet``: each actor component, the actors' ``other`` (split into ZeroMQ I/O threads, from /proc, and
    the rest), then the learner's, then the supervisor (/proc). ``dpnet-proc`` and ``peer``: the /proc
    figures per role (``dpnet: <role>``, ``peer: <role>``)."""
    if system in ("peer", "dpnet-proc"):
        tag = "peer" if system == "peer" else "dpnet"
        return {f"{tag}: {r}": v for r, v in sorted(ledger["proc"]["per_1k_steps"].items())}
    out: dict[str, float] = {}
    proc = ledger.get("proc", {})
    for side in ("actor", "learner"):
        per = ledger[side]["per_1k_steps"]
        out.update({f"{side}: {c}": per[c] for c in (ACTOR_COMPONENTS if side == "actor" else LEARNER_COMPONENTS)})
        zmq = per_1k(proc.get("zmq_io_s", {}).get(side, 0.0), ledger[side]["steps"]) if proc else 0.0
        zmq = min(zmq, per["other"])
        if zmq > 0:
            out[f"{side}: zmq I/O threads"] = zmq
        out[f"{side}: other"] = per["other"] - zmq
    if proc:
        out["supervisor"] = proc["per_1k_steps"].get("supervisor", 0.0)
    return out


def draw(ledgers: Mapping[str, tuple[str, Mapping[str, Any]]], path: str, title: str = "") -> str:
    """Stacked bars, one per ledger (``{label: (system, ledger)}``, system as :func:`bars` takes it), of CPU
    seconds per 1,000 env steps; written to ``path`` (PNG). Returns ``path``."""
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 6), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    segments = {label: bars(led, system) for label, (system, led) in ledgers.items()}
    names = list(dict.fromkeys(n for seg in segments.values() for n in seg))
    colors = {}
    cmap = {"actor": "Blues", "learner": "Oranges", "peer": "Greens", "dpnet": "Purples", "supervisor": "Greys"}
    for group, cm in cmap.items():
        members = [n for n in names if n.split(":")[0] == group]
        for i, n in enumerate(members):
            shade = 0.3 + 0.65 * i / (len(members) - 1) if len(members) > 1 else 0.6
            colors[n] = matplotlib.colormaps[cm](shade)
    x = np.arange(len(segments))
    bottom = np.zeros(len(segments))
    for n in names:
        vals = np.array([segments[label].get(n, 0.0) for label in segments])
        if vals.any():
            ax.bar(x, vals, 0.6, bottom=bottom, label=n, color=colors.get(n), edgecolor="white", linewidth=0.5)
            bottom += vals
    for xi, total in zip(x, bottom):
        ax.text(xi, total, f"{total:.3f}", ha="center", va="bottom", fontsize=9)
    ax.set_ylim(0, 1.1 * max(bottom.max(), 1e-6))
    ax.set_xticks(x, list(segments))
    ax.set_ylabel("CPU seconds per 1,000 env steps")
    ax.set_title(title or "Where the CPU goes (steady window)")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.savefig(path, format="png")
    return path
