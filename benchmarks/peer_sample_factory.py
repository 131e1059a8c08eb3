"""The Sample Factory 2.1.1 (APPO) peer of `benchmarks/peers.py`, on the model and task dpnet trains.

Run it with the interpreter of a virtual environment that holds Sample Factory (it pins old gymnasium and
numpy, so it cannot share dpnet's): `torch`, `nle==1.3.0`, `minihack==1.0.2`, `sample-factory==2.1.1`
(installed with ``--no-deps``) and its runtime dependencies (`signal-slot-mp faster-fifo tensorboardX
colorlog psutil threadpoolctl filelock opencv-python-headless "numpy<2"`). `benchmarks/peers.py
--sf-python PATH` starts it; by hand:

    PYTHON benchmarks/peer_sample_factory.py --env=minihack_glyph_crop --experiment=peer --train_dir=DIR \\
        --num_workers=2 --num_envs_per_worker=16 --device=cpu --use_rnn=False --normalize_input=False \\
        --seed=1 --window_s=180 [--target_return=0.95] [--launched_at=UNIX_TIME]

What it trains: `$PEER_ENV_ID` (default MiniHack-Room-Random-5x5-v0, MiniHack's default rewards), seen
through its 9x9 ``glyphs_crop`` only, with dpnet's ``{arch: cnn}`` network: Embedding(5977, 16) -> conv
3x3 (32) -> ELU -> conv 3x3 (32) -> ELU -> FC 128 -> ELU, then Sample Factory's own policy and value
heads (213,209 parameters in all for the 8 actions of Room; no RNN). ``--normalize_input=False`` is
needed: Sample Factory's running-mean normalisation would turn the glyph ids into floats.

The clock: ``--launched_at`` (default: when this script started) is time zero, so start-up counts, as
it does for dpnet. Training stops at ``--window_s`` after it, or earlier once the mean return over the
last ``--stats_avg`` (100) episodes reaches ``--target_return``. It prints machine-readable lines
prefixed ``[peer] `` (one JSON object each, ``kind`` says which; `benchmarks/peers.py` parses them):
``pids`` (Sample Factory's processes by role, for the CPU ledger), ``model`` (parameter count), ``tick``
(every ``--tick_s``: seconds since launch, trained env steps, mean return), ``target`` (the first time
the mean return reached each of ``--report_returns`` and the target), and ``result`` at the end.
"""
from __future__ import annotations

import json
import os
import sys
import time
from typing import Any, Optional

STARTED = time.time()  # the default time zero: before the heavy imports below

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from signal_slot.signal_slot import EventLoopObject, Timer  # noqa: E402
from torch import nn  # noqa: E402

from sample_factory.algo.runners.runner import AlgoObserver, Runner  # noqa: E402
from sample_factory.algo.utils.context import global_model_factory  # noqa: E402
from sample_factory.algo.utils.misc import ExperimentStatus  # noqa: E402
from sample_factory.cfg.arguments import parse_full_cfg, parse_sf_args  # noqa: E402
from sample_factory.envs.env_utils import register_env  # noqa: E402
from sample_factory.model.encoder import Encoder  # noqa: E402
from sample_factory.train import make_runner  # noqa: E402

ENV_NAME = "minihack_glyph_crop"  # the name given to --env
NUM_GLYPHS = 5977  # nle.nethack.MAX_GLYPH + 1: the embedding's rows, as in dpnet's glyph models
CROP = 9
PREFIX = "[peer] "


def emit(kind: str, **fields: Any) -> None:
    """Print one machine-readable line: ``[peer] {"kind": kind, ...}``."""
    print(PREFIX + json.dumps({"kind": kind, **fields}), flush=True)


class GlyphCropEnv(gym.Env):
    """A MiniHack task whose observation is its 9x9 ``glyphs_crop`` (int16 glyph ids), nothing else."""

    def __init__(self, env_id: str, render_mode: Optional[str] = None) -> None:
        import minihack  # noqa: F401 -- registers the MiniHack ids with gymnasium

        self.inner = gym.make(env_id, observation_keys=("glyphs_crop",))
        self.observation_space = gym.spaces.Box(0, NUM_GLYPHS - 1, (CROP, CROP), np.int16)
        self.action_space = self.inner.action_space
        self.render_mode = render_mode

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict]:
        obs, info = self.inner.reset(**kwargs)
        return obs["glyphs_crop"], info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        obs, reward, terminated, truncated, _info = self.inner.step(int(action))
        return obs["glyphs_crop"], float(reward), terminated, truncated, {}

    def render(self) -> None:
        return None

    def close(self) -> None:
        self.inner.close()


def make_env(_full_env_name: str, _cfg: Any = None, _env_config: Any = None,
             render_mode: Optional[str] = None) -> GlyphCropEnv:
    """Sample Factory's env factory: the task of ``$PEER_ENV_ID``."""
    return GlyphCropEnv(os.environ.get("PEER_ENV_ID", "MiniHack-Room-Random-5x5-v0"), render_mode)


