"""The report's tables: final per-task rewards with R_final (Table S3 style) and EDD box statistics.

Each table is built as plain data first (written to JSON next to the Markdown, so the numbers the
Markdown shows can be checked against the run's own JSON) and then rendered as Markdown. Over several
run directories (seeds) a cell is ``mean ± std (n=k)``: the mean over the k runs that have the value
and their population standard deviation (ddof = 0, numpy's default; :data:`STD_CONVENTION`), for every
task and for R_final. A single run's final reward shows its standard error over the final evaluation's
episodes when ``results.json`` has it.
"""
from __future__ import annotations

import math
import os
from typing import Any, Mapping, Optional, Sequence

import numpy as np

from deploy.report_data import RunData

NOT_RECORDED = "not recorded in this run"
STD_DDOF = 0
STD_CONVENTION = ("mean ± std (n=k) over the k runs (seeds) that have the value; std is the population standard "
                  "deviation (ddof 0, numpy's default) of the runs' values")


def run_label(run: RunData) -> str:
    """The column name of a run: its directory's base name."""
    return os.path.basename(os.path.normpath(run.run_dir))


def mean_std(values: Sequence[Optional[float]]) -> tuple[Optional[float], Optional[float], int]:
    """Mean, std (ddof :data:`STD_DDOF`) and count of the finite values; ``(None, None, 0)`` when none."""
    xs = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    if not xs:
        return None, None, 0
    return float(np.mean(xs)), float(np.std(xs, ddof=STD_DDOF)), len(xs)


def common_mode(runs: Sequence[RunData]) -> Optional[str]:
    """The evaluation mode (greedy / sampled) of the first run whose results name one: every run's figures
    are read in it (:func:`_in_mode`)."""
    return next((r.results.get("mode") for r in runs if r.results and r.results.get("mode")), None)


def _in_mode(run: RunData, mode: Optional[str], several: bool) -> tuple[dict[str, Any], str, bool]:
    """``run``'s results as the table uses them, the source text, and whether they enter the mean over runs.

    Over several runs every run is read in ``mode``: a run whose primary mode is the other one gives its
    other mode's figures when it logged them (then without forgetting and transfer, which were measured in
    its primary mode), and is left out otherwise. A run without a final round (no results.json: its
    figures are its last evaluations) is shown but left out of the mean: pooled with finished seeds, its
    early rounds read as final rewards.
    """
    res, source = run.results or {}, run.results_source or NOT_RECORDED
    if not several or not res:
        return res, source, bool(res)
    if res.get("provisional"):
        return res, f"{source}; left out of the mean", False
    own = res.get("mode")
    if mode is None or own is None or own == mode:
        return res, source, True
    if res.get("other_mode") == mode and res.get("final_other"):
        swapped = {"final": res["final_other"], "final_se": res.get("final_other_se") or {},
                   "R_final": res.get("R_final_other"), "R_final_se": res.get("R_final_other_se")}
        return swapped, f"{source}, its {mode} returns (its primary mode is {own})", True
    return {}, f"{source}; left out: evaluated {own}, the table is {mode}", False


def final_table(runs: Sequence[RunData], order: Sequence[str]) -> dict[str, Any]:
    """The final-reward table as plain data, every run read in one evaluation mode (:func:`_in_mode`).

    Returns:
        ``{"runs": [label...], "sources": [...], "std_ddof", "std_convention", "rows": [{"task", "type",
        "values": [per run or None], "se": [per run: the final reward's standard error or None], "mean",
        "std", "n", "forgetting": {...}, "forgetting_after": {...}, "forward_transfer": {...}}], "R_final": {"values", "se", "mean",
        "std", "n"}, "mode", "pooled": [per run: whether it enters the mean]}``; runs without results
        contribute None.
    """
    mode = common_mode(runs)
    views = [_in_mode(run, mode, len(runs) > 1) for run in runs]
    pooled = [p for _r, _s, p in views]
    only = lambda xs: [x if p else None for x, p in zip(xs, pooled)]  # noqa: E731  the values the mean takes
    rows = []
    for task in order:
        vals, extra = [], {}
        for res, _src, _p in views:
            final = res.get("final") or {}
            vals.append(float(final[task]) if task in final and final[task] is not None else None)
        m, s, n = mean_std(only(vals))
        ses = [(res.get("final_se") or {}).get(task) for res, _s, _p in views]
        for key in ("forgetting", "forgetting_after", "forward_transfer"):
            per = [(res.get(key) or {}).get(task) for res, _s, _p in views]
            em, es, en = mean_std(only(per))
            if en:
                extra[key] = {"values": per, "mean": em, "std": es, "n": en}
        types = {run.task_type(task) for run in runs} - {"default"}
        rows.append({"task": task, "type": ", ".join(sorted(types)) or "default", "values": vals, "se": ses,
                     "mean": m, "std": s, "n": n, **extra})
    r_vals = []
    for res, _s, _p in views:
        r = res.get("R_final")
        r_vals.append(float(r) if r is not None else None)
    m, s, n = mean_std(only(r_vals))
    r_se = [res.get("R_final_se") for res, _s, _p in views]
    return {"runs": [run_label(r) for r in runs], "sources": [src for _r, src, _p in views], "mode": mode,
            "pooled": pooled, "std_ddof": STD_DDOF, "std_convention": STD_CONVENTION,
            "rows": rows, "R_final": {"values": r_vals, "se": r_se, "mean": m, "std": s, "n": n}}


