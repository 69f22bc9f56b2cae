"""One tolerance helper for the suite; every test states the tolerance it uses.

Defaults: rtol=1e-12 (generated C vs symbolic: same expression graph, only the evaluation
order differs), atol=0.
"""

from __future__ import annotations

import numpy as np

DEFAULT_RTOL = 1e-12
DEFAULT_ATOL = 0.0


def max_rel_error(actual, expected, floor: float = 1.0) -> float:
    """max |actual - expected| / max(max |finite expected|, floor): a norm-wise relative
    error. Entries equal in both (including the same infinity) count as exact; any other
    non-finite entry (NaN anywhere, an infinity on one side) gives inf, never a silent 0."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    same = actual == expected
    finite = np.isfinite(expected)
    scale = max(float(np.max(np.abs(expected[finite]), initial=0.0)), floor)
    with np.errstate(invalid="ignore"):  # inf - inf: those entries are "same" anyway
        diff = np.where(same, 0.0, np.abs(actual - expected))
    diff = np.where(np.isnan(diff), np.inf, diff)
    return float(np.max(diff, initial=0.0)) / scale


def assert_close(actual, expected, *, rtol: float = DEFAULT_RTOL, atol: float = DEFAULT_ATOL,
                 what: str = "value") -> None:
    """Elementwise |actual - expected| <= atol + rtol * |expected|, with a readable message."""
    actual, expected = np.asarray(actual, float), np.asarray(expected, float)
    if actual.shape != expected.shape:
        raise AssertionError(f"{what}: shape {actual.shape} != expected {expected.shape}")
    err = np.abs(actual - expected)
    bound = atol + rtol * np.abs(expected)
    if not np.all(err <= bound):
        i = np.unravel_index(np.argmax(err - bound), err.shape)
        raise AssertionError(
            f"{what}: |actual - expected| = {err[i]:.3e} > {bound[i]:.3e} at index {i} "
            f"(actual {actual[i]!r}, expected {expected[i]!r}; rtol={rtol}, atol={atol})"
        )
