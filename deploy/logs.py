"""Logging set-up for dpnet processes (called by the command line, never at import)."""
from __future__ import annotations

import logging
import os
import sys
from typing import Optional

FORMAT = "%(asctime)s %(processName)s[%(process)d] %(name)s %(levelname)s: %(message)s"
PROGRESS_FORMAT = "%(asctime)s %(message)s"


class _ProgressFormatter(logging.Formatter):
    """Progress lines short on the terminal; everything else in the full format."""

    def __init__(self) -> None:
        super().__init__(FORMAT, datefmt="%H:%M:%S")
        self._short = logging.Formatter(PROGRESS_FORMAT, datefmt="%H:%M:%S")

    def format(self, record: logging.LogRecord) -> str:
        if record.name == "dpnet.progress":
            return self._short.format(record)
        return super().format(record)


def setup_logging(process_name: str, log_file: Optional[str] = None, level: int = logging.INFO,
                  stream: bool = True) -> None:
    """Log to stderr (short progress lines) and, if given, to ``log_file`` (full format)."""
    import multiprocessing

    multiprocessing.current_process().name = process_name
    root = logging.getLogger()
    root.setLevel(level)
    for h in list(root.handlers):
        root.removeHandler(h)
    if stream:
        h = logging.StreamHandler(sys.stderr)
        h.setFormatter(_ProgressFormatter())
        root.addHandler(h)
    if log_file:
        os.makedirs(os.path.dirname(os.path.abspath(log_file)), exist_ok=True)
        fh = logging.FileHandler(log_file, encoding="utf-8")
        fh.setFormatter(logging.Formatter(FORMAT))
        root.addHandler(fh)
    for noisy in ("matplotlib", "PIL", "urllib3"):
        logging.getLogger(noisy).setLevel(logging.WARNING)
