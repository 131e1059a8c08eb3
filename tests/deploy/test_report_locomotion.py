"""`dpnet report` on quadruped runs: the Fig. 1 analogue (terrain level per arm) and Table 1 (TLR per terrain).

Synthetic run directories (config.yaml with Go1 tasks, metrics.jsonl with ``curriculum/terrain_level/<task>``,
tlr.json as ``dpnet eval-tlr`` writes it) with known numbers; the expected means and stds are worked out by
hand below. Also: a MiniHack run gets no locomotion part, and ``eval-tlr``'s default save path.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Callable, Optional

import pytest

from deploy import report_figures as figs
from deploy.eval_tlr import add_parser, default_save_path
from deploy.report import write_report
from deploy.report_data import load_run
from deploy.report_locomotion import LEVEL_PANEL, group_name, group_runs, mean_level_curve

TASKS = (("dpnet/Go1-Flat-v0", "Flat", "walking"), ("dpnet/Go1-Gap-v0", "Gap", "parkour"))


def _loco_run(run_dir: Path, name: str, levels: Optional[dict[str, list[float]]] = None,
              tlr: Optional[dict[str, float]] = None) -> Path:
    """A quadruped run directory: ``levels[task]`` is the terrain level at steps 100, 200, ...; ``tlr`` the
    TLR per terrain (tlr.json's avg_tlr their mean, as eval-tlr writes it)."""
    run_dir.mkdir(parents=True)
    tasks = "\n".join(f"  - {{id: {i}, name: {label}, type: {kind}}}" for i, label, kind in TASKS)
    (run_dir / "config.yaml").write_text(f"name: {name}\nseed: 1\ntasks:\n{tasks}\n"
                                         "env:\n  env_kwargs: {terrain_curriculum: true}\n"
                                         "curriculum:\n  steps_per_task: 1000\n")
    lines = []
    for k in range(max((len(v) for v in (levels or {}).values()), default=3)):
        rec = {"step": 100 * (k + 1), "time": 1_700_000_000.0 + k, "perf/sps": 100.0, "perf/avg_sps": 100.0}
        rec.update({f"curriculum/terrain_level/{t}": v[k] for t, v in (levels or {}).items() if k < len(v)})
        lines.append(json.dumps(rec))
    (run_dir / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    if tlr is not None:
        (run_dir / "tlr.json").write_text(json.dumps(
            {"checkpoint": str(run_dir), "agents": 250, "terrains": {t: {"tlr": v} for t, v in tlr.items()},
             "avg_tlr": sum(tlr.values()) / len(tlr)}))
    return run_dir


ALL7 = ("flat", "stairs", "slope", "gap", "climb", "hurdle", "tilted_ramp")
PROG_S1 = dict(zip(ALL7, (10.0, 9.0, 10.0, 8.0, 10.0, 10.0, 8.0)))  # avg 65/7
PROG_S2 = dict(zip(ALL7, (10.0, 7.0, 10.0, 6.0, 10.0, 9.0, 8.0)))   # avg 60/7
PARALLEL = {"flat": 1.0, "stairs": 1.0, "slope": 1.0, "climb": 5.0, "hurdle": 7.0, "tilted_ramp": 6.0}  # no gap


@pytest.fixture
def loco_runs(tmp_path: Path) -> list[str]:
    runs = [_loco_run(tmp_path / "lc-progressive-s1", "lc-progressive-s1",
                      {"Flat": [1.0, 3.0, 5.0], "Gap": [1.0, 2.0, 3.0]}, PROG_S1),
            _loco_run(tmp_path / "lc-progressive-s2", "lc-progressive-s2",
                      {"Flat": [2.0, 4.0, 6.0], "Gap": [1.0, 1.0, 2.0]}, PROG_S2),
            _loco_run(tmp_path / "lc-parallel_seed1", "lc-parallel_seed1", {"Flat": [1.0, 1.0, 2.0]}, PARALLEL),
            _loco_run(tmp_path / "lc-pretrain-s1", "lc-pretrain-s1", {"Flat": [3.0, 4.0, 5.0]})]
    return [str(r) for r in runs]


@pytest.mark.parametrize("name, group", [("lc-progressive-s1", "lc-progressive"), ("lc-parallel_seed12", "lc-parallel"),
                                         ("lc-pretrain-seed3", "lc-pretrain"), ("walk-s1-long", "walk-s1-long"),
                                         ("locomotion-quick", "locomotion-quick"), ("arms1", "arms1")])
def test_a_seed_suffix_is_removed_from_the_group_name(name: str, group: str) -> None:
    assert group_name(name) == group


def test_runs_group_by_config_name_and_the_curve_averages_the_tasks(loco_runs: list[str]) -> None:
    runs = [load_run(d) for d in loco_runs]
    groups = group_runs(runs)
    assert {g: [r.config_name for r in rs] for g, rs in groups.items()} == {
        "lc-progressive": ["lc-progressive-s1", "lc-progressive-s2"], "lc-parallel": ["lc-parallel_seed1"],
        "lc-pretrain": ["lc-pretrain-s1"]}
    steps, level = mean_level_curve(runs[0])
    assert steps.tolist() == [100.0, 200.0, 300.0] and level.tolist() == [1.0, 2.5, 4.0]  # (Flat + Gap) / 2


def test_report_draws_fig1_and_table1(loco_runs: list[str], tmp_path: Path, assert_png: Callable) -> None:
    out = tmp_path / "report"
    written = {Path(p).name for p in write_report(loco_runs, str(out))}
    assert {"terrain_level.png", "terrain_level_by_task.png", "table1.json"} <= written
    assert_png(out / "terrain_level.png", figs.figure_pixels(figs.SQUARE))
    assert_png(out / "terrain_level_by_task.png", figs.figure_pixels(LEVEL_PANEL, 2, 2))  # Flat and Gap
    assert (out / "terrain_level.png").stat().st_size > 10_000

    table = json.loads((out / "table1.json").read_text())
    assert [g["group"] for g in table["groups"]] == ["lc-progressive", "lc-parallel"]  # pretrain: no tlr.json
    prog, par = table["groups"]
    assert prog["runs"] == ["lc-progressive-s1", "lc-progressive-s2"] and prog["n"] == 2
    # by hand: stairs 9, 7 -> 8 ± 1; gap 8, 6 -> 7 ± 1; hurdle 10, 9 -> 9.5 ± 0.5; flat 10, 10 -> 10 ± 0
    for t, (m, s) in {"stairs": (8.0, 1.0), "gap": (7.0, 1.0), "hurdle": (9.5, 0.5), "flat": (10.0, 0.0)}.items():
        assert (prog["terrains"][t]["mean"], prog["terrains"][t]["std"], prog["terrains"][t]["n"]) == \
            pytest.approx((m, s, 2))
    # Avg.TLR 65/7 and 60/7: mean 62.5/7, std (ddof 0) 2.5/7
    assert prog["avg_tlr"]["mean"] == pytest.approx(62.5 / 7) and prog["avg_tlr"]["std"] == pytest.approx(2.5 / 7)
    assert par["terrains"]["gap"] == {"values": [None], "mean": None, "std": None, "n": 0}
    assert par["avg_tlr"]["mean"] == pytest.approx(21.0 / 6) and table["std_ddof"] == 0
    assert table["paper"]["Pretrain"]["terrains"]["stairs"] == {"mean": 5.0, "std": 0.0}
    assert [e["run"] for e in table["not_evaluated"]] == ["lc-pretrain-s1"]

    md = (out / "report.md").read_text()
    assert "![terrain level](terrain_level.png)" in md
    assert "lc-progressive: lc-progressive-s1, lc-progressive-s2" in md
    lines = md.splitlines()
    assert "| Arm | n | flat | stairs | slope | gap | climb | hurdle | tilted_ramp | Avg.TLR |" in lines
    assert "| lc-progressive | 2 | 10.0 ± 0.0 | 8.0 ± 1.0 | 10.0 ± 0.0 | 7.0 ± 1.0 | 10.0 ± 0.0 | 9.5 ± 0.5 | " \
           "8.0 ± 0.0 | 8.9 ± 0.4 |" in lines
    assert "| lc-parallel | 1 | 1.0 | 1.0 | 1.0 | — | 5.0 | 7.0 | 6.0 | 3.5 |" in lines
    assert "| Parallel (paper) | — | 1.0 ± 0.0 | 1.0 ± 0.0 | 1.0 ± 0.0 | 5.7 ± 1.2 | 5.7 ± 0.8 | 6.7 ± 0.8 | " \
           "5.7 ± 0.5 | 3.8 ± 0.3 |" in lines
    assert "| Ours (progressive + DPNet) (paper) | — | 10.0 ± 0.0 | 9.0 ± 0.8 | 10.0 ± 0.0 | 8.0 ± 0.8 | 10.0 ± 0.0 " \
           "| 9.7 ± 0.5 | 8.0 ± 0.0 | 9.2 ± 0.1 |" in lines
    assert "4,500 robots on a GPU" in md and "no DPNet-parallel row" in md
    assert (f"- lc-pretrain-s1: TLR not evaluated (run `dpnet eval-tlr {loco_runs[3]} --terrain all`)"
            in lines)


def test_the_cli_writes_the_locomotion_parts(loco_runs: list[str], tmp_path: Path) -> None:
    out = tmp_path / "cli"
    proc = subprocess.run([sys.executable, "-m", "deploy.cli", "report", *loco_runs[:2], "--out", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:]
    assert str(out / "table1.json") in proc.stdout.splitlines()
    assert (out / "terrain_level.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "TLR not evaluated" not in (out / "report.md").read_text()


def test_a_quadruped_run_without_levels_or_tlr_says_so(tmp_path: Path) -> None:
    run = _loco_run(tmp_path / "walk-s1", "walk-s1")
    out = tmp_path / "report"
    written = {Path(p).name for p in write_report([str(run)], str(out))}
    assert not written & {"terrain_level.png", "terrain_level_by_task.png", "table1.json"}
    md = (out / "report.md").read_text()
    assert "Terrain levels (curriculum/terrain_level/<task>): not recorded in this run" in md
    assert f"- walk-s1: TLR not evaluated (run `dpnet eval-tlr {run} --terrain all`)" in md


def test_a_minihack_run_has_no_locomotion_part(tmp_path: Path, make_synthetic_run: Callable) -> None:
    make_synthetic_run(tmp_path / "run")
    out = tmp_path / "report"
    written = {Path(p).name for p in write_report([str(tmp_path / "run")], str(out))}
    assert not written & {"terrain_level.png", "terrain_level_by_task.png", "table1.json"}
    md = (out / "report.md").read_text()
    assert "Terrain level" not in md and "TLR" not in md and "not recorded" not in md


def test_eval_tlr_saves_into_the_run_directory_by_default(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    (run / "config.yaml").write_text("name: r\n")
    (run / "checkpoints" / "latest.pt").write_bytes(b"")
    loose = tmp_path / "elsewhere" / "policy.pt"
    loose.parent.mkdir()
    loose.write_bytes(b"")
    assert default_save_path(str(run)) == str(run / "tlr.json")
    assert default_save_path(str(run / "checkpoints" / "latest.pt")) == str(run / "tlr.json")
    assert default_save_path(str(run), no_save=True) is None
    assert default_save_path(str(run / "checkpoints" / "latest.pt"), no_save=True) is None
    assert default_save_path(str(loose)) is None  # not in a run directory: nothing saved unless --json

    sub = argparse.ArgumentParser().add_subparsers()
    add_parser(sub)
    parser = sub.choices["eval-tlr"]
    assert parser.parse_args([str(run)]).no_save is False
    args = parser.parse_args([str(run), "--no-save", "--json", "x.json"])
    assert args.no_save is True and args.json == "x.json"
