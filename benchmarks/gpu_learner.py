"""Learner training throughput (samples/s) of the paper runs on a GPU, fp32 and bf16 autocast.

For each paper config -- ``curricula/minihack-10-paper.yaml`` (the 58M-parameter DPNet-CNN on pixel84
observations) and ``curricula/locomotion-paper.yaml`` (its stage-1 MLP, and the DPNet it grows into at
stage parkour-a) -- the learner's own :class:`~learner.run.state.Run` is built from the YAML, moved to the
middle of each stretch of one network (:mod:`benchmarks.learner_batch`), and timed on ``Run.train``: what
``dpnet learner`` calls per batch (host-to-device copy of the batch, EWC state buffer and penalty where the
curriculum applies it, the V-trace targets, ``learner.epochs x learner.minibatches`` IMPALA/PPO gradient
steps with the optimiser, the lr schedule, an EDD-recorded forward every 10th update).

**Batch** means ``learner.batch_size``: B columns (trajectories) of the config's unroll length T
(``actors.unroll_length``: 20 MiniHack, 24 locomotion); one update trains T x B samples (env steps, what
samples/s counts). Rows: B = 32 and 640, and the config's own B ("paper": 25 MiniHack, 1024 locomotion),
whose rows give the learner-bound hours of the paper runs (their steps / samples/s, printed on every row).

dtypes: ``fp32`` is the learner as it runs (torch's defaults: TF32 for cuDNN convolutions, not for
matmuls); ``bf16`` wraps each ``Run.train`` in ``torch.autocast(bfloat16)`` with the weight cache off (a
cached bf16 copy of a weight would outlive the optimiser steps inside one region: PPO's later epochs
would forward stale weights). The learner itself has no bf16 switch; this measures what one would give.

bf16 exactness: on each row's batch and parameters, the first gradient step's loss and gradient, and one
whole ``Algorithm.update``'s loss, gradient norm and parameter delta (no EWC term), under bf16 autocast
and under the learner's default fp32 (CUDA only; on the CPU it is the reference), are compared with
strict fp32 (TF32 off). A bf16 row whose loss or gradient relative error (``|x - ref| / |ref|``, norms
for the gradient) exceeds ``--tolerance`` (default 2%: a few bf16 roundings, 2^-9 each, in a row) is
marked "NOT EXACT ENOUGH". The update's delta is reported, not judged: from the fresh optimiser state of
this benchmark's run, Adam's first steps are about lr x sign(g), so small gradients move by rounding noise.

    python benchmarks/gpu_learner.py                # on a GPU host: a few minutes
    python benchmarks/gpu_learner.py --quick        # CPU smoke (CI): 1 column of 5 steps, 1 PPO epoch,
                                                    # no EWC snapshot, 1 warm-up + 1 timed update per dtype

Writes benchmarks/results/gpu_learner.json (``--quick`` or no GPU: gpu_learner_quick.json).
"""
from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import gc
import json
import os
import resource
import sys
import time
from typing import Any, Iterator, Optional

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if ROOT not in sys.path:
    sys.path.insert(0, ROOT)

import torch  # noqa: E402

from benchmarks.common import RESULTS, machine  # noqa: E402
from benchmarks.learner_batch import Phase, ewc_terms, learner_at, paper_steps, phases, synthetic_batch  # noqa: E402
from curricula.loader import load_config  # noqa: E402
from learner.algo.algorithm import Algorithm  # noqa: E402
from learner.algo.update import compute_loss  # noqa: E402
from learner.transport.batching import Batch  # noqa: E402

CONFIGS = {"minihack": "curricula/minihack-10-paper.yaml", "locomotion": "curricula/locomotion-paper.yaml"}
QUICK_UNROLL = 5  # --quick: steps per column
TOLERANCE = 0.02  # bf16 vs strict fp32: largest relative error of the loss and the gradient still exact enough
BATCH_UNIT = ("columns (learner.batch_size trajectories) of the config's unroll length T; "
              "samples per update = T x B env steps")


