"""The curriculum part of the schema: stages, regulariser, smoothness, evaluation; the shipped curricula.

Every error names the file, the key path and what was expected. Checks that need the task list are made
by RunConfig and reported on ``curriculum`` with the rest of the key path at the start of the message.
The shipped files are loaded without building environments (the quadruped envs need not be registered).
"""
from __future__ import annotations

import glob
import os
from collections import Counter
from pathlib import Path

import pytest
import yaml

from curricula.controller import Controller
from curricula.loader import dump_config, load_config, parse_config
from curricula.schema import GROW_DEFAULTS, RunConfig
from curricula.validate import ConfigError

REPO = Path(__file__).resolve().parents[2]

LOCO_TASKS = """tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat, type: walking}
  - {id: dpnet/Go1-Slope-v0, name: Slope, type: walking}
  - {id: dpnet/Go1-Gap-v0, name: Gap, type: parkour}
"""
GROWABLE = "model: {arch: dpnet-mlp, hidden: [8, 8], span: 0, backbone_gating: false}\n"
STAGED = LOCO_TASKS + GROWABLE + """curriculum:
  smoothness: {weight: 0.2, epsilon: 0.25}
  regularizer: {kind: ewc, lambda_: 5}
  stages:
    - name: walk
      steps: 1000
      tasks: [{task: Flat}, {task: Slope}]
    - name: parkour
      steps: 2000
      role: compositional
      regularize: true
      grow: dpnet
      tasks: [{task: Flat, share: 2}, {task: Gap, share: 3}]
"""
MH = """tasks:
  - {id: MiniHack-Room-Random-5x5-v0, type: room, direct_reward: 0.8}
  - {id: MiniHack-Corridor-R2-v0, type: corridor, direct_reward: -0.8}
"""


def _error(tmp_path: Path, text: str) -> tuple[ConfigError, str]:
    path = tmp_path / "curr.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(str(path))
    assert info.value.source == str(path)
    return info.value, str(path)


def _stage_text(stage1_extra: str = "", stage0_extra: str = "", curriculum_extra: str = "") -> str:
    return LOCO_TASKS + f"""curriculum:
{curriculum_extra}  stages:
    - name: walk
      steps: 1000
      tasks: [{{task: Flat}}, {{task: Slope}}]
{stage0_extra}    - name: parkour
      steps: 2000
      tasks: [{{task: Flat}}, {{task: Gap}}]
{stage1_extra}"""


# -- valid configurations ----------------------------------------------------------------------------

def test_staged_config_values_and_total_steps() -> None:
    cfg = parse_config(STAGED)
    cur = cfg.curriculum
    assert cur.staged and cfg.total_steps == 3000
    assert cur.stages[1].shares == pytest.approx({"Flat": 0.4, "Gap": 0.6})  # normalised
    assert cur.stages[0].shares == pytest.approx({"Flat": 0.5, "Slope": 0.5})  # default share 1
    assert cur.stages[1].uses_regularizer and not cur.stages[0].uses_regularizer
    assert cur.regularizer.enabled and cur.regularizer.lambda_ == 5.0
    assert cur.regularizer.min_task_steps == 0 and cur.regularizer.min_task_steps_scope == "total"
    assert parse_config(dump_config(cfg)) == cfg


def test_sequential_total_steps_with_per_task_override() -> None:
    cfg = parse_config(MH.replace("type: corridor,", "type: corridor, steps: 300,") +
                       "curriculum: {steps_per_task: 100, cycles: 3}\n")
    assert cfg.total_steps == (100 + 300) * 3


def test_stage_block_on_a_stage_turns_the_regulariser_on() -> None:
    cfg = parse_config(_stage_text(stage1_extra="      regularizer: {kind: ewc, lambda_: 3, online: true, "
                                                "online_decay: 0.9}\n"))
    st = cfg.curriculum.stages[1]
    assert st.regularize is None and st.uses_regularizer and st.regularizer.online_decay == 0.9


def test_existing_single_task_quick_config_still_loads() -> None:
    cfg = load_config(str(REPO / "curricula" / "minihack-room-quick.yaml"))
    assert not cfg.curriculum.staged and cfg.total_steps == 1_000_000
    assert not cfg.curriculum.regularizer.enabled and not cfg.curriculum.evaluation.enabled


