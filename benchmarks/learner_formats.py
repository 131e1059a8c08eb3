"""Image features in channels-last against plain NCHW: the learner's update and the actor's forward, per preset.

``learner.models.inputs.IMAGE_MEMORY_FORMAT`` (channels-last by default) sets the memory format of the
feature map every CNN trunk reads. This script measures both formats one after the other, in alternating
rounds, on one thread: the learner's samples/s on synthetic batches (``benchmarks/throughput.py``'s
``learner_samples``: forward, V-trace, backward, RMSProp; 32 x 20 samples) and the CPU microseconds of one
batched 16-observation forward under ``torch.inference_mode`` (an actor's step). The forward runs in a
fresh process of its own, as in an actor: in a process that has run a training update, plain NCHW
forwards of pixel84 ran twice as fast as in a fresh one, which would hide what an actor sees. It prints
a table and writes ``benchmarks/results/learner_formats.json``.

    python benchmarks/learner_formats.py [--presets glyph-crop pixel84] [--rounds 2] [--seconds 15]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
from typing import Any

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import save_results  # noqa: E402

FORMATS = ("contiguous_format", "channels_last")


def actor_forward_us(preset: str, seconds: float, batch: int = 16) -> float:
    """Thread-CPU microseconds of one forward of ``batch`` observations, inference mode."""
    import torch

    from benchmarks.throughput import MODELS, _spaces, forward_cpu_us
    from learner.models import build_model

    info = _spaces(preset)
    model = build_model(MODELS[preset], info.obs_space, info.action_space)
    pixels = info.obs_space.dtype == "uint8"
    obs = torch.randint(0, 255 if pixels else 5976, (batch, *info.obs_space.shape))
    return forward_cpu_us(model, obs.to(torch.uint8 if pixels else torch.int16), seconds)


def forward_in_fresh_process(preset: str, fmt: str, seconds: float) -> float:
    """:func:`actor_forward_us` in a new interpreter with ``IMAGE_MEMORY_FORMAT`` set to ``fmt``."""
    import subprocess

    code = ("import sys, torch; sys.path.insert(0, sys.argv[1]); import learner.models.inputs as i; "
            "torch.set_num_threads(1); i.IMAGE_MEMORY_FORMAT = getattr(torch, sys.argv[3]); "
            "from benchmarks.learner_formats import actor_forward_us; "
            "print(actor_forward_us(sys.argv[2], float(sys.argv[4])))")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run([sys.executable, "-c", code, root, preset, fmt, str(seconds)], capture_output=True,
                         text=True, check=True, timeout=600)
    return float(out.stdout.split()[-1])


def main() -> int:
    """Measure each preset in both formats, alternating, and write the results."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--presets", nargs="+", default=["glyph-crop", "pixel84"])
    p.add_argument("--rounds", type=int, default=2, help="alternating rounds per format")
    p.add_argument("--seconds", type=float, default=15.0, help="per learner measurement (the forward gets half)")
    args = p.parse_args()
    import torch

    import learner.models.inputs as inputs
    from benchmarks.throughput import learner_samples

    torch.set_num_threads(1)
    rows: dict[str, dict[str, Any]] = {}
    for preset in args.presets:
        got: dict[str, dict[str, list[float]]] = {f: {"learner": [], "forward": []} for f in FORMATS}
        for r in range(args.rounds):
            for fmt in FORMATS:
                inputs.IMAGE_MEMORY_FORMAT = getattr(torch, fmt)
                got[fmt]["learner"].append(learner_samples(preset, args.seconds))
                got[fmt]["forward"].append(forward_in_fresh_process(preset, fmt, args.seconds / 2))
                print(f"  {preset} {fmt} round {r + 1}/{args.rounds}: learner {got[fmt]['learner'][-1]:,.0f} "
                      f"samples/s, forward {got[fmt]['forward'][-1]:,.0f} us", flush=True)
        inputs.IMAGE_MEMORY_FORMAT = torch.channels_last
        rows[preset] = {fmt: {"learner_samples_per_s": statistics.median(v["learner"]),
                              "forward_us": statistics.median(v["forward"]), "rounds": v} for fmt, v in got.items()}
    print("\n| preset | format | learner samples/s (1 thread) | 16-observation forward, CPU us |")
    print("|---|---|---|---|")
    for preset, by_format in rows.items():
        for fmt, r in by_format.items():
            print(f"| {preset} | {fmt} | {r['learner_samples_per_s']:,.0f} | {r['forward_us']:,.0f} |")
        a, b = by_format["contiguous_format"], by_format["channels_last"]
        print(f"| {preset} | channels_last / NCHW | {b['learner_samples_per_s'] / a['learner_samples_per_s']:.2f}x "
              f"| {a['forward_us'] / b['forward_us']:.2f}x faster |")
    path = save_results("learner_formats", {"presets": rows, "threads": 1, "seconds": args.seconds,
                                            "load": os.getloadavg()})
    print(f"written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
