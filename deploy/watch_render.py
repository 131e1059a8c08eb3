"""How ``dpnet watch`` shows a :class:`~deploy.watch_state.WatchState`: a rich dashboard or plain lines.

The dashboard (a terminal that someone leaves open): the curriculum as progress bars with stage,
task and ETA; throughput and policy lag; actors; the latest losses; and a per-task table of the
latest evaluation returns with their change since the previous evaluation (red when a task got
worse: forgetting at a glance). Without a TTY the same facts are printed as one line per record.
"""
from __future__ import annotations

import math
from typing import Optional

from rich.console import Group, RenderableType
from rich.panel import Panel
from rich.progress_bar import ProgressBar
from rich.table import Table
from rich.text import Text

from deploy.report_formats import Evaluation
from deploy.watch_state import LOSS_KEYS, WatchState


def fmt_duration(seconds: Optional[float]) -> str:
    """``1h02m``, ``3m05s``, or ``?`` when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = int(max(0.0, seconds))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


def fmt_num(x: Optional[float], spec: str = ".3f") -> str:
    """``x`` formatted with ``spec``, ``—`` when missing."""
    return "—" if x is None else format(x, spec)


def fmt_delta(x: Optional[float]) -> str:
    """A signed change, ``—`` when there is no previous evaluation."""
    return "—" if x is None else f"{x:+.3f}"


def curriculum_text(state: WatchState) -> str:
    """``task i/n LABEL (type) · cycle c`` (sequential) or ``stage i/n NAME (role) · tasks a, b`` (staged)."""
    idx, n = state.value("curriculum/task_index"), state.stages
    seg = state.schedule[int(idx)] if idx is not None and 0 <= idx < n else None
    pos = (f"{int(idx) + 1}/{n} " if n else f"{int(idx) + 1} ") if idx is not None else ""
    stage = state.latest.get("curriculum/stage")
    if stage is not None:  # a staged curriculum: the stage's tasks train in parallel
        text = f"stage {pos}{stage}" + (f" ({seg.type})" if seg is not None else "")
        return text + (f" · tasks {', '.join(seg.tasks)}" if seg is not None and seg.tasks else "")
    task = state.latest.get("curriculum/task")
    if task is None:
        return "curriculum: not reported yet"
    kind = state.tasks[task].type if task in state.tasks else "default"
    text = f"task {pos}{task}" + (f" ({kind})" if kind != "default" else "")
    cycle = state.value("curriculum/cycle")  # 0-based in the metrics; people count cycles from 1
    return text + (f" · cycle {int(cycle) + 1}" if cycle is not None else "")


def progress_line(state: WatchState) -> str:
    """One plain line for the latest record."""
    budget = state.budget
    p = state.progress
    steps = f"step {state.step:,}" + (f"/{budget:,}" if budget else "") + (f" ({100 * p:.1f}%)" if p is not None else "")
    losses = " ".join(f"{k} {state.value('loss/' + k):.4g}" for k in LOSS_KEYS if state.value("loss/" + k) is not None)
    current = current_tasks(state)
    fields = [
        steps, curriculum_text(state), f"ETA {fmt_duration(state.eta_s)}",
        f"{fmt_num(state.value('perf/sps'), ',.0f')} SPS (avg {fmt_num(state.value('perf/avg_sps'), ',.0f')})",
        f"lag {fmt_num(state.value('perf/policy_lag_mean'), '.1f')}/{fmt_num(state.value('perf/policy_lag_max'), '.0f')}",
        f"actors {fmt_num(state.value('actors/alive'), '.0f')} alive, "
        f"{fmt_num(state.value('actors/restarts'), '.0f')} restarts",
        f"loss {losses or '—'}",
    ]
    trains = [state.tasks[t].train_return for t in current if t in state.tasks]
    if len(current) == 1:
        fields.append(f"train {current[0]} {fmt_num(trains[0] if trains else None, '+.3f')}")
    elif current:
        known = [x for x in trains if x is not None]
        mean = sum(known) / len(known) if known else None
        fields.append(f"train {state.latest.get('curriculum/stage')} mean {fmt_num(mean, '+.3f')} "
                      f"({len(known)} of {len(current)} tasks)")
    return " | ".join(fields)


def current_tasks(state: WatchState) -> list[str]:
    """The tasks trained now: the current stage's (trained together) in a staged curriculum, else the one task."""
    idx, stage = state.value("curriculum/task_index"), state.latest.get("curriculum/stage")
    if stage is not None and idx is not None and 0 <= idx < state.stages and state.schedule[int(idx)].tasks:
        return list(state.schedule[int(idx)].tasks)
    cur = state.latest.get("curriculum/task")
    return [cur] if isinstance(cur, str) else []


def eval_line(ev: Evaluation, state: WatchState) -> str:
    """One plain line for a new evaluation: each task's return and change since its previous evaluation."""
    cells = []
    for task in ev.tasks:
        row = state.tasks.get(task)
        cells.append(f"{task} {ev.tasks[task]['return']:+.3f} ({fmt_delta(row.delta if row else None)})")
    avg = ev.mean_return()
    return f"eval step {ev.step:,} | " + " | ".join(cells) + f" | avg {fmt_num(avg, '+.3f')}"


