"""Config validation: every kind of mistake names the file, the key path and what was expected."""
from __future__ import annotations

import glob
import os
from pathlib import Path

import pytest
import yaml

from curricula.loader import check_tasks, dump_config, load_config, parse_config
from curricula.schema import RunConfig
from curricula.validate import ConfigError

REPO = Path(__file__).resolve().parents[2]
TASK = "MiniHack-Room-Random-5x5-v0"
ONE_TASK = f"tasks:\n  - id: {TASK}\n    type: room\n"


def _error(tmp_path: Path, text: str) -> tuple[ConfigError, str]:
    """Write ``text`` to a file, load it, insist on ConfigError; returns it and the file's path."""
    path = tmp_path / "my-run.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(str(path))
    assert info.value.source == str(path)
    assert str(info.value).startswith(f"{path}: ")
    return info.value, str(path)


def test_unknown_top_level_key_suggests_the_closest(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "lerner:\n  batch_size: 8\n")
    assert err.path == "lerner"
    assert str(err).startswith(f"{path}: lerner: unknown key (did you mean 'learner'?); expected one of [")
    assert "'curriculum'" in str(err) and "'optimizer'" in str(err)


def test_unknown_key_without_a_close_match_has_no_suggestion(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, ONE_TASK + "zzzqqq: 1\n")
    assert err.path == "zzzqqq" and "did you mean" not in str(err) and "unknown key; expected one of" in str(err)


def test_unknown_nested_key_suggests_the_closest(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "learner:\n  batchsize: 8\n")
    assert err.path == "learner.batchsize"
    assert str(err).startswith(f"{path}: learner.batchsize: unknown key (did you mean 'batch_size'?); expected one of [")
    assert "'max_policy_lag'" in str(err)


def test_unknown_key_inside_a_task(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, f"tasks:\n  - id: {TASK}\n    typ: room\n")
    assert err.path == "tasks[0].typ" and "did you mean 'type'?" in str(err)


def test_wrong_type(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "actors:\n  count: two\n")
    assert str(err) == f"{path}: actors.count: expected an integer, got 'two'"


@pytest.mark.parametrize("snippet,key_path,problem", [
    ("actors: {count: true}", "actors.count", "expected an integer, got True"),
    ("learner: {device: 3}", "learner.device", "expected a string, got 3"),
    ("optimizer: {betas: 0.9}", "optimizer.betas", "expected a list of a number, got 0.9"),
    ("env: {env_kwargs: [1, 2]}", "env.env_kwargs", "expected a mapping, got [1, 2]"),
    ("actors: 5", "actors", "expected a mapping, got 5"),
    ("learner: {reward_clip: abc}", "learner.reward_clip", "expected a number or null, got 'abc'"),
])
def test_more_wrong_types(tmp_path: Path, snippet: str, key_path: str, problem: str) -> None:
    err, path = _error(tmp_path, ONE_TASK + snippet + "\n")
    assert (err.path, err.problem) == (key_path, problem)
    assert str(err) == f"{path}: {key_path}: {problem}"


def test_value_below_min(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "actors:\n  envs_per_actor: 0\n")
    assert str(err) == f"{path}: actors.envs_per_actor: expected a value in [1, 4096], got 0"


def test_value_above_max(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "optimizer:\n  alpha: 1.5\n")
    assert str(err) == f"{path}: optimizer.alpha: expected a value in [0.0, 1.0], got 1.5"


def test_bad_choice(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "curriculum:\n  order: sideways\n")
    assert err.path == "curriculum.order"
    assert str(err) == (f"{path}: curriculum.order: expected one of ['explicit', 'by-type', "
                        "'atomic-to-compositional', 'compositional-to-atomic'], got 'sideways'")


def test_literal(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "optimizer:\n  name: adagrad\n")
    assert str(err) == f"{path}: optimizer.name: expected one of 'rmsprop', 'adam', 'sgd', got 'adagrad'"


