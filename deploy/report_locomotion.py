"""The report's locomotion parts: the paper's Fig. 1 (terrain level during training) and Table 1 (TLR) analogues.

Runs are grouped into training arms by their config ``name`` with a trailing seed suffix removed
(:func:`group_name`: ``lc-progressive-s1`` and ``lc-progressive-s2`` are the arm ``lc-progressive``).

* ``terrain_level.png`` (Fig. 1 style): per arm, the mean over the run's tasks of the
  ``curriculum/terrain_level/<task>`` metrics against env steps; the line is the mean over the arm's runs,
  the shaded band their min-max; ``terrain_level_by_task.png``: the same, one panel per task.
* ``table1.json`` and a Markdown table (Table 1 style): per arm, the TLR of the seven terrains and Avg.TLR
  from each run's ``tlr.json`` (``dpnet eval-tlr``), mean ± std (ddof 0) over the arm's runs, beside the
  paper's rows. Runs without ``tlr.json`` are listed as not evaluated; a terrain a ``tlr.json`` lacks is "—".

A run counts as a locomotion run when it has a quadruped task, terrain level metrics or a ``tlr.json``; a
report without one (MiniHack) has none of these parts.
"""
from __future__ import annotations

import json
import os
import re
from typing import Any, Optional, Sequence

import numpy as np

from deploy import report_figures as figs
from deploy.report_data import RunData
from deploy.report_tables import NOT_RECORDED, STD_CONVENTION, STD_DDOF, fmt, mean_std, run_label

SEED_SUFFIX = re.compile(r"[-_](s|seed)\d+$")
LEVEL_PREFIX = "curriculum/terrain_level/"
TERRAINS = ("flat", "stairs", "slope", "gap", "climb", "hurdle", "tilted_ramp")  # the paper's column order
_PAPER_ROWS = {  # (mean, std) per terrain in TERRAINS order, then Avg.TLR
    "Parallel": ((1.0, 0.0), (1.0, 0.0), (1.0, 0.0), (5.7, 1.2), (5.7, 0.8), (6.7, 0.8), (5.7, 0.5), (3.8, 0.3)),
    "Pretrain": ((9.7, 0.5), (5.0, 0.0), (9.7, 0.5), (4.3, 0.5), (9.0, 0.0), (8.0, 0.0), (7.3, 0.5), (7.6, 0.1)),
    "Ours (progressive + DPNet)": ((10.0, 0.0), (9.0, 0.8), (10.0, 0.0), (8.0, 0.8), (10.0, 0.0), (9.7, 0.5),
                                   (8.0, 0.0), (9.2, 0.1)),
}
PAPER_TABLE1 = {arm: {"terrains": {t: {"mean": m, "std": s} for t, (m, s) in zip(TERRAINS, row)},
                      "avg_tlr": {"mean": row[-1][0], "std": row[-1][1]}} for arm, row in _PAPER_ROWS.items()}
PAPER_NOTE = ("from the paper's Table 1 (4,500 robots on a GPU; mean ± std over seeds); the paper has no "
              "DPNet-parallel row")
LEVEL_PANEL = (4.0, 3.0)  # inches per task panel of terrain_level_by_task.png


def group_name(name: str) -> str:
    """The training arm of a run name: the name without a trailing seed suffix (``-s1``, ``_seed2``)."""
    return SEED_SUFFIX.sub("", name)


def group_runs(runs: Sequence[RunData]) -> dict[str, list[RunData]]:
    """Runs by arm (:func:`group_name` of the config name, else of the run name), in order of appearance."""
    groups: dict[str, list[RunData]] = {}
    for r in runs:
        groups.setdefault(group_name(r.config_name or r.name), []).append(r)
    return groups


def level_tasks(run: RunData) -> list[str]:
    """The tasks with ``curriculum/terrain_level/<task>`` metrics, config order first."""
    seen = list(dict.fromkeys(k[len(LEVEL_PREFIX):] for r in run.records for k in r if k.startswith(LEVEL_PREFIX)))
    configured = [t.label for t in run.tasks]
    return [t for t in configured if t in seen] + [t for t in seen if t not in configured]


