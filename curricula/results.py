"""End-of-run results of a continual-learning run: final rewards, R_final, forgetting, forward transfer.

Pure functions over two plain inputs:

- ``history``: the evaluations, a list of ``{"step": int, "tasks": {label: mean_return}, ...}`` (other
  keys ignored; a task missing from an entry, or with a None return, was not evaluated there), as kept
  by :attr:`curricula.controller.Controller.history`; ``{label: {"return": r, ...}}`` entries (the
  records of ``learner.evaluation``) are read too;
- ``schedule``: task label -> the ``(start, end)`` step ranges in which the task is trained, in order, as
  :meth:`curricula.controller.Controller.task_schedule` returns it.

Definitions (R_i(e) is the mean evaluation return of task i in evaluation e, evaluations in step order):

- final reward ``R_i,final``: R_i of the last evaluation of task i (Sec. 4, "final reward"), in the primary
  evaluation mode (``"mode"`` of the entry: sampled, or greedy with ``evaluation.greedy``), with its standard
  error ``se_i = s_i / sqrt(n_i)`` (s_i the sample standard deviation, ddof 1, of the n_i episode returns of
  that evaluation: the entry's ``"stderr"``) and, when the entry has the other mode (``"other_mode"``), the
  other mode's final reward and standard error beside it.
- ``R_final`` (eq. 7): the mean of R_i,final over the K tasks; its standard error ``sqrt(sum se_i^2) / K``
  (the tasks' episodes are independent), when every final reward has one.
- forgetting ``F_i = max_{e : step(e) >= t_i} R_i(e) - R_i,final``, with t_i the end of the first range
  in which task i is trained. This is the forgetting measure of Chaudhry et al. 2018 (RWalk, "the maximum
  knowledge gained about the task throughout learning minus the knowledge at the end"), with our
  periodic evaluations from the end of the task's first training onwards standing in for their
  "after training each later task". The final evaluation is in the range, so F_i >= 0; 0 means nothing
  was lost. It is at least Continual World's ``p_i(t_i) - p_i(T)`` (Wolczyk et al. 2021), which uses the
  evaluation at t_i instead of the maximum. None when the task is never trained or never evaluated
  from t_i on.
- forgetting after training ``F'_i = R_i(e_i') - R_i,final``, with e_i' the first evaluation at or after t_i:
  Continual World's ``p_i(t_i) - p_i(T)`` itself. F_i's maximum over many evaluations is biased upwards when
  each evaluation is noisy (a few episodes per task mid-run): a task whose true return never changed still
  shows F_i > 0, about the spread of its evaluations. F'_i compares two single evaluations, so its noise
  averages out over tasks and seeds; it is negative when the task got better after its first training
  (its second visit). Reported beside F_i, not instead of it.
- forward transfer ``FT_i = R_i(e_i) - R_i(e_0)``: e_i is the last evaluation at or before s_i, the step
  at which task i is first trained, and e_0 the evaluation at step 0 (the untrained policy). This is
  the forward transfer of GEM (Lopez-Paz and Ranzato 2017: ``R_{i-1,i} - b_i``, b_i the score of the
  randomly initialised model): how much training on the earlier tasks changed task i's score before
  task i was ever trained. We use it because it needs no single-task reference runs (Continual World's
  forward transfer compares against one per task). A task trained from step 0 has FT_i = 0 by
  definition and is left out of the mean. None without a step-0 evaluation.
"""
from __future__ import annotations

import json
import math
import os
from typing import Any, Mapping, Optional, Sequence

History = Sequence[Mapping[str, Any]]
Schedule = Mapping[str, Sequence[Sequence[int]]]