def test_missing_required_key(tmp_path: Path) -> None:
    err, path = _error(tmp_path, "tasks:\n  - type: room\n")
    assert err.path == "tasks[0].id"
    assert str(err).startswith(f"{path}: tasks[0].id: required key is missing (environment id")


def test_missing_required_key_in_a_later_task(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, f"tasks:\n  - id: {TASK}\n  - name: second\n")
    assert err.path == "tasks[1].id"


@pytest.mark.parametrize("text", ["tasks: []\n", "name: no-tasks\n"])
def test_empty_tasks(tmp_path: Path, text: str) -> None:
    err, path = _error(tmp_path, text)
    assert str(err) == f"{path}: tasks: at least one task is required"


def test_duplicate_task_names(tmp_path: Path) -> None:
    err, path = _error(tmp_path, f"tasks:\n  - id: {TASK}\n  - id: MiniHack-Room-5x5-v0\n  - id: {TASK}\n")
    assert str(err) == f"{path}: tasks: task names must be unique, repeated: ['Room-Random-5x5']"


def test_explicit_names_make_repeated_ids_distinct(tmp_path: Path) -> None:
    cfg = parse_config(f"tasks:\n  - id: {TASK}\n    name: a\n  - id: {TASK}\n    name: b\n")
    assert [t.label for t in cfg.tasks] == ["a", "b"]


def test_more_minibatches_than_columns_is_rejected(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "learner:\n  batch_size: 4\n  minibatches: 8\n  minibatch_unit: columns\n")
    assert str(err) == (f"{path}: learner: minibatches (8) must not exceed batch_size (4) "
                        "with minibatch_unit: columns")
    cfg = parse_config(ONE_TASK + "learner:\n  batch_size: 8\n  minibatches: 8\n  epochs: 5\n")
    assert (cfg.learner.epochs, cfg.learner.minibatches, cfg.learner.minibatch_unit) == (5, 8, "steps")
    cfg = parse_config(ONE_TASK + "learner:\n  batch_size: 4\n  minibatches: 8\n")  # 8 minibatches of steps
    assert cfg.learner.minibatches == 8


def test_lead_unrolls_needs_waiting_actors_and_a_lag_limit_that_keeps_their_unrolls(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "actors:\n  lead_unrolls: 1\n")
    assert str(err) == (f"{path}: actors: lead_unrolls (1) needs wait_for_new_params: true (free-running "
                        "actors have no lead to bound)")
    err, path = _error(tmp_path, ONE_TASK + "actors:\n  lead_unrolls: 2\n  wait_for_new_params: true\n"
                                 "learner:\n  max_policy_lag: 1\n")
    assert str(err) == (f"{path}: actors: lead_unrolls (2) exceeds learner.max_policy_lag (1): the learner "
                        "would drop the unrolls made ahead")
    cfg = parse_config(ONE_TASK + "actors:\n  lead_unrolls: 1\n  wait_for_new_params: true\n")
    assert cfg.actors.lead_unrolls == 1 and parse_config(ONE_TASK).actors.lead_unrolls == 0


def test_exploration_bonus_needs_a_glyph_preset_and_a_sane_size(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "env:\n  observation: pixel84\n  exploration_bonus: 0.01\n")
    assert str(err) == (f"{path}: env: exploration_bonus (0.01) counts glyph-map cells, so it needs observation "
                        "glyph-crop or glyph-map, got 'pixel84'")
    err, path = _error(tmp_path, ONE_TASK + "env:\n  exploration_bonus: -0.1\n")
    assert "env.exploration_bonus" in str(err) and "-0.1" in str(err)
    err, path = _error(tmp_path, ONE_TASK + "env:\n  exploration_bonus: 2\n")
    assert "env.exploration_bonus" in str(err)
    cfg = parse_config(ONE_TASK + "env:\n  observation: glyph-map\n  exploration_bonus: 0.01\n")
    assert cfg.env.exploration_bonus == 0.01 and parse_config(ONE_TASK).env.exploration_bonus == 0.0
    assert cfg.env.exploration_stop == "never"
    err, path = _error(tmp_path, ONE_TASK + "env:\n  exploration_bonus: 0.05\n  exploration_stop: goal\n")
    assert "env.exploration_stop" in str(err) and "goal_seen" in str(err) and "'goal'" in str(err)
    stop = parse_config(ONE_TASK + "env:\n  exploration_bonus: 0.05\n  exploration_stop: goal_seen\n")
    assert stop.env.exploration_stop == "goal_seen"


