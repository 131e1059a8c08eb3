"""A direct path through NLE for MiniHack's plain tasks: the same episodes for less CPU per step.

:class:`MiniHackEnv <actors.envs.minihack.MiniHackEnv>` normally calls MiniHack's ``step``. For a task
that only walks to a goal (every paper task) most of that call's time is not NetHack's: NLE copies all
16 of its observation buffers twice per step (MiniHack keeps a copy for a reward manager it does not
have, NLE one for its reward), the C side fills ten buffers nobody reads (chars, colors, specials,
four inventory arrays and a terminal emulator's three), and MiniHack crops the glyph map with
``np.pad`` of the whole 21x79 map. :class:`DirectNLE` replaces that call with the same sequence of
NetHack steps and the same arithmetic:

- NLE's C core writes only glyphs, blstats, message, program_state, internal and
  screen_descriptions (``set_buffers`` before the first reset, NLE's own arrays). The dropped ones are
  pure copies of state NetHack keeps anyway; ``screen_descriptions`` stays because filling it runs
  NetHack's ``do_screen_description``, which can draw from the game's RNGs (a hallucinated name, a
  remembered object's fake copy), so dropping it could change later episodes.
- The step does what ``MiniHack.step`` -> ``NLE.step`` do for a task without reward manager, in the
  same order: the C step, NLE's known-step handling (delegated to NLE when a prompt is open), the end
  status, ``MiniHack._reward_fn`` with ``NetHackScore._get_time_penalty`` (its frozen-step count
  carried across episodes as NLE does) and NLE's ``_quit_game`` when the task ends the game.
- The 9x9 crop is a slice of the glyph buffer when the agent is 4 cells from the map's edges, else a
  slice of a preallocated padded copy (MiniHack's ``np.pad`` result, without allocating it).

:func:`direct_path` decides once, at construction, whether this applies: a MiniHack class whose step,
reset, reward and end-of-episode methods are exactly MiniHack 1.0.2 / NLE 1.3.0's, no reward manager,
no level-seed list, no ttyrec, full blstats, a known penalty mode, plain numbers as rewards, and a
preset reading only ``glyphs``, ``glyphs_crop`` and ``blstats``. Anything else keeps MiniHack's path.
After attaching, the gym env's Python-side bookkeeping (``_steps``, ``_frozen_steps``, the arrays of
the dropped keys) is no longer kept up to date: step it only through the owner.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np

from actors.envs.observations import CROP_SIZE, ObservationPreset

__all__ = ["DIRECT_KEYS", "DirectNLE", "direct_path"]

DIRECT_KEYS = frozenset({"glyphs", "glyphs_crop", "blstats"})
"""The raw observation keys :class:`DirectNLE` can build."""
_C_KEYS = ("glyphs", "blstats", "message", "program_state", "internal", "screen_descriptions")
_PENALTY_MODES = ("constant", "exp", "square", "linear", "always")
_HALF = CROP_SIZE // 2
_ASCII_SPACE = ord(" ")
_ABORTED, _RUNNING, _DEATH, _TASK_SUCCESSFUL = -1, 0, 1, 2


def _reference_methods() -> tuple[type, dict[str, Any]]:
    """MiniHack's base class, and method name -> the MiniHack 1.0.2 / NLE 1.3.0 function
    :class:`DirectNLE` reproduces or calls."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # minihack imports the deprecated pkg_resources
        from minihack.base import MiniHack
    from nle.env.base import NLE
    from nle.env.tasks import NetHackScore

    owners = {
        MiniHack: ("step", "reset", "_reward_fn", "_is_episode_end", "_get_observation", "_crop_observation"),
        NetHackScore: ("_get_time_penalty",),
        NLE: ("_check_abort", "_get_end_status", "_get_information", "_perform_known_steps", "_quit_game",
              "_in_moveloop"),
    }
    return MiniHack, {name: getattr(owner, name) for owner, names in owners.items() for name in names}


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float))


