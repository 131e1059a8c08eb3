"""The report's final-reward table: a single run shows each final reward's standard error; over seeds every
task row and R_final are mean ± std (ddof 0) with the seed count."""
from __future__ import annotations

import numpy as np
import pytest

from deploy.report_data import RunData
from deploy.report_formats import results_from_file
from deploy.report_tables import final_table, final_table_markdown


def _run(name: str, a: float, b: float, se: float) -> RunData:
    doc = {"tasks": [{"task": "A", "final": a, "final_se": se}, {"task": "B", "final": b, "final_se": None}],
           "R_final": (a + b) / 2, "R_final_se": se / 2}
    return RunData(run_dir=f"/runs/{name}", name=name, results=results_from_file(doc), results_source="results.json")


def test_one_run_shows_the_standard_errors() -> None:
    md = final_table_markdown(final_table([_run("s0", 0.5, 0.25, 0.04)], ["A", "B"]))
    assert "| A | default | 0.500 ± 0.040 s.e. |" in md and "| B | default | 0.250 |" in md
    assert "| **R_final** (eq. 7) |  | 0.375 ± 0.020 s.e. |" in md and "ddof 1" in md


def test_seeds_give_mean_std_and_n_per_task_and_r_final() -> None:
    vals = [(0.5, 0.25), (0.7, 0.0), (0.1, 0.5)]
    runs = [_run(f"s{i}", a, b, 0.01) for i, (a, b) in enumerate(vals)]
    table = final_table(runs, ["A", "B"])
    md = final_table_markdown(table)
    for j, task in enumerate("AB"):
        xs = [v[j] for v in vals]
        row = table["rows"][j]
        assert (row["mean"], row["std"], row["n"]) == (pytest.approx(np.mean(xs)), pytest.approx(np.std(xs)), 3)
        assert f"{np.mean(xs):.3f} ± {np.std(xs):.3f} (n=3) |" in next(l for l in md.splitlines()
                                                                       if l.startswith(f"| {task} |"))
    r = [(a + b) / 2 for a, b in vals]
    assert table["R_final"]["mean"] == pytest.approx(np.mean(r)) and table["R_final"]["std"] == pytest.approx(np.std(r))
    assert f"{np.mean(r):.3f} ± {np.std(r):.3f} (n=3) |" in next(l for l in md.splitlines() if "R_final" in l)
    assert "population standard deviation (ddof 0" in md
    runs[2].results["final"].pop("B")  # a seed without B: B's row counts two
    row_b = final_table(runs, ["A", "B"])["rows"][1]
    assert row_b["n"] == 2 and row_b["std"] == pytest.approx(np.std([0.25, 0.0]))


def _moded(name: str, mode: str, final: tuple[float, float], other: "tuple[float, float] | None") -> RunData:
    rows = [{"task": t, "final": f, "final_se": 0.1, "forgetting": 0.2} for t, f in zip("AB", final)]
    doc = {"tasks": rows, "mode": mode, "R_final": sum(final) / 2}
    if other is not None:
        doc["other_mode"] = "sampled" if mode == "greedy" else "greedy"
        doc["R_final_other"] = sum(other) / 2
        for row, o in zip(rows, other):
            row.update(final_other=o, final_other_se=0.05)
    return RunData(run_dir=f"/runs/{name}", name=name, results=results_from_file(doc), results_source="results.json")


def test_seeds_are_read_in_one_evaluation_mode() -> None:
    """A greedy-primary run was averaged with sampled-primary seeds as if its greedy returns were sampled ones."""
    runs = [_moded("s1", "sampled", (0.6, 0.2), (0.9, -0.1)), _moded("s2", "greedy", (1.0, 0.0), (0.4, 0.4))]
    table = final_table(runs, ["A", "B"])
    assert table["mode"] == "sampled" and table["pooled"] == [True, True]
    assert table["rows"][0]["values"] == [0.6, 0.4] and table["rows"][0]["mean"] == pytest.approx(0.5)
    assert table["rows"][0]["se"] == [0.1, 0.05]
    assert table["R_final"]["values"] == [pytest.approx(0.4), pytest.approx(0.4)]
    assert table["rows"][0]["forgetting"]["values"] == [0.2, None]  # measured in s2's greedy rounds: not pooled
    assert table["sources"][1] == "results.json, its sampled returns (its primary mode is greedy)"
    assert "read in the sampled evaluation mode" in final_table_markdown(table)
    lone = [runs[0], _moded("s3", "greedy", (1.0, 0.0), None)]  # no sampled returns logged: left out
    table = final_table(lone, ["A", "B"])
    assert table["pooled"] == [True, False] and table["rows"][0]["n"] == 1 and table["rows"][0]["values"][1] is None
    assert "left out: evaluated greedy, the table is sampled" in table["sources"][1]
    assert "Not in the mean ± std: s3" in final_table_markdown(table)


def test_an_unfinished_run_is_shown_but_not_pooled(tmp_path) -> None:
    """Without results.json a run's figures are its last evaluations (step 0, for one just started): they were
    printed as its final rewards and pooled with finished seeds."""
    import json

    from deploy.report_data import load_run

    run = tmp_path / "half"
    run.mkdir()
    (run / "metrics.jsonl").write_text(json.dumps({"step": 0, "eval/A/return": 0.9}) + "\n")
    half = load_run(str(run))
    assert half.results["final"] == {"A": 0.9} and half.results["provisional"]
    assert half.results_source.startswith("not final (no results.json: the run has not finished): the last "
                                          "evaluation of each task, latest round at step 0")
    table = final_table([_run("s0", 0.5, 0.25, 0.04), half], ["A", "B"])
    assert table["pooled"] == [True, False] and table["rows"][0]["values"] == [0.5, 0.9]
    assert table["rows"][0]["mean"] == 0.5 and table["rows"][0]["n"] == 1
    assert table["sources"][1].endswith("; left out of the mean")
