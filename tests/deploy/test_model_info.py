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