# -- errors -----------------------------------------------------------------------------------------

def test_unknown_stage_task_names_the_key_path_and_the_tasks(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text().replace("{task: Gap}", "{task: gapp}"))
    assert err.path == "curriculum"
    assert str(err) == (f"{path}: curriculum: stages[1].tasks[1].task: unknown task 'gapp' (did you mean 'Gap'?); "
                        "tasks are ['Flat', 'Slope', 'Gap']")


def test_unknown_stage_task_without_a_close_match(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, _stage_text().replace("{task: Gap}", "{task: zzz}"))
    assert err.problem == "stages[1].tasks[1].task: unknown task 'zzz'; tasks are ['Flat', 'Slope', 'Gap']"


@pytest.mark.parametrize("share, want", [("0", "a value > 0"), ("-1", "a value in [0.0, 1e+09]")])
def test_share_must_be_positive(tmp_path: Path, share: str, want: str) -> None:
    err, path = _error(tmp_path, _stage_text().replace("{task: Gap}", f"{{task: Gap, share: {share}}}"))
    assert str(err) == f"{path}: curriculum.stages[1].tasks[1].share: expected {want}, got {float(share)!r}"


def test_task_twice_in_a_stage(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text().replace("{task: Gap}", "{task: Flat}"))
    assert str(err) == f"{path}: curriculum.stages[1].tasks: a task may appear once per stage, repeated: ['Flat']"


def test_stage_without_tasks(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, _stage_text().replace("tasks: [{task: Flat}, {task: Gap}]", "tasks: []"))
    assert (err.path, err.problem) == ("curriculum.stages[1].tasks", "a stage needs at least one task")


def test_missing_stage_steps(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, _stage_text().replace("      steps: 2000\n", ""))
    assert err.path == "curriculum.stages[1].steps"
    assert err.problem == "required key is missing (environment steps of this stage)"


def test_unknown_key_in_a_stage(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, _stage_text(stage1_extra="      smoothnes_weight: 0.1\n"))
    assert err.path == "curriculum.stages[1].smoothnes_weight"
    assert err.problem.startswith("unknown key (did you mean 'smoothness_weight'?); expected one of [")


@pytest.mark.parametrize("key,value,why", [
    ("steps_per_task", "5000", "each stage has steps"),
    ("order", "by-type", "the stage list is the order"),
    ("cycles", "2", "stages are not repeated"),
])
def test_sequential_keys_contradict_stages(tmp_path: Path, key: str, value: str, why: str) -> None:
    err, path = _error(tmp_path, _stage_text(curriculum_extra=f"  {key}: {value}\n"))
    assert str(err) == f"{path}: curriculum.{key}: not used with stages ({why}); remove it or the stages"


def test_task_steps_contradict_stages(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text().replace("name: Slope,", "name: Slope, steps: 10,"))
    assert str(err) == f"{path}: tasks: tasks[1].steps: not used with curriculum.stages (each stage has steps)"


def test_duplicate_stage_names(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text().replace("name: parkour", "name: walk"))
    assert str(err) == f"{path}: curriculum.stages: stage names must be unique, repeated: ['walk']"


def test_first_stage_cannot_grow(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text(stage0_extra="      grow: dpnet\n"))
    assert str(err) == (f"{path}: curriculum.stages: the first stage ('walk') cannot grow the network; "
                        "write the grown network in model: instead")


def test_bad_grow_value(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text(stage1_extra="      grow: moe\n"))
    assert str(err) == f"{path}: curriculum.stages[1].grow: expected one of 'dpnet' or null, got 'moe'"


def test_grow_model_without_grow(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text(stage1_extra="      grow_model: {span: 2}\n"))
    assert str(err) == f"{path}: curriculum.stages[1].grow_model: given without grow: dpnet"


def test_regularize_true_needs_a_block(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text(stage1_extra="      regularize: true\n"))
    assert str(err) == (f"{path}: curriculum.stages: stage 1 ('parkour') has regularize: true but neither it "
                        "nor curriculum.regularizer has a regularizer block")


