"""`dpnet model-info` on model block files and whole run configs; a bad block names the file and key."""
from __future__ import annotations

from pathlib import Path

import pytest

from deploy.model_info import model_info_text
from learner.models import ModelConfigError

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", ["models/minihack-quick-glyph.yaml", "models/locomotion-quick-mlp.yaml",
                                  "minihack-room-quick.yaml", "locomotion-quick.yaml"])
def test_model_info_describes_block_files_and_run_configs(name: str) -> None:
    text = model_info_text(str(REPO / "curricula" / name))
    assert "parameters: " in text and "FLOPs per forward" in text


def test_a_bad_block_file_names_the_file_and_key(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("model: {arch: dpnet-mlp, spn: 3}\nexample_spaces: {observation: {shape: [4]}, "
                    "action: {discrete: 2}}\n", encoding="utf-8")
    with pytest.raises(ModelConfigError) as info:
        model_info_text(str(path))
    assert str(info.value).startswith(f"{path}: model.spn: unknown key (did you mean 'span'?)")


def test_a_bad_run_config_names_the_file_and_key(tmp_path: Path) -> None:
    """`dpnet model-info RUN.yaml` went to the task set's spaces without the loader's checks: an unknown id or
    observation preset came out without the file or the key."""
    from curricula.validate import ConfigError

    path = tmp_path / "run.yaml"
    path.write_text("tasks: [{id: MiniHack-Room-Random-5x5-v0}]\nenv: {observation: glyph-mapp}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"run.yaml: env.observation: unknown observation preset 'glyph-mapp'"):
        model_info_text(str(path))
    path.write_text("tasks: [{id: MiniHack-Room-Randm-5x5-v0}]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"run.yaml: tasks\[0\].id: unknown task 'MiniHack-Room-Randm-5x5-v0'"):
        model_info_text(str(path))


def test_task_after_a_run_configs_path_is_read_and_model_block_flags_refused() -> None:
    """`dpnet model-info RUN.yaml --task T`: argparse leaves the flag among the model-block flags; it was
    ignored (every task described, an unknown one accepted)."""
    from deploy.cli import build_parser

    path = str(REPO / "curricula" / "minihack-10-quick.yaml")
    args = build_parser().parse_args(["model-info", path, "--task", "Nope"])
    assert args.task is None and args.extra == ["--task", "Nope"]  # where argparse puts it
    with pytest.raises(ValueError, match=r"no task 'Nope'; tasks are \['Room-Random-5x5'"):
        model_info_text(path, args.task, args.extra)
    one = model_info_text(path, None, ["--task", "Room-Random-5x5"])
    assert one == model_info_text(path, "Room-Random-5x5") != model_info_text(path)  # 8 actions, not the 11 of all ten
    with pytest.raises(ValueError, match="is a run config, whose spaces come from its tasks: --discrete 8"):
        model_info_text(path, None, ["--discrete", "8"])
    with pytest.raises(ValueError, match="given twice"):
        model_info_text(path, "Corridor-R2", ["--task", "Room-Random-5x5"])