def direct_path(nle_env: Any, preset: ObservationPreset) -> str | None:
    """Why ``nle_env`` (a constructed, never reset MiniHack env) cannot take the direct path, or None if it can."""
    if not set(preset.observation_keys) <= DIRECT_KEYS:
        return f"preset {preset.name} reads {sorted(set(preset.observation_keys) - DIRECT_KEYS)}"
    try:
        base, reference = _reference_methods()
    except ImportError as exc:  # pragma: no cover - depends on the installation
        return f"MiniHack/NLE internals not found: {exc}"
    cls = type(nle_env)
    mro = cls.__mro__
    if base not in mro or mro[mro.index(base) :] != base.__mro__:  # what super() reaches from MiniHack on
        return f"{cls.__name__} is not a plain MiniHack subclass"
    changed = sorted(n for n, f in reference.items() if getattr(cls, n, None) is not f or n in vars(nle_env))
    if changed:
        return f"{cls.__name__} overrides {', '.join(changed)}"
    nethack = getattr(nle_env, "nethack", None)
    buffers = getattr(nethack, "_obs_buffers", None)
    if not isinstance(buffers, dict) or not hasattr(getattr(nethack, "_pynethack", None), "set_buffers"):
        return "NLE's Nethack lacks _obs_buffers/_pynethack (API change?)"
    live = tuple(getattr(nethack, "_obs", ()))
    if not set(_C_KEYS) <= set(buffers) or len(live) != len(buffers) or any(
        a is not b for a, b in zip(live, buffers.values())
    ):
        return "NLE's observation buffers are not the ones its steps return"
    checks = {
        "a reward manager": getattr(nle_env, "reward_manager", None) is not None,
        "level seeds": getattr(nle_env, "_level_seeds", None) is not None,
        "ttyrec recording": bool(getattr(nle_env, "savedir", None)),
        "blstats without alignment": bool(getattr(nle_env, "remove_alignment_blstats", True)),
        "an already started game": bool(getattr(nle_env, "last_observation", ())),
        "an unknown penalty_mode": getattr(nle_env, "penalty_mode", None) not in _PENALTY_MODES,
        "non-numeric rewards": not all(_is_number(getattr(nle_env, k, None)) for k in (
            "reward_win", "reward_lose", "penalty_step", "penalty_time")),
        "a crop other than 9x9": (nle_env.obs_crop_h, nle_env.obs_crop_w) != (CROP_SIZE, CROP_SIZE),
    }
    bad = [what for what, failed in checks.items() if failed]
    if bad:
        return f"{cls.__name__} has {', '.join(bad)}"
    try:  # the pad value as np.pad casts it into the int16 map
        np.pad(np.zeros((1, 1), np.int16), 1, mode="constant", constant_values=nle_env.obs_crop_pad)
    except (TypeError, ValueError, OverflowError) as exc:
        return f"obs_crop_pad {nle_env.obs_crop_pad!r}: {exc}"
    return None


