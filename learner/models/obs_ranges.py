"""``model.actor_obs`` / ``model.critic_obs``: which observation values each trunk reads (torch-free).

Both the plain ``mlp`` and ``dpnet-mlp`` take the keys: None (the default: every value), N (the first
N) or a non-empty list of non-overlapping ``[start, end)`` ranges, read in the order listed. An
asymmetric critic reads privileged values appended to the observation (the quadruped's
``privileged_obs``) that the policy does not; the trunks then read different inputs, so the keys need
``shared_trunk: false``.

Config loading checks the syntax (:func:`parse_obs_ranges`); the builders check the ranges against
the observation size (:func:`parse_obs_ranges` with ``in_dim``, through
:func:`learner.models.obs_select.obs_select`) and select the values with
:class:`learner.models.obs_select.ObsSelect`.
"""
from __future__ import annotations

from typing import Any, Optional

from learner.models.errors import ModelConfigError

ObsRanges = Optional[tuple[tuple[int, int], ...]]
"""Validated ``actor_obs`` / ``critic_obs``: ``((start, end), ...)``, or None for every value."""

OBS_KEYS = ("actor_obs", "critic_obs")
MAX_OBS_VALUES = 10_000_000
"""No range may end past this: far above any observation here (the quadruped's is 936), and it keeps a
mistyped bound from building an index of 10^30 positions at config load."""


def _bad(key: str, value: Any, in_dim: Optional[int]) -> ModelConfigError:
    within = "" if in_dim is None else f" within the {in_dim} observation values"
    return ModelConfigError(f"{key}: expected N or a list of non-overlapping [start, end) ranges{within}, "
                            f"got {value!r}")


def parse_obs_ranges(value: Any, key: str, in_dim: Optional[int] = None) -> ObsRanges:
    """Validate an ``actor_obs`` / ``critic_obs`` value found at key path ``key``.

    Args:
        value: None (all values), N (the first N) or a list of ``[start, end)`` ranges.
        key: the key path errors name (``model.actor_obs``).
        in_dim: the observation size the ranges must fit, or None where it is not known (config load).

    Raises:
        ModelConfigError: for any other value, an empty or reversed range, overlapping ranges, or a
            range past ``in_dim``.
    """
    if value is None:
        return None
    ranges = [[0, value]] if isinstance(value, int) and not isinstance(value, bool) else value
    if not isinstance(ranges, (list, tuple)) or not ranges:
        raise _bad(key, value, in_dim)
    out: list[tuple[int, int]] = []
    for rng in ranges:
        if (not isinstance(rng, (list, tuple)) or len(rng) != 2
                or any(isinstance(x, bool) or not isinstance(x, int) for x in rng) or not 0 <= rng[0] < rng[1]
                or (in_dim is not None and rng[1] > in_dim)):
            raise _bad(key, value, in_dim)
        if rng[1] > MAX_OBS_VALUES:
            raise ModelConfigError(f"{key}: range {list(rng)} ends past {MAX_OBS_VALUES:,} observation values")
        out.append((int(rng[0]), int(rng[1])))
    spans = sorted(out)
    if any(b[0] < a[1] for a, b in zip(spans, spans[1:])):  # overlapping ranges
        raise _bad(key, value, in_dim)
    return tuple(out)


def obs_index(ranges: tuple[tuple[int, int], ...]) -> list[int]:
    """The positions ``ranges`` read, in order."""
    return [i for a, b in ranges for i in range(a, b)]


def obs_size(ranges: ObsRanges, in_dim: int) -> int:
    """How many values a trunk reading ``ranges`` (None: all ``in_dim``) gets."""
    return in_dim if ranges is None else sum(b - a for a, b in ranges)


def describe_obs(ranges: ObsRanges, in_dim: Optional[int] = None) -> str:
    """``[0, 921) (921 values)``, or ``all`` / ``all 936 values`` for None."""
    if ranges is None:
        return "all" if in_dim is None else f"all {in_dim} values"
    return f"{' + '.join(f'[{a}, {b})' for a, b in ranges)} ({obs_size(ranges, 0)} values)"


def check_obs_trunks(actor_obs: ObsRanges, critic_obs: ObsRanges, shared_trunk: bool, path: str = "model") -> None:
    """Raise unless a model with ``actor_obs`` / ``critic_obs`` set has separate trunks."""
    if (actor_obs is not None or critic_obs is not None) and shared_trunk:
        raise ModelConfigError(f"{path}.shared_trunk: actor_obs / critic_obs need shared_trunk: false "
                               "(the trunks read different inputs)")
