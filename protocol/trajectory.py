"""One unroll of E environments for T steps, as a typed value, and its checks.

An actor builds a :class:`Trajectory`, sends ``to_message()``; the learner reads it back with
:meth:`Trajectory.from_message`, which checks every array against the run's :class:`TrajectorySpec`.
The arrays (time-major)::

    obs            [T+1, E, *obs_shape]   obs[0] repeats the previous unroll's last observation
    actions        [T, E] int64           (categorical)  or [T, E, A] float32 (Gaussian)
    behaviour_logp [T, E] float32         log-probability of the action under the acting policy
    rewards        [T, E] float32         environment reward (+ weighted smoothness reward)
    terminated     [T, E] bool            the episode ended at step t (no bootstrap)
    truncated      [T, E] bool            the episode was cut at step t by a time limit (bootstrap)
    trunc_obs      [K, *obs_shape]        the last observation of each truncated episode
    trunc_index    [K, 2] int32           its (t, e) position
    mask           [A] bool               legal actions of the unroll's task (categorical only)
    core/<name>    [E, ...] float32       optional: a recurrent core's state at the unroll's start

On the wire the arrays are frames of a TRAJECTORY message and ``meta`` holds ``run``, ``task``,
``actor_id`` and ``episodes`` (the :class:`~protocol.episodes.EpisodeStat` of episodes that finished
during the unroll).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Optional

import numpy as np

from protocol.episodes import EpisodeStat, episodes_from_wire
from protocol.errors import ProtocolError
from protocol.messages import Kind, Message

REQUIRED = ("obs", "actions", "behaviour_logp", "rewards", "terminated", "truncated", "trunc_obs", "trunc_index")
CORE_PREFIX = "core/"


class TrajectoryError(ProtocolError):
    """A TRAJECTORY decoded fine but does not fit this run (wrong keys, shapes, dtypes or values)."""


@dataclass(frozen=True)
class TrajectorySpec:
    """What this run's unrolls must look like.

    ``core_shapes``: the recurrent core's state per name, without the E axis; ``None`` accepts any
    float32 ``[E, ...]`` core state (or none), ``{}`` accepts none.
    """

    unroll_length: int
    obs_shape: tuple[int, ...]
    obs_dtype: np.dtype
    head: str  # "categorical" | "gaussian"
    num_actions: int
    core_shapes: Optional[Mapping[str, tuple[int, ...]]] = None


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Every array of one unroll plus who sent it, for which run and task, with which policy."""

    run_id: str
    task: str
    sender: str
    incarnation: int
    seq: int
    policy_version: int
    obs: np.ndarray
    actions: np.ndarray
    behaviour_logp: np.ndarray
    rewards: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    trunc_obs: np.ndarray
    trunc_index: np.ndarray
    mask: Optional[np.ndarray] = None
    actor_id: int = -1
    episodes: tuple[EpisodeStat, ...] = ()
    core_state: Optional[Mapping[str, np.ndarray]] = None

    @property
    def num_columns(self) -> int:
        """E: the number of environment columns."""
        return int(self.obs.shape[1])

    @property
    def source(self) -> tuple[str, int]:
        """``(sender, incarnation)``: whose accounting this unroll belongs to."""
        return self.sender, self.incarnation

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays under their wire names."""
        out = {k: getattr(self, k) for k in REQUIRED}
        if self.mask is not None:
            out["mask"] = self.mask
        for name, arr in (self.core_state or {}).items():
            out[CORE_PREFIX + name] = arr
        return out

    def to_message(self) -> Message:
        """The TRAJECTORY message carrying this unroll (arrays are passed as they are, not copied)."""
        meta = {"run": self.run_id, "task": self.task, "actor_id": int(self.actor_id),
                "episodes": [e.to_wire() for e in self.episodes]}
        return Message(Kind.TRAJECTORY, sender=self.sender, incarnation=self.incarnation, seq=self.seq,
                       policy_version=self.policy_version, meta=meta, arrays=self.arrays())

    @classmethod
    def from_message(cls, msg: Message, spec: TrajectorySpec) -> "Trajectory":
        """Read and check a TRAJECTORY message against ``spec``.

        Raises:
            TrajectoryError: naming the first field or array that does not fit.
        """
        if msg.kind != Kind.TRAJECTORY:
            raise TrajectoryError(f"expected a TRAJECTORY message, got {msg.kind.name}")
        meta = msg.meta
        for key in ("run", "task"):
            if not isinstance(meta.get(key), str) or not meta[key]:
                raise TrajectoryError(f"meta {key!r}: expected a non-empty string, got {meta.get(key)!r}")
        actor_id = meta.get("actor_id", -1)
        if isinstance(actor_id, bool) or not isinstance(actor_id, int):
            raise TrajectoryError(f"meta 'actor_id': expected an integer, got {actor_id!r}")
        try:
            episodes = episodes_from_wire(meta.get("episodes", []), "meta 'episodes'")
        except ProtocolError as exc:
            raise TrajectoryError(str(exc)) from None
        a = msg.arrays
        core = {k[len(CORE_PREFIX):]: v for k, v in a.items() if k.startswith(CORE_PREFIX)}
        unknown = sorted(k for k in a if k not in REQUIRED and k != "mask" and not k.startswith(CORE_PREFIX))
        if unknown:
            raise TrajectoryError(f"unknown arrays {unknown}")
        E = check_arrays(a, spec)
        check_core_state(core, E, spec)
        return cls(meta["run"], meta["task"], msg.sender, msg.incarnation, msg.seq, msg.policy_version,
                   *(a[k] for k in REQUIRED), mask=a.get("mask"), actor_id=actor_id, episodes=episodes,
                   core_state=core or None)


def check_arrays(a: Mapping[str, np.ndarray], spec: TrajectorySpec) -> int:
    """Check an unroll's arrays (by wire name) against ``spec``; return E (its column count).

    Raises:
        TrajectoryError: naming the first array that does not fit.
    """
    missing = [k for k in REQUIRED if k not in a]
    if missing:
        raise TrajectoryError(f"unroll is missing arrays {missing}")
    T = spec.unroll_length
    obs = a["obs"]
    if obs.ndim < 2 or obs.shape[0] != T + 1 or tuple(obs.shape[2:]) != tuple(spec.obs_shape):
        raise TrajectoryError(f"obs: expected shape [{T + 1}, E, {', '.join(map(str, spec.obs_shape))}], "
                              f"got {list(obs.shape)}")
    if obs.dtype != spec.obs_dtype:
        raise TrajectoryError(f"obs: expected dtype {spec.obs_dtype}, got {obs.dtype}")
    E = obs.shape[1]
    if E == 0:
        raise TrajectoryError("obs: an unroll needs at least one environment column")
    categorical = spec.head == "categorical"
    want_actions = (T, E) if categorical else (T, E, spec.num_actions)
    _expect(a, "actions", want_actions, np.int64 if categorical else np.float32)
    if not categorical and not np.isfinite(a["actions"]).all():
        raise TrajectoryError("actions: contains NaN or infinity")
    for key in ("behaviour_logp", "rewards"):
        _expect(a, key, (T, E), np.float32)
        if not np.isfinite(a[key]).all():
            raise TrajectoryError(f"{key}: contains NaN or infinity")
    for key in ("terminated", "truncated"):
        _expect(a, key, (T, E), np.bool_)
    if np.any(a["terminated"] & a["truncated"]):
        raise TrajectoryError("terminated and truncated are both set at the same step")
    if categorical:
        acts = a["actions"]
        if acts.size and (acts.min() < 0 or acts.max() >= spec.num_actions):
            raise TrajectoryError(f"actions: values must be in [0, {spec.num_actions}), "
                                  f"got [{acts.min()}, {acts.max()}]")
        if "mask" not in a:
            raise TrajectoryError("mask: a categorical unroll needs its task's legal-action mask")
        _expect(a, "mask", (spec.num_actions,), np.bool_)
        if not a["mask"].any():
            raise TrajectoryError("mask: no legal action")
        if not a["mask"][acts].all():
            raise TrajectoryError("actions: an action outside the task's legal set was taken")
    elif "mask" in a:
        raise TrajectoryError("mask: only categorical unrolls carry a legal-action mask")
    _check_truncations(a, spec, T, E)
    return E


def _check_truncations(a: Mapping[str, np.ndarray], spec: TrajectorySpec, T: int, E: int) -> None:
    ti, to = a["trunc_index"], a["trunc_obs"]
    if ti.ndim != 2 or ti.shape[1] != 2 or ti.dtype != np.int32:
        raise TrajectoryError(f"trunc_index: expected int32 [K, 2], got {ti.dtype} {list(ti.shape)}")
    if tuple(to.shape) != (ti.shape[0], *spec.obs_shape) or to.dtype != spec.obs_dtype:
        raise TrajectoryError(f"trunc_obs: expected {spec.obs_dtype} [{ti.shape[0]}, "
                              f"{', '.join(map(str, spec.obs_shape))}], got {to.dtype} {list(to.shape)}")
    if int(a["truncated"].sum()) != ti.shape[0]:
        raise TrajectoryError("trunc_index: must list exactly the truncated steps")
    if ti.shape[0]:
        t, e = ti[:, 0], ti[:, 1]
        if t.min() < 0 or t.max() >= T or e.min() < 0 or e.max() >= E:
            raise TrajectoryError("trunc_index: position outside the unroll")
        if not a["truncated"][t, e].all() or len({(int(x), int(y)) for x, y in ti}) != ti.shape[0]:
            raise TrajectoryError("trunc_index: must list exactly the truncated steps")


def check_core_state(core: Mapping[str, np.ndarray], E: int, spec: TrajectorySpec) -> None:
    """Check a recurrent core's initial state: float32, finite, ``[E, ...]`` (``spec.core_shapes`` when set).

    Raises:
        TrajectoryError: naming the state that does not fit.
    """
    if spec.core_shapes is not None and set(core) != set(spec.core_shapes):
        raise TrajectoryError(f"core state: expected {sorted(spec.core_shapes)}, got {sorted(core)}")
    for name, arr in core.items():
        key = CORE_PREFIX + name
        if not name:
            raise TrajectoryError(f"{key}: a core state needs a name")
        if arr.dtype != np.float32:
            raise TrajectoryError(f"{key}: expected dtype float32, got {arr.dtype}")
        want = None if spec.core_shapes is None else (E, *spec.core_shapes[name])
        if arr.ndim < 1 or arr.shape[0] != E or (want is not None and tuple(arr.shape) != want):
            shape = f"{list(want)}" if want is not None else f"[{E}, ...]"
            raise TrajectoryError(f"{key}: expected shape {shape}, got {list(arr.shape)}")
        if not np.isfinite(arr).all():
            raise TrajectoryError(f"{key}: contains NaN or infinity")


def _expect(a: Mapping[str, np.ndarray], key: str, shape: tuple, dtype: Any) -> None:
    arr = a[key]
    if tuple(arr.shape) != tuple(shape):
        raise TrajectoryError(f"{key}: expected shape {list(shape)}, got {list(arr.shape)}")
    if arr.dtype.type is not dtype:
        raise TrajectoryError(f"{key}: expected dtype {np.dtype(dtype)}, got {arr.dtype}")
