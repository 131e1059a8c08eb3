"""Batch assembly from several unrolls: columns, truncations, masks, and which unrolls a batch finishes."""
from __future__ import annotations

import numpy as np
import torch

from learner.transport.batching import ColumnQueue
from protocol.trajectory import TrajectorySpec

T, A = 4, 5
SPEC = TrajectorySpec(T, (2, 2), np.dtype(np.int16), "categorical", A)


def test_batches_cut_across_unrolls_keep_columns_and_truncations(make_trajectory) -> None:
    q = ColumnQueue(batch_size=4)
    m1 = make_trajectory(SPEC, 3, seed=100, sender="a", trunc_at=[(1, 2)], version=7, legal=[0, 1, 2])
    m2 = make_trajectory(SPEC, 3, seed=200, sender="b", incarnation=1, task="u", trunc_at=[(2, 0), (3, 1)],
                         version=9, legal=[0, 1, 2])
    for m in (m1, m2):
        q.add(m)
    batch = q.pop_batch()
    assert batch.sources == (("a", 0),) and q.columns == 2  # m2's last columns are not in it: not its batch
    assert batch.run_id == "run"
    assert batch.obs.shape == (T + 1, 4, 2, 2)
    np.testing.assert_array_equal(batch.obs[:, :3].numpy(), m1.obs)
    np.testing.assert_array_equal(batch.obs[:, 3].numpy(), m2.obs[:, 0])
    np.testing.assert_array_equal(batch.rewards[:, 3].numpy(), m2.rewards[:, 0])
    assert batch.tasks == ["t", "t", "t", "u"] and batch.versions.tolist() == [7, 7, 7, 9]
    # truncations of m1 column 2 -> batch column 2; m2 column 0 -> batch column 3; m2 column 1 not in this batch
    assert sorted(map(tuple, batch.trunc_index.tolist())) == [(1, 2), (2, 3)]
    assert batch.trunc_obs.shape == (2, 2, 2)
    assert batch.mask.shape == (4, A) and not batch.mask[:, 3:].any()
    assert not q.ready()  # only 2 columns left
    m3 = make_trajectory(SPEC, 3, seed=300, sender="c")
    q.add(m3)
    b2 = q.pop_batch()
    assert b2.sources == (("b", 1),) and q.columns == 1  # m2's last columns went into b2
    assert b2.trunc_index.tolist() == [[3, 0]]  # m2 column 1 is now the batch's column 0
    assert q.drain() == [m3] and q.columns == 0


def test_sub_batches_and_moves_keep_run_and_sources(make_trajectory) -> None:
    q = ColumnQueue(batch_size=2)
    q.add(make_trajectory(SPEC, 2, run_id="r", sender="x", incarnation=3))
    batch = q.pop_batch()
    for sub in (batch.columns(torch.tensor([1])), batch.to(torch.device("cpu"))):
        assert sub.run_id == "r" and sub.sources == (("x", 3),)
