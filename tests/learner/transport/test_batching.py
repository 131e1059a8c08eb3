"""Unroll validation and batch assembly from several unrolls."""
from __future__ import annotations

import numpy as np
import pytest

from learner.transport.batching import ColumnQueue, UnrollError, UnrollSpec, check_unroll
from protocol.messages import Kind, Message

T, A = 4, 5
SPEC = UnrollSpec(T, (2, 2), np.dtype(np.int16), "categorical", A)


def unroll(E: int, base: int, trunc_at=(), task="t", version=0) -> Message:
    rng = np.random.default_rng(base)
    trunc = np.zeros((T, E), bool)
    for t, e in trunc_at:
        trunc[t, e] = True
    a = {
        "obs": (base + np.arange((T + 1) * E * 4).reshape(T + 1, E, 2, 2)).astype(np.int16),
        "actions": rng.integers(0, 3, (T, E)).astype(np.int64),
        "behaviour_logp": np.full((T, E), -1.0, np.float32),
        "rewards": np.tile(np.arange(E, dtype=np.float32) + base, (T, 1)),
        "terminated": np.zeros((T, E), bool),
        "truncated": trunc,
        "trunc_obs": np.full((len(trunc_at), 2, 2), base, np.int16),
        "trunc_index": np.asarray(trunc_at, np.int32).reshape(-1, 2),
        "mask": np.array([True, True, True, False, False]),
    }
    return Message(Kind.TRAJECTORY, sender="s", policy_version=version, meta={"task": task}, arrays=a)


def test_batches_cut_across_unrolls_keep_columns_and_truncations() -> None:
    q = ColumnQueue(batch_size=4)
    m1, m2 = unroll(3, 100, trunc_at=[(1, 2)], version=7), unroll(3, 200, trunc_at=[(2, 0), (3, 1)], task="u", version=9)
    for m in (m1, m2):
        q.add(m, check_unroll(m, SPEC))
    batch, done = q.pop_batch()
    assert done == [m1] and q.columns == 2
    assert batch.obs.shape == (T + 1, 4, 2, 2)
    np.testing.assert_array_equal(batch.obs[:, :3].numpy(), m1.arrays["obs"])
    np.testing.assert_array_equal(batch.obs[:, 3].numpy(), m2.arrays["obs"][:, 0])
    assert batch.tasks == ["t", "t", "t", "u"] and batch.versions.tolist() == [7, 7, 7, 9]
    # truncations of m1 column 2 -> batch column 2; m2 column 0 -> batch column 3; m2 column 1 not in this batch
    assert sorted(map(tuple, batch.trunc_index.tolist())) == [(1, 2), (2, 3)]
    assert batch.trunc_obs.shape == (2, 2, 2)
    assert batch.mask.shape == (4, A) and not batch.mask[:, 3:].any()
    assert not q.ready()  # only 2 columns left
    m3 = unroll(3, 300)
    q.add(m3, 3)
    b2, done2 = q.pop_batch()
    assert done2 == [m2] and q.columns == 1
    assert b2.trunc_index.tolist() == [[3, 0]]  # m2 column 1 is now the batch's column 0
    assert q.drain_messages() == [m3] and q.columns == 0


@pytest.mark.parametrize("breaker, text", [
    (lambda a: a.pop("rewards"), "missing"),
    (lambda a: a.__setitem__("obs", a["obs"][:-1]), "obs: expected shape"),
    (lambda a: a.__setitem__("obs", a["obs"].astype(np.int32)), "obs: expected dtype"),
    (lambda a: a.__setitem__("actions", a["actions"].astype(np.int32)), "actions: expected dtype"),
    (lambda a: a.__setitem__("actions", a["actions"] + 10), "actions: values must be"),
    (lambda a: a["actions"].__setitem__((0, 0), 4), "outside the task's legal set"),
    (lambda a: a["rewards"].__setitem__((0, 0), np.nan), "NaN"),
    (lambda a: a["terminated"].__setitem__((1, 2), True), "both set"),
    (lambda a: a.update(trunc_index=np.zeros((0, 2), np.int32), trunc_obs=np.zeros((0, 2, 2), np.int16)),
     "exactly the truncated steps"),
    (lambda a: a.__setitem__("trunc_index", np.array([[9, 0]], np.int32)), "outside the unroll"),
    (lambda a: a.__setitem__("mask", np.zeros(A, bool)), "no legal action"),
    (lambda a: a.pop("mask"), "legal-action mask"),
])
def test_unroll_that_does_not_fit_is_rejected(breaker, text) -> None:
    m = unroll(3, 0, trunc_at=[(1, 2)])
    breaker(m.arrays)
    with pytest.raises(UnrollError, match=text):
        check_unroll(m, SPEC)
