"""Message kinds, the protocol version and the decoded message type.

The protocol version is the wire format's own number (not the package version); bump it on any
incompatible change of the header layout or of a kind's meaning.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

import numpy as np

PROTOCOL_VERSION = 1

#: Largest message accepted by default (header + all array frames), in bytes.
DEFAULT_MAX_MESSAGE_BYTES = 512 * 1024 * 1024
#: Largest msgpack header accepted, in bytes.
MAX_HEADER_BYTES = 1024 * 1024

#: dtypes allowed in array frames (numpy ``dtype.str`` of little-endian / byte types).
ALLOWED_DTYPES = frozenset(
    np.dtype(t).str for t in ("bool", "uint8", "int8", "int16", "uint16", "int32", "int64", "float16", "float32", "float64")
)


class Kind(enum.IntEnum):
    """Every message kind on the wire. Dispatch is on this enum, never on strings."""

    HELLO = 1  # actor/CLI -> learner: protocol check, ask for an id
    WELCOME = 2  # learner -> actor: id, incarnation, task, model spec, parameter version
    HEARTBEAT = 3  # both directions on the control channel
    TRAJECTORY = 4  # actor -> learner: one unroll of E environments
    PARAMETERS = 5  # learner -> actors: (version, weights)
    TASK_ASSIGNMENT = 6  # learner -> actor: run this task now
    METRICS = 7  # learner -> watchers
    SUBMIT = 8  # CLI -> learner: a curriculum to queue
    STATUS = 9  # CLI -> learner: ask; learner -> CLI: answer
    CANCEL = 10  # CLI -> learner: cancel a queued/running curriculum
    REPLY = 11  # learner -> CLI: generic answer to submit/cancel
    ERROR = 12  # either way: the request was refused, with a reason
    GOODBYE = 13  # actor -> learner: leaving, with its final sent count
    SHUTDOWN = 14  # learner -> actors: the run is over, exit cleanly


@dataclass
class Message:
    """A decoded message.

    Attributes:
        kind: the message kind.
        sender: sender id (actor id, ``"learner"``, a CLI id).
        incarnation: the sender's incarnation number (a restarted actor gets a new one).
        seq: per-sender sequence number.
        policy_version: parameter version the payload refers to (the one that produced an unroll,
            or the version of published weights).
        meta: small msgpack-able mapping (task name, episode statistics, ...).
        arrays: named numpy arrays; decoded arrays are read-only views on the received frames.
    """

    kind: Kind
    sender: str = ""
    incarnation: int = 0
    seq: int = 0
    policy_version: int = 0
    meta: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
