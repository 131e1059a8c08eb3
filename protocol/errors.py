"""The one exception type the wire raises."""
from __future__ import annotations


class ProtocolError(ValueError):
    """A message could not be decoded or failed validation.

    The text says what was wrong (which frame, which field, what was expected). Receivers count and
    drop such messages; they never crash a long-running process.
    """


class TransportError(ConnectionError):
    """A socket operation failed or timed out; the message says how to recover (usually: reconnect)."""
