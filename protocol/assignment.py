"""What the learner tells an actor to run: the ``assignment`` of WELCOME and TASK_ASSIGNMENT.

``None`` on the wire means "no task now: wait". :meth:`TaskAssignment.from_wire` checks every key, so
an actor can log and ignore a bad assignment instead of failing deep inside environment construction.
The model block travels as the plain mapping the learner built the network from.
"""
from __future__ import annotations

import math
from dataclasses import MISSING, asdict, dataclass, fields
from typing import Any, Callable, Mapping, Optional

from protocol.errors import ProtocolError

MODES = ("train", "eval")
EXPLORATION_STOPS = ("never", "goal_seen")  # env.exploration_stop; actors.envs.exploration.STOPS and the schema's
# Literal repeat it (the layering keeps them apart) and a test pins the three together


@dataclass(frozen=True)
class EvalTask:
    """A further task of an evaluation job: what the actor needs to build its environments (the model,
    observation, spaces and action union are the assignment's)."""

    task: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    max_episode_steps: Optional[int]


@dataclass(frozen=True)
class EvalSpec:
    """An evaluation job: which round, how many episodes, greedy actions or sampled.

    ``both``: run ``episodes`` in the other mode as well (the actor tags each episode's mode:
    :data:`protocol.episodes.EVAL_GREEDY` or ``"eval"`` for sampled). ``also``: the job's other tasks,
    evaluated beside the assignment's own, each with the same plan of episodes, their environments stepped
    together in one batched forward (``curriculum.evaluation.tasks_per_actor``)."""

    round: int
    episodes: int
    greedy: bool = False
    both: bool = False
    also: tuple[EvalTask, ...] = ()


