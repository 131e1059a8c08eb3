"""The report's figures, drawn with matplotlib's object API (no pyplot: no global state, no display).

Every figure has a fixed size in pixels (``width_in * DPI`` by ``height_in * DPI``; saved without
``bbox_inches="tight"`` so the size is exactly that), labelled axes with units, a title and a legend.
Styles follow the paper: the average reward curve is red (Fig. 6), task boundaries are dashed
vertical lines labelled by the task that starts there, EDD is shown as boxplots (Fig. 4, Fig. S6) and
the action spectrum as amplitude over frequency (Fig. 5).
"""
from __future__ import annotations

import os
from typing import Any, Mapping, Optional, Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from deploy.report_data import RunData
from deploy.report_formats import Segment

DPI = 100
AVERAGE_COLOUR = "red"
# tab10 without its red, so that no task curve looks like the average
TASK_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:gray",
                "tab:olive", "tab:cyan", "navy", "darkgoldenrod", "teal")
WIDE = (11.0, 5.0)  # inches: 1100 x 500 pixels at DPI
SQUARE = (8.0, 5.0)


def figure_pixels(size: tuple[float, float], panels: int = 1, cols: int = 1) -> tuple[int, int]:
    """The pixel size (width, height) of a figure of ``size`` inches per panel, ``panels`` in ``cols`` columns."""
    rows = -(-panels // cols)
    return int(round(size[0] * cols * DPI)), int(round(size[1] * rows * DPI))


def new_figure(size: tuple[float, float], panels: int = 1, cols: int = 1) -> tuple[Figure, list[Any]]:
    """A figure of ``panels`` axes of ``size`` inches each, row by row in ``cols`` columns (default: stacked)."""
    rows = -(-panels // cols)
    fig = Figure(figsize=(size[0] * cols, size[1] * rows), dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    axes = [fig.add_subplot(rows, cols, i + 1) for i in range(panels)]
    return fig, axes


def save_figure(fig: Figure, path: str) -> str:
    """Save ``fig`` as a PNG of its exact pixel size (plain tick labels); returns ``path``."""
    for ax in fig.axes:  # plain tick labels: an offset like "1e-6+9.839e-1" is unreadable
        for axis in (ax.xaxis, ax.yaxis):
            fmt = axis.get_major_formatter()
            if hasattr(fmt, "set_useOffset"):
                fmt.set_useOffset(False)
    fig.savefig(path, dpi=DPI, format="png")
    return path


def colour(i: int) -> str:
    """The colour of the i-th task."""
    return TASK_COLOURS[i % len(TASK_COLOURS)]


def series(records: Sequence[Mapping[str, Any]], key: str) -> tuple[np.ndarray, np.ndarray]:
    """``(steps, values)`` of the numeric ``key`` across metric records (records without it skipped)."""
    pts = [(r["step"], r[key]) for r in records if isinstance(r.get(key), (int, float)) and not isinstance(r.get(key), bool)]
    if not pts:
        return np.zeros(0), np.zeros(0)
    arr = np.asarray(pts, dtype=np.float64)
    return arr[:, 0], arr[:, 1]


def _boundaries(ax: Any, schedule: Sequence[Segment]) -> None:
    """Dashed vertical lines at the task boundaries; the task names on a top axis, centred on their segment."""
    if not schedule:
        return
    for seg in schedule:
        ax.axvline(seg.start_step, color="0.55", linestyle="--", linewidth=0.8, zorder=0)
    ax.axvline(schedule[-1].end_step, color="0.55", linestyle="--", linewidth=0.8, zorder=0)
    top = ax.secondary_xaxis("top")
    top.set_xticks([(s.start_step + s.end_step) / 2 for s in schedule],
                   [s.task for s in schedule], rotation=30 if len(schedule) > 3 else 0, fontsize=7,
                   ha="left" if len(schedule) > 3 else "center")
    top.tick_params(length=0)


def _reward_panel(ax: Any, run: RunData, order: Sequence[str]) -> None:
    label = os.path.basename(os.path.normpath(run.run_dir))
    label = run.name if label == run.name else f"{run.name} ({label})"
    if run.evaluations:
        for i, task in enumerate(order):
            pts = [(e.step, e.tasks[task]["return"]) for e in run.evaluations if task in e.tasks]
            if pts:
                x, y = zip(*pts)
                ax.plot(x, y, marker=".", linewidth=1.2, color=colour(i), label=task)
        avg = [(e.step, e.mean_return()) for e in run.evaluations if e.mean_return() is not None]
        what, note = "evaluation return", ""
    else:
        avg_by_step: dict[float, list[float]] = {}
        for i, task in enumerate(order):
            x, y = series(run.records, f"train/{task}/return")
            if len(x):
                ax.plot(x, y, linewidth=1.2, color=colour(i), label=task)
                for s, v in zip(x, y):
                    avg_by_step.setdefault(float(s), []).append(float(v))
        avg = [(s, float(np.mean(v))) for s, v in sorted(avg_by_step.items())]
        what, note = "training return", " (evaluation not recorded in this run: running training returns)"
    if avg and len(order) > 1:  # with one task the average is that task's curve
        x, y = zip(*avg)
        ax.plot(x, y, color=AVERAGE_COLOUR, linewidth=2.4, label="average over tasks", zorder=5)
    _boundaries(ax, run.schedule)
    ax.set_title(f"{label}: {what} per task{note}", fontsize=10)
    ax.set_xlabel("environment steps (frames, summed over actors)")
    ax.set_ylabel("mean episode return")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8, title="task")
    else:
        ax.text(0.5, 0.5, "no returns recorded in this run", transform=ax.transAxes, ha="center")


def reward_curves(runs: Sequence[RunData], order: Sequence[str], path: str) -> str:
    """Fig. 6 style: one panel per run, a curve per task, the average in red, task boundaries marked."""
    fig, axes = new_figure(WIDE, len(runs))
    for ax, run in zip(axes, runs):
        _reward_panel(ax, run, order)
    return save_figure(fig, path)


def _boxplot(ax: Any, groups: Mapping[str, Sequence[float]], colours: Sequence[str],
             legend: Mapping[str, str]) -> None:
    """One box per group; ``legend`` maps a legend label to a box colour."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    labels = list(groups)
    box = ax.boxplot([np.asarray(groups[k], dtype=np.float64) for k in labels], patch_artist=True,
                     showfliers=True, widths=0.6)
    rotate = len(labels) > 4
    ax.set_xticks(range(1, len(labels) + 1), labels, rotation=25 if rotate else 0, ha="right" if rotate else "center",
                  fontsize=8)
    for patch, c in zip(box["boxes"], colours):
        patch.set_facecolor(c)
        patch.set_alpha(0.6)
    for med in box["medians"]:
        med.set_color("black")
    ax.grid(axis="y", alpha=0.3)
    ax.set_ylabel("effective decision depth (layers)")
    handles = [Patch(facecolor=c, alpha=0.6, edgecolor="black", label=k) for k, c in legend.items()]
    handles.append(Line2D([], [], color="black", label="median"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, title="task type")
    ax.text(1.01, 0.0, "box: Q1-Q3\nwhiskers: 1.5 IQR\ncircles: outliers", transform=ax.transAxes, fontsize=7,
            va="bottom", color="0.3")


def edd_by_task(edd: Mapping[str, Sequence[float]], types: Mapping[str, str], path: str) -> str:
    """Fig. S6 style: one EDD box per task, coloured by task type."""
    fig, (ax,) = new_figure(WIDE)
    kinds = sorted(set(types.get(t, "default") for t in edd))
    _boxplot(ax, edd, [colour(kinds.index(types.get(t, "default"))) for t in edd],
             {k: colour(i) for i, k in enumerate(kinds)})
    ax.set_xlabel("task")
    ax.set_title("Effective decision depth per task (one sample per policy step, Appendix F)")
    return save_figure(fig, path)


def edd_by_type(edd: Mapping[str, Sequence[float]], types: Mapping[str, str], path: str) -> str:
    """Fig. 4 style: the samples of all tasks of one type pooled into one box per task type."""
    pooled: dict[str, list[float]] = {}
    for task, xs in edd.items():
        pooled.setdefault(types.get(task, "default"), []).extend(float(x) for x in xs)
    fig, (ax,) = new_figure(SQUARE)
    kinds = sorted(pooled)
    _boxplot(ax, pooled, [colour(kinds.index(k)) for k in pooled], {k: colour(i) for i, k in enumerate(kinds)})
    ax.set_xlabel("task type")
    ax.set_title("Effective decision depth per task type\n(samples pooled over the type's tasks)", fontsize=11)
    return save_figure(fig, path)


def spectrum(groups: Mapping[str, tuple[Sequence[float], Sequence[float]]], unit: str, path: str,
             title: str = "Action frequency spectrum", n: Optional[int] = None) -> str:
    """Fig. 5 style: amplitude d_f over frequency for each group; the DC bin f = 0 is not drawn.

    ``groups`` maps a label to ``(frequencies, d)``; ``unit`` is ``"Hz"`` or ``"cycles/step"``;
    ``n`` is the transform length (shown in the title).
    """
    fig, (ax,) = new_figure(SQUARE)
    for i, (label, (freq, d)) in enumerate(groups.items()):
        f, a = np.asarray(freq, np.float64), np.asarray(d, np.float64)
        ax.plot(f[1:], a[1:], linewidth=1.5, color=colour(i), label=label)
    ax.set_xlabel(f"frequency ({unit})")
    ax.set_ylabel("amplitude d_f (mean |rFFT|, summed over action outputs)")
    length = f"n = {n} transform; " if n else ""
    ax.set_title(f"{title} ({length}DC bin f = 0 omitted)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title="task group")
    return save_figure(fig, path)


def _time_unit(span_s: float) -> tuple[float, str]:
    """Divisor and name of a readable time unit for a span of ``span_s`` seconds."""
    if span_s < 120:
        return 1.0, "seconds"
    if span_s < 3 * 3600:
        return 60.0, "minutes"
    return 3600.0, "hours"


def throughput(runs: Sequence[tuple[str, Sequence[Mapping[str, Any]]]], path: str) -> str:
    """Env steps per second over wall-clock time (top) and env steps over time (bottom), per run.

    ``runs`` is ``[(label, metric records), ...]``; solid: the last log interval's rate
    (``perf/sps``), dashed: the average since the start (``perf/avg_sps``). The learner's closing
    record carries ``perf/sps = 0`` (no interval measured); it is left out of the solid line.
    """
    fig, (top, bottom) = new_figure(WIDE, 2)
    timed_runs = [(label, [r for r in recs if isinstance(r.get("time"), (int, float))]) for label, recs in runs]
    span = max((t[-1]["time"] - t[0]["time"] for _, t in timed_runs if t), default=0.0)
    div, unit = _time_unit(span)
    for i, (label, timed) in enumerate(timed_runs):
        if not timed:
            continue
        t0 = timed[0]["time"]
        for key, what, style in (("perf/sps", "steps/s, last interval", "-"),
                                 ("perf/avg_sps", "steps/s, average since start", "--")):
            rs = [r for r in timed if isinstance(r.get(key), (int, float))]
            if key == "perf/sps" and rs and rs[-1][key] == 0:
                rs = rs[:-1]
            if rs:
                top.plot([(r["time"] - t0) / div for r in rs], [r[key] for r in rs], style, color=colour(i),
                         marker=".", linewidth=1.4, label=f"{label}: {what}")
        steps = [r for r in timed if isinstance(r.get("step"), int)]
        bottom.plot([(r["time"] - t0) / div for r in steps], [r["step"] for r in steps], color=colour(i),
                    marker=".", label=label)
    top.set_ylabel("environment steps per second")
    top.set_title("Throughput (environment steps summed over actors)")
    top.set_ylim(bottom=0)
    bottom.set_ylabel("environment steps")
    bottom.set_title("Training progress")
    for ax in (top, bottom):
        ax.set_xlabel(f"wall-clock time since the run's first metrics record ({unit})")
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8, loc="best")
    return save_figure(fig, path)


def edd_single(samples: Sequence[float], task: str, path: str) -> str:
    """One EDD box for one task (``dpnet analyze``)."""
    return edd_by_task({task: list(samples)}, {task: "default"}, path)
