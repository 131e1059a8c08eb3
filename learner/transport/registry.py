"""Bounds on the learner's actor registry: who may be evicted when it is full, and pruning between runs.

The control server (:mod:`learner.transport.control_server`) keeps one record per actor name. Forged
names must not grow it without bound, so it holds at most ``max_actors`` records. When a new name says
HELLO and the registry is full, the oldest record (in order of first HELLO) that is *evictable* goes:
one that said GOODBYE, one never heard from since its HELLO (no HEARTBEAT or report), or one not heard
from within the liveness window. When none is (every record is a live, heard-from actor), the HELLO is
refused. At the start of every run the records of actors that are gone, dead or never heard from are
dropped (:func:`prune`), so a flood before one run leaves nothing to the next.

An evicted actor that comes back is a new record (a new id, incarnation 0).
"""
from __future__ import annotations

from typing import Any, Mapping, MutableMapping, Optional

#: Actor records the control server keeps, by default.
DEFAULT_MAX_ACTORS = 1024


def evictable(rec: Any, now: float, liveness_s: float) -> bool:
    """Whether ``rec`` (an ``ActorRecord``) may make room: gone, never heard from, or not heard from lately."""
    return bool(rec.gone or not rec.heard or now - rec.last_seen > liveness_s)


def oldest_evictable(actors: Mapping[str, Any], now: float, liveness_s: float) -> Optional[str]:
    """The name of the oldest evictable record (insertion order: first HELLO first), or None."""
    for name, rec in actors.items():  # a flood's records are the oldest unheard ones: found at once
        if evictable(rec, now, liveness_s):
            return name
    return None


def prune(actors: MutableMapping[str, Any], now: float, liveness_s: float) -> list[str]:
    """Drop every record that said GOODBYE or was not heard from within ``liveness_s``; returns the names
    dropped. Live actors, heard from or just joined, stay."""
    gone = [n for n, r in actors.items() if r.gone or now - r.last_seen > liveness_s]
    for n in gone:
        del actors[n]
    return gone
