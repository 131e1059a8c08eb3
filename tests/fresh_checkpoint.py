"""A run directory with an untrained checkpoint, saved the way the learner saves one (for the tests of tools
that read checkpoints: `dpnet analyze`, benchmarks/corridor_doors.py)."""
from __future__ import annotations

from pathlib import Path

import torch


def write_fresh_checkpoint(run_dir: Path, config_text: str, version: int = 3, env_steps: int = 1200) -> Path:
    """Write ``run_dir/config.yaml`` and ``run_dir/checkpoints/latest.pt`` (a freshly initialised network of
    the config's model, torch seed 0); returns the checkpoint's path."""
    from actors.envs.tasks import describe_task_set
    from curricula.loader import dump_config, parse_config
    from learner.models import build_model
    from learner.run.state import task_specs

    cfg = parse_config(config_text)
    (run_dir / "config.yaml").write_text(dump_config(cfg))
    info = describe_task_set(task_specs(cfg), cfg.env.observation)
    torch.manual_seed(0)
    model = build_model(dict(cfg.model), info.obs_space, info.action_space)
    (run_dir / "checkpoints").mkdir(exist_ok=True)
    path = run_dir / "checkpoints" / "latest.pt"
    torch.save({"run_id": "x", "version": version, "env_steps": env_steps, "updates": version,
                "model": model.state_dict(), "optimizer": {}, "model_config": dict(cfg.model),
                "spaces": info.space_meta()}, path)
    return path