@contextlib.contextmanager
def precision(device: torch.device, dtype: str) -> Iterator[None]:
    """``fp32`` (as the learner runs), ``fp32-strict`` (TF32 off) or ``bf16`` (autocast) around a block."""
    cuda = torch.backends.cuda.matmul, torch.backends.cudnn
    saved = cuda[0].allow_tf32, cuda[1].allow_tf32
    try:
        if dtype == "fp32-strict":
            cuda[0].allow_tf32 = cuda[1].allow_tf32 = False
        if dtype == "bf16":
            # no weight cache: a cached bf16 copy outlives the optimiser steps of one region (seen here with
            # it on: PPO's later steps forwarded the first step's weights, the critic trunk was not updated)
            with torch.autocast(device.type, dtype=torch.bfloat16, cache_enabled=False):
                yield
        else:
            yield
    finally:
        cuda[0].allow_tf32, cuda[1].allow_tf32 = saved


def sync(device: torch.device) -> None:
    """Wait for the device's queued work (a no-op on the CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _flat(tensors: Any) -> torch.Tensor:
    return torch.cat([t.detach().float().reshape(-1) for t in tensors])


def _rel(x: torch.Tensor, ref: torch.Tensor) -> float:
    return float((x - ref).norm() / ref.norm().clamp_min(1e-30))


def one_update(algo: Algorithm, batch: Batch, device: torch.device, dtype: str) -> dict[str, Any]:
    """The first gradient step's loss and gradient, then one whole update's terms and parameter delta, under
    ``dtype``; the parameters, optimiser and shuffle state are put back as they were afterwards."""
    model = algo.model
    params = [p for p in model.parameters() if p.requires_grad]
    saved = ({k: v.detach().clone() for k, v in model.state_dict().items()},
             copy.deepcopy(algo.optimizer.state_dict()), algo.shuffle.get_state())
    try:
        model.zero_grad(set_to_none=True)
        with precision(device, dtype):
            terms, _ = compute_loss(model, batch, algo.loss_cfg, algo.learner_cfg.reward_clip)
            terms.total.backward()
            grad = _flat(p.grad if p.grad is not None else torch.zeros_like(p) for p in params)
            before = _flat(params)
            res = algo.update(batch)
        sync(device)
        return {"loss": float(terms.total.detach()), "grad": grad, "update_loss": res.terms["total"],
                "update_grad_norm": res.grad_norm, "delta": _flat(params) - before}
    finally:
        model.load_state_dict(saved[0])
        algo.optimizer.load_state_dict(saved[1])
        algo.shuffle.set_state(saved[2])
        model.zero_grad(set_to_none=True)


def compare(ref: dict[str, Any], other: dict[str, Any]) -> dict[str, float]:
    """Relative errors of ``other``'s loss, gradient, update and parameter delta against ``ref``'s."""
    def r(a: float, b: float) -> float:
        return abs(a - b) / max(abs(b), 1e-30)

    return {"loss": r(other["loss"], ref["loss"]), "grad": _rel(other["grad"], ref["grad"]),
            "grad_norm": r(float(other["grad"].norm()), float(ref["grad"].norm())),
            "update_loss": r(other["update_loss"], ref["update_loss"]),
            "update_grad_norm": r(other["update_grad_norm"], ref["update_grad_norm"]),
            "param_delta": _rel(other["delta"], ref["delta"])}


def exactness(algo: Algorithm, batch: Batch, device: torch.device, tolerance: float) -> dict[str, Any]:
    """bf16 autocast and the learner's default fp32 against strict fp32 on the same batch and parameters.

    ``exact_enough``: bf16's loss and gradient (first step) relative errors are both within ``tolerance``.
    """
    batch = batch.to(device)
    ref = one_update(algo, batch, device, "fp32-strict")
    out: dict[str, Any] = {"reference": "fp32-strict", "tolerance": tolerance,
                           "reference_loss": ref["loss"], "reference_grad_norm": float(ref["grad"].norm())}
    for dtype in ("fp32", "bf16"):
        # on the CPU the learner's fp32 is strict fp32 (no TF32): nothing to compare
        out[dtype] = compare(ref, one_update(algo, batch, device, dtype)) if dtype == "bf16" or device.type == "cuda" \
            else None
    errs = [out["bf16"]["loss"], out["bf16"]["grad"]]
    out["exact_enough"] = bool(all(e == e for e in errs) and max(errs) <= tolerance)
    return out


def peak_memory(device: torch.device) -> Optional[float]:
    """Peak GPU memory allocated since the last reset, MiB (on the CPU: the process's peak RSS)."""
    if device.type == "cuda":
        return torch.cuda.max_memory_allocated(device) / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def time_updates(run: Any, batch: Batch, device: torch.device, dtype: str, warmup: int, iters: int) -> dict[str, Any]:
    """``warmup`` then ``iters`` timed :meth:`Run.train` calls under ``dtype``: samples/s, s/update, peak memory."""
    if device.type == "cuda":
        torch.cuda.reset_peak_memory_stats(device)
    with precision(device, dtype):
        for _ in range(warmup):
            run.train(batch)
        sync(device)
        t0 = time.perf_counter()
        for _ in range(iters):
            run.train(batch)
        sync(device)
        elapsed = time.perf_counter() - t0
    return {"samples_per_s": iters * batch.steps / elapsed, "s_per_update": elapsed / iters,
            "peak_memory_mib": peak_memory(device), "gradient_steps": int(run.last_terms.get("gradient_steps", 1))}


def _free(device: torch.device) -> None:
    gc.collect()
    if device.type == "cuda":
        torch.cuda.empty_cache()


def bench_phase(name: str, cfg: Any, phase: Phase, args: argparse.Namespace, device: torch.device) -> list[dict]:
    """The rows of one stretch of one config: every batch size and dtype, with the bf16 check."""
    if args.epochs is not None:
        cfg = dataclasses.replace(cfg, learner=dataclasses.replace(cfg.learner, epochs=args.epochs))
    run = learner_at(cfg, phase.midpoint, device, args.max_snapshots)
    T = args.unroll or int(cfg.actors.unroll_length)
    params = sum(p.numel() for p in run.model.parameters())
    snaps = ewc_terms(run)
    rows = []
    for spec in args.batches:
        B = int(cfg.learner.batch_size) if spec == "paper" else int(spec)
        base = {"config": name, "phase": phase.label, "phase_steps": phase.steps, "measured_at_step": phase.midpoint,
                "params": params, "ewc_snapshots": snaps, "batch": spec, "columns": B, "unroll": T,
                "samples_per_update": T * B, "epochs": int(cfg.learner.epochs),
                "minibatches": int(cfg.learner.minibatches)}
        check: Optional[dict[str, Any]] = None
        batch = synthetic_batch(run, B, T, seed=B)
        if "bf16" in args.dtypes:
            try:
                check = exactness(run.algo, batch, device, args.tolerance)
            except torch.cuda.OutOfMemoryError as exc:
                check = {"error": f"out of memory: {str(exc).splitlines()[0]}", "exact_enough": None}
            _free(device)
        for dtype in args.dtypes:
            row = {**base, "dtype": dtype}
            try:
                row.update(time_updates(run, batch, device, dtype, args.warmup, args.iters), status="ok")
                row["learner_bound_hours"] = phase.steps / row["samples_per_s"] / 3600
            except torch.cuda.OutOfMemoryError as exc:
                row.update(status="out of memory", error=str(exc).splitlines()[0])
            if dtype == "bf16" and check is not None:
                row.update(bf16_check=check, exact_enough=check["exact_enough"])
            rows.append(row)
            _free(device)
        del batch
        _free(device)
    del run
    _free(device)
    return rows


def paper_hours(rows: list[dict], configs: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Learner-bound hours of each whole paper run at its own batch, per dtype: the phases' sum."""
    out: dict[str, dict[str, Any]] = {}
    for name, info in configs.items():
        for dtype in sorted({r["dtype"] for r in rows}):
            mine = [r for r in rows if r["config"] == name and r["dtype"] == dtype and r["batch"] == "paper"]
            if mine and all(r["status"] == "ok" for r in mine) and len(mine) == len(info["phases"]):
                out.setdefault(name, {})[dtype] = sum(r["learner_bound_hours"] for r in mine)
    return out


def table(rows: list[dict]) -> str:
    """The rows as an aligned text table."""
    head = (f"{'config':10} {'phase':42} {'batch':>5} {'B':>5} {'smp/upd':>8} {'dtype':5} {'samples/s':>10} "
            f"{'s/upd':>7} {'peak MiB':>9} {'hours':>8}  bf16 check")
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["status"] == "ok":
            speed = (f"{r['samples_per_s']:>10,.0f} {r['s_per_update']:>7.3f} {r['peak_memory_mib']:>9,.0f} "
                     f"{r['learner_bound_hours']:>8,.1f}")
        else:
            speed = f"{r['status']:>37}"
        note = ""
        if "bf16_check" in r and "error" in r["bf16_check"]:
            note = f"check {r['bf16_check']['error'][:40]}"
        elif "bf16_check" in r:
            c = r["bf16_check"]["bf16"]
            note = (f"loss {c['loss']:.1e} grad {c['grad']:.1e} delta {c['param_delta']:.1e} "
                    f"{'ok' if r['exact_enough'] else 'NOT EXACT ENOUGH'}")
        lines.append(f"{r['config']:10} {r['phase'][:42]:42} {r['batch']:>5} {r['columns']:>5} "
                     f"{r['samples_per_update']:>8} {r['dtype']:5} {speed}  {note}")
    return "\n".join(lines)


def parse_args(argv: Optional[list[str]]) -> argparse.Namespace:
    """Command-line options; ``--quick`` fills in the CPU smoke's settings."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default=None, help="torch device (default: cuda if available, else cpu; quick: cpu)")
    p.add_argument("--quick", action="store_true",
                   help="CPU smoke: 1 column of 5 steps, 1 epoch, no EWC snapshot, 1 warm-up and 1 timed update")
    p.add_argument("--configs", nargs="+", choices=sorted(CONFIGS), default=list(CONFIGS))
    p.add_argument("--batches", nargs="+", default=None, help="columns per update, or 'paper' (default 32 640 paper)")
    p.add_argument("--dtypes", nargs="+", choices=["fp32", "bf16"], default=["fp32", "bf16"])
    p.add_argument("--warmup", type=int, default=None, help="untimed updates first (default 3; quick 1)")
    p.add_argument("--iters", type=int, default=None, help="timed updates (default 10; quick 1)")
    p.add_argument("--unroll", type=int, default=None, help="override the config's unroll length T (quick: 5)")
    p.add_argument("--epochs", type=int, default=None, help="override learner.epochs (quick: 1)")
    p.add_argument("--max-snapshots", type=int, default=None,
                   help="at most this many EWC snapshots (default: as many as the run has there; quick 0)")
    p.add_argument("--tolerance", type=float, default=TOLERANCE,
                   help=f"largest bf16 relative error of loss and gradient still exact enough (default {TOLERANCE})")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op CPU threads (default 1)")
    p.add_argument("--out", default=None, help="results file (default benchmarks/results/gpu_learner[_quick].json)")
    args = p.parse_args(argv)
    args.no_gpu = args.device is None and not args.quick and not torch.cuda.is_available()
    args.device = args.device or ("cuda" if torch.cuda.is_available() and not args.quick else "cpu")
    if args.no_gpu:
        print("NO GPU: the GPU figures have NOT been measured. Running the --quick CPU smoke instead (the paper "
              "models at 1 column of 5 steps, 1 PPO epoch, 1 timed update; not a throughput figure).", flush=True)
        args.quick = True
    if args.device == "cpu" and not args.quick:
        print("warning: full batches on the CPU: hours, and 640 MiniHack columns need ~300 GB", flush=True)
    quick = args.quick
    args.batches = args.batches or (["1"] if quick else ["32", "640", "paper"])
    args.warmup = args.warmup if args.warmup is not None else (1 if quick else 3)
    args.iters = args.iters if args.iters is not None else (1 if quick else 10)
    if quick:
        args.max_snapshots = 0 if args.max_snapshots is None else args.max_snapshots
        args.unroll = args.unroll or QUICK_UNROLL
        args.epochs = args.epochs or 1
    args.out = args.out or os.path.join(RESULTS, "gpu_learner_quick.json" if quick else "gpu_learner.json")
    return args


def run_benchmark(args: argparse.Namespace) -> dict[str, Any]:
    """Measure every config's phases; returns the results document (also written to ``args.out``)."""
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    gpu = device.type == "cuda"
    rows: list[dict] = []
    configs: dict[str, Any] = {}
    for name in args.configs:
        cfg = load_config(os.path.join(ROOT, CONFIGS[name]))
        ph = phases(cfg)
        configs[name] = {"path": CONFIGS[name], "total_steps": paper_steps(cfg),
                         "unroll_length": int(cfg.actors.unroll_length), "batch_size": int(cfg.learner.batch_size),
                         "phases": [{"label": p.label, "start": p.start, "end": p.end} for p in ph]}
        for phase in ph:
            t0, c0 = time.perf_counter(), time.process_time()
            rows += bench_phase(name, cfg, phase, args, device)
            print(table([r for r in rows if r["config"] == name and r["phase"] == phase.label]).split("\n", 2)[-1],
                  f"\n  ({name}, {phase.label}: {time.perf_counter() - t0:.0f} s, "
                  f"{time.process_time() - c0:.0f} s CPU)", flush=True)
    doc = {"machine": machine(), "device": torch.cuda.get_device_name(device) if gpu else "cpu",
           "device_type": device.type, "gpu_measured": gpu, "quick": bool(args.quick),
           "note": "" if gpu else "no GPU figures: this ran on the CPU (a smoke of the code path, not a measurement)",
           "batch_unit": BATCH_UNIT, "tolerance": args.tolerance, "threads": args.threads, "warmup": args.warmup,
           "iters": args.iters, "max_snapshots": args.max_snapshots, "unroll_override": args.unroll,
           "epochs_override": args.epochs,
           "peak_memory": ("torch.cuda.max_memory_allocated over the row's updates" if gpu
                           else "the process's peak RSS so far (not per row)"),
           "tf32_default": {"matmul": torch.backends.cuda.matmul.allow_tf32, "cudnn": torch.backends.cudnn.allow_tf32},
           "configs": configs, "rows": rows, "paper_hours": paper_hours(rows, configs)}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=1)
    return doc


def main(argv: Optional[list[str]] = None) -> int:
    """Run the benchmark, print the table and the paper runs' learner-bound hours, write the JSON."""
    args = parse_args(argv)
    doc = run_benchmark(args)
    print(f"\ndevice: {doc['device']}   batch = {BATCH_UNIT}")
    print(table(doc["rows"]))
    for name, by_dtype in doc["paper_hours"].items():
        total = doc["configs"][name]["total_steps"]
        print(f"{name}: {total:,} env steps at the paper batch -> learner-bound "
              + ", ".join(f"{h:,.1f} h ({d})" for d, h in by_dtype.items()))
    if not doc["gpu_measured"]:
        print("\nNOTE: no GPU was used: the GPU figures have NOT been measured; the rows above are a CPU smoke.")
    print(f"\nwrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
