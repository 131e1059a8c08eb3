"""What one MiniHack episode end costs: NLE's quit of the game and its reset, with MiniHack's NetHack options
against ours (the quiet disclosure of ``actors.envs.minihack_tasks.QUIET_DISCLOSE``).

One env, random actions, thread CPU time (``time.thread_time_ns``) around NLE's ``_quit_game`` (called on
every episode end that NetHack itself did not end) and around ``reset``; per episode, for each option set.
Then the share of the reset that is NLE reloading the game's library: NLE's reset (``nle_reset`` in its
``nledl.c``) ends the game, ``dlclose``s its private copy of ``libnethack.so`` and ``dlopen``s it again
(to get fresh NetHack globals) before NetHack's own start-up; :func:`library_reload_us` times the
``dlopen`` + ``dlclose`` pair alone on such a copy, and the third row resets with the library kept loaded
(:mod:`actors.envs.nethack_image`), which shows the whole cost of the reload: the pair, the page faults of
a fresh image and the lazy binding of its functions. Prints a table and writes
``benchmarks/results/episode_end.json``.

    python benchmarks/episode_end.py [--task MiniHack-Room-Random-5x5-v0] [--steps 20000]
"""
from __future__ import annotations

import argparse
import ctypes
import os
import shutil
import statistics
import sys
import tempfile
import time
from typing import Any, Optional

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks.common import save_results  # noqa: E402


def measure(task: str, steps: int, options: Optional[tuple[str, ...]], seed: int = 0,
            keep: bool = False) -> dict[str, Any]:
    """Episodes, and mean quit / reset CPU microseconds per episode, over ``steps`` random steps; ``keep``
    resets with NetHack's library kept loaded (:mod:`actors.envs.nethack_image`) instead of NLE's reload."""
    from contextlib import nullcontext

    from actors.envs.minihack_tasks import construct_env
    from actors.envs.nethack_image import KeptImage

    env = construct_env(task, {} if options is None else {"options": options}, ("glyphs_crop",))
    raw = env.unwrapped
    image = KeptImage(raw.nethack.dlpath) if keep else None
    spent = {"quit": 0, "reset": 0}
    original_quit = raw._quit_game

    def timed_quit(*args: Any) -> Any:
        t0 = time.thread_time_ns()
        try:
            return original_quit(*args)
        finally:
            spent["quit"] += time.thread_time_ns() - t0

    raw._quit_game = timed_quit
    rng = np.random.default_rng(seed)
    raw.reset()
    episodes = 0
    t_start = time.monotonic()
    for i in range(steps):
        _, _, term, trunc, _ = raw.step(int(rng.integers(raw.action_space.n)))
        if term or trunc:
            t0 = time.thread_time_ns()
            with image.resetting() if image is not None else nullcontext():
                raw.reset()
            spent["reset"] += time.thread_time_ns() - t0
            episodes += 1
        if (i + 1) % 5000 == 0:
            rate = (i + 1) / max(1e-9, time.monotonic() - t_start)
            print(f"  {i + 1:,}/{steps:,} steps ({rate:,.0f}/s), {episodes} episodes", flush=True)
    env.close()
    if image is not None:
        image.release()
    n = max(1, episodes)
    return {"episodes": episodes, "quit_us": spent["quit"] / n / 1e3, "reset_us": spent["reset"] / n / 1e3}


def library_reload_us(repeats: int = 300) -> dict[str, float]:
    """Median thread-CPU microseconds of ``dlopen(RTLD_LAZY)`` and of ``dlclose`` of a private copy of NLE's
    ``libnethack.so`` (as NLE loads one per environment), over ``repeats`` pairs."""
    import nle

    libc = ctypes.CDLL(None)
    libc.dlopen.restype, libc.dlopen.argtypes = ctypes.c_void_p, [ctypes.c_char_p, ctypes.c_int]
    libc.dlclose.argtypes = [ctypes.c_void_p]
    rtld_lazy = 1
    opened, closed = [], []
    with tempfile.TemporaryDirectory(prefix="nle-reload-") as d:
        path = os.path.join(d, "libnethack.so")
        shutil.copy(os.path.join(os.path.dirname(nle.__file__), "libnethack.so"), path)
        for _ in range(repeats):
            t0 = time.thread_time_ns()
            handle = libc.dlopen(path.encode(), rtld_lazy)
            t1 = time.thread_time_ns()
            if not handle:
                raise RuntimeError(f"dlopen of {path} failed")
            libc.dlclose(handle)
            closed.append(time.thread_time_ns() - t1)
            opened.append(t1 - t0)
    return {"dlopen_us": statistics.median(opened) / 1e3, "dlclose_us": statistics.median(closed) / 1e3,
            "repeats": repeats}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--task", default="MiniHack-Room-Random-5x5-v0")
    p.add_argument("--steps", type=int, default=20_000)
    args = p.parse_args()
    import gymnasium as gym
    import minihack  # noqa: F401  (registers the MiniHack ids with gymnasium)

    from actors.envs.minihack_tasks import QUIET_DISCLOSE, construct_env

    reference = gym.make(args.task, observation_keys=("glyphs_crop",))
    minihack_options = tuple(o for o in reference.unwrapped.nethack.options if not o.startswith("name:"))
    reference.close()
    probe = construct_env(args.task, {}, ("glyphs_crop",))
    ours = tuple(o for o in probe.unwrapped.nethack.options if not o.startswith("name:"))
    probe.close()
    assert QUIET_DISCLOSE in ours
    rows = {}
    variants = (("minihack options", minihack_options, False), ("dpnet (quiet disclosure)", ours, False),
                ("dpnet, library kept", ours, True))
    for name, opts, keep in variants:
        print(f"{name}:", flush=True)
        rows[name] = measure(args.task, args.steps, opts, keep=keep)
    print(f"\n{'options':<28}{'episodes':>10}{'quit us/episode':>18}{'reset us/episode':>18}")
    for name, r in rows.items():
        print(f"{name:<28}{r['episodes']:>10}{r['quit_us']:>18.0f}{r['reset_us']:>18.0f}")
    reload = library_reload_us()
    print(f"of each reset, NLE's reload of libnethack.so: dlopen {reload['dlopen_us']:.0f} us + dlclose "
          f"{reload['dlclose_us']:.0f} us (median of {reload['repeats']}) alone; the kept row shows what the reload "
          "costs with its page faults and lazy binding")
    with open("/proc/loadavg", encoding="utf-8") as f:
        load = f.read().split()[:3]
    path = save_results("episode_end", {"task": args.task, "steps": args.steps, "rows": rows,
                                        "library_reload": reload, "load": load})
    print(f"written to {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