def test_regularize_false_contradicts_a_block(tmp_path: Path) -> None:
    err, path = _error(tmp_path, _stage_text(stage1_extra="      regularize: false\n      regularizer: {kind: ewc, lambda_: 1}\n"))
    assert str(err) == (f"{path}: curriculum.stages[1].regularize: false contradicts this stage's regularizer "
                        "block (remove one)")


def test_task_not_trained_by_any_stage(tmp_path: Path) -> None:
    text = _stage_text().replace("tasks:\n", "tasks:\n  - {id: dpnet/Go1-Hurdle-v0, name: Hurdle}\n", 1)
    err, path = _error(tmp_path, text)
    assert str(err) == (f"{path}: curriculum: stages: tasks ['Hurdle'] are not trained by any stage "
                        "(remove them from tasks or add them to a stage)")


def test_online_decay_needs_online(tmp_path: Path) -> None:
    err, path = _error(tmp_path, MH + "curriculum:\n  regularizer: {kind: ewc, online_decay: 0.5}\n")
    assert str(err) == f"{path}: curriculum.regularizer.online_decay: only used with online: true, got 0.5"


@pytest.mark.parametrize("snippet,key_path,problem", [
    ("regularizer: {kind: l2}", "curriculum.regularizer.kind", "expected one of 'none', 'ewc', got 'l2'"),
    ("regularizer: {kind: none, lambda_: 5}", "curriculum.regularizer.kind",
     "'none' means no regulariser; set kind: ewc to use these settings"),
    ("regularizer: {lambda_: 100}", "curriculum.regularizer.kind", "required key is missing (ewc, or none (no regulariser))"),
    ("regularizer: null", "curriculum.regularizer.kind", "required key is missing (ewc, or none (no regulariser))"),
    ("regularizer: {kind: ewc, min_task_steps_scope: task}", "curriculum.regularizer.min_task_steps_scope",
     "expected one of 'total', 'visit', got 'task'"),
    ("regularizer: {kind: ewc, fisher_samples: 0}", "curriculum.regularizer.fisher_samples", "expected a value in [1, 1_000_000], got 0"),
    ("regularizer: {kind: ewc, min_task_steps: -1}", "curriculum.regularizer.min_task_steps",
     "expected a value in [0, 1_000_000_000_000], got -1"),
    ("regularizer: {kind: ewc, normalize_fisher: 1}", "curriculum.regularizer.normalize_fisher", "expected true or false, got 1"),
    ("smoothness: {epsilon: 1.5}", "curriculum.smoothness.epsilon", "expected a value in [0.0, 1.0], got 1.5"),
    ("smoothness: {weight: -0.1}", "curriculum.smoothness.weight", "expected a value in [0.0, 1e+09], got -0.1"),
    ("evaluation: {episodes: -1}", "curriculum.evaluation.episodes", "expected a value in [0, 10000], got -1"),
    ("evaluation: {episodes: 0, every_steps: 1000}", "curriculum.evaluation.episodes",
     "0 means no evaluation; set episodes >= 1 to use these settings"),
    ("evaluation: {every_steps: 1000}", "curriculum.evaluation.episodes",
     "required key is missing (episodes per task per evaluation (M; 0: no evaluation))"),
    ("evaluation: {episodes: 3, every_steps: 0}", "curriculum.evaluation.every_steps",
     "expected a value in [1, 1_000_000_000_000], got 0"),
    ("evaluation: {episodes: 3, greedy: maybe}", "curriculum.evaluation.greedy", "expected true or false, got 'maybe'"),
    ("interleave: shuffle", "curriculum.interleave", "expected one of 'zipper', 'spread', got 'shuffle'"),
    ("type_order: [room, corridor]", "curriculum.type_order", "only used with order: by-type, not 'explicit'"),
])
def test_curriculum_block_errors(tmp_path: Path, snippet: str, key_path: str, problem: str) -> None:
    err, path = _error(tmp_path, MH + "curriculum:\n  " + snippet + "\n")
    assert (err.path, err.problem) == (key_path, problem)
    assert str(err) == f"{path}: {key_path}: {problem}"


def test_reward_order_needs_direct_rewards(tmp_path: Path) -> None:
    text = MH.replace(", direct_reward: -0.8", "") + "curriculum: {order: atomic-to-compositional}\n"
    err, path = _error(tmp_path, text)
    assert str(err) == (f"{path}: curriculum: order 'atomic-to-compositional': task 'Corridor-R2' has no direct "
                        "reward; reward-based orderings need one for every task")