# Table S3 (Appendix H) of the paper: final reward per task, mean and standard deviation over three runs,
# by method; keys are our task labels (the MiniHack id without "MiniHack-" and "-v0").
TABLE_S3_SOURCE = "paper Table S3 (Appendix H): final rewards of the individual MiniHack tasks, 3 runs"
TABLE_S3: dict[str, dict[str, tuple[float, float]]] = {
    "EWC": {"Room-Random-5x5": (0.897, 0.000), "Corridor-R2": (0.049, 0.062), "Room-Dark-5x5": (0.588, 0.000),
            "Corridor-R3": (-0.468, 0.001), "Room-Monster-5x5": (0.931, 0.002), "CorridorBattle": (-0.320, 0.001),
            "Room-Trap-5x5": (0.863, 0.002), "HideNSeek": (0.624, 0.003), "Room-Ultimate-5x5": (0.694, 0.007),
            "HideNSeek-Lava": (0.597, 0.007)},
    "P&C": {"Room-Random-5x5": (0.884, 0.000), "Corridor-R2": (0.224, 0.018), "Room-Dark-5x5": (0.850, 0.016),
            "Corridor-R3": (-0.289, 0.001), "Room-Monster-5x5": (0.812, 0.009), "CorridorBattle": (-0.039, 0.000),
            "Room-Trap-5x5": (0.781, 0.000), "HideNSeek": (-0.014, 0.000), "Room-Ultimate-5x5": (0.809, 0.002),
            "HideNSeek-Lava": (0.026, 0.002)},
    "CLEAR": {"Room-Random-5x5": (0.816, 0.003), "Corridor-R2": (0.505, 0.049), "Room-Dark-5x5": (0.633, 0.019),
              "Corridor-R3": (-0.596, 0.003), "Room-Monster-5x5": (0.892, 0.008), "CorridorBattle": (0.357, 0.049),
              "Room-Trap-5x5": (0.780, 0.032), "HideNSeek": (0.698, 0.027), "Room-Ultimate-5x5": (0.636, 0.003),
              "HideNSeek-Lava": (0.664, 0.015)},
    "SANE": {"Room-Random-5x5": (0.819, 0.034), "Corridor-R2": (-0.070, 0.140), "Room-Dark-5x5": (0.892, 0.023),
             "Corridor-R3": (-0.910, 0.004), "Room-Monster-5x5": (0.963, 0.003), "CorridorBattle": (0.008, 0.161),
             "Room-Trap-5x5": (0.999, 0.000), "HideNSeek": (0.731, 0.002), "Room-Ultimate-5x5": (0.853, 0.001),
             "HideNSeek-Lava": (0.731, 0.009)},
    "Ours": {"Room-Random-5x5": (1.000, 0.000), "Corridor-R2": (0.480, 0.014), "Room-Dark-5x5": (0.744, 0.003),
             "Corridor-R3": (-0.347, 0.001), "Room-Monster-5x5": (1.000, 0.000), "CorridorBattle": (-0.141, 0.006),
             "Room-Trap-5x5": (1.000, 0.000), "HideNSeek": (0.298, 0.010), "Room-Ultimate-5x5": (0.897, 0.010),
             "HideNSeek-Lava": (0.847, 0.002)},
}
"""Per method, task label -> (mean, std) of the final reward."""
TABLE_S3_R_FINAL: dict[str, tuple[float, float]] = {
    "EWC": (0.445, 0.001), "P&C": (0.4045, 0.003), "CLEAR": (0.538, 0.005), "SANE": (0.502, 0.003),
    "Ours": (0.578, 0.001)}
"""Per method, the "Final Average Reward" row of Table S3 (also Table 4)."""

DEFINITIONS = {
    "final": "mean evaluation return of the task in its last evaluation (primary mode)",
    "final_se": "standard error of the final reward: sample standard deviation (ddof 1) of that evaluation's "
                "episode returns / sqrt(n); R_final's: sqrt(sum of the tasks' se^2) / K",
    "R_final": "eq. 7: mean of the final rewards over the K tasks",
    "forgetting": "max over evaluations from the end of the task's first training on, minus the final "
                  "reward (Chaudhry et al. 2018); >= 0; not measured (none) when no evaluation lies between the end of "
                  "the task's first training and the final one while other training came between",
    "forgetting_after": "return at the first evaluation from the end of the task's first training on, minus the "
                        "final reward (Continual World's p_i(t_i) - p_i(T)); not biased upwards by noisy "
                        "evaluations as the maximum is; negative when the task improved",
    "forward_transfer": "evaluation return just before the task is first trained minus the return at step 0, "
                        "the untrained policy (Lopez-Paz and Ranzato 2017); tasks trained from step 0 are 0 "
                        "and left out of the mean",
}


def _sorted(history: History) -> list[Mapping[str, Any]]:
    return sorted(history, key=lambda h: int(h["step"]))  # stable: equal steps keep their order