class DirectNLE:
    """Steps one MiniHack env's NLE core directly (see the module docstring; build it only where
    :func:`direct_path` returned None). ``reset``/``step`` return the raw observation dict of the
    preset's keys: live NLE buffers and a crop view, valid until the next call."""

    def __init__(self, nle_env: Any, preset: ObservationPreset, quit_games: bool = True) -> None:
        """Cut NLE's C buffers down to the six it needs (before the first reset) and precompute the crop.

        ``quit_games=False`` ends a won (or NLE-aborted) game without NetHack's quit: see :meth:`_game_over`.
        Only for an env whose resets keep NetHack's library (:mod:`actors.envs.nethack_image`)."""
        from nle import nethack as nh_consts

        self._nle = nle_env
        nethack = nle_env.nethack
        buffers = nethack._obs_buffers
        nethack._pynethack.set_buffers(**{k: buffers[k] for k in _C_KEYS})
        self._nethack = nethack
        self._obs = nethack._obs  # NLE's tuple (its indices: _internal_index...), live for the kept keys
        self._glyphs: np.ndarray = buffers["glyphs"]
        self._blstats: np.ndarray = buffers["blstats"]
        self._program_state: np.ndarray = buffers["program_state"]
        self._internal: np.ndarray = buffers["internal"]
        rows, cols = self._glyphs.shape
        self._x_inner, self._y_inner = range(_HALF, cols - _HALF), range(_HALF, rows - _HALF)
        self._x_all, self._y_all = range(cols), range(rows)
        self._padded = np.pad(self._glyphs, _HALF, mode="constant", constant_values=nle_env.obs_crop_pad)
        self._padded_map = self._padded[_HALF : _HALF + rows, _HALF : _HALF + cols]
        self._time = int(nh_consts.NLE_BL_TIME)
        self._actions = tuple(nle_env.actions)
        self._max_steps = int(nle_env._max_episode_steps)
        self._allow_all_modes = bool(nle_env._allow_all_modes)
        self._reward_win, self._reward_lose = nle_env.reward_win, nle_env.reward_lose
        self._penalty_mode = nle_env.penalty_mode
        self._penalty_step, self._penalty_time = nle_env.penalty_step, nle_env.penalty_time
        self._frozen_steps = int(nle_env._frozen_steps)
        self._steps = 0
        self._raw: dict[str, np.ndarray] = {k: buffers[k] for k in preset.observation_keys if k in buffers}
        self._quit_games = quit_games
        self._message: np.ndarray = buffers["message"]
        self._screen_descriptions: np.ndarray = buffers["screen_descriptions"]
        self._no_glyph = int(nh_consts.GLYPH_CMAP_OFF)  # cmap_to_glyph(S_stone), NLE's blank-map glyph

    @property
    def max_episode_steps(self) -> int:
        """NLE's own step limit (it aborts the game at this step)."""
        return self._max_steps

    @property
    def glyphs(self) -> np.ndarray:
        """NLE's live 21x79 glyph buffer (NetHack rewrites it in place at every step and reset)."""
        return self._glyphs

    def _observation(self) -> Mapping[str, np.ndarray]:
        """The raw dict: ``glyphs_crop`` as MiniHack's ``_crop_observation`` would build it, the live buffers."""
        blstats, glyphs = self._blstats, self._glyphs
        x, y = blstats.item(0), blstats.item(1)
        if x in self._x_inner and y in self._y_inner:  # the crop lies inside the map: no padding
            crop = glyphs[y - _HALF : y + _HALF + 1, x - _HALF : x + _HALF + 1]
        elif x in self._x_all and y in self._y_all:
            self._padded_map[...] = glyphs
            crop = self._padded[y : y + CROP_SIZE, x : x + CROP_SIZE]
        else:  # pragma: no cover - NLE keeps the agent on the map; MiniHack's own (mis)behaviour
            crop = self._nle._crop_observation(glyphs, blstats[:2])
        self._raw["glyphs_crop"] = crop
        return self._raw

    def reset(self) -> Mapping[str, np.ndarray]:
        """``MiniHack.reset()`` (no reward manager, no level seeds: ``NLE.reset``), its observation only."""
        nle_env, nethack = self._nle, self._nethack
        nle_env._episode += 1
        nethack.reset(None)  # no ttyrec (checked by direct_path)
        nle_env.last_observation = self._obs
        self._steps = 0
        program_state = self._program_state
        for _ in range(1000):  # as NLE.reset: get past the initial menus
            if program_state[3]:  # in_moveloop
                break
            _, done = nethack.step(_ASCII_SPACE)
            assert not done, "Game ended unexpectedly"
        else:
            warnings.warn("Not in moveloop after 1000 tries, aborting (ttyrec: None).", stacklevel=2)
            return self.reset()
        return self._observation()

    def step(self, action: int) -> tuple[Mapping[str, np.ndarray], float, bool, bool, int]:
        """``MiniHack.step(action)`` as ``(raw obs, reward, done, NLE's truncated, end status)``."""
        blstats, internal = self._blstats, self._internal
        old_time = blstats.item(self._time)
        _, done = self._nethack.step(self._actions[action])
        truncated = self._steps >= self._max_steps  # NLE._check_abort, before the count moves
        if (
            not done
            and (internal[3] or internal[1] or internal[2])  # else _perform_known_steps breaks at once
            and (self._program_state[0] == 1 or not self._allow_all_modes)
        ):
            _, done = self._nle._perform_known_steps(self._obs, done, exceptions=True)
        self._steps += 1
        if self._steps >= self._max_steps:  # NLE._get_end_status
            status = _ABORTED
        else:  # MiniHack._is_episode_end without reward manager: NetHackStaircase's stairs check
            status = _TASK_SUCCESSFUL if internal[4] else _RUNNING
        if done:
            status = _DEATH  # StepStatus(done or end_status)
        if status == _TASK_SUCCESSFUL:  # MiniHack._reward_fn
            reward = self._reward_win
        elif status == _RUNNING:
            reward = 0
        else:
            reward = self._reward_lose
        reward = float(reward + self._time_penalty(old_time, blstats.item(self._time)))
        if status and not done:
            if self._quit_games:
                self._nle._quit_game(self._obs, done)  # the observation below is the quit game's, as NLE's
            else:
                self._game_over()
            done = True
        return self._observation(), reward, bool(done), truncated, status

    def _game_over(self) -> None:
        """Write the frame NetHack shows once a quit game is over, without quitting it.

        NLE quits a game that the task ended (``_quit_game``: ``M-q``, ``y`` and NetHack's end of game,
        about as much CPU as the next reset). Over, the game's observation is NLE's blank one (its
        ``fill_obs`` once the windows are gone): every map glyph ``cmap_to_glyph(S_stone)``, blstats,
        message and screen descriptions zero; that frame is what this writes. The game itself is left
        running and ended by the next reset, which frees it (``nle_end``: NetHack's ``freedynamicdata``),
        as NLE does with every game cut by a time limit. ``program_state`` and ``internal`` keep the last
        live frame's values (no observation preset reads them). Episodes are the same value for value:
        ``tests/actors/envs/test_minihack_fast.py``."""
        self._glyphs.fill(self._no_glyph)
        self._blstats.fill(0)
        self._message.fill(0)
        self._screen_descriptions.fill(0)

    def _time_penalty(self, old_time: int, new_time: int) -> float:
        """``NetHackScore._get_time_penalty`` on the two steps' game times."""
        if old_time == new_time:
            self._frozen_steps += 1
        else:
            self._frozen_steps = 0
        mode, step = self._penalty_mode, self._penalty_step
        penalty = 0
        if mode == "constant":
            if self._frozen_steps > 0:
                penalty += step
        elif mode == "exp":
            penalty += 2**self._frozen_steps * step
        elif mode == "square":
            penalty += self._frozen_steps**2 * step
        elif mode == "linear":
            penalty += self._frozen_steps * step
        else:  # "always" (direct_path admits the five known modes only)
            penalty += step
        penalty += (new_time - old_time) * self._penalty_time
        return penalty
