"""benchmarks/dpnet_cost.py measures the shipped quick DPNet and its plain twin: the figures it reports are
those of the two networks (parameters, convolutions, FLOPs) and its operator shares are shares."""
from __future__ import annotations

import pytest

from benchmarks.dpnet_cost import NETWORKS, measure

pytestmark = pytest.mark.timeout(300)


@pytest.mark.parametrize("name, params, convs", [("dpnet", 274_508, 10), ("dpnet proc1", 274_525, 6),
                                                   ("plain twin", 272_132, 2)])
def test_measure_reports_the_networks_own_figures(name: str, params: int, convs: int) -> None:
    r = measure(name, NETWORKS[name], 0.2, 1, False)
    assert (r["parameters"], r["convolutions"]) == (params, convs)  # the counts the model files' headers give
    assert r["learner_samples_per_s"] > 0 and r["actor_forward16_us"] > 0 and r["flops_per_sample"] > 0
    shares = [o["share"] for o in r["learner_ops"]]
    assert shares == sorted(shares, reverse=True) and 0 < sum(shares) <= 1.0 + 1e-9
    assert any(o["op"] == "aten::convolution_backward" for o in r["learner_ops"])