@dataclass(frozen=True)
class TaskAssignment:
    """Everything an actor needs to run one task of one run (see the module docstring)."""

    run: str
    task: str
    env_id: str
    env_kwargs: Mapping[str, Any]
    max_episode_steps: Optional[int]
    observation: str
    envs: int
    unroll_length: int
    threads: int
    model: Mapping[str, Any]
    model_rev: int
    spaces: Mapping[str, Any]
    union: Optional[Mapping[str, Any]]
    mode: str
    seed: int
    smoothness_weight: float
    param_wait_s: float
    eval: Optional[EvalSpec] = None
    # training tasks the actor keeps alive when it is moved to another task (``actors.park_tasks``): a task it
    # returns to resumes with its environments, episodes and terrain-curriculum levels where they stopped
    park_tasks: int = 0
    # on-policy actors (param_wait_s > 0): unrolls the actor may have outstanding at the learner when it starts
    # the next one (``actors.lead_unrolls``; 0: every unroll is made by the weights it is trained with)
    lead_unrolls: int = 0
    # MiniHack training tasks: the reward per newly seen map cell (``env.exploration_bonus``; 0: none)
    exploration_bonus: float = 0.0
    # when an episode's bonus ends (``env.exploration_stop``: never, or once the goal is on the map)
    exploration_stop: str = "never"

    @property
    def key(self) -> tuple:
        """What identifies the environments and model this assignment needs (a change means a rebuild)."""
        also = tuple(t.task for t in self.eval.also) if self.eval else ()
        return self.run, self.task, self.mode, self.eval.round if self.eval else None, also, self.model_rev

    def to_wire(self) -> dict[str, Any]:
        """Plain msgpack-able data."""
        out = asdict(self)
        out["env_kwargs"], out["model"], out["spaces"] = dict(self.env_kwargs), dict(self.model), dict(self.spaces)
        out["union"] = dict(self.union) if self.union is not None else None
        if out["eval"] is not None:  # asdict leaves a tuple of maps; the wire has lists (msgpack's arrays)
            out["eval"]["also"] = [dict(t, env_kwargs=dict(t["env_kwargs"])) for t in out["eval"]["also"]]
        return out

    @classmethod
    def from_wire(cls, data: Any) -> "TaskAssignment":
        """Check and read :meth:`to_wire` output.

        Raises:
            ProtocolError: naming the key that is missing, unknown or of the wrong type.
        """
        if not isinstance(data, dict):
            raise ProtocolError(f"assignment: expected a map, got {type(data).__name__}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(str(k) for k in data if k not in names)
        if unknown:
            raise ProtocolError(f"assignment: unknown keys {unknown}")
        values: dict[str, Any] = {}
        for name in names:
            if name not in data:
                if name in _OPTIONAL:  # absent on the wire from learners that predate the key
                    values[name] = _OPTIONAL[name]
                    continue
                raise ProtocolError(f"assignment: missing key {name!r}")
            check, want = _CHECKS[name]
            if not check(data[name]):
                raise ProtocolError(f"assignment: {name!r} must be {want}, got {data[name]!r}")
            values[name] = data[name]
        if values["mode"] == "eval" and data.get("eval") is None:
            raise ProtocolError("assignment: 'eval' is required when mode is 'eval'")
        if values["eval"] is not None:
            values["eval"] = _eval_from_wire(values["eval"])
            labels = [values["task"], *(t.task for t in values["eval"].also)]
            if len(set(labels)) != len(labels):
                raise ProtocolError(f"assignment: an evaluation job names a task twice: {labels}")
        values["smoothness_weight"] = float(values["smoothness_weight"])
        values["param_wait_s"] = float(values["param_wait_s"])
        values["exploration_bonus"] = float(values["exploration_bonus"])
        return cls(**values)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _pos_int(v: Any) -> bool:
    return _is_int(v) and v >= 1


def _finite(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _nonempty_str(v: Any) -> bool:
    return isinstance(v, str) and bool(v)


def _str_map(v: Any) -> bool:
    return isinstance(v, dict) and all(isinstance(k, str) for k in v)


_CHECKS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "run": (_nonempty_str, "a non-empty string"),
    "task": (_nonempty_str, "a non-empty string"),
    "env_id": (_nonempty_str, "a non-empty string"),
    "env_kwargs": (_str_map, "a map with string keys"),
    "max_episode_steps": (lambda v: v is None or _pos_int(v), "a positive integer or null"),
    "observation": (_nonempty_str, "a non-empty string"),
    "envs": (_pos_int, "a positive integer"),
    "unroll_length": (_pos_int, "a positive integer"),
    "threads": (_pos_int, "a positive integer"),
    "model": (_str_map, "a map with string keys"),
    "model_rev": (lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
    "spaces": (_str_map, "a map with string keys"),
    "union": (lambda v: v is None or _str_map(v), "a map with string keys or null"),
    "mode": (lambda v: v in MODES, f"one of {list(MODES)}"),
    "seed": (_is_int, "an integer"),
    "smoothness_weight": (_finite, "a finite number"),
    "param_wait_s": (lambda v: _finite(v) and v >= 0, "a finite non-negative number"),
    "eval": (lambda v: v is None or isinstance(v, dict), "a map or null"),
    "park_tasks": (lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
    "lead_unrolls": (lambda v: _is_int(v) and v >= 0, "a non-negative integer"),
    "exploration_bonus": (lambda v: _finite(v) and v >= 0, "a finite non-negative number"),
    "exploration_stop": (lambda v: v in EXPLORATION_STOPS, f"one of {list(EXPLORATION_STOPS)}"),
}
# keys a learner that predates them leaves out: the fields with a default take it
_OPTIONAL: dict[str, Any] = {f.name: f.default for f in fields(TaskAssignment) if f.default is not MISSING}


def _eval_from_wire(data: Mapping[str, Any]) -> EvalSpec:
    unknown = sorted(str(k) for k in data if k not in ("round", "episodes", "greedy", "both", "also"))
    if unknown:
        raise ProtocolError(f"assignment: eval has unknown keys {unknown}")
    for key, check, want in (("round", _is_int, "an integer"), ("episodes", _pos_int, "a positive integer")):
        if key not in data:
            raise ProtocolError(f"assignment: eval is missing {key!r}")
        if not check(data[key]):
            raise ProtocolError(f"assignment: eval {key!r} must be {want}, got {data[key]!r}")
    flags = {k: data.get(k, False) for k in ("greedy", "both")}
    for k, v in flags.items():
        if not isinstance(v, bool):
            raise ProtocolError(f"assignment: eval {k!r} must be a boolean, got {v!r}")
    also = data.get("also", [])
    if not isinstance(also, (list, tuple)):
        raise ProtocolError(f"assignment: eval 'also' must be a list of tasks, got {also!r}")
    return EvalSpec(data["round"], data["episodes"], flags["greedy"], flags["both"],
                    tuple(_eval_task_from_wire(i, t) for i, t in enumerate(also)))


_EVAL_TASK_KEYS = ("task", "env_id", "env_kwargs", "max_episode_steps")


def _eval_task_from_wire(index: int, data: Any) -> EvalTask:
    where = f"assignment: eval 'also' [{index}]"
    if not isinstance(data, dict):
        raise ProtocolError(f"{where}: expected a map, got {type(data).__name__}")
    unknown = sorted(str(k) for k in data if k not in _EVAL_TASK_KEYS)
    if unknown:
        raise ProtocolError(f"{where}: unknown keys {unknown}")
    for key in _EVAL_TASK_KEYS:
        if key not in data:
            raise ProtocolError(f"{where}: missing key {key!r}")
        check, want = _CHECKS[key]
        if not check(data[key]):
            raise ProtocolError(f"{where}: {key!r} must be {want}, got {data[key]!r}")
    return EvalTask(data["task"], data["env_id"], dict(data["env_kwargs"]), data["max_episode_steps"])
