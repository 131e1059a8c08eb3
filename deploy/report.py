"""``dpnet report RUN_DIR [RUN_DIR ...] [--out DIR]``: PNG figures and a Markdown summary of a run.

Written to ``--out`` (default ``RUN_DIR/report`` of the first run):

* ``report.md`` -- the summary: runs, the final reward table, links to the figures, EDD statistics,
  and for every part the run did not record, the words "not recorded in this run";
* ``final_rewards.json`` -- the numbers of the final reward table (Table S3 style, R_final of eq. 7;
  mean and std over the run directories when several are given, e.g. seeds);
* ``reward_curves.png`` -- evaluation return per task, the average in red, task boundaries (Fig. 6);
* ``edd_by_task.png``, ``edd_by_type.png``, ``edd_stats.json`` -- effective decision depth boxplots
  (Fig. S6, Fig. 4), when the run recorded EDD samples (``edd.json`` or ``dpnet analyze`` output);
* ``action_spectrum.png`` -- the action frequency spectrum per task group (Fig. 5), when ``dpnet
  analyze`` wrote spectra into the run directory;
* ``terrain_level.png``, ``terrain_level_by_task.png`` -- quadruped runs with a terrain curriculum: the
  average terrain level during training per training arm (Fig. 1), and per task; runs are grouped into arms
  by config name without a seed suffix (``lc-progressive-s1`` -> ``lc-progressive``), seeds' range shaded;
* ``table1.json`` -- quadruped runs with a ``tlr.json`` (``dpnet eval-tlr``): terrain level reached per
  terrain and Avg.TLR per arm, mean ± std over its runs, beside the paper's Table 1 rows
  (:mod:`deploy.report_locomotion`);
* ``throughput.png`` -- environment steps per second and steps over wall-clock time.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from typing import Any, Optional, Sequence

import numpy as np

from deploy.report_data import RunData, load_run, task_order
from deploy.report_tables import (NOT_RECORDED, edd_markdown, edd_table, final_table, final_table_markdown,
                                  run_label)

log = logging.getLogger(__name__)


def _runs_markdown(runs: Sequence[RunData]) -> str:
    lines = ["| Run | Name | State | Env steps | Updates | Wall time | Mean SPS |", "|---|---|---|---|---|---|---|"]
    for r in runs:
        s = r.summary
        if not s:
            last = r.records[-1] if r.records else {}
            steps = f"{int(last['step']):,} (last record)" if "step" in last else "—"
            lines.append(f"| {run_label(r)} | {r.name} | running or stopped early (no summary.json) | {steps} | "
                         f"{last.get('perf/updates', '—')} | — | — |")
            continue
        steps, wall = int(s.get("env_steps") or 0), float(s.get("wall_s") or 0.0)
        sps = f"{steps / wall:,.0f}" if wall > 0 else "—"
        lines.append(f"| {run_label(r)} | {r.name} | {s.get('state', '—')} | {steps:,} | {s.get('updates', '—')} | "
                     f"{wall / 60:.1f} min | {sps} |")
    return "\n".join(lines)


def _last_train_return(run: RunData, task: str) -> Optional[float]:
    """The task's running training return in summary.json, else in the last metrics record that has it."""
    key = f"train/{task}/return"
    v = ((run.summary or {}).get("episodes") or {}).get(key)
    if v is None:
        v = next((r[key] for r in reversed(run.records) if isinstance(r.get(key), (int, float))), None)
    return float(v) if isinstance(v, (int, float)) else None


def _train_returns_markdown(runs: Sequence[RunData], order: Sequence[str]) -> str:
    head = "| Task | " + " | ".join(run_label(r) for r in runs) + " |"
    lines = [head, "|" + "---|" * (len(runs) + 1)]
    for task in order:
        cells = []
        for r in runs:
            v = _last_train_return(r, task)
            cells.append(f"{v:.3f}" if v is not None else "—")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _spectrum_groups(runs: Sequence[RunData]) -> tuple[dict[str, tuple[list[float], list[float]]], str,
                                                       Optional[int]]:
    """Average the task-level spectra d of each task type (over tasks and runs); unit and n."""
    spectra = [(r, s) for r in runs for s in r.spectra]
    units = {str(s.get("frequency_unit", "cycles/step")) for _, s in spectra}
    unit = units.pop() if len(units) == 1 else "cycles/step"
    lengths = {s.get("n") for _, s in spectra}
    by_type: dict[str, list[dict[str, Any]]] = {}
    for r, s in spectra:
        kind = str(s.get("type") or r.task_type(str(s.get("task", ""))))
        by_type.setdefault(kind, []).append(s)
    groups = {}
    for kind, items in by_type.items():
        n_bins = len(items[0]["d"])
        same = [s for s in items if len(s["d"]) == n_bins]
        if len(same) < len(items):
            log.warning("task type %s: %d spectra with another transform length left out", kind, len(items) - len(same))
        tasks = sorted({str(s.get("task")) for s in same})
        d = np.mean([np.asarray(s["d"], np.float64) for s in same], axis=0)
        groups[f"{kind} ({', '.join(tasks)})"] = (list(same[0]["frequency"]), d.tolist())
    return groups, unit, (lengths.pop() if len(lengths) == 1 else None)


