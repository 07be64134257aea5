"""Percentiles for the benchmarks' tables (bench/stop_bench.py, bench/daemon_bench.py)."""

from __future__ import annotations

import math


def percentile(values, q: float) -> float:
    """The q-quantile of `values` (q from 0 to 1), interpolated linearly between the two
    closest ranks; NaN when there are no values."""
    values = sorted(values)
    if not values:
        return float("nan")
    k = (len(values) - 1) * q
    lo, hi = math.floor(k), math.ceil(k)
    return values[lo] + (values[hi] - values[lo]) * (k - lo)
