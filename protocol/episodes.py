"""Episode statistics on the wire: one finished episode, and an evaluator's report of several.

Training episodes ride inside the TRAJECTORY of the unroll they finished in (see
:mod:`protocol.trajectory`); evaluation episodes come as an :class:`EvalReport` in a METRICS message on
the control socket. Both name the run they belong to, so a learner drops those of another run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

from protocol.errors import ProtocolError

EVAL_GREEDY = "eval-greedy"
MODES = ("train", "eval", EVAL_GREEDY)  # "eval": an evaluation episode of sampled actions; EVAL_GREEDY: argmax


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass(frozen=True)
class EpisodeStat:
    """One finished episode of one environment.

    Attributes:
        task: label of the task it ran.
        episode_return: undiscounted return (``"return"`` on the wire).
        length: steps.
        success: whether the environment reported success.
        mode: ``"train"``, ``"eval"`` (evaluation, sampled actions) or ``"eval-greedy"`` (evaluation,
            greedy actions).
        extras: per-episode means of reward components (``"reward/<term>"``), ``"progress"`` and a training
            curriculum's state at the episode (``"curriculum/<name>"``, e.g. the terrain level).
    """

    task: str
    episode_return: float
    length: int
    success: bool = False
    mode: str = "train"
    extras: Mapping[str, float] = field(default_factory=dict)

    def to_wire(self) -> dict[str, Any]:
        """Plain msgpack-able data."""
        return {"task": self.task, "return": float(self.episode_return), "length": int(self.length),
                "success": bool(self.success), "mode": self.mode,
                "extras": {str(k): float(v) for k, v in self.extras.items()}}

    @classmethod
    def from_wire(cls, data: Any) -> "EpisodeStat":
        """Check and read :meth:`to_wire` output.

        Raises:
            ProtocolError: naming the field that is missing or of the wrong type or value.
        """
        if not isinstance(data, dict):
            raise ProtocolError(f"episode: expected a map, got {type(data).__name__}")
        unknown = sorted(set(map(str, data)) - {"task", "return", "length", "success", "mode", "extras"})
        if unknown:
            raise ProtocolError(f"episode: unknown fields {unknown}")
        for key in ("task", "return", "length"):
            if key not in data:
                raise ProtocolError(f"episode: missing field {key!r}")
        task, ret, length = data["task"], data["return"], data["length"]
        if not isinstance(task, str) or not task:
            raise ProtocolError(f"episode: 'task' must be a non-empty string, got {task!r}")
        if not _is_number(ret) or not math.isfinite(ret):
            raise ProtocolError(f"episode: 'return' must be a finite number, got {ret!r}")
        if not _is_int(length) or length < 0:
            raise ProtocolError(f"episode: 'length' must be a non-negative integer, got {length!r}")
        success = data.get("success", False)
        if not isinstance(success, bool):
            raise ProtocolError(f"episode: 'success' must be a boolean, got {success!r}")
        mode = data.get("mode", "train")
        if mode not in MODES:
            raise ProtocolError(f"episode: 'mode' must be one of {list(MODES)}, got {mode!r}")
        extras = data.get("extras", {})
        if not isinstance(extras, dict):
            raise ProtocolError(f"episode: 'extras' must be a map, got {type(extras).__name__}")
        for k, v in extras.items():
            if not isinstance(k, str) or not (k.startswith(("reward/", "curriculum/")) or k == "progress"):
                raise ProtocolError(f"episode: extras key {k!r} is not 'reward/<term>', 'curriculum/<name>' "
                                    "or 'progress'")
            if not _is_number(v) or not math.isfinite(v):
                raise ProtocolError(f"episode: extras[{k!r}] must be a finite number, got {v!r}")
        return cls(task, float(ret), int(length), success, mode, {k: float(v) for k, v in extras.items()})


def episodes_from_wire(data: Any, what: str = "episodes") -> tuple[EpisodeStat, ...]:
    """A list of :meth:`EpisodeStat.to_wire` maps, checked (the error names the item's position)."""
    if not isinstance(data, list):
        raise ProtocolError(f"{what}: expected a list, got {type(data).__name__}")
    out = []
    for i, item in enumerate(data):
        try:
            out.append(EpisodeStat.from_wire(item))
        except ProtocolError as exc:
            raise ProtocolError(f"{what}[{i}]: {exc}") from None
    return tuple(out)


@dataclass(frozen=True)
class EvalReport:
    """Evaluation episodes an actor finished for one round of one task (``meta["eval"]`` of METRICS).

    Attributes:
        run: the run id of the assignment the episodes were played for.
        round: the evaluation round (the step it was due at).
        task: task label.
        episodes: the finished episodes (mode ``"eval"`` or ``"eval-greedy"``: how they were played).
    """

    run: str
    round: int
    task: str
    episodes: tuple[EpisodeStat, ...] = ()

    def to_wire(self) -> dict[str, Any]:
        """Plain msgpack-able data."""
        return {"run": self.run, "round": int(self.round), "task": self.task,
                "episodes": [e.to_wire() for e in self.episodes]}

    @classmethod
    def from_wire(cls, data: Any) -> "EvalReport":
        """Check and read :meth:`to_wire` output.

        Raises:
            ProtocolError: naming the field that is missing or wrong.
        """
        if not isinstance(data, dict):
            raise ProtocolError(f"eval report: expected a map, got {type(data).__name__}")
        for key, ok, want in (("run", lambda v: isinstance(v, str), "a string"),
                              ("round", _is_int, "an integer"),
                              ("task", lambda v: isinstance(v, str), "a string")):
            if key not in data:
                raise ProtocolError(f"eval report: missing field {key!r}")
            if not ok(data[key]):
                raise ProtocolError(f"eval report: {key!r} must be {want}, got {data[key]!r}")
        episodes = episodes_from_wire(data.get("episodes", []), "eval report: episodes")
        for i, ep in enumerate(episodes):
            if ep.mode not in ("eval", EVAL_GREEDY):
                raise ProtocolError(f"eval report: episodes[{i}]: 'mode' must be 'eval' or {EVAL_GREEDY!r}, "
                                    f"got {ep.mode!r}")
        return cls(data["run"], data["round"], data["task"], episodes)
