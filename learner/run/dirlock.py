"""One owner per run directory: an advisory ``flock`` on a lock file inside it.

Two supervisors (or two learners) on the same run directory write the same ``config.yaml``,
``metrics.jsonl``, ``endpoints.json`` and checkpoints, and the second one's actors connect to whichever
learner wrote ``endpoints.json`` last: the runs corrupt each other and one of them crashes. A process that
owns a run directory takes :class:`RunDirLock` first; a second one is refused with the owner's pid and
command line. The kernel drops a ``flock`` when its process dies, however it dies (``SIGKILL`` included),
so a crashed owner never leaves a stale lock behind and ``--resume`` after a crash just works.

Imports nothing heavy: the supervisor takes its lock before it imports torch.
"""
from __future__ import annotations

import fcntl
import json
import os
import sys
import time
from typing import IO, Optional


class RunDirBusy(RuntimeError):
    """Another live process owns the run directory."""


class RunDirLock:
    """Hold ``RUN_DIR/<role>.lock`` exclusively for the life of this object (or of the process).

    ``role`` names the owner kind (``supervisor``, ``learner``): a supervisor and the learner it starts
    hold different files, two supervisors or two learners of one directory the same one.
    """

    def __init__(self, run_dir: str, role: str) -> None:
        self.path = os.path.join(run_dir, f"{role}.lock")
        self.role = role
        self._file: Optional[IO[str]] = None

    def acquire(self) -> "RunDirLock":
        """Take the lock or raise :class:`RunDirBusy` saying who holds it (``OSError``: no such directory)."""
        f = open(self.path, "a+", encoding="utf-8")  # a+: never truncates what the owner wrote
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            owner = _describe(f.read())
            f.close()
            raise RunDirBusy(f"run directory {os.path.dirname(self.path)} is in use by another {self.role}"
                             f"{owner}; stop it first, or give another run directory") from None
        f.seek(0)
        f.truncate()
        f.write(json.dumps({"pid": os.getpid(), "argv": sys.argv, "since": time.time()}) + "\n")
        f.flush()
        self._file = f
        return self

    def release(self) -> None:
        """Drop the lock (the file stays; its content names the last owner)."""
        if self._file is not None:
            fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
            self._file.close()
            self._file = None

    def __enter__(self) -> "RunDirLock":
        return self.acquire()

    def __exit__(self, *_exc: object) -> None:
        self.release()


def lock_or_refusal(run_dir: Optional[str], role: str) -> "RunDirLock | str | None":
    """Own ``run_dir`` as ``role`` for the rest of the process: the held lock (keep it referenced: a
    collected lock is released), ``None`` without a run directory, or the refusal's text."""
    if not run_dir:
        return None
    try:
        return RunDirLock(run_dir, role).acquire()
    except RunDirBusy as exc:
        return str(exc)
    except OSError as exc:
        return f"run directory {run_dir}: {exc}"


def _describe(text: str) -> str:
    try:
        info = json.loads(text.strip().splitlines()[-1])
        since = time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(float(info["since"])))
        return f" (pid {int(info['pid'])}, since {since}: {' '.join(map(str, info.get('argv', [])))})"
    except (ValueError, KeyError, IndexError, TypeError):
        return ""