def _return(value: Any) -> Optional[float]:
    """A task's entry of an evaluation: a mean return, or ``{"return": ...}`` (learner.evaluation's records)."""
    if isinstance(value, Mapping):
        value = value.get("return")
    return None if value is None else float(value)


def _values(history: History, task: str) -> list[tuple[int, float]]:
    """(step, return) of every evaluation of ``task``, in step order (entries without a return skipped)."""
    out = []
    for h in _sorted(history):
        v = _return(h.get("tasks", {}).get(task))
        if v is not None:
            out.append((int(h["step"]), v))
    return out


def _labels(history: History, schedule: Optional[Schedule], tasks: Optional[Sequence[str]]) -> list[str]:
    if tasks is not None:
        return list(tasks)
    out: list[str] = list(schedule or {})
    for h in _sorted(history):
        out += [x for x in h.get("tasks", {}) if x not in out]
    return out


def final_rewards(history: History, tasks: Optional[Sequence[str]] = None) -> dict[str, Optional[float]]:
    """Task label -> its return in its last evaluation (None if never evaluated)."""
    out: dict[str, Optional[float]] = {}
    for task in _labels(history, None, tasks):
        vals = _values(history, task)
        out[task] = vals[-1][1] if vals else None
    return out


def _cell(part: Mapping[str, Any], task: str) -> tuple[Optional[float], Optional[float], Optional[int]]:
    """(mean return, standard error, episodes) of ``task`` in one mode of an evaluation entry, either form."""
    value = part.get("tasks", {}).get(task)
    se = (part.get("stderr") or {}).get(task)
    n = value.get("episodes") if isinstance(value, Mapping) else (part.get("episodes") or {}).get(task)
    return _return(value), None if se is None else float(se), None if n is None else int(n)


def final_details(history: History, task: str) -> dict[str, Any]:
    """The final evaluation of ``task`` (its last one with a return): ``{"final", "final_se", "final_n"}``
    in the primary mode and ``{"final_other", "final_other_se", "final_other_n"}`` in the other mode of the
    same evaluation (None where not recorded), and the modes' names (``"mode"``, ``"other_mode"``)."""
    last = next((h for h in reversed(_sorted(history)) if _return(h.get("tasks", {}).get(task)) is not None), None)
    out: dict[str, Any] = dict.fromkeys(("final", "final_se", "final_n", "final_other", "final_other_se",
                                         "final_other_n", "mode", "other_mode"))
    if last is None:
        return out
    out["final"], out["final_se"], out["final_n"] = _cell(last, task)
    out["mode"] = last.get("mode")
    other = last.get("other_mode")
    if isinstance(other, Mapping):
        out["final_other"], out["final_other_se"], out["final_other_n"] = _cell(other, task)
        out["other_mode"] = other.get("mode")
    return out


def final_average_reward(final: Mapping[str, Optional[float]]) -> Optional[float]:
    """R_final (eq. 7): the mean of the final rewards of the tasks that have one (None if none has)."""
    vals = [v for v in final.values() if v is not None]
    return sum(vals) / len(vals) if vals else None


def _since_first_training(history: History, task: str, schedule: Schedule) -> list[float]:
    """``task``'s returns from the end of its first training range on, in step order; none if untrained.

    Also none when the only such return is the final one and some training (of any task, this one in a
    later cycle included) came between that end and it: no evaluation lay between (e.g. with
    ``evaluation.every_steps: null``), so forgetting is not measured, where 0 would read as "nothing
    forgotten". A task trained last keeps its one return (nothing came after it: 0)."""
    ranges = schedule.get(task, ())
    if not ranges:
        return []
    t_end = int(ranges[0][1])
    since = [(s, v) for s, v in _values(history, task) if s >= t_end]
    if len(since) == 1:
        last = since[0][0]
        if any(t_end <= int(r[0]) < last for rs in schedule.values() for r in rs):
            return []
    return [v for _s, v in since]


def forgetting(history: History, schedule: Schedule) -> dict[str, Optional[float]]:
    """Task label -> F_i (module docstring): best return from the end of its first training on, minus final."""
    out: dict[str, Optional[float]] = {}
    for task, ranges in schedule.items():
        vals = _since_first_training(history, task, schedule)
        out[task] = max(vals) - vals[-1] if vals else None
    return out


