"""Every shipped model block file (curricula/models, ablations included) builds and describes itself.

A model file is what a user copies into a run config; one that no longer parses or builds (a renamed key,
a shape that no longer fits its example spaces) should fail here, not in the first run that uses it.
"""
from __future__ import annotations

import glob
import os

import pytest

from deploy.model_info import model_info_text

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
MODEL_FILES = sorted(glob.glob(os.path.join(ROOT, "curricula", "models", "**", "*.yaml"), recursive=True))


def test_the_model_files_are_found() -> None:
    assert len(MODEL_FILES) >= 10


@pytest.mark.parametrize("path", MODEL_FILES, ids=[os.path.relpath(p, ROOT) for p in MODEL_FILES])
def test_model_file_builds(path: str) -> None:
    text = model_info_text(path)
    assert "parameters:" in text
    count = int(text.split("parameters:")[1].split("(")[0].replace(",", "").strip())
    assert count > 0


def test_model_info_names_an_unreadable_file(tmp_path) -> None:
    """`dpnet model-info` on a missing file, a directory or broken YAML: a ValueError naming the path
    (the CLI prints it), not a traceback."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("model: [\n")
    for path, what in ((bad, "not valid YAML at line 2"), (tmp_path / "none.yaml", "no such file"),
                       (tmp_path, "not a regular file")):
        with pytest.raises(ValueError) as err:
            model_info_text(str(path))
        assert str(path) in str(err.value) and what in str(err.value)
