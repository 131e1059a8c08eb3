"""Size caps on what a peer may send: enforced by libzmq before a frame is read into memory.

``ZMQ_MAXMSGSIZE`` limits each *frame* (message part) a socket accepts; a peer that sends a larger one is
disconnected while the frame's length prefix is read, so the frame is never buffered (it reconnects, and
its message is lost). libzmq applies the option to connections made through a later ``bind``/``connect``
only, and an ``unbind`` keeps the connections it accepted, so a socket whose cap changes is closed and made
again (:func:`bind_retrying`): its peers reconnect, with the new cap.

The caps:

- the learner's trajectory PULL: :func:`trajectory_frame_cap` of the current run's shapes (the largest
  array frame of an unroll of up to ``ENVS_HEADROOM`` times the run's environments per actor, at least
  ``MIN_ENVS``), and ``IDLE_FRAME_BYTES`` between runs;
- the learner's control ROUTER: ``CONTROL_FRAME_BYTES`` (a control message is its msgpack header, which
  :func:`protocol.codec.decode` limits to ``MAX_HEADER_BYTES``: a SUBMIT carries its YAML there);
- an actor's parameter SUB: ``PARAMETER_FRAME_BYTES`` (one frame per weight tensor).

Note that libzmq has no limit on the number of frames of one message; :func:`protocol.codec.decode`
still refuses a message over ``DEFAULT_MAX_MESSAGE_BYTES`` in total.
"""
from __future__ import annotations

import logging
import math
import time
from typing import Callable

import numpy as np
import zmq

from protocol.errors import TransportError
from protocol.messages import DEFAULT_MAX_MESSAGE_BYTES, MAX_HEADER_BYTES
from protocol.trajectory import TrajectorySpec

log = logging.getLogger(__name__)

#: The control socket's frame cap: twice the largest header :func:`protocol.codec.decode` accepts.
CONTROL_FRAME_BYTES = 2 * MAX_HEADER_BYTES
#: The trajectory socket's frame cap while no run is in progress (nothing is wanted then).
IDLE_FRAME_BYTES = 2 * MAX_HEADER_BYTES
#: An actor's parameter SUB: the largest weight tensor it accepts.
PARAMETER_FRAME_BYTES = 256 * 1024 * 1024
#: Unrolls of up to this many times the run's ``envs_per_actor`` fit (an actor's ``--envs`` may exceed it).
ENVS_HEADROOM = 8
#: ... and of at least this many environments.
MIN_ENVS = 256


def trajectory_frame_cap(spec: TrajectorySpec, envs_per_actor: int) -> int:
    """The largest frame a valid unroll of ``spec`` with up to ``max(ENVS_HEADROOM * envs_per_actor,
    MIN_ENVS)`` environments has (observations, actions or the header), capped at the decoder's limit."""
    envs = max(ENVS_HEADROOM * int(envs_per_actor), MIN_ENVS)
    obs_bytes = int(np.dtype(spec.obs_dtype).itemsize) * math.prod(spec.obs_shape)
    per_env = max((spec.unroll_length + 1) * obs_bytes,  # obs (trunc_obs has at most T rows per env)
                  spec.unroll_length * max(8, 4 * int(spec.num_actions)))  # int64 actions or float32 vectors
    return int(min(DEFAULT_MAX_MESSAGE_BYTES, max(MAX_HEADER_BYTES, envs * per_env) + MAX_HEADER_BYTES))


def bind_retrying(make: Callable[[], zmq.Socket], timeout_s: float = 5.0) -> zmq.Socket:
    """``make()`` (a :func:`protocol.sockets.make_socket` call that binds) until it succeeds: the listener of a
    socket closed just now may hold the port for a moment. Raises its TransportError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return make()
        except TransportError:
            if time.monotonic() >= deadline:
                raise
            time.sleep(0.01)