def test_model_block_needs_an_arch(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "model:\n  hidden: [64]\n")
    assert str(err) == f"{path}: model: expected a mapping with an 'arch' key"


def test_yaml_syntax_error_names_the_line(tmp_path: Path) -> None:
    err, path = _error(tmp_path, ONE_TASK + "learner:\n  batch_size: 8\n  device: cpu: 0\n")
    assert err.path == ""
    assert str(err).startswith(f"{path}: <top level>: not valid YAML at line 6, column 14: ")
    assert "mapping values are not allowed here" in str(err)


def test_yaml_syntax_error_unclosed_bracket(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, "name: x\ntasks: [{id: a}\nseed: 1\n")
    assert "not valid YAML at line" in str(err)


@pytest.mark.parametrize("text", ["", "\n\n", "# only a comment\n", "---\n"])
def test_empty_file(tmp_path: Path, text: str) -> None:
    err, path = _error(tmp_path, text)
    assert str(err) == f"{path}: <top level>: the file is empty"


@pytest.mark.parametrize("text,kind", [("- a\n- b\n", "list"), ("just a string\n", "str"), ("42\n", "int")])
def test_top_level_not_a_mapping(tmp_path: Path, text: str, kind: str) -> None:
    err, path = _error(tmp_path, text)
    assert str(err) == f"{path}: <top level>: expected a mapping at the top level, got {kind}"


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError) as info:
        load_config(str(path))
    assert str(info.value) == f"{path}: <top level>: no such file"
    with pytest.raises(ConfigError, match="not a regular file"):
        load_config(str(tmp_path))  # a directory is not a config file either


@pytest.mark.parametrize("snippet,key_path,problem", [
    ("loss: {discount: 1.5}", "loss.discount", "expected a value in [0.0, 1.0], got 1.5"),
    ("loss: {entropy_cost: -0.1}", "loss.entropy_cost", "expected a value in [0.0, 1e+09], got -0.1"),
    ("loss: {reduction: median}", "loss.reduction", "expected one of ['sum', 'mean'], got 'median'"),
    ("loss: {clip_rho_threshold: 0}", "loss.clip_rho_threshold", "expected a number > 0 or None, got 0.0"),
])
def test_loss_value_errors(tmp_path: Path, snippet: str, key_path: str, problem: str) -> None:
    err, path = _error(tmp_path, ONE_TASK + snippet + "\n")
    assert str(err) == f"{path}: {key_path}: {problem}"


def test_loss_unknown_key(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, ONE_TASK + "loss:\n  discont: 0.9\n")
    assert err.path == "loss.discont" and "did you mean 'discount'?" in str(err)


@pytest.mark.parametrize("text,value", [("1e6", 1_000_000), ("2.5e3", 2500), ("1_000_000", 1_000_000),
                                        ("1.0e6", 1_000_000), ("'3e2'", 300)])
def test_scientific_notation_accepted_for_ints(text: str, value: int) -> None:
    cfg = parse_config(ONE_TASK + f"curriculum:\n  steps_per_task: {text}\n")
    assert cfg.curriculum.steps_per_task == value and type(cfg.curriculum.steps_per_task) is int


def test_large_ints_stay_exact() -> None:
    cfg = parse_config(ONE_TASK + "curriculum: {steps_per_task: 999999999999}\n")
    assert cfg.curriculum.steps_per_task == 999_999_999_999


