"""benchmarks/compare_revisions.py: the paired change and its interval."""

from __future__ import annotations

import pytest

from benchmarks import _common, compare_revisions


def test_paired_change_is_the_median_paired_speed_up_with_its_interval():
    # base / head per pair: 2.0, 1.0, 1.5 -> +100 %, 0 %, +50 %; the median is +50 %.
    change = compare_revisions.paired_change([2.0, 2.0, 3.0], [1.0, 2.0, 2.0])
    assert change["change_pct"] == 50.0
    low, high = change["change_pct_interval"]
    assert 0.0 <= low <= 50.0 <= high <= 100.0
    assert change["change_pct_interval"] == _common.median_interval([100.0, 0.0, 50.0], 1)
    # A slower head is a negative change; a pair at half the box's speed changes nothing.
    slower = compare_revisions.paired_change([1.0, 2.0], [1.25, 2.5])
    assert slower == {"change_pct": -20.0, "change_pct_interval": [-20.0, -20.0]}
    with pytest.raises(ValueError):
        compare_revisions.paired_change([1.0, 2.0], [1.0])