class GlyphCropEncoder(Encoder):
    """dpnet's ``{arch: cnn}`` trunk: glyph embedding, two valid 3x3 convolutions, one hidden layer."""

    def __init__(self, cfg: Any, _obs_space: Any) -> None:
        super().__init__(cfg)
        self.embed = nn.Embedding(NUM_GLYPHS, 16)
        self.convs = nn.Sequential(nn.Conv2d(16, 32, 3), nn.ELU(), nn.Conv2d(32, 32, 3), nn.ELU())  # 9 -> 7 -> 5
        self.hidden = nn.Sequential(nn.Linear(32 * 5 * 5, 128), nn.ELU())

    def forward(self, obs_dict: dict) -> torch.Tensor:
        x = self.embed(obs_dict["obs"].long()).permute(0, 3, 1, 2)  # [B, 9, 9, 16] -> [B, 16, 9, 9]
        return self.hidden(self.convs(x).flatten(1))

    def get_out_size(self) -> int:
        return 128


class _Tick(EventLoopObject):
    """The slot a timer on the runner's event loop calls: :meth:`Clock.check` every ``period`` seconds."""

    def __init__(self, runner: Runner, clock: "Clock", period: float) -> None:
        super().__init__(runner.event_loop, "peer_clock")
        self.runner, self.clock = runner, clock
        self.timer = Timer(runner.event_loop, period)
        self.timer.timeout.connect(self.check)

    def check(self) -> None:
        self.clock.check(self.runner)


class Clock(AlgoObserver):
    """Ticks, the returns reached, the window and the target (see the module docstring), checked every
    0.2 s on the runner's event loop, whether or not training has started."""

    def __init__(self, cfg: Any, launched_at: float) -> None:
        self.cfg, self.t0 = cfg, launched_at
        wanted = [float(x) for x in str(cfg.report_returns).split(",") if x.strip()]
        if cfg.target_return is not None:
            wanted.append(float(cfg.target_return))
        self.thresholds = sorted(set(wanted))
        self.reached: dict[str, dict[str, float]] = {}
        self.next_tick = 0.0
        self.started_s: Optional[float] = None
        self.stop: Optional[dict[str, Any]] = None
        self.tick: Optional[_Tick] = None

    def on_init(self, runner: Runner) -> None:
        self.tick = _Tick(runner, self, 0.2)

    def _now(self, runner: Runner) -> dict[str, Any]:
        stats = runner.policy_avg_stats.get("reward")
        window = stats[0] if stats else ()
        full = len(window) > 0 and len(window) >= window.maxlen
        return {"t": round(time.time() - self.t0, 3), "steps": int(sum(runner.env_steps.values())),
                "mean_return": float(np.mean(window)) if full else None, "episodes_in_mean": len(window)}

    def on_start(self, runner: Runner) -> None:
        self.started_s = time.time() - self.t0
        procs = list(getattr(runner, "processes", [])) + list(getattr(runner.sampler, "processes", []))
        emit("pids", main=os.getpid(), started_s=round(self.started_s, 3),
             workers={p._process.name: p._process.pid for p in procs if p._process.pid})

    def check(self, runner: Runner) -> None:
        """Print a tick when one is due, note the returns reached, stop at the window or the target."""
        if self.stop is not None:
            return
        now = self._now(runner)
        if now["t"] >= self.next_tick:
            emit("tick", **now)
            self.next_tick = now["t"] + self.cfg.tick_s
        ret = now["mean_return"]
        for th in self.thresholds:
            if str(th) not in self.reached and ret is not None and ret >= th:
                self.reached[str(th)] = now
                emit("target", threshold=th, **now)
        target = self.cfg.target_return
        if now["t"] >= self.cfg.window_s or (target is not None and str(float(target)) in self.reached):
            self.stop = {**now, "why": "window" if now["t"] >= self.cfg.window_s else "target"}
            emit("tick", **now)
            runner._stop_training()  # Sample Factory 2.1.1 does not enforce --train_for_seconds itself

    def on_stop(self, runner: Runner) -> None:
        end = self._now(runner)
        emit("result", started_s=self.started_s, stop=self.stop or {**end, "why": "ended"},
             reached=self.reached, at_exit=end)


def main() -> int:
    """Parse Sample Factory's arguments and ours, train, report; returns Sample Factory's status."""
    torch.set_num_threads(1)  # this process; Sample Factory sets 1 in its learner and inference workers
    register_env(ENV_NAME, make_env)
    global_model_factory().register_encoder_factory(GlyphCropEncoder)
    parser, _ = parse_sf_args(sys.argv[1:])
    parser.add_argument("--window_s", type=float, default=180.0, help="stop this long after --launched_at")
    parser.add_argument("--launched_at", type=float, default=STARTED, help="time zero (unix seconds)")
    parser.add_argument("--target_return", type=float, default=None, help="stop when the mean return reaches it")
    parser.add_argument("--report_returns", type=str, default="", help="comma-separated returns to report")
    parser.add_argument("--tick_s", type=float, default=5.0, help="seconds between tick lines")
    cfg = parse_full_cfg(parser, sys.argv[1:])
    cfg.train_for_seconds = max(cfg.train_for_seconds, int(cfg.window_s) + 60)
    cfg, runner = make_runner(cfg)
    runner.register_observer(Clock(cfg, cfg.launched_at))
    status = runner.init()
    if status != ExperimentStatus.SUCCESS:
        return status
    from sample_factory.algo.utils.make_env import make_env_func_batched
    from sample_factory.model.actor_critic import create_actor_critic
    from sample_factory.utils.attr_dict import AttrDict

    env = make_env_func_batched(cfg, env_config=AttrDict(worker_index=0, vector_index=0, env_id=0))
    model = create_actor_critic(cfg, env.observation_space, env.action_space)
    env.close()
    emit("model", params=sum(p.numel() for p in model.parameters()), actions=int(env.action_space.n))
    return runner.run()


if __name__ == "__main__":
    sys.exit(main())