@pytest.mark.parametrize("text", ["2.5", "1.5e0", "'1e-3'", ".nan", ".inf", "nan"])
def test_non_integral_or_non_finite_rejected_for_ints(tmp_path: Path, text: str) -> None:
    err, _ = _error(tmp_path, ONE_TASK + f"curriculum:\n  steps_per_task: {text}\n")
    assert err.path == "curriculum.steps_per_task" and err.problem.startswith("expected an integer, got ")


def test_nan_rejected_for_floats(tmp_path: Path) -> None:
    err, _ = _error(tmp_path, ONE_TASK + "optimizer:\n  lr: .nan\n")
    assert err.path == "optimizer.lr" and err.problem == "expected a number, got nan"


def test_scientific_notation_accepted_for_floats() -> None:
    assert parse_config(ONE_TASK + "optimizer:\n  lr: 3e-4\n").optimizer.lr == pytest.approx(3e-4)


def test_parse_config_names_its_source() -> None:
    with pytest.raises(ConfigError) as info:
        parse_config(ONE_TASK + "actors: {count: -1}\n", source="<submitted by cli-1>")
    assert str(info.value) == "<submitted by cli-1>: actors.count: expected a value in [0, 10000], got -1"


def test_config_is_frozen() -> None:
    cfg = parse_config(ONE_TASK)
    with pytest.raises(AttributeError):
        cfg.learner.batch_size = 3  # type: ignore[misc]


# -- task ids ---------------------------------------------------------------------------------------

def test_check_tasks_rejects_an_unknown_id_with_a_suggestion() -> None:
    cfg = parse_config(f"tasks:\n  - id: {TASK}\n  - id: MiniHack-Room-Randm-5x5-v0\n", "typo.yaml")
    with pytest.raises(ConfigError) as info:
        check_tasks(cfg, "typo.yaml")
    err = info.value
    assert err.path == "tasks[1].id"
    assert str(err).startswith("typo.yaml: tasks[1].id: unknown task 'MiniHack-Room-Randm-5x5-v0'; did you mean ")
    assert TASK in err.problem


def test_check_tasks_accepts_known_ids() -> None:
    check_tasks(parse_config(f"tasks:\n  - id: {TASK}\n  - id: MiniHack-Corridor-R2-v0\n"))


@pytest.mark.parametrize("tasks, observation, message", [
    (f"[{{id: {TASK}}}]", "glyph-mapp",
     "env.observation: unknown observation preset 'glyph-mapp' (did you mean 'glyph-map'?); MiniHack tasks take "
     "glyph-crop, glyph-map, pixel84"),
    (f"[{{id: {TASK}}}]", "proprio-scandots",
     "env.observation: 'proprio-scandots' is a quadruped (dpnet/Go1-*) preset; MiniHack tasks take glyph-crop, "
     "glyph-map, pixel84"),
    ("[{id: dpnet/Go1-Flat-v0}]", "glyph-crop",
     "env.observation: 'glyph-crop' is a MiniHack preset; quadruped (dpnet/Go1-*) tasks take proprio-scandots "
     "(env.observation defaults to glyph-crop, so a Go1 config must set it)"),
    ("[{id: dpnet/Go1-Flat-v0}]", "scandots", "env.observation: unknown observation preset 'scandots' (did you "
                                              "mean 'proprio-scandots'?); quadruped (dpnet/Go1-*) tasks take proprio-scandots"),
])
def test_check_tasks_names_an_observation_preset_outside_the_tasks_family(tasks: str, observation: str,
                                                                          message: str) -> None:
    """`dpnet run` and `submit` check only what check_tasks checks: a misspelt preset used to start the
    learner and the actors and fail there, leaving an empty run directory (or a failed submitted run)."""
    cfg = parse_config(f"tasks: {tasks}\nenv: {{observation: {observation}}}\n", "o.yaml")
    with pytest.raises(ConfigError) as info:
        check_tasks(cfg, "o.yaml")
    assert str(info.value) == f"o.yaml: {message}"