def fmt(x: Optional[float], std: Optional[float] = None, n: int = 1, seeds: bool = False, digits: int = 3) -> str:
    """``0.123``, ``0.123 ± 0.004`` (more than one value; ``seeds``: ``0.123 ± 0.004 (n=3)``, the count
    also when it is one), or ``—`` when missing; ``digits`` decimals."""
    if x is None:
        return "—"
    out = f"{x:.{digits}f} ± {std:.{digits}f}" if n > 1 and std is not None else f"{x:.{digits}f}"
    return f"{out} (n={n})" if seeds else out


def _single(x: Optional[float], se: Optional[float]) -> str:
    """One run's final reward, with its standard error over the final evaluation's episodes when known."""
    return fmt(x) if x is None or se is None else f"{x:.3f} ± {se:.3f} s.e."


def final_table_markdown(table: Mapping[str, Any]) -> str:
    """Table S3 style Markdown: a row per task, a column per run, mean ± std, and R_final last."""
    runs = list(table["runs"])
    several = len(runs) > 1
    keys = (("forgetting", "Forgetting (max)"), ("forgetting_after", "Forgetting (after training)"),
            ("forward_transfer", "Forward transfer"))
    has = {k: any(k in row for row in table["rows"]) for k, _ in keys}
    head = ["Task", "Type"] + (runs if several else ["Final reward"])
    if several:
        head.append(f"Mean ± std over seeds (n ≤ {len(runs)})")
    head += [name for key, name in keys if has[key]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in table["rows"]:
        cells = [row["task"], row["type"]]
        cells += [fmt(v) for v in row["values"]] if several else [_single(row["values"][0], (row.get("se") or [None])[0])]
        if several:
            cells.append(fmt(row["mean"], row["std"], row["n"], seeds=True))
        for key, _ in keys:
            if has[key]:
                e = row.get(key)
                cells.append(fmt(e["mean"], e["std"], e["n"], seeds=several) if e else "—")
        lines.append("| " + " | ".join(cells) + " |")
    r = table["R_final"]
    cells = ["**R_final** (eq. 7)", ""]
    cells += [fmt(v) for v in r["values"]] if several else [_single(r["values"][0], (r.get("se") or [None])[0])]
    if several:
        cells.append(fmt(r["mean"], r["std"], r["n"], seeds=True))
    cells += [""] * sum(has.values())
    lines.append("| " + " | ".join(cells) + " |")
    if several:
        lines += ["", f"Cells over seeds: {table.get('std_convention') or STD_CONVENTION}."]
        if table.get("mode"):
            lines += ["", f"Every run is read in the {table['mode']} evaluation mode (see Source)."]
        out = [run for run, p in zip(runs, table.get("pooled") or [True] * len(runs)) if not p]
        if out:
            lines += ["", f"Not in the mean ± std: {', '.join(out)} (see Source)."]
    elif any(item.get("se") and item["se"][0] is not None for item in (*table["rows"], r)):
        lines += ["", "± s.e.: the standard error of the final evaluation's mean return (sample std, ddof 1, / "
                      "sqrt(episodes))."]
    return "\n".join(lines)


def edd_stats(samples: Sequence[float]) -> dict[str, float]:
    """Box statistics of EDD samples: n, mean, median, quartiles and 1.5-IQR whiskers (as the boxplot draws)."""
    x = np.sort(np.asarray(samples, dtype=np.float64))
    q1, med, q3 = (float(v) for v in np.percentile(x, [25, 50, 75]))
    iqr = q3 - q1
    low = float(x[x >= q1 - 1.5 * iqr].min())
    high = float(x[x <= q3 + 1.5 * iqr].max())
    return {"n": int(x.size), "mean": float(x.mean()), "median": med, "q1": q1, "q3": q3,
            "whisker_low": low, "whisker_high": high}


def edd_table(edd: Mapping[str, Sequence[float]], types: Mapping[str, str]) -> dict[str, Any]:
    """EDD box statistics per task and per task type (samples of a type pooled)."""
    pooled: dict[str, list[float]] = {}
    for task, xs in edd.items():
        pooled.setdefault(types.get(task, "default"), []).extend(float(v) for v in xs)
    return {"tasks": {t: {"type": types.get(t, "default"), **edd_stats(xs)} for t, xs in edd.items()},
            "types": {k: edd_stats(xs) for k, xs in pooled.items()}}


def edd_markdown(table: Mapping[str, Any]) -> str:
    """Markdown of :func:`edd_table`: per task, then per type."""
    stats = "n | Median | Q1 | Q3 | Lower whisker | Upper whisker | Mean |"

    def row(names: Sequence[str], s: Mapping[str, float]) -> str:
        vals = " | ".join(f"{s[k]:.3f}" for k in ("median", "q1", "q3", "whisker_low", "whisker_high", "mean"))
        return "| " + " | ".join(names) + f" | {s['n']} | {vals} |"

    lines = ["| Task | Type | " + stats, "|---" * 9 + "|"]
    lines += [row((t, s["type"]), s) for t, s in table["tasks"].items()]
    lines += ["", "| Task type | " + stats, "|---" * 8 + "|"]
    lines += [row((k,), s) for k, s in table["types"].items()]
    return "\n".join(lines)
