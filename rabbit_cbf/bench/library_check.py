"""Interpolation check of the gait library (`rabbit-cbf library-check`): random off-grid
(previous, next) step pairs, one planned step each, with and without foothold barriers.

Each pair (L_prev, L_next) is walked as a two-step foothold walk with explicit spacings
(L_prev, L_next) from the library's start state: step 0 is itself an interpolated step that
lands near L_prev, so step 1 starts where a real walk after an L_prev step starts (off every
grid orbit) and is planned by interpolation over all three library indices. Reported: the
landing error of every step (against its foothold's centre) under the CLF-QP (no barriers:
what interpolation alone gives) and whether step 1 lands inside a `width` foothold under the
CLF-CBF-QP.
"""

from __future__ import annotations

import numpy as np

from rabbit_cbf.terrain import DEFAULT_TERRAIN
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.walk import Walk


def random_pairs(n: int, seed: int = 0, low: float = DEFAULT_TERRAIN["min_step"],
                 high: float = DEFAULT_TERRAIN["max_step"]) -> np.ndarray:
    """(n, 2) (L_prev, L_next) pairs uniform in [low, high]^2, m."""
    return np.random.default_rng(seed).uniform(low, high, (n, 2))


def check_pair(L_prev: float, L_next: float, width: float = 0.04, robot=None,
               library: str | None = None) -> dict:
    """One pair: step 1's landing error without barriers, and with barriers whether it
    landed inside its foothold (and how far from the centre), planned from `library` (a
    `GaitLibrary.load` name or path; None: the standard one)."""
    out = {"L_prev": float(L_prev), "L_next": float(L_next)}
    terrain = TerrainSpec("footholds", spacings=(float(L_prev), float(L_next)), width=width)
    for key, controller in (("clf_qp", "clf-qp"), ("clf_cbf_qp", "clf-cbf-qp")):
        spec = WalkSpec(terrain, ControllerSpec(controller, "library", library=library), steps=2)
        summary = Walk(spec, robot).run(figures=False).summary
        steps = summary["steps"]
        # Each step's error against its own foothold's centre (relative to its stance foot,
        # so step 0's miss does not count again in step 1's). A step that misses its
        # foothold ends the run; it is still measured.
        errors = [abs(s["step_length"] - 0.5 * (s["l_min"] + s["l_max"])) for s in steps]
        landed = len(steps) == 2 and summary["completed"]
        out[key] = {"completed": bool(summary["completed"]), "failure": summary["failure"],
                    "landing_errors_m": errors,
                    "landing_error_m": errors[1] if len(errors) == 2 else None,
                    "in_foothold": bool(landed and steps[1]["in_range"])}
    return out


def summarize_pairs(results: list[dict]) -> dict:
    """Median, p95 and max landing error without barriers over every planned step taken
    (both steps of each pair: each is an interpolated library step), the pairs whose step 1
    was never reached (`clf_qp_step1_not_reached`), and how many step 1s landed inside their
    foothold with barriers."""
    errors = np.array([e for r in results for e in r["clf_qp"]["landing_errors_m"]])
    return {
        "pairs": len(results),
        "clf_qp_completed": sum(r["clf_qp"]["completed"] for r in results),
        "clf_qp_step1_not_reached": sum(r["clf_qp"]["landing_error_m"] is None
                                        for r in results),
        "clf_qp_steps_measured": int(errors.size),
        "clf_qp_landing_error_m": ({"median": float(np.median(errors)),
                                    "p95": float(np.percentile(errors, 95)),
                                    "max": float(errors.max())} if errors.size else None),
        "clf_cbf_qp_in_foothold": sum(r["clf_cbf_qp"]["in_foothold"] for r in results),
    }