def forgetting_after_training(history: History, schedule: Schedule) -> dict[str, Optional[float]]:
    """Task label -> F'_i (module docstring): return at the first evaluation from the end of its first
    training on, minus final; None where F_i is None."""
    out: dict[str, Optional[float]] = {}
    for task, ranges in schedule.items():
        vals = _since_first_training(history, task, schedule)
        out[task] = vals[0] - vals[-1] if vals else None
    return out


def forward_transfer(history: History, schedule: Schedule) -> dict[str, Optional[float]]:
    """Task label -> FT_i (module docstring): return just before its first training minus the step-0 return."""
    out: dict[str, Optional[float]] = {}
    for task, ranges in schedule.items():
        vals = _values(history, task)
        at0 = [v for s, v in vals if s == 0]
        if not ranges or not at0:
            out[task] = None
            continue
        before = [v for s, v in vals if s <= int(ranges[0][0])]
        out[task] = before[-1] - at0[0]
    return out


def _mean(values: Sequence[Optional[float]]) -> Optional[float]:
    vals = [v for v in values if v is not None]
    return sum(vals) / len(vals) if vals else None


def compute_results(history: History, schedule: Schedule, tasks: Optional[Sequence[str]] = None,
                    random_policy: Optional[Mapping[str, float]] = None) -> dict[str, Any]:
    """All results as plain data (what ``results.json`` holds, less the inputs)."""
    labels = _labels(history, schedule, tasks)
    final = final_rewards(history, labels)
    sched = {x: schedule.get(x, ()) for x in labels}
    forget, after, ft = (forgetting(history, sched), forgetting_after_training(history, sched),
                         forward_transfer(history, sched))
    rows, details = [], {x: final_details(history, x) for x in labels}
    for x in labels:
        d = details[x]
        row: dict[str, Any] = {"task": x, "final": final[x], "final_se": d["final_se"], "final_n": d["final_n"],
                               "final_other": d["final_other"], "final_other_se": d["final_other_se"],
                               "final_other_n": d["final_other_n"], "forgetting": forget[x], "forgetting_after": after[x],
                               "forward_transfer": ft[x]}
        if random_policy is not None:
            row["random"] = random_policy.get(x)
        rows.append(row)
    first_at_zero = {x for x in labels if schedule.get(x) and int(schedule[x][0][0]) == 0}
    modes = [d["mode"] for d in details.values() if d["mode"]]
    others = [d["other_mode"] for d in details.values() if d["other_mode"]]
    have = [x for x in labels if final[x] is not None]
    ses = [details[x]["final_se"] for x in have]
    other = {x: details[x]["final_other"] for x in labels}
    out: dict[str, Any] = {
        "tasks": rows,
        "mode": modes[-1] if modes else None,
        "other_mode": others[-1] if others else None,
        "R_final": final_average_reward(final),
        "R_final_se": (math.sqrt(sum(se * se for se in ses)) / len(ses)
                       if ses and all(se is not None for se in ses) else None),
        "R_final_other": final_average_reward(other) if others else None,
        "mean_forgetting": _mean([forget[x] for x in labels]),
        "mean_forgetting_after": _mean([after[x] for x in labels]),
        "mean_forward_transfer": _mean([ft[x] for x in labels if x not in first_at_zero]),
        "missing": [x for x in labels if final[x] is None],
        "evaluations": len(history),
        "definitions": dict(DEFINITIONS),
    }
    if random_policy is not None:
        out["random_R_final"] = _mean([random_policy.get(x) for x in labels])
    return out


def _fmt(v: Optional[float], digits: int = 3) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def _fmt_se(v: Optional[float], se: Optional[float], n: Optional[int] = None) -> str:
    """``0.512 ± 0.034 (n=20)``: a mean with its standard error and episode count, what is known of them."""
    out = _fmt(v)
    if v is not None and se is not None:
        out += f" ± {se:.3f}"
    return out + (f" (n={n})" if v is not None and n is not None else "")


