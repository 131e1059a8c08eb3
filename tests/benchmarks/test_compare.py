"""The arms of benchmarks/compare.py: each parses as a run config and trains what its name says, on equal budgets."""
from __future__ import annotations

import copy

import pytest
import yaml

from benchmarks.compare import (ARMS, DPNET_MODEL, PLAIN_MODEL, QUICK, arm_config, load_model_block, override,
                               result_path)
from curricula.loader import parse_config


@pytest.fixture(scope="module")
def configs() -> dict[str, dict]:
    with open(QUICK, encoding="utf-8") as f:
        base = yaml.safe_load(f)
    plain, dpnet = load_model_block(PLAIN_MODEL), load_model_block(DPNET_MODEL)
    return {a: arm_config(base, a, plain, dpnet, 1000, None, "glyph-map", 7, 1000, 20) for a in ARMS}


def test_every_arm_is_a_valid_config_with_the_same_budget(configs: dict[str, dict]) -> None:
    budgets = set()
    for arm, cfg in configs.items():
        rc = parse_config(yaml.safe_dump(cfg), f"<{arm}>")
        assert rc.seed == 7 and rc.env.observation == "glyph-map"
        stages = cfg["curriculum"].get("stages")
        budgets.add(stages[0]["steps"] if stages else 1000 * len(cfg["tasks"]) * cfg["curriculum"]["cycles"])
    assert budgets == {20_000}  # ten tasks x two cycles x 1,000 steps, the joint stage included


@pytest.mark.parametrize("arm, arch, reg", [("naive", "cnn", "none"), ("ewc", "cnn", "ewc"), ("joint", "cnn", "none"),
                                            ("dpnet", "dpnet-cnn", "ewc"), ("dpnet-noreg", "dpnet-cnn", "none"),
                                            ("dpnet-joint", "dpnet-cnn", "none")])
def test_each_arm_trains_its_network_with_its_regulariser(configs: dict[str, dict], arm: str, arch: str,
                                                          reg: str) -> None:
    cfg = configs[arm]
    assert cfg["model"]["arch"] == arch and cfg["curriculum"]["regularizer"]["kind"] == reg
    if reg == "ewc":
        assert cfg["curriculum"]["regularizer"]["min_task_steps"] == 0  # the penalty from the second task on
    assert ("stages" in cfg["curriculum"]) == (arm in ("joint", "dpnet-joint"))
    if "stages" in cfg["curriculum"]:
        assert cfg["curriculum"]["stages"] == configs["joint"]["curriculum"]["stages"]  # the same joint stage
    else:
        assert cfg["curriculum"]["order"] == "atomic-to-compositional"


def test_the_ewc_arms_take_table_s1s_ewc_from_the_paper_file(configs: dict[str, dict]) -> None:
    """The quick config trains without a regulariser (its measured best); the EWC arms still get Table S1's
    EWC, read from curricula/minihack-10-paper.yaml, and CORA's rule only in ewc-cora."""
    from benchmarks.common import paper_ewc

    with open(QUICK, encoding="utf-8") as f:
        assert yaml.safe_load(f)["curriculum"]["regularizer"] == {"kind": "none"}
    table_s1 = paper_ewc()
    assert (table_s1["lambda_"], table_s1["fisher_samples"], table_s1["normalize_fisher"]) == (100, 100, False)
    for arm in ("ewc", "dpnet"):
        assert configs[arm]["curriculum"]["regularizer"] == {**table_s1, "min_task_steps": 0}
    cora = configs["ewc-cora"]["curriculum"]["regularizer"]
    assert cora == {**table_s1, "min_task_steps": 1000, "min_task_steps_scope": "total"}


def test_result_files_keep_budgets_and_tags_apart() -> None:
    assert result_path("dpnet-noreg", 2, 80000, "crop").endswith("dpnet-noreg-crop-spt80000-seed2.json")
    assert result_path("naive", 1, 20000) != result_path("naive", 1, 40000)


