"""Run directories: ``RUNS_ROOT/<name>-<YYYYmmdd-HHMMSS>-<id>``, always inside ``RUNS_ROOT``.

A run's name comes from its configuration, which may come from anyone who can reach the learner's
control socket. The schema already refuses a name that is not a single safe directory name
(:data:`curricula.validate.RUN_NAME_PATTERN`); :func:`make_run_dir` checks again (it is also called
with names that did not pass the schema) and then checks the directory it made by its resolved real
path, so that neither ``..``, an absolute name nor a symbolic link already in the runs root can put
checkpoints and logs anywhere else.
"""
from __future__ import annotations

import os
import time

from curricula.validate import check_run_name


class RunDirError(ValueError):
    """The run directory would not lie inside the runs root (or could not be made)."""


def inside(root: str, path: str) -> bool:
    """Whether ``path`` resolves (symbolic links followed) to ``root`` itself or a path below it."""
    real_root, real = os.path.realpath(root), os.path.realpath(path)
    return real == real_root or real.startswith(real_root.rstrip(os.sep) + os.sep)


def make_run_dir(root: str, name: str, run_id: str) -> str:
    """Create ``root/<name>-<YYYYmmdd-HHMMSS>-<id[:6]>`` (and ``root``) and return its path.

    Raises:
        RunDirError: if ``name`` is not a safe run name, the id is not alphanumeric, or the directory
            does not resolve to a path inside ``root`` (e.g. a symbolic link placed there).
    """
    try:
        check_run_name(name)
    except ValueError as exc:
        raise RunDirError(str(exc)) from None
    suffix = str(run_id)[:6]
    if not suffix.isalnum():
        raise RunDirError(f"run id: expected letters and digits, got {run_id!r}")
    path = os.path.join(root, f"{name}-{time.strftime('%Y%m%d-%H%M%S')}-{suffix}")
    os.makedirs(root, exist_ok=True)
    if os.path.islink(path) or not inside(root, path):
        raise RunDirError(f"run directory {path}: resolves to {os.path.realpath(path)}, outside the runs "
                          f"root {os.path.realpath(root)}")
    os.makedirs(path, exist_ok=True)
    if not inside(root, path):  # raced in between
        raise RunDirError(f"run directory {path}: resolves outside the runs root {os.path.realpath(root)}")
    return path
