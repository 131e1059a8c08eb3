"""Running one ``dpnet`` subcommand as its own module (``python -m deploy.watch ...``)."""
from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, Optional, Sequence


def run_subcommand(name: str, add_parser: Callable[[Any], argparse.ArgumentParser],
                   argv: Optional[Sequence[str]] = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``) as ``dpnet NAME ...`` with the module's ``add_parser``, run it."""
    parser = argparse.ArgumentParser(prog="dpnet")
    add_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args([name, *(sys.argv[1:] if argv is None else argv)])
    return int(args.fn(args))