def write_report(run_dirs: Sequence[str], out_dir: Optional[str] = None) -> list[str]:
    """Write the report of ``run_dirs`` (several: seeds of one experiment) into ``out_dir``.

    Returns:
        The paths written, ``report.md`` first.

    Raises:
        FileNotFoundError: if a run directory does not exist.
    """
    from deploy import report_figures as figs  # matplotlib: imported only when a report is drawn
    from deploy.report_locomotion import locomotion_sections

    runs = [load_run(d) for d in run_dirs]
    out_dir = out_dir or os.path.join(run_dirs[0], "report")
    os.makedirs(out_dir, exist_ok=True)
    path = lambda name: os.path.join(out_dir, name)  # noqa: E731
    order = task_order(runs)
    written: list[str] = []
    md = [f"# Report: {', '.join(sorted({r.name for r in runs}))}", "", _runs_markdown(runs), ""]

    names = sorted({r.config_name for r in runs if r.config_name})
    if len(names) > 1:  # seeds of one experiment share a config name; these do not
        md += [f"**Note:** these runs come from configs of different names ({', '.join(names)}); the mean ± std "
               "below pools them as if they were seeds of one experiment.", ""]
    table = final_table(runs, order)
    with open(path("final_rewards.json"), "w", encoding="utf-8") as f:
        json.dump(table, f, indent=1)
    written.append(path("final_rewards.json"))
    md += ["## Final reward per task (Table S3 style)", ""]
    if any(r.results for r in runs):
        md += [f"Source: {'; '.join(f'{run_label(r)}: {src}' for r, src in zip(runs, table['sources']))}.", "",
               final_table_markdown(table), ""]
    else:
        md += [f"Final evaluation rewards: {NOT_RECORDED}. Last running training return per task "
               "(summary.json, else the last metrics record):", "", _train_returns_markdown(runs, order), ""]

    written.append(figs.reward_curves(runs, order, path("reward_curves.png")))
    srcs = "; ".join(f"{run_label(r)}: {r.eval_source or 'evaluation ' + NOT_RECORDED + ', training returns shown'}"
                     for r in runs)
    md += ["## Reward curves (Fig. 6 style)", "", "![reward curves](reward_curves.png)", "",
           f"Average over tasks in red; dashed lines: task boundaries (from "
           f"{', '.join(sorted({r.schedule_source or NOT_RECORDED for r in runs}))}). Data: {srcs}.", ""]

    edd: dict[str, list[float]] = {}
    types: dict[str, str] = {}
    for r in runs:
        for task, xs in r.edd.items():
            edd.setdefault(task, []).extend(xs)
            types[task] = r.task_type(task)
    md += ["## Effective decision depth (Fig. 4 / Fig. S6 style)", ""]
    if edd:
        written.append(figs.edd_by_task(edd, types, path("edd_by_task.png")))
        written.append(figs.edd_by_type(edd, types, path("edd_by_type.png")))
        stats = edd_table(edd, types)
        with open(path("edd_stats.json"), "w", encoding="utf-8") as f:
            json.dump(stats, f, indent=1)
        written.append(path("edd_stats.json"))
        md += ["![EDD per task](edd_by_task.png)", "", "![EDD per task type](edd_by_type.png)", "",
               f"Source: {', '.join(sorted({r.edd_source for r in runs if r.edd_source}))}.", "",
               edd_markdown(stats), ""]
    else:
        md += [f"EDD samples: {NOT_RECORDED} (no edd.json, no `dpnet analyze` output; a plain CNN/MLP "
               "has no EDD).", ""]

    md += ["## Action frequency spectrum (Fig. 5 style)", ""]
    groups, unit, n = _spectrum_groups(runs)
    if groups:
        written.append(figs.spectrum(groups, unit, path("action_spectrum.png"),
                                     "Action frequency spectrum per task group", n))
        md += ["![action spectrum](action_spectrum.png)", "",
               "d_f of Appendix E averaged over the group's tasks; from `dpnet analyze` output.", ""]
    else:
        md += [f"Action spectra: {NOT_RECORDED} (run `dpnet analyze CHECKPOINT --task TASK`).", ""]

    loco_md, loco_files = locomotion_sections(runs, out_dir)
    md += loco_md
    written += loco_files
    written.append(figs.throughput([(run_label(r), r.records) for r in runs], path("throughput.png")))
    md += ["## Throughput", "", "![throughput](throughput.png)", ""]
    md += ["## Files", ""] + [f"- `{os.path.basename(p)}`" for p in written] + [""]
    with open(path("report.md"), "w", encoding="utf-8") as f:
        f.write("\n".join(md))
    return [path("report.md"), *written]


def cmd_report(args: argparse.Namespace) -> int:
    """`dpnet report`: write the report and print the files written."""
    try:
        files = write_report(args.run_dirs, args.out)
    except (FileNotFoundError, OSError) as exc:
        print(f"dpnet report: error: {exc}", file=sys.stderr)
        return 2
    for p in files:
        print(p)
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dpnet report`` on ``subparsers``."""
    p = subparsers.add_parser("report", help="write PNG figures and a Markdown summary of finished runs")
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                   help="run directory; several (e.g. seeds) give mean and std in the reward table")
    p.add_argument("--out", default=None, help="output directory (default: RUN_DIR/report of the first run)")
    p.set_defaults(fn=cmd_report)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m deploy.report RUN_DIR ...``."""
    from deploy.subcommand import run_subcommand

    return run_subcommand("report", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
