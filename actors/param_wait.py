"""The on-policy wait rule (``actors.wait_for_new_params``): when an actor may start its next unroll.

An actor that waits for new weights sends one unroll per policy version. The learner's PARAMETERS
messages of such a run carry ``need``: the training actors whose next unroll it wants now, those with no
earlier unroll waiting untrained at the learner (all of them when every one has one there: the batch
needs more than one unroll each; :func:`learner.run.on_policy.needed_actors`), each with the sequence
number of its newest unroll the learner had received. An actor is *needed* when it is listed and the
learner had its newest unroll; otherwise that unroll is in the next batch (or on its way there), and an
unroll made now would go into a later batch, one version behind, and would stay there (each version then
consumes and receives one unroll per actor). A needed actor starts on new weights; one that is not waits
for the weights after them (``param_wait_s`` at the latest). The learner also re-publishes unchanged
weights every second it waits without a full batch: two re-publishes that say the actor is needed
release it on the same weights (the learner cannot fill its batch without it). Re-publishes sent before
its newest unroll arrived (read late, e.g. by an actor that was stopped) do not count. A learner that
does not say (``need`` absent) leaves the older rule: new weights or two re-publishes release an actor.

With ``actors.lead_unrolls`` L > 0 an actor may run ahead of the learner by L unrolls: it collects its
next unroll on the weights it holds while the learner trains on the batch before (collection and the
PPO epochs overlap; each unroll is then trained up to L versions after the weights that made it). Such
a learner's messages also carry ``standing``: every training actor with the sequence number of its
newest unroll received and how many of its unrolls the learner holds untrained. The actor counts its
*outstanding* unrolls (those held, plus those it sent after the newest the learner had received) and
starts when at most L are outstanding (:func:`may_lead`), or after two re-publishes of unchanged weights
(as above), or after ``param_wait_s``.
"""
from __future__ import annotations

from typing import Any, Mapping, Optional

#: Re-publishes of unchanged weights since an actor's last unroll that release it (when it is needed).
REPUBLISHES_TO_RELEASE = 2


def read_need(meta: Mapping[str, Any]) -> Optional[dict[str, int]]:
    """A PARAMETERS message's ``need`` (actor name -> newest sequence number received); None when it has
    none or a malformed one (an off-policy run, an older learner: the older rule holds)."""
    need = meta.get("need")
    if not isinstance(need, dict):
        return None
    if not all(isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool) for k, v in need.items()):
        return None
    return dict(need)


def is_needed(need: Optional[Mapping[str, int]], name: str, last_sent: int) -> Optional[bool]:
    """Whether the learner that sent ``need`` (:func:`read_need`) needs actor ``name``'s next unroll, given
    the sequence number of its newest unroll sent (``last_sent``, -1: none); None: it did not say."""
    if need is None:
        return None
    return name in need and need[name] >= last_sent


def may_unroll(version: int, last: int, needed: Optional[bool], republished: int) -> bool:
    """Whether an on-policy actor may start an unroll now (the deadline ``param_wait_s`` aside).

    ``version``: the weights it holds; ``last``: those of its previous unroll; ``needed``: what the
    newest PARAMETERS message says of it (:func:`is_needed`); ``republished``: re-publishes of unchanged
    weights since it sent its previous unroll that counted (:func:`counts_as_republish`).
    """
    if needed is False:
        return False  # the learner holds an unroll of ours for the next batch: wait for the weights after it
    return version > last or republished >= REPUBLISHES_TO_RELEASE


def counts_as_republish(needed: Optional[bool]) -> bool:
    """Whether a re-publish of unchanged weights counts towards releasing the actor: unless the learner
    says it does not need the actor or sent it before the actor's newest unroll arrived."""
    return needed is not False


def read_standing(meta: Mapping[str, Any]) -> Optional[dict[str, tuple[int, int]]]:
    """A PARAMETERS message's ``standing`` (actor name -> [newest sequence number received, unrolls held
    untrained]); None when it has none or a malformed one (the ``need`` rule holds)."""
    standing = meta.get("standing")
    if not isinstance(standing, dict):
        return None
    out: dict[str, tuple[int, int]] = {}
    for name, value in standing.items():
        if not (isinstance(name, str) and isinstance(value, (list, tuple)) and len(value) == 2
                and all(isinstance(v, int) and not isinstance(v, bool) for v in value) and value[1] >= 0):
            return None
        out[name] = (int(value[0]), int(value[1]))
    return out


def outstanding(standing: Optional[Mapping[str, tuple[int, int]]], name: str, last_sent: int) -> Optional[int]:
    """Unrolls of actor ``name`` not yet trained, as far as the message that carried ``standing`` tells:
    those it held plus those sent after the newest it had received (``last_sent``: the sequence number of
    the actor's newest unroll, -1: none). None: the message does not list the actor."""
    if standing is None or name not in standing:
        return None
    received, held = standing[name]
    return held + max(0, last_sent - received)


def may_lead(pending: Optional[int], lead: int, republished: int) -> Optional[bool]:
    """Whether an actor with ``lead`` (> 0) unrolls of lead may start one now: at most ``lead`` of its
    unrolls outstanding (``pending``, :func:`outstanding`), or two counted re-publishes of unchanged
    weights. None: the message says nothing of it (the ``need`` rule decides)."""
    if pending is None:
        return None
    return pending <= lead or republished >= REPUBLISHES_TO_RELEASE
