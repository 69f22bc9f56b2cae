"""The control layer: controllers (q, dq) -> u, each built once and called every 1 ms tick.

    virtual_constraints  VirtualConstraints: a generated function bound with the gait
    io_pd                IoPd (paper eq. 5-8): IO linearisation plus PD, clipped
    clf_qp               ClfQp (paper eq. 13-20): the CLF-QP with torque saturation
    clf_cbf_qp           ClfCbfQp (paper eq. 31-33, 45): the CLF-QP plus barrier and contact rows
    problem              QpProblem: the QP a controller solves each tick, handed to a backend
    tick_log             TickLog: the per-tick records every controller keeps
    qp                   the QP backends (Clarabel, DAQP) behind one seam
    clf                  the RES-CLF (ResClf)
    barriers             barrier gains, the barrier parameter vector, its per-step schedule

Every controller meets the `Controller` protocol, which is all a simulator uses;
`CONTROLLERS` maps the command line's controller names to the classes.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from rabbit_cbf.control.clf_cbf_qp import ClfCbfQp
from rabbit_cbf.control.clf_qp import ClfQp, QpTuning
from rabbit_cbf.control.io_pd import IoPd
from rabbit_cbf.control.problem import QpProblem, RowLayout
from rabbit_cbf.control.tick_log import TickLog
from rabbit_cbf.control.virtual_constraints import VirtualConstraints


@runtime_checkable
class Controller(Protocol):
    """What a simulator needs of a controller.

    name: the controller's name (a `CONTROLLERS` key). torque_limit: N m, |u_i| <= it.
    log: its `TickLog`, one row per call.
    """

    name: str
    torque_limit: float
    log: TickLog

    def set_gait(self, gait) -> None:
        """Track `gait` from now on (a step planner calls this before `begin_step`)."""

    def begin_step(self, index: int, stance_x: float, q=None, dq=None) -> None:
        """Step `index` starts at (q, dq) with the stance foot at `stance_x` m; step 0 starts
        a new run (the records restart)."""

    def touchdown(self) -> None:
        """The swing foot has touched the ground; the next step has not begun (a simulator
        whose impacts take time calls it). A no-op for controllers that need nothing then."""

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The torque u (4,) N m for the state (q (5,), dq (5,))."""

    def report(self) -> dict:
        """The run's totals (and `per_tick` arrays) for summary.json and trajectory.npz."""

    def reset_records(self) -> None:
        """Clear the records (`log`)."""


CONTROLLERS = {"io-pd": IoPd, "clf-qp": ClfQp, "clf-cbf-qp": ClfCbfQp}
"""Controller name -> class."""

__all__ = ["CONTROLLERS", "ClfCbfQp", "ClfQp", "Controller", "IoPd", "QpProblem", "QpTuning", "RowLayout",
           "TickLog", "VirtualConstraints"]
