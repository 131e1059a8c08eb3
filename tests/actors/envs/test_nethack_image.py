"""NLE's reset with NetHack's library kept loaded (actors/envs/nethack_image.py).

The value-for-value check of single envs on the ten paper tasks is in ``test_minihack_fast.py`` (its direct-path
envs keep the image, its references reload it). Here: several kept envs interleaved as the lockstep envs step
them, memory over thousands of resets of abandoned and finished games, the image unloaded on close and on
garbage collection, the switch that turns it off, and the ELF reading it rests on.
"""

from __future__ import annotations

import gc
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actors.envs import nethack_image
from actors.envs.minihack import make_minihack


def _rss_kb() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024


def _mapped_images() -> int:
    """Mappings of NLE's per-env library copies (memfd ``nle.so`` or a temp file) in this process."""
    with open("/proc/self/maps") as maps:
        return sum(1 for line in maps if "nle.so" in line or "libnethack" in line.rsplit("/", 1)[-1])


def test_interleaved_kept_envs_equal_reloading_ones(nle_tmp: Path) -> None:
    """Four kept envs of two tasks stepped in turn give the episodes of four envs that reload NetHack."""
    tasks = ["MiniHack-Room-Monster-5x5-v0", "MiniHack-Corridor-R2-v0"] * 2
    kept = [make_minihack(t, "glyph-crop", seed=20 + i, max_episode_steps=12) for i, t in enumerate(tasks)]
    ref = [make_minihack(t, "glyph-crop", seed=20 + i, max_episode_steps=12, fast=False) for i, t in enumerate(tasks)]
    rng = np.random.default_rng(0)
    try:
        obs = [e.reset() for e in kept]
        ref_obs = [e.reset() for e in ref]
        episodes = [0] * len(tasks)
        for t in range(300):
            for i, (k, r) in enumerate(zip(kept, ref)):
                assert np.array_equal(obs[i], ref_obs[i]), f"env {i} step {t}"
                a = int(rng.integers(k.num_actions))
                o, rew, term, trunc, info = k.step(a)
                ro, rrew, rterm, rtrunc, rinfo = r.step(a)
                assert (rew, term, trunc, info) == (rrew, rterm, rtrunc, rinfo), f"env {i} step {t}"
                obs[i], ref_obs[i] = o, ro
                if term or trunc:
                    obs[i], ref_obs[i] = k.reset(), r.reset()
                    episodes[i] += 1
        assert min(episodes) >= 10
        assert [k._image.restores for k in kept] == episodes
    finally:
        for e in kept + ref:
            e.close()


@pytest.mark.parametrize("env_id", ["MiniHack-Memento-Short-F2-v0", "MiniHack-KeyRoom-S5-v0"])
def test_kept_image_off_the_direct_path(env_id: str, nle_tmp: Path) -> None:
    """A task on MiniHack's own step (a reward manager; a key to pick up) keeps its image and its episodes."""
    kept = make_minihack(env_id, "glyph-crop", seed=5, max_episode_steps=15)
    ref = make_minihack(env_id, "glyph-crop", seed=5, max_episode_steps=15, fast=False)
    rng = np.random.default_rng(5)
    with kept, ref:
        assert kept.keep_reason is None
        obs, ref_obs = kept.reset(), ref.reset()
        episodes = 0
        for t in range(150):
            assert np.array_equal(obs, ref_obs), f"{env_id}: step {t}"
            a = int(rng.integers(kept.num_actions))
            obs, rew, term, trunc, info = kept.step(a)
            ref_obs, rrew, rterm, rtrunc, rinfo = ref.step(a)
            assert (rew, term, trunc, info) == (rrew, rterm, rtrunc, rinfo), f"{env_id}: step {t}"
            if term or trunc:
                obs, ref_obs = kept.reset(), ref.reset()
                episodes += 1
        assert episodes >= 5 and kept._image.restores == episodes


@pytest.mark.parametrize("limit", [3, 200], ids=["abandoned-games", "finished-games"])
def test_memory_does_not_grow_with_resets(limit: int, nle_tmp: Path) -> None:
    """Thousands of kept resets leave the resident set where a few hundred left it.

    With a limit of 3 steps nearly every game is abandoned mid-play: then only the restore's call of the
    window port's destructor frees that game's 130 KB window state (without it: +125 KB per reset). With 200
    most random-action games end by themselves (death or goal)."""
    env = make_minihack("MiniHack-Room-Random-5x5-v0", "glyph-crop", seed=1, max_episode_steps=limit)
    rng = np.random.default_rng(1)

    def episodes(n: int) -> None:
        done = 0
        env.reset()
        while done < n:
            _, _, term, trunc, _ = env.step(int(rng.integers(env.num_actions)))
            if term or trunc:
                env.reset()
                done += 1

    with env:
        assert env.keep_reason is None
        episodes(300)
        before = _rss_kb()
        n = 3000 if limit == 3 else 1000
        episodes(n)
        grown = _rss_kb() - before
        assert env._image.restores >= n
        assert grown < 20_000, f"resident set grew by {grown} KB over {n} resets"


def test_close_and_garbage_collection_unload_the_image(nle_tmp: Path) -> None:
    """A closed or collected env's library copy is unmapped, as NLE's own close does; none pile up."""
    baseline = _mapped_images()
    for _ in range(5):
        env = make_minihack("MiniHack-Room-Random-5x5-v0", "glyph-crop", seed=0)
        env.reset()
        env.step(0)
        env.reset()
        assert env._image.loaded and env._image.restores == 1
        assert _mapped_images() > baseline
        env.close()
        assert _mapped_images() == baseline
    env = make_minihack("MiniHack-Room-Random-5x5-v0", "glyph-crop", seed=0)
    env.reset()
    env.reset()
    image = env._image
    del env
    gc.collect()
    assert _mapped_images() == baseline
    assert not image.loaded
    assert not any(nle_tmp.glob("nle*"))


def test_the_switch_keeps_nles_reload() -> None:
    """``DPNET_KEEP_NETHACK=0`` leaves NLE's reset alone and says so."""
    code = (
        "from actors.envs.minihack import make_minihack\n"
        "e = make_minihack('MiniHack-Room-Random-5x5-v0', 'glyph-crop', seed=0)\n"
        "e.reset(); e.reset(); print(e.fast_path, e.keep_reason); e.close()\n"
    )
    env = dict(os.environ, DPNET_KEEP_NETHACK="0")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["True", "DPNET_KEEP_NETHACK=0"]


def test_elf_reading() -> None:
    """The GOT slots of _pynethack and NetHack's global range are found; a file that is not ELF is refused."""
    from nle import _pynethack
    from nle.nethack.nethack import DLPATH

    slots = nethack_image._plt_slots(_pynethack.__file__, {"dlopen", "dlclose", "no_such_symbol"})
    assert set(slots) == {"dlopen", "dlclose"} and slots["dlopen"] != slots["dlclose"]
    layout = nethack_image._layout(DLPATH)
    assert layout.data_size > 100_000  # NetHack's globals: hundreds of KB
    assert layout.data_offset < layout.window_port < layout.data_offset + layout.data_size
    start, end = nethack_image._relro(_pynethack.__file__)
    assert end > start and all(not start <= offset < end for offset in slots.values())  # writable GOT slots
    assert nethack_image.keep_reason() is None
    with pytest.raises(ValueError, match="not a little-endian x86-64 ELF64"):
        nethack_image._sections(__file__)
