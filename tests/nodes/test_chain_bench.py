"""The chain load test behind ``caustic-ros bench``: a driver and ``caustic-ros run`` in processes of their own."""

from __future__ import annotations

from pathlib import Path

import pytest
from live_ros import unique_domain_id

from caustic_ros.nodes.chain_bench import ChainCase, measure_chain

pytestmark = [pytest.mark.live, pytest.mark.slow]


def test_a_short_dive_played_twice_is_answered_in_both_passes_and_its_counters_are_read(tmp_path: Path) -> None:
    # Patient, so that a loaded test machine drops nothing as late: this counts, it does not time.
    case = ChainCase(width=160, height=120, rate_hz=5.0, pairs=6, passes=2, threads=1,
                     node_parameters=("segmenter:=threshold", "max_latency_s:=30.0"))
    result = measure_chain(case, domain_id=unique_domain_id())
    assert result.sent == 12
    assert result.answered_per_pass == (6, 6) and result.features == result.odometry == 12
    assert result.latency_median_ms is not None and 0 < result.latency_median_ms <= result.latency_max_ms
    feature_node = next(counters for name, counters in result.losses.items() if name.startswith("caustic_feature_node"))
    assert "inputs_dropped_unpaired" in feature_node and feature_node["inputs_received"] == 24
    assert not any(count for key, count in feature_node.items() if key.startswith("inputs_dropped_"))
    assert result.lost_in_transport == 0
    assert result.odometry_counts["time_jumps"] == "1"
    assert any("2 passes with stamps starting over" in line for line in result.lines())
