"""The model: block and the stages' grow_model, validated at config load (not at run start).

Every error names the file, the key path and what was expected; the loaded block is a typed, frozen
ModelConfig that dumps and reloads unchanged.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from curricula.controller import Controller
from curricula.loader import dump_config, load_config, parse_config
from curricula.validate import ConfigError
from learner.models import ModelConfig
from learner.models.dpnet_config import MLPConfig

ONE_TASK = "tasks:\n  - {id: MiniHack-Room-Random-5x5-v0, type: room}\n"
LOCO = """tasks:
  - {id: dpnet/Go1-Flat-v0, name: Flat}
  - {id: dpnet/Go1-Gap-v0, name: Gap}
"""


def _error(tmp_path: Path, text: str) -> tuple[ConfigError, str]:
    path = tmp_path / "x.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(str(path))
    assert info.value.source == str(path)
    return info.value, str(path)


def _staged(model: str, grow: str) -> str:
    return LOCO + f"model: {model}\n" + f"""curriculum:
  stages:
    - name: walk
      steps: 100
      tasks: [{{task: Flat}}]
    - name: jump
      steps: 100
      tasks: [{{task: Flat}}, {{task: Gap}}]
{grow}"""


PLAIN_DPNET = "{arch: dpnet-mlp, hidden: [8, 8], span: 0, backbone_gating: false}"


@pytest.mark.parametrize("model, key_path, problem", [
    ("{arch: dpnet-mlp, spn: 3}", "model.spn", "unknown key (did you mean 'span'?); expected one of ["),
    ("{arch: dpnet-mlp, gating: heavy}", "model.gating", "expected 'full' or 'light', got 'heavy'"),
    ("{arch: dpnet-mlp, init: {branch_gate: 1.0}}", "model.init.branch_gate",
     "expected a number strictly between 0 and 1, got 1.0"),
    ("{arch: cnn, kernal: 3}", "model.kernal", "unknown key (did you mean 'kernel'?)"),
    ("{arch: mlp, hidden: 64}", "model.hidden", "expected a list of integers >= 1, got 64"),
    ("{arch: mlp, normalize_obs: 1}", "model.normalize_obs", "expected true or false, got 1"),
    ("{arch: resnet}", "model.arch", "unknown architecture 'resnet'"),
    ("[cnn]", "model", "expected a mapping with an 'arch' key"),
])
def test_a_wrong_model_key_fails_at_load_with_file_and_key_path(tmp_path: Path, model: str, key_path: str,
                                                                 problem: str) -> None:
    err, path = _error(tmp_path, ONE_TASK + f"model: {model}\n")
    assert err.path == key_path and err.problem.startswith(problem)
    assert str(err).startswith(f"{path}: {key_path}: {problem}")


@pytest.mark.parametrize("model, grow, key_path, problem", [
    (PLAIN_DPNET, "      grow: dpnet\n      grow_model: {spn: 2}\n", "curriculum.stages[1].grow_model.spn",
     "not a branch key (did you mean 'span'?)"),
    (PLAIN_DPNET, "      grow: dpnet\n      grow_model: {hidden: [4, 4]}\n", "curriculum.stages[1].grow_model.hidden",
     "not a branch key; growth keeps the backbone"),
    (PLAIN_DPNET, "      grow: dpnet\n      grow_model: {gating: heavy}\n",
     "curriculum.stages[1].grow_model.gating", "expected 'full' or 'light', got 'heavy'"),
    (PLAIN_DPNET, "      grow: dpnet\n      grow_model: {gate_hidden: [4, 4, 4]}\n",
     "curriculum.stages[1].grow_model.gate_hidden", "expected one integer or 2 (one per branched layer)"),
    ("{arch: mlp, hidden: [8]}", "      grow: dpnet\n", "curriculum.stages[1].grow",
     "dpnet needs a DPNet model (model.arch dpnet-mlp or dpnet-cnn), got arch 'mlp'"),
])
def test_a_bad_grow_model_fails_at_load(tmp_path: Path, model: str, grow: str, key_path: str, problem: str) -> None:
    err, path = _error(tmp_path, _staged(model, grow))
    assert err.path == key_path and err.problem.startswith(problem), str(err)
    assert str(err).startswith(f"{path}: {key_path}: ")


def test_the_loaded_model_is_typed_and_survives_a_dump() -> None:
    cfg = parse_config(_staged(PLAIN_DPNET, "      grow: dpnet\n      grow_model: {span: 2, gating: light}\n"))
    assert isinstance(cfg.model, ModelConfig) and isinstance(cfg.model.spec, MLPConfig)
    assert cfg.model.arch == "dpnet-mlp" and cfg.model.spec.branches.span == 0
    walk, jump = cfg.stage_models
    assert walk == cfg.model and jump.spec.branches.span == 2 and jump.spec.branches.gating == "light"
    assert jump.spec.branches.shortcuts and jump["hidden"] == [8, 8]  # GROW_DEFAULTS under grow_model
    again = parse_config(dump_config(cfg), "<dumped>")
    assert again == cfg and again.model.to_mapping() == cfg.model.to_mapping()
    ctl = Controller(cfg)
    assert ctl.model_config(99) == walk and ctl.model_config(100) == jump


def test_sequential_curricula_have_no_stage_models() -> None:
    cfg = parse_config(ONE_TASK)
    assert cfg.stage_models == () and cfg.model.arch == "cnn"
