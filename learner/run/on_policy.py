"""Whom an on-policy learner needs an unroll from (``actors.wait_for_new_params``).

Its PARAMETERS messages carry the answer as ``need`` (:meth:`learner.run.state.Run.parameters_message`);
the actors' side of the rule is :mod:`actors.param_wait`.
"""
from __future__ import annotations

from typing import Collection, Mapping, Optional, Sequence

from curricula.allocation import ActorJob


def needed_actors(on_policy: bool, assignments: Mapping[str, ActorJob], alive: Sequence[str],
                  holding: Collection[str], last_seq: Mapping[str, int]) -> Optional[dict[str, int]]:
    """Which training actors the learner needs an unroll from now; None when the actors do not wait for
    new weights (``on_policy`` false).

    The ``alive`` actors on a training assignment (``assignments``) whose earlier unroll is not
    ``holding`` (waiting untrained at the learner: :meth:`learner.transport.receiver.TrajectoryReceiver.standing`);
    all of them when every one is held (the batch needs more than one unroll each). Each maps to the
    sequence number of its newest unroll received (``last_seq``; -1: none), so that an actor can tell
    whether the message was sent before its newest unroll arrived. An actor left out waits for the next
    weights even when the learner re-publishes: its next unroll would go into a later batch, one version
    behind, and such an extra unroll, once queued, stays queued (every version then consumes and receives
    as many unrolls as there are actors).
    """
    if not on_policy:
        return None
    training = _training(assignments, alive)
    need = [n for n in training if n not in holding] or training
    return {n: int(last_seq.get(n, -1)) for n in need}


def standing_of(lead_unrolls: int, assignments: Mapping[str, ActorJob], alive: Sequence[str],
                held: Mapping[str, int], last_seq: Mapping[str, int]) -> Optional[dict[str, tuple[int, int]]]:
    """Where every alive training actor's unrolls stand: ``(newest sequence number received, unrolls held
    untrained)``; None without ``actors.lead_unrolls`` (the actors then follow ``need`` alone). An actor
    with a lead counts its outstanding unrolls from it (:func:`actors.param_wait.outstanding`)."""
    if lead_unrolls <= 0:
        return None
    return {n: (int(last_seq.get(n, -1)), int(held.get(n, 0))) for n in _training(assignments, alive)}


def _training(assignments: Mapping[str, ActorJob], alive: Sequence[str]) -> list[str]:
    """The ``alive`` actors on a training assignment, in that order."""
    return [n for n in alive if (a := assignments.get(n)) is not None and a.mode == "train"]