def mean_level_curve(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, level)``: per metrics record, the mean terrain level over the tasks the record has."""
    pts = [(r["step"], float(np.mean(v))) for r in run.records if isinstance(r.get("step"), (int, float))
           and (v := [x for k, x in r.items() if k.startswith(LEVEL_PREFIX) and isinstance(x, (int, float))])]
    arr = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def is_locomotion(run: RunData) -> bool:
    """Whether ``run`` is a quadruped run: a Go1 task, terrain level metrics or a ``tlr.json``."""
    from actors.envs.quadruped.registration import ENV_PREFIX

    return (run.tlr is not None or any(t.env_id.startswith(ENV_PREFIX) for t in run.tasks)
            or bool(level_tasks(run)))


def level_band(ax: Any, curves: Sequence[tuple[np.ndarray, np.ndarray]], colour: str, label: str) -> None:
    """The mean of ``curves`` (on the steps all of them cover) as a line, their min-max shaded."""
    curves = [c for c in curves if len(c[0])]
    if not curves:
        return
    if len(curves) == 1:
        x, ys = curves[0][0], curves[0][1][None, :]
    else:
        lo, hi = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
        x = np.linspace(lo, hi, 200) if hi > lo else np.unique(np.concatenate([c[0] for c in curves]))
        ys = np.array([np.interp(x, cx, cy) for cx, cy in curves])
    ax.plot(x, ys.mean(0), color=colour, linewidth=1.8, label=label)
    if len(curves) > 1:
        ax.fill_between(x, ys.min(0), ys.max(0), color=colour, alpha=0.2, linewidth=0)


def _axes_style(ax: Any, title: str) -> None:
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("environment steps (frames, summed over actors)")
    ax.set_ylabel("terrain level (1-10)")
    ax.grid(alpha=0.3)


def terrain_level_figure(groups: dict[str, list[RunData]], path: str) -> str:
    """Fig. 1 style: the mean terrain level over each run's tasks; per arm, the runs' mean and min-max."""
    return mean_level_figure({g: [mean_level_curve(r) for r in runs] for g, runs in groups.items()}, path)


def mean_level_figure(curves: dict[str, list[tuple[np.ndarray, np.ndarray]]], path: str) -> str:
    """:func:`terrain_level_figure` from ``{arm: [(steps, mean level) per run]}`` (a driver's records)."""
    fig, (ax,) = figs.new_figure(figs.SQUARE)
    for i, (group, arm_curves) in enumerate(curves.items()):
        level_band(ax, arm_curves, figs.colour(i), f"{group} (n={len(arm_curves)})")
    _axes_style(ax, "Average terrain level during training (Fig. 1 style)\n"
                    "mean over the run's tasks; line: mean over the arm's runs, shaded: their min-max")
    ax.legend(fontsize=8, title="arm")
    return figs.save_figure(fig, path)


def terrain_level_by_task_figure(groups: dict[str, list[RunData]], path: str) -> str:
    """One panel per task: ``curriculum/terrain_level/<task>`` per arm (mean line, min-max of the runs)."""
    tasks = list(dict.fromkeys(t for runs in groups.values() for r in runs for t in level_tasks(r)))
    cols = min(3, len(tasks))
    fig, axes = figs.new_figure(LEVEL_PANEL, len(tasks), cols)
    for ax, task in zip(axes, tasks):
        for i, (group, runs) in enumerate(groups.items()):
            level_band(ax, [figs.series(r.records, LEVEL_PREFIX + task) for r in runs], figs.colour(i), group)
        _axes_style(ax, task)
    axes[0].legend(fontsize=7, title="arm")
    fig.suptitle("Terrain level per task (line: mean over the arm's runs, shaded: their min-max)", fontsize=10)
    return figs.save_figure(fig, path)


def _tlr(tlr: Optional[dict[str, Any]], terrain: Optional[str]) -> Optional[float]:
    """A terrain's TLR in a ``tlr.json`` (None: Avg.TLR), None when it lacks it."""
    tlr = tlr or {}
    if terrain is None:
        avg = tlr.get("avg_tlr")
        vals = [v for t in tlr.get("terrains", {}) if (v := _tlr(tlr, t)) is not None]
        return float(avg) if isinstance(avg, (int, float)) else (float(np.mean(vals)) if vals else None)
    v = (tlr.get("terrains", {}).get(terrain) or {}).get("tlr")
    return float(v) if isinstance(v, (int, float)) else None


def _cell(values: list[Optional[float]]) -> dict[str, Any]:
    m, s, n = mean_std(values)
    return {"values": values, "mean": m, "std": s, "n": n}


def table1(runs: Sequence[RunData]) -> dict[str, Any]:
    """Table 1 as plain data: per arm with a ``tlr.json``, the seven TLRs and Avg.TLR over its runs.

    Returns:
        ``{"terrains", "std_ddof", "std_convention", "groups": [{"group", "runs", "n", "agents", "terrains":
        {t: {"values", "mean", "std", "n"}}, "avg_tlr": {...}}], "not_evaluated": [{"run", "run_dir"}],
        "paper": {arm: {"terrains": {t: {"mean", "std"}}, "avg_tlr"}}, "paper_source"}``.
    """
    rows = [table1_row(group, [run_label(r) for r in members], [r.tlr or {} for r in members])
            for group, members in group_runs([r for r in runs if r.tlr is not None]).items()]
    return table1_from_rows(rows, [{"run": run_label(r), "run_dir": r.run_dir} for r in runs
                                   if r.tlr is None and is_locomotion(r)])


def table1_row(group: str, labels: list[str], tlrs: list[dict[str, Any]]) -> dict[str, Any]:
    """One arm's row of :func:`table1` from its runs' ``tlr.json`` contents (``labels`` name the runs)."""
    return {"group": group, "runs": labels, "n": len(tlrs),
            "agents": sorted({a for x in tlrs if isinstance(a := x.get("agents"), int)}),
            "terrains": {t: _cell([_tlr(x, t) for x in tlrs]) for t in TERRAINS},
            "avg_tlr": _cell([_tlr(x, None) for x in tlrs])}


def table1_from_rows(rows: list[dict[str, Any]], not_evaluated: Sequence[dict[str, Any]] = ()) -> dict[str, Any]:
    """:func:`table1`'s data from :func:`table1_row` rows, beside the paper's rows."""
    return {"terrains": list(TERRAINS), "std_ddof": STD_DDOF, "std_convention": STD_CONVENTION, "groups": rows,
            "not_evaluated": list(not_evaluated), "paper": PAPER_TABLE1, "paper_source": PAPER_NOTE}


def table1_markdown(table: dict[str, Any]) -> str:
    """Table 1 style Markdown: a row per arm (ours, then the paper's), the seven terrains and Avg.TLR."""
    head = ["Arm", "n", *table["terrains"], "Avg.TLR"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in table["groups"]:
        cells = [fmt(c["mean"], c["std"], c["n"], seeds=c["n"] != g["n"], digits=1)
                 for c in (*(g["terrains"][t] for t in table["terrains"]), g["avg_tlr"])]
        lines.append(f"| {g['group']} | {g['n']} | " + " | ".join(cells) + " |")
    for arm, row in table["paper"].items():
        cells = [f"{c['mean']:.1f} ± {c['std']:.1f}" for c in (*row["terrains"].values(), row["avg_tlr"])]
        lines.append(f"| {arm} (paper) | — | " + " | ".join(cells) + " |")
    agents = "/".join(str(a) for a in sorted({a for g in table["groups"] for a in g["agents"]}))
    robots = f", {agents} robots per terrain" if agents else ""
    lines += ["", f"Ours: each run's tlr.json (`dpnet eval-tlr`{robots}); "
              "Avg.TLR: the tlr.json's mean over the terrains it evaluated. Cells: mean ± std over the arm's n runs "
              "(population std, ddof 0); (n=k): only k of them have the terrain; —: none has it. Rows marked "
              f"(paper): {table['paper_source']}."]
    return "\n".join(lines)


def locomotion_sections(runs: Sequence[RunData], out_dir: str) -> tuple[list[str], list[str]]:
    """The report.md lines and the files written for the locomotion parts; nothing without a locomotion run."""
    loco = [r for r in runs if is_locomotion(r)]
    if not loco:
        return [], []
    md, written = ["## Terrain level during training (Fig. 1 style)", ""], []
    groups = group_runs([r for r in loco if level_tasks(r)])
    if groups:
        written.append(terrain_level_figure(groups, os.path.join(out_dir, "terrain_level.png")))
        written.append(terrain_level_by_task_figure(groups, os.path.join(out_dir, "terrain_level_by_task.png")))
        md += ["![terrain level](terrain_level.png)", "", "![terrain level per task](terrain_level_by_task.png)",
               "", "Arms: " + "; ".join(f"{g}: {', '.join(run_label(r) for r in rs)}" for g, rs in groups.items())
               + f" (runs grouped by config name without its seed suffix). From metrics.jsonl ({LEVEL_PREFIX}<task>).",
               ""]
    else:
        md += [f"Terrain levels ({LEVEL_PREFIX}<task>): {NOT_RECORDED} (no terrain curriculum).", ""]
    md += ["## Terrain level reached (Table 1 style)", ""]
    table = table1(loco)
    if table["groups"]:
        with open(os.path.join(out_dir, "table1.json"), "w", encoding="utf-8") as f:
            json.dump(table, f, indent=1)
        written.append(os.path.join(out_dir, "table1.json"))
        md += [table1_markdown(table), ""]
    md += [f"- {e['run']}: TLR not evaluated (run `dpnet eval-tlr {e['run_dir']} --terrain all`)"
           for e in table["not_evaluated"]]
    return md + ([""] if table["not_evaluated"] else []), written