def test_overrides_reach_only_the_arms_they_are_for(configs: dict[str, dict]) -> None:
    for arm in ("naive", "ewc", "dpnet", "dpnet-noreg"):
        cfg = copy.deepcopy(configs[arm])
        override(cfg, gate_lr_scale=10, gate_eps=1e-8, fisher_estimator="sampled", ewc_lambda=10, entropy_cost=1e-3,
                 exploration_bonus=0.05, exploration_stop="goal_seen")
        env = parse_config(yaml.safe_dump(cfg), f"<{arm}>").env
        assert env.exploration_bonus == 0.05 and env.exploration_stop == "goal_seen"
        assert cfg["optimizer"]["gate_lr_scale"] == 10 and cfg["optimizer"]["gate_eps"] == 1e-8
        assert cfg["loss"]["entropy_cost"] == 1e-3
        reg = cfg["curriculum"]["regularizer"]
        if arm in ("ewc", "dpnet"):
            assert reg["lambda_"] == 10 and reg["fisher_estimator"] == "sampled"
        else:
            assert reg == {"kind": "none"}
    cfg = copy.deepcopy(configs["ewc"])
    override(cfg)  # nothing given: the quick config's own settings stay
    assert cfg == configs["ewc"]


def test_paired_differences_use_only_the_seeds_both_arms_ran() -> None:
    """a - b per shared seed, its mean, SE (ddof 1) and wins; a seed one arm lacks (or an R_final of None)
    is left out; a single shared seed has no SE."""
    from benchmarks.compare import markdown, paired, table

    def run(arm: str, seed: int, r: float | None) -> dict:
        return {"arm": arm, "seed": seed, "results": {"R_final": r, "tasks": [{"task": "T", "final": r}]}}

    runs = [run("dpnet", 1, 0.60), run("dpnet", 2, 0.70), run("dpnet", 3, 0.50), run("dpnet", 4, 0.9),
            run("naive", 1, 0.55), run("naive", 2, 0.72), run("naive", 3, 0.40), run("naive", 4, None),
            run("ewc", 1, 0.5)]
    out = paired(runs, ["dpnet", "naive", "ewc"])
    dn, de, ne = out
    assert (dn["a"], dn["b"], dn["seeds"]) == ("dpnet", "naive", [1, 2, 3])
    d = [0.60 - 0.55, 0.70 - 0.72, 0.50 - 0.40]
    mean = sum(d) / 3
    se = (sum((x - mean) ** 2 for x in d) / 2) ** 0.5 / 3 ** 0.5
    assert dn["diff"] == pytest.approx(d) and dn["mean"] == pytest.approx(mean) and dn["se"] == pytest.approx(se)
    assert dn["a_ahead"] == 2
    assert de["seeds"] == [1] and de["se"] is None and de["diff"] == pytest.approx([0.1])
    assert ne["seeds"] == [1] and ne["a_ahead"] == 1
    md = markdown(table(runs, ["dpnet", "naive", "ewc"], {"T": 0.0}), ["dpnet", "naive", "ewc"])
    assert "dpnet - naive on the same seeds [1, 2, 3]: +0.050, -0.020, +0.100" in md
    assert "dpnet ahead on 2 of 3" in md


def test_the_table_recomputes_forgetting_after_training_from_each_runs_history() -> None:
    """Runs recorded before results.json had ``forgetting_after`` still get it, from their history."""
    from benchmarks.compare import markdown, table

    def run(seed: int, returns: list[float]) -> dict:
        history = [{"step": 100 * i, "tasks": {"T": v}} for i, v in enumerate(returns)]
        return {"arm": "naive", "seed": seed, "results": {
            "R_final": returns[-1], "mean_forgetting": max(returns[1:]) - returns[-1],
            "tasks": [{"task": "T", "final": returns[-1], "forgetting": max(returns[1:]) - returns[-1]}],
            "history": history, "schedule": {"T": [[0, 100]]}}}

    tab = table([run(1, [0.0, 0.5, 0.9, 0.3]), run(2, [0.0, 0.2, 0.1, 0.4])], ["naive"], {"T": 0.0})
    cell = tab["rows"][0]["naive"]
    # seed 1: max 0.9 - 0.3 = 0.6, after 0.5 - 0.3 = 0.2; seed 2: max 0.4 - 0.4 = 0, after 0.2 - 0.4 = -0.2
    assert cell["forgetting"] == pytest.approx(0.3) and cell["forgetting_after"] == pytest.approx(0.0)
    assert tab["R_final"]["naive"]["forgetting"] == pytest.approx(0.3)
    assert tab["R_final"]["naive"]["forgetting_after"] == pytest.approx(0.0)
    assert "(0.30 / +0.00)" in markdown(tab, ["naive"])