def task_table_lines(state: WatchState) -> list[str]:
    """The per-task table as plain text lines (printed when a plain watch ends)."""
    rows = state.task_order()
    width = max([len("task")] + [len(r.label) for r in rows])
    tw = max([len("type")] + [len(r.type) for r in rows])
    out = [f"{'task':<{width}}  {'type':<{tw}} {'train':>8} {'eval':>8} {'change':>8} {'best':>8}"]
    for r in rows:
        out.append(f"{r.label:<{width}}  {r.type:<{tw}} {fmt_num(r.train_return, '+.3f'):>8} "
                   f"{fmt_num(r.last_eval, '+.3f'):>8} {fmt_delta(r.delta):>8} {fmt_num(r.best, '+.3f'):>8}")
    out.append(f"{'average':<{width}}  {'':<{tw}} {'':>8} {fmt_num(state.avg_eval(), '+.3f'):>8}")
    return out


def _kv_table(title: str, rows: list[tuple[str, str]]) -> Table:
    t = Table(title=title, show_header=False, box=None, title_justify="left", padding=(0, 1))
    t.add_column(style="cyan")
    t.add_column(justify="right")
    for k, v in rows:
        t.add_row(k, v)
    return t


def _delta_text(x: Optional[float]) -> Text:
    if x is None:
        return Text("—", style="dim")
    style = "bold red" if x < -1e-9 else ("green" if x > 1e-9 else "")
    return Text(f"{x:+.3f}", style=style)


def dashboard(state: WatchState) -> RenderableType:
    """The whole dashboard as one rich renderable."""
    p = state.progress or 0.0
    bars = Table.grid(padding=(0, 1))
    bars.add_column(style="bold")
    bars.add_column(width=42)
    bars.add_column()
    budget = state.budget
    bars.add_row("curriculum", ProgressBar(total=1.0, completed=p, width=40),
                 f"{100 * p:5.1f}%  {state.step:,}" + (f"/{budget:,}" if budget else "") + " steps  "
                 f"ETA {fmt_duration(state.eta_s)}")
    tp = state.value("curriculum/task_progress")
    if tp is not None:
        what = "stage" if state.latest.get("curriculum/stage") is not None else "task"
        bars.add_row(what, ProgressBar(total=1.0, completed=tp, width=40), f"{100 * tp:5.1f}%")
    v = state.value
    perf = _kv_table("Throughput", [
        ("env steps/s", fmt_num(v("perf/sps"), ",.0f")), ("average steps/s", fmt_num(v("perf/avg_sps"), ",.0f")),
        ("learner samples/s", fmt_num(v("perf/learner_samples_per_s"), ",.0f")),
        ("policy lag mean/max", f"{fmt_num(v('perf/policy_lag_mean'), '.1f')} / {fmt_num(v('perf/policy_lag_max'), '.0f')}"),
        ("updates", fmt_num(v("perf/updates"), ",.0f")),
        ("actors alive", fmt_num(v("actors/alive"), ".0f")), ("actor restarts", fmt_num(v("actors/restarts"), ".0f")),
        ("unrolls received", fmt_num(v("protocol/received"), ",.0f")),
        ("dropped (lag) / rejected", f"{fmt_num(v('protocol/dropped_lag'), ',.0f')} / {fmt_num(v('protocol/rejected'), ',.0f')}"),
    ])
    losses = _kv_table("Losses", [(k, fmt_num(v("loss/" + k), ".4g")) for k in LOSS_KEYS]
                       + [("grad norm", fmt_num(v("grad/norm"), ".3g"))])
    side = Table.grid(padding=(0, 4))
    side.add_row(perf, losses)
    tasks = Table(title="Tasks (latest evaluation; change since the previous one)", title_justify="left")
    show_edd = any(r.edd is not None for r in state.task_order())
    for name, just in (("task", "left"), ("type", "left"), ("train return", "right"), ("eval return", "right"),
                       ("change", "right"), ("best", "right"), ("success", "right"), ("eval step", "right"),
                       *((("EDD", "right"),) if show_edd else ())):
        tasks.add_column(name, justify=just)
    current = set(current_tasks(state))
    for r in state.task_order():
        last = r.evals[-1] if r.evals else None
        cells = [fmt_num(r.train_return, "+.3f"), fmt_num(r.last_eval, "+.3f"), _delta_text(r.delta),
                 fmt_num(r.best, "+.3f"), fmt_num(last[2] if last else None, ".2f"), f"{last[0]:,}" if last else "—"]
        if show_edd:
            cells.append(fmt_num(r.edd, ".2f"))
        tasks.add_row(Text(r.label, style="bold" if r.label in current else ""), r.type, *cells)
    tasks.add_row(Text("average", style="red"), "", "", Text(fmt_num(state.avg_eval(), "+.3f"), style="red"))
    title = f"dpnet watch · {state.name or 'run'}" + (f" ({state.run_id})" if state.run_id else "")
    status = f"{state.source} · {state.state_text}" + (f" · {state.learner_error}" if state.learner_error else "")
    body = Group(Text(curriculum_text(state), style="bold"), bars, Text(""), side, Text(""), tasks)
    return Panel(body, title=title, subtitle=status, subtitle_align="left")
