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


def int_in(lo: int, hi: Optional[int] = None) -> Callable[[str], int]:
    """An argparse ``type``: an integer in ``[lo, hi]`` (no upper bound when ``hi`` is None).

    ``--actors -1`` or ``--steps 0`` is then argparse's usage error naming the option, instead of a run that
    waits for actors that never come or a numpy error from an empty analysis.
    """
    def integer(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            bound = f"in [{lo}, {hi}]" if hi is not None else f">= {lo}"
            raise argparse.ArgumentTypeError(f"expected an integer {bound}, got {value}")
        return value

    return integer


def float_from(lo: float = 0.0, *, inclusive: bool = False) -> Callable[[str], float]:
    """An argparse ``type``: a finite number above ``lo`` (at least ``lo`` when ``inclusive``)."""
    def number(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not ((value >= lo if inclusive else value > lo) and value < float("inf")):
            raise argparse.ArgumentTypeError(f"expected a finite number {'>=' if inclusive else '>'} {lo:g}, got {text}")
        return value

    return number


#: seconds, rates: a finite number > 0
positive_float = float_from(0.0)
