"""``dpnet analyze CHECKPOINT --task TASK``: roll a checkpoint out on one task; action spectrum and EDD.

The rollout: N environments of the task in lockstep (``--envs``), T steps each (``--steps``, default
100 = n), one batched forward per step with ``record=True``. Environments auto-reset, so a sequence
runs on across episode boundaries, like the paper's fixed-length rollouts.

Action output per step (the rows k of M [N, K, T], Appendix E):
* categorical head (MiniHack): the action probabilities of the task's legal actions (the masked
  softmax of the logits, one row per legal action, K = the task's action count) -- the policy's output
  before sampling, the same signal the smoothness reward uses (``actors.policy.ActorPolicy.act``);
* Gaussian head (locomotion): the policy means (K = action dimension).
The action sent to the environment is sampled (``--act sample``, default) or the most likely /
mean action (``--act greedy``); the spectrum uses the outputs above either way.

Spectrum (``learner.analysis.spectrum.action_spectrum``): rFFT along time with transform length n
(``--n``, default 100; sequences truncated or zero-padded to n), magnitudes averaged over the N
sequences, summed over the K outputs: d [F], F = floor(n/2) + 1. Frequencies are in Hz at the task's
control rate when known (``--control-hz``, or the quadruped env's policy step) and in cycles per step
otherwise (MiniHack has no physical time).

EDD (``learner.models.edd.effective_decision_depth``): one value per sample (N x T samples) from each
recorded forward; a model without DPNet records (plain ``cnn``/``mlp``) has none: "not applicable".

Writes to ``--out`` (default ``RUN_DIR/analysis/<task>/``): ``spectrum.json``, ``spectrum.png``,
``edd.json`` and, when applicable, ``edd.png``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from typing import Any, Optional, Sequence

import numpy as np


@dataclass
class Rollout:
    """What a rollout collected: M [N, K, T], EDD samples (or None) and episode returns."""

    outputs: np.ndarray
    edd: Optional[np.ndarray]
    returns: list[float]
    action_output: str


def _control_hz(envs: Any) -> Optional[float]:
    """Policy steps per second of a physical task (the quadruped's ``batch.dt``), else None."""
    env = envs.envs[0]
    dt = getattr(getattr(env, "batch", None), "dt", None)
    return 1.0 / float(dt) if isinstance(dt, (int, float)) and dt > 0 else None


def rollout(model: Any, envs: Any, steps: int, mask: Optional[np.ndarray], to_local: Any, act: str,
            seed: int) -> Rollout:
    """Run ``model`` on the lockstep ``envs`` for ``steps`` steps and collect M, EDD and returns.

    ``mask`` is the task's legal-action mask over the union (categorical head); ``to_local`` maps
    union actions to the task's own (identity for continuous control).
    """
    import torch

    from learner.models.distributions import categorical_probs, categorical_sample, gaussian_sample
    from learner.models.edd import RECORD_KEY, effective_decision_depth

    gen = torch.Generator().manual_seed(seed)
    tmask = None if mask is None else torch.as_tensor(mask, dtype=torch.bool)
    from learner.models.core import reset_ended, step_once

    obs = envs.reset(seeds=[seed + i for i in range(envs.num_envs)])
    outs, depths, returns = [], [], []
    state = None  # a recurrent core's state per environment (zeros at the first step)
    with torch.inference_mode():
        for _ in range(steps):
            out, state = step_once(model, torch.from_numpy(obs), state, record=True)
            if model.head == "categorical":
                probs = categorical_probs(out.policy, tmask)
                a = probs.argmax(-1) if act == "greedy" else categorical_sample(out.policy, tmask, generator=gen)
                outs.append((probs[:, tmask] if tmask is not None else probs).numpy())
                actions = to_local(a.numpy().astype(np.int64))
            else:
                a = out.policy if act == "greedy" else gaussian_sample(out.policy, out.log_std, generator=gen)
                outs.append(out.policy.numpy())
                actions = a.numpy().astype(np.float32)
            if RECORD_KEY in out.record:
                depths.append(effective_decision_depth(out.record).reshape(-1).numpy())
            res = envs.step(actions)
            state = reset_ended(state, res.terminated | res.truncated)
            obs = res.obs
            returns += [ep.episode_return for ep in res.episodes]
    m = np.stack(outs, axis=-1).astype(np.float64)  # [N, K, T]
    what = "legal-action probabilities" if model.head == "categorical" else "policy means"
    return Rollout(m, np.concatenate(depths) if depths else None, returns, what)


def _find_task(cfg: Any, name: str) -> Any:
    for t in cfg.tasks:
        if name in (t.label, t.id):
            return t
    raise ValueError(f"--task {name!r}: not a task of this run; expected one of {[t.label for t in cfg.tasks]}")


def analyze(checkpoint: str, task: str, out_dir: Optional[str] = None, config: Optional[str] = None,
            envs: int = 16, steps: int = 100, n: int = 100, act: str = "sample", seed: int = 0,
            control_hz: Optional[float] = None) -> dict[str, Any]:
    """Roll ``checkpoint`` out on ``task`` and write the spectrum and EDD files (see the module docstring).

    Returns:
        ``{"spectrum": <spectrum.json content>, "edd": <edd.json content>, "files": [paths]}``.

    ``checkpoint`` is a checkpoint file or a run directory (its ``checkpoints/latest.pt``, else
    ``previous.pt``).

    Raises:
        ValueError: unknown task, or a checkpoint that does not fit the run's task set.
        CheckpointError: missing or unreadable checkpoint; ConfigError: missing or invalid config.
    """
    from actors.envs.tasks import describe_task_set
    from actors.vector import LockstepEnvs
    from curricula.loader import load_config
    from deploy import report_figures as figs
    from deploy.report_tables import edd_stats
    from learner.run.checkpoints import policy_from_checkpoint
    from learner.run.state import task_specs
    from learner.analysis.spectrum import action_spectrum, frequency_axis

    if os.path.isdir(checkpoint):  # a run directory: its latest (else previous) checkpoint
        run_dir = os.path.abspath(checkpoint)
    else:
        run_dir = os.path.dirname(os.path.dirname(os.path.abspath(checkpoint)))
    model, state = policy_from_checkpoint(checkpoint)
    cfg = load_config(config or os.path.join(run_dir, "config.yaml"))
    tcfg = _find_task(cfg, task)
    spec = {s.label: s for s in task_specs(cfg)}[tcfg.label]
    info = describe_task_set(list(task_specs(cfg)), cfg.env.observation)
    mask = info.masks.get(tcfg.label)
    if mask is not None and len(mask) != model.num_actions:
        raise ValueError(f"{checkpoint}: the policy has {model.num_actions} actions, the run's task set {len(mask)}")
    to_local = (lambda a: info.union.to_local(spec.env_id, a)) if info.union is not None else (lambda a: a)
    lock = LockstepEnvs.from_task(spec.env_id, cfg.env.observation, envs, dict(spec.env_kwargs), seed=seed,
                                  max_episode_steps=spec.max_episode_steps)
    try:
        hz = control_hz or _control_hz(lock)
        ro = rollout(model, lock, steps, mask, to_local, act, seed)
    finally:
        lock.close()
    sp = action_spectrum(ro.outputs, n=n)
    freq = frequency_axis(hz, n) if hz else np.fft.rfftfreq(n)
    unit = "Hz" if hz else "cycles/step"
    meta = {"task": tcfg.label, "type": tcfg.type, "env_id": spec.env_id, "checkpoint": os.path.abspath(checkpoint),
            "env_steps": int(state.get("env_steps", 0)), "policy_version": int(state.get("version", 0)),
            "arch": str(state["model_config"].get("arch")), "act": act, "seed": seed}
    spectrum = {**meta, "n": n, "N": int(ro.outputs.shape[0]), "K": int(ro.outputs.shape[1]),
                "T": int(ro.outputs.shape[2]), "F": int(sp.d.shape[0]), "action_output": ro.action_output,
                "control_hz": hz, "frequency_unit": unit, "frequency": freq.tolist(), "d": sp.d.tolist(),
                "P": sp.P.tolist(), "episodes": len(ro.returns),
                "mean_return": float(np.mean(ro.returns)) if ro.returns else None}
    if ro.edd is None:
        edd = {**meta, "applicable": False, "samples": [],
               "reason": f"model arch {meta['arch']!r} records no DPNet gates (EDD is defined for DPNet only)"}
    else:
        edd = {**meta, "applicable": True, "samples": ro.edd.tolist(), "summary": edd_stats(ro.edd)}
    out_dir = out_dir or os.path.join(run_dir, "analysis", tcfg.label)
    os.makedirs(out_dir, exist_ok=True)
    files = []
    for name, data in (("spectrum.json", spectrum), ("edd.json", edd)):
        with open(os.path.join(out_dir, name), "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1)
        files.append(os.path.join(out_dir, name))
    files.append(figs.spectrum({f"{tcfg.label} ({tcfg.type})": (spectrum["frequency"], spectrum["d"])}, unit,
                               os.path.join(out_dir, "spectrum.png"), f"Action frequency spectrum, {tcfg.label}", n))
    if ro.edd is not None:
        files.append(figs.edd_single(ro.edd.tolist(), tcfg.label, os.path.join(out_dir, "edd.png")))
    return {"spectrum": spectrum, "edd": edd, "files": files}


def cmd_analyze(args: argparse.Namespace) -> int:
    """`dpnet analyze`: print the files written and a one-line summary."""
    from curricula.validate import ConfigError
    from learner.run.checkpoints import CheckpointError

    try:
        res = analyze(args.checkpoint, args.task, args.out, args.config, args.envs, args.steps, args.n, args.act,
                      args.seed, args.control_hz)
    except (ValueError, CheckpointError, ConfigError, OSError) as exc:
        print(f"dpnet analyze: error: {exc}", file=sys.stderr)
        return 2
    for p in res["files"]:
        print(p)
    sp, edd = res["spectrum"], res["edd"]
    peak = int(np.argmax(sp["d"][1:])) + 1 if sp["F"] > 1 else 0
    edd_txt = f"EDD median {edd['summary']['median']:.3f}" if edd["applicable"] else "EDD not applicable"
    print(f"{sp['task']}: N={sp['N']} K={sp['K']} T={sp['T']} n={sp['n']}, strongest non-DC bin "
          f"{sp['frequency'][peak]:.3g} {sp['frequency_unit']}; {edd_txt}")
    return 0


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``dpnet analyze`` on ``subparsers``."""
    from deploy.subcommand import int_in, positive_float

    p = subparsers.add_parser("analyze", help="action frequency spectrum and EDD of a checkpoint on a task")
    p.add_argument("checkpoint", help="a checkpoint (RUN_DIR/checkpoints/latest.pt) or a run directory")
    p.add_argument("--task", required=True, help="task name (as in metrics) or env id")
    p.add_argument("--config", default=None, help="the run's config (default: RUN_DIR/config.yaml)")
    p.add_argument("--out", default=None, help="output directory (default: RUN_DIR/analysis/TASK)")
    p.add_argument("--envs", type=int_in(1, 4096), default=16, help="N, parallel sequences (default %(default)s)")
    p.add_argument("--steps", type=int_in(1), default=100, help="T, steps per sequence (default %(default)s)")
    p.add_argument("--n", type=int_in(1), default=100, help="rFFT transform length (default %(default)s, as the paper)")
    p.add_argument("--act", choices=("sample", "greedy"), default="sample", help="how actions are chosen")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--control-hz", type=positive_float, default=None, help="control rate for a frequency axis in Hz")
    p.set_defaults(fn=cmd_analyze)
    return p


def main(argv: Optional[Sequence[str]] = None) -> int:
    """``python -m deploy.analyze CHECKPOINT --task TASK``."""
    from deploy.subcommand import run_subcommand

    return run_subcommand("analyze", add_parser, argv)


if __name__ == "__main__":
    sys.exit(main())
