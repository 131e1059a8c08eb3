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