def test_type_order_must_match_the_task_types(tmp_path: Path) -> None:
    err, path = _error(tmp_path, MH + "curriculum: {order: by-type, type_order: [room, corridr]}\n")
    assert str(err) == (f"{path}: curriculum: order 'by-type': type_order must list exactly the task types "
                        "['room', 'corridor']; missing ['corridor'], unknown ['corridr']")


# -- shipped curricula ------------------------------------------------------------------------------

def _shipped() -> list[str]:
    out = []
    for path in sorted(glob.glob(str(REPO / "curricula" / "*.yaml"))):
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
        if isinstance(data, dict) and "tasks" in data:
            out.append(path)
    return out


SHIPPED = _shipped()
NEW_FILES = {"minihack-10-paper.yaml", "minihack-10-quick.yaml", "minihack-10-order-by-type.yaml",
             "minihack-10-order-a2c.yaml", "minihack-10-order-c2a.yaml", "locomotion-paper.yaml",
             "locomotion-quick.yaml", "minihack-room-quick.yaml"}


def test_the_issue_files_are_shipped() -> None:
    assert NEW_FILES <= {os.path.basename(p) for p in SHIPPED}


@pytest.mark.parametrize("path", SHIPPED, ids=[os.path.basename(p) for p in SHIPPED])
def test_shipped_curriculum_loads_and_schedules(path: str) -> None:
    cfg = load_config(path)  # no environment is built: the quadruped ids need not be registered
    assert isinstance(cfg, RunConfig)
    ctl = Controller(cfg)
    assert ctl.total_steps == cfg.total_steps == ctl.segments[-1].end
    assert {x for s in ctl.segments for x in s.labels} == {t.label for t in cfg.tasks}
    assert parse_config(dump_config(cfg)) == cfg


ID = {"Room-Random-5x5": 1, "Corridor-R2": 2, "Room-Dark-5x5": 3, "Corridor-R3": 4, "Room-Monster-5x5": 5,
      "CorridorBattle": 6, "Room-Trap-5x5": 7, "HideNSeek": 8, "Room-Ultimate-5x5": 9, "HideNSeek-Lava": 10}


def _load(name: str) -> RunConfig:
    return load_config(str(REPO / "curricula" / name))


def test_minihack_paper_file_is_table_s1() -> None:
    cfg = _load("minihack-10-paper.yaml")
    cur, reg = cfg.curriculum, cfg.curriculum.regularizer
    assert [ID[t.label] for t in cfg.tasks] == list(range(1, 11))
    assert (cfg.actors.count, cfg.learner.batch_size, cfg.actors.unroll_length, cfg.learner.threads) == (16, 25, 20, 2)
    assert (cfg.optimizer.grad_clip, cfg.learner.reward_clip, cfg.optimizer.lr) == (40, 1.0, 3e-4)
    assert (cfg.loss.entropy_cost, cfg.loss.discount, cfg.loss.reduction) == (0.01, 0.99, "sum")
    assert (reg.lambda_, reg.fisher_samples, reg.normalize_fisher) == (100, 100, False)
    # Table S1's "min. task steps 1e6" read as each task's visit before its snapshot: the penalty is on from the
    # second task of cycle 1 (Appendix D: EWC "in each epoch"), not CORA's off-for-cycle-1 rule
    assert reg.min_task_steps == 0
    from curricula.controller import Controller
    ctl = Controller(cfg)
    assert not ctl.regularizer_active(500_000) and ctl.regularizer_active(1_000_001)  # task 2 of cycle 1
    assert (cur.steps_per_task, cur.cycles, cfg.total_steps) == (1_000_000, 2, 20_000_000)
    assert cur.evaluation.every_steps == 100_000 and cfg.env.observation == "pixel84"
    assert cfg.env.env_kwargs == {"reward_win": 1, "reward_lose": 0, "penalty_step": -0.001}
    paper_model = yaml.safe_load((REPO / "curricula" / "models" / "minihack-paper-cnn.yaml").read_text())["model"]
    assert cfg.model == paper_model
    assert [ID[t.label] for t in Controller(cfg).order] == [1, 6, 7, 4, 3, 2, 5, 10, 9, 8]


