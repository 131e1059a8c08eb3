"""The learner's side of CURVE (issue 12): its authenticator, the rule for binding, and what each role may do.

:class:`LearnerAuth` owns the one :class:`~protocol.auth.Authenticator` of the learner's context when it
was given a key directory (``dpnet learner --keys DIR``); without one it is inert and every socket is
plain TCP. Its :attr:`LearnerAuth.security` goes to all four of the learner's sockets, so a client
whose key is not ``actor.key`` or ``admin.key`` is refused during the handshake and counted
(``unauthenticated``). Accepted clients carry their key's role on every message; :func:`denied` says
which requests a role may not make, and the control server answers those with an ERROR.

:func:`check_bind` is the rule that a learner serves a non-loopback address only with keys, or with an
explicit ``--insecure``.
"""
from __future__ import annotations

import logging
import threading
from typing import Optional

import zmq

from protocol.auth import Authenticator, AuthError, Security, load_server_keys
from protocol.endpoints import is_loopback
from protocol.messages import Kind

log = logging.getLogger(__name__)

# what each role may ask on the control socket; anything else is for admins only
ACTOR_KINDS = frozenset({Kind.HELLO, Kind.HEARTBEAT, Kind.GOODBYE, Kind.METRICS, Kind.STATUS})
# roles whose trajectories and reports the learner takes (the ZAP handler admits no others)
TRAJECTORY_ROLES = frozenset({"actor", "admin"})


def denied(role: Optional[str], kind: Kind) -> Optional[str]:
    """Why a client whose key has ``role`` may not send ``kind`` on the control socket, or None if it may.

    ``role`` None is a plain (not CURVE) socket: no roles, everything allowed, as before keys existed.
    """
    if role is None or role == "admin":
        return None
    if role == "actor" and kind in ACTOR_KINDS:
        return None
    return (f"the key's role {role!r} may not send {kind.name}: only an admin key may "
            "(use admin.key_secret from the learner's key directory: dpnet ... --keys DIR)")


def check_bind(address: str, keys: Optional[str], insecure: bool) -> Optional[str]:
    """The error text for serving ``address`` without ``keys`` on a non-loopback address without
    ``insecure``; None when allowed (a warning is logged for the insecure non-loopback case)."""
    if keys or is_loopback(address):
        return None
    if not insecure:
        return (f"refusing to bind {address} without authentication: anyone who can reach it could "
                "submit runs and send data. Pass --keys DIR (make them with `dpnet keys generate DIR`), "
                "bind a loopback address, or pass --insecure to serve plain TCP anyway")
    log.warning("serving %s WITHOUT authentication or encryption (--insecure): anyone who can reach "
                "it can submit, cancel and send trajectories", address)
    return None


class LearnerAuth:
    """The learner's CURVE state: inert without a key directory, else a running authenticator.

    Args:
        ctx: the learner's context (one authenticator per context).
        keys: the key directory (``learner.key_secret`` plus ``actor.key`` / ``admin.key``), or None.

    Raises:
        AuthError: if the key files are missing or malformed, or the authenticator cannot start.
    """

    def __init__(self, ctx: zmq.Context, keys: Optional[str] = None) -> None:
        self.keys_dir = keys
        self.authenticator: Optional[Authenticator] = None
        self._lock = threading.Lock()
        self._denied = 0
        self._refused_unrolls = 0
        if keys:
            server = load_server_keys(keys)
            self.authenticator = Authenticator(ctx, server).start()
            log.info("CURVE on: clients need a key of %s from %s",
                     " or ".join(sorted(set(server.clients.values()))), keys)

    @property
    def enabled(self) -> bool:
        """Whether the learner's sockets are CURVE-secured."""
        return self.authenticator is not None

    @property
    def security(self) -> Optional[Security]:
        """``security=`` for the learner's sockets (None: plain TCP)."""
        return self.authenticator.security if self.authenticator is not None else None

    def denied_request(self) -> None:
        """Count a control request refused because of its key's role."""
        with self._lock:
            self._denied += 1

    def refused_unroll(self) -> None:
        """Count a trajectory from a role that may not send them (dropped before the accounting)."""
        with self._lock:
            self._refused_unrolls += 1

    def counts(self) -> dict[str, int]:
        """``unauthenticated`` (refused handshakes), ``denied`` (requests refused for the role) and
        ``refused_unrolls``, for STATUS's protocol block and the metrics."""
        with self._lock:
            out = {"denied": self._denied, "refused_unrolls": self._refused_unrolls}
        out["unauthenticated"] = self.authenticator.unauthenticated if self.authenticator is not None else 0
        return out

    def stop(self) -> None:
        """Stop the authenticator (before ``ctx.term()``); idempotent."""
        if self.authenticator is not None:
            self.authenticator.stop()


__all__ = ["ACTOR_KINDS", "AuthError", "LearnerAuth", "TRAJECTORY_ROLES", "check_bind", "denied"]