@pytest.mark.parametrize("tasks, observation", [(f"[{{id: {TASK}}}]", o) for o in ("glyph-crop", "glyph-map", "pixel84")]
                         + [("[{id: dpnet/Go1-Stairs-v0}]", "proprio-scandots")])
def test_check_tasks_accepts_each_familys_presets(tasks: str, observation: str) -> None:
    check_tasks(parse_config(f"tasks: {tasks}\nenv: {{observation: {observation}}}\n"))


def test_the_loaders_preset_names_are_the_envs() -> None:
    from actors.envs.quadruped import env as go1_env

    assert go1_env.OBSERVATION_PRESETS == ("proprio-scandots",)


# -- round trip and shipped files -----------------------------------------------------------------

RICH = f"""
name: rich
seed: 7
tasks:
  - id: {TASK}
    type: room
    direct_reward: 0.9
    env_kwargs: {{reward_win: 1, penalty_step: -0.001}}
  - id: MiniHack-Corridor-R2-v0
    name: corr
    type: corridor
    max_episode_steps: 200
env: {{observation: glyph-crop, env_kwargs: {{reward_lose: 0}}}}
actors: {{count: 3, envs_per_actor: 4, unroll_length: 10}}
learner: {{batch_size: 8, reward_clip: null, device: cpu}}
loss: {{discount: 0.95, lambda_: 0.9, reduction: mean}}
optimizer: {{name: adam, lr: 1e-4, eps: 1.0e-8, betas: [0.8, 0.99], grad_clip: null}}
model: {{arch: dpnet-cnn, channels: [16, 32], span: 2}}
curriculum: {{order: by-type, steps_per_task: 2e5, cycles: 2}}
"""


@pytest.mark.parametrize("text", [ONE_TASK, RICH], ids=["minimal", "rich"])
def test_dump_config_reparses_to_an_equal_config(text: str) -> None:
    cfg = parse_config(text)
    dumped = dump_config(cfg)
    again = parse_config(dumped, "<dumped>")
    assert again == cfg
    assert dump_config(again) == dumped
    assert isinstance(yaml.safe_load(dumped), dict)


def test_rich_config_values() -> None:
    cfg = parse_config(RICH)
    assert cfg.learner.reward_clip is None and cfg.optimizer.betas == (0.8, 0.99)
    assert cfg.curriculum.steps_per_task == 200_000 and cfg.total_steps == 200_000 * 2 * 2
    assert cfg.tasks[1].label == "corr" and cfg.tasks[0].label == "Room-Random-5x5"


def _shipped_run_files() -> list[str]:
    out = []
    for path in sorted(glob.glob(str(REPO / "curricula" / "*.yaml"))):
        if os.sep + "models" + os.sep in path:
            continue  # model blocks, not runs
        with open(path, encoding="utf-8") as f:
            data = yaml.safe_load(f)
        if isinstance(data, dict) and "tasks" in data:
            out.append(path)
    return out


SHIPPED = _shipped_run_files()


def test_there_are_shipped_curricula() -> None:
    assert SHIPPED, "no curricula/*.yaml with a tasks: key found"


@pytest.mark.parametrize("path", SHIPPED, ids=[os.path.basename(p) for p in SHIPPED])
def test_shipped_curriculum_loads_and_names_known_tasks(path: str) -> None:
    cfg = load_config(path)
    assert isinstance(cfg, RunConfig) and cfg.tasks
    check_tasks(cfg, path)
    assert parse_config(dump_config(cfg)) == cfg


def test_exploration_stop_values_match_the_wire() -> None:
    """The schema's Literal, the wire check and the bonus accept the same stop values."""
    import typing

    from actors.envs.exploration import STOPS
    from curricula.schema import EnvConfig
    from protocol.assignment import EXPLORATION_STOPS

    hint = typing.get_type_hints(EnvConfig)["exploration_stop"]
    assert typing.get_args(hint) == EXPLORATION_STOPS == STOPS