def results_markdown(results: Mapping[str, Any], paper: Sequence[str] = ("Ours", "EWC"), title: str = "") -> str:
    """A table shaped like the paper's Table S3: one row per task, the R_final row last.

    Columns: final reward, forgetting, forward transfer, the random policy (when ``results`` has it) and
    the paper's Table S3 figures for the methods in ``paper`` (e.g. ``("Ours", "EWC")``; ``()`` for none;
    tasks the paper does not have show "–").
    """
    has_random = any("random" in r for r in results["tasks"])
    has_other = any(r.get("final_other") is not None for r in results["tasks"])
    mode, has_se = results.get("mode"), any(r.get("final_n") is not None for r in results["tasks"])
    head = ["Task", f"Final reward ({mode + ', ' if mode else ''}± s.e., n)" if has_se or mode else "Final reward"]
    head += [f"Final reward ({results.get('other_mode') or 'other mode'}, ± s.e.)"] if has_other else []
    head += ["Forgetting (max)", "Forgetting (after training)", "Forward transfer"]
    head += ["Random policy"] if has_random else []
    head += [f"Paper: {m}" for m in paper]
    lines = [f"### {title}", ""] if title else []
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" + "---:|" * (len(head) - 1)]

    def paper_cell(method: str, task: Optional[str]) -> str:
        pair = TABLE_S3_R_FINAL.get(method) if task is None else TABLE_S3.get(method, {}).get(task)
        return "–" if pair is None else f"{pair[0]:.3f} ± {pair[1]:.3f}"

    for r in results["tasks"]:
        cells = [r["task"], _fmt_se(r["final"], r.get("final_se"), r.get("final_n"))]
        cells += [_fmt_se(r.get("final_other"), r.get("final_other_se"))] if has_other else []
        cells += [_fmt(r["forgetting"]), _fmt(r.get("forgetting_after")), _fmt(r["forward_transfer"])]
        cells += [_fmt(r.get("random"))] if has_random else []
        cells += [paper_cell(m, r["task"]) for m in paper]
        lines.append("| " + " | ".join(cells) + " |")
    last = ["**Final average reward (R_final, eq. 7)**", f"**{_fmt_se(results['R_final'], results.get('R_final_se'))}**"]
    last += [_fmt(results.get("R_final_other"))] if has_other else []
    last += [_fmt(results["mean_forgetting"]), _fmt(results.get("mean_forgetting_after")),
             _fmt(results["mean_forward_transfer"])]
    last += [_fmt(results.get("random_R_final"))] if has_random else []
    last += [paper_cell(m, None) for m in paper]
    lines.append("| " + " | ".join(last) + " |")
    if has_se or mode:
        lines += ["", "Final reward: mean return of the task's last evaluation ± its standard error (sample "
                      "standard deviation, ddof 1, of its n episode returns / sqrt(n)); R_final's standard error "
                      "is sqrt(sum of the tasks' se^2) / K." + (" R_final uses the first mode; the other mode is "
                                                               "shown beside it." if has_other else "")]
    lines += ["", "Last row: R_final (eq. 7) in the reward columns, the mean over tasks for forgetting and forward "
                  "transfer (tasks trained from step 0 left out of the latter).",
              "Forgetting (max): " + DEFINITIONS["forgetting"] + ". Forgetting (after training): "
              + DEFINITIONS["forgetting_after"] + ". Forward transfer: " + DEFINITIONS["forward_transfer"] + "."]
    if paper:
        lines.append(f"Paper columns: {TABLE_S3_SOURCE} (mean ± std over the runs, not a standard error).")
    if results.get("missing"):
        lines.append(f"Never evaluated (left out of R_final): {', '.join(results['missing'])}.")
    return "\n".join(lines) + "\n"


def write_results(run_dir: str, history: History, schedule: Schedule, tasks: Optional[Sequence[str]] = None,
                  random_policy: Optional[Mapping[str, float]] = None, paper: Sequence[str] = ("Ours", "EWC"),
                  title: str = "") -> tuple[str, str]:
    """Write ``results.json`` (results, history and schedule) and ``results.md`` into ``run_dir``.

    Returns the two paths. Each file is written to a temporary name and renamed, so a reader never
    sees half a file.
    """
    os.makedirs(run_dir, exist_ok=True)
    results = compute_results(history, schedule, tasks, random_policy)
    doc = {**results, "history": [dict(h) for h in _sorted(history)],
           "schedule": {k: [list(r) for r in v] for k, v in schedule.items()}}
    paths = (os.path.join(run_dir, "results.json"), os.path.join(run_dir, "results.md"))
    for path, text in zip(paths, (json.dumps(doc, indent=2, sort_keys=False) + "\n",
                                  results_markdown(results, paper, title))):
        tmp = f"{path}.tmp-{os.getpid()}"
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    return paths
