"""Timing summaries shared by the controllers' records and the benchmarks."""

from __future__ import annotations

import numpy as np


def percentiles_us(samples_s) -> dict:
    """{median, p99, max} in microseconds of timings in seconds (all None if there are none)."""
    us = np.asarray(samples_s, dtype=float) * 1e6
    if us.size == 0:
        return {"median": None, "p99": None, "max": None}
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max())}
