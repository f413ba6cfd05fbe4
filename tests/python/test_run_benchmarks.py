# SPDX-License-Identifier: GPL-3.0-or-later
"""`make bench`'s issue-15 summary (tests/bench/run_benchmarks.py) on hand-made Google Benchmark
JSON: medians in any time unit against each target, the mean and other aggregates ignored."""
from __future__ import annotations

import pytest


@pytest.fixture(scope="module")
def rb(load_script):
    return load_script("tests/bench/run_benchmarks.py")


def aggregate(run_name, kind, value, unit):
    return {"name": f"{run_name}_{kind}", "run_name": run_name, "run_type": "aggregate",
            "aggregate_name": kind, "real_time": value, "time_unit": unit}


def test_medians_in_any_unit_are_compared_with_their_targets(rb):
    iso, dvr, first = (rb.ISSUE15_TARGETS[i][0] for i in (0, 1, 3))
    bench = {"benchmarks": [
        aggregate(iso, "median", 180.0, "ms"),
        aggregate(iso, "mean", 50.0, "ms"),       # a mean under the target, after the median: ignored
        aggregate(dvr, "median", 2.4e8, "ns"),    # 0.24 s
        aggregate(first, "median", 0.25, "s"),    # exactly the target: met
    ]}
    rows = {what: (sec, target, met) for what, sec, target, met in rb.issue15_rows(bench)}
    assert set(rows) == {"iso frame", "DVR frame", "first iso image (field, octree, frame)"}  # MIP absent
    assert rows["iso frame"] == pytest.approx((0.18, 0.10, False))
    assert rows["DVR frame"][0] == pytest.approx(0.24) and rows["DVR frame"][2]
    assert rows["first iso image (field, octree, frame)"][2]


def test_a_run_without_repetitions_reads_its_single_iteration(rb):
    mip = rb.ISSUE15_TARGETS[2][0]
    bench = {"benchmarks": [{"name": mip, "run_name": mip, "run_type": "iteration", "real_time": 610.0,
                             "time_unit": "ms"}]}
    assert rb.issue15_rows(bench) == [("MIP frame", pytest.approx(0.61), 0.5, False)]