def test_minihack_quick_file_keeps_the_order_and_a_small_budget() -> None:
    cfg = _load("minihack-10-quick.yaml")
    assert [ID[t.label] for t in Controller(cfg).order] == [1, 6, 7, 4, 3, 2, 5, 10, 9, 8]
    assert cfg.total_steps <= 1_000_000 and cfg.env.observation == "glyph-crop"
    quick_model = yaml.safe_load((REPO / "curricula" / "models" / "minihack-quick-glyph.yaml").read_text())["model"]
    assert cfg.model == quick_model


@pytest.mark.parametrize("name,ids", [
    ("minihack-10-order-by-type.yaml", [1, 3, 5, 7, 9, 2, 4, 8, 10, 6]),
    ("minihack-10-order-a2c.yaml", [1, 6, 7, 4, 3, 2, 5, 10, 9, 8]),
    ("minihack-10-order-c2a.yaml", [8, 9, 10, 5, 2, 3, 4, 7, 6, 1]),
])
def test_fig6_order_files(name: str, ids: list[int]) -> None:
    cfg = _load(name)
    assert [ID[t.label] for t in Controller(cfg).order] == ids
    assert cfg.curriculum.cycles == 1 and cfg.total_steps == 1_000_000


def test_locomotion_paper_file_stages_shares_and_growth() -> None:
    cfg = _load("locomotion-paper.yaml")
    stages = cfg.curriculum.stages
    assert [s.name for s in stages] == ["walk", "walk-gaps", "parkour-a", "parkour-b"]
    assert [s.grow for s in stages] == [None, None, "dpnet", None]
    assert [s.uses_regularizer for s in stages] == [False, False, True, True]
    assert [s.role for s in stages] == ["atomic", "atomic", "compositional", "compositional"]
    assert cfg.model["span"] == 0 and cfg.model["backbone_gating"] is False
    types = {t.label: t.type for t in cfg.tasks}
    gaps = {t.label: t.env_kwargs.get("gaps", False) for t in cfg.tasks}
    assert all(gaps[x] for x in stages[1].shares) and not any(gaps[x] for x in stages[0].shares)
    for stage, parkour in ((stages[2], {"Gap", "Climb"}), (stages[3], {"Gap", "Climb", "Hurdle", "TiltedRamp"})):
        walking = sum(v for x, v in stage.shares.items() if types[x] == "walking")
        assert walking == pytest.approx(0.4)
        assert {x for x in stage.shares if types[x] == "parkour"} == parkour
        for x in parkour:
            assert stage.shares[x] == pytest.approx(0.6 / len(parkour))
    ctl = Controller(cfg)
    counts = Counter(a.task for a in ctl.assign(stages[0].steps + stages[1].steps,
                                                [f"actor-{i}" for i in range(cfg.actors.count)]).values())
    assert counts == {"Flat": 4, "Slope": 4, "Stairs": 4, "Gap": 9, "Climb": 9}
    grown = ctl.model_config(cfg.total_steps)
    assert grown["span"] == GROW_DEFAULTS["span"] == 3 and grown["backbone_gating"] is True


def test_locomotion_quick_file() -> None:
    cfg = _load("locomotion-quick.yaml")
    assert cfg.model["arch"] == "mlp" and cfg.model["hidden"] == [256, 128]
    assert [t.id for t in cfg.tasks] == ["dpnet/Go1-Flat-v0"] and cfg.total_steps == 4_000_000
    # the asymmetric critic: the policy reads the Appendix B blocks after the scandots, the critic those and
    # the privileged block the task turns on
    from actors.envs.quadruped.observations import OBS_LAYOUT, OBS_SIZE, obs_size

    assert cfg.tasks[0].env_kwargs["privileged_obs"] is True
    scan_end = sum(OBS_LAYOUT["scandots"])
    assert cfg.model["actor_obs"] == [[scan_end, OBS_SIZE]] and cfg.model["critic_obs"] == [[scan_end, obs_size(True)]]
    assert (cfg.learner.epochs, cfg.learner.minibatches, cfg.learner.minibatch_unit) == (5, 4, "steps")
    assert cfg.actors.wait_for_new_params and cfg.actors.count * cfg.actors.envs_per_actor == cfg.learner.batch_size
