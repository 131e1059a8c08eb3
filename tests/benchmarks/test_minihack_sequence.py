"""benchmarks/minihack_sequence.py: its three ways take Table S1's EWC from the paper file, whatever the quick
config's regulariser (it has none since it measured best without)."""
from __future__ import annotations

import yaml

from benchmarks.common import paper_ewc
from benchmarks.minihack_sequence import QUICK, variant
from curricula.loader import parse_config


def test_the_three_ways_and_their_regularisers() -> None:
    with open(QUICK, encoding="utf-8") as f:
        base = yaml.safe_load(f)
    got = {}
    for name in ("naive", "ewc", "dpnet"):
        cfg = variant(base, name)
        parse_config(yaml.safe_dump(cfg), f"<{name}>")  # a valid run config
        got[name] = (cfg["model"]["arch"], cfg["curriculum"]["regularizer"])
    assert got["naive"] == ("cnn", {"kind": "none"})
    assert got["ewc"] == ("cnn", paper_ewc()) and got["dpnet"] == ("dpnet-cnn", paper_ewc())
    assert paper_ewc()["min_task_steps"] == 0 and base["curriculum"]["regularizer"] == {"kind": "none"}
