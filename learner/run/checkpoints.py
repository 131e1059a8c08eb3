"""Reading checkpoints back: the policy for rollouts (analyze, eval-tlr) and the run state for resume.

A checkpoint is ``torch.save`` of plain data (tensors, numbers, strings, lists, dicts), so it loads
with ``weights_only=True``. ``latest.pt`` is written atomically (temporary file, then rename) and the
one before it is kept as ``previous.pt``, so a checkpoint cut short by a crash never costs the run.
"""
from __future__ import annotations

import os
from typing import Any, Optional

import torch

from learner.models import build_model
from learner.models.base import ActorCritic


class CheckpointError(RuntimeError):
    """A checkpoint is missing, truncated or does not fit; the message says which file and what to do."""


def load_checkpoint(path: str) -> dict[str, Any]:
    """Load one checkpoint file (raises :class:`CheckpointError` with the reason)."""
    if not os.path.isfile(path):
        raise CheckpointError(f"{path}: no such checkpoint")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types on truncated or foreign files
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(exc).__name__}: {exc})") from None
    if not isinstance(state, dict) or "model" not in state or "model_config" not in state:
        raise CheckpointError(f"{path}: not a dpnet checkpoint (no model / model_config)")
    return state


def latest_checkpoint(run_dir: str) -> tuple[str, dict[str, Any]]:
    """The newest readable checkpoint of a run directory: latest.pt, else previous.pt.

    Raises:
        CheckpointError: if neither exists or both are unreadable (naming both problems).
    """
    errors = []
    for name in ("latest.pt", "previous.pt"):
        path = os.path.join(run_dir, "checkpoints", name)
        try:
            return path, load_checkpoint(path)
        except CheckpointError as exc:
            errors.append(str(exc))
    raise CheckpointError("no usable checkpoint in " + os.path.join(run_dir, "checkpoints") + ": " + "; ".join(errors))


def save_atomic(state: dict[str, Any], path: str) -> None:
    """Write ``state`` to ``path`` via a temporary file and a rename; keep the old file as previous.pt."""
    tmp = f"{path}.tmp-{os.getpid()}"
    with open(tmp, "wb") as f:
        torch.save(state, f)
        f.flush()
        os.fsync(f.fileno())
    if os.path.exists(path):
        os.replace(path, os.path.join(os.path.dirname(path), "previous.pt"))
    os.replace(tmp, path)


def policy_from_checkpoint(path_or_state: Any) -> tuple[ActorCritic, dict[str, Any]]:
    """Rebuild the network of a checkpoint (file path, run directory, or loaded state) in eval mode."""
    from actors.envs.tasks import spaces_from_meta

    if isinstance(path_or_state, dict):
        state = path_or_state
    elif os.path.isdir(path_or_state):
        _p, state = latest_checkpoint(path_or_state)
    else:
        state = load_checkpoint(path_or_state)
    obs_space, action_space = spaces_from_meta(state["spaces"])
    model = build_model(dict(state["model_config"]), obs_space, action_space)
    try:
        model.load_state_dict(state["model"])
    except RuntimeError as exc:
        raise CheckpointError(f"checkpoint weights do not fit its model block: {exc}") from None
    model.eval()
    return model, state


def run_dir_of(checkpoint_path: str) -> Optional[str]:
    """The run directory a checkpoint file lives in (``RUN/checkpoints/x.pt``), if it looks like one."""
    d = os.path.dirname(os.path.dirname(os.path.abspath(checkpoint_path)))
    return d if os.path.exists(os.path.join(d, "config.yaml")) else None
