"""IoPd (paper eq. 5-8): input-output linearisation of the virtual constraints plus PD on the
linearised outputs, u = u* + LgLf_y^-1 mu with mu = -Kp y - Kd dy, then clipped to the torque
limit (a real actuator saturates; summary.json counts the ticks at the limit)."""

from __future__ import annotations

import math
import time

import numpy as np

from rabbit_model import parameters as par
from rabbit_cbf.control.tick_log import NO_QP, TickLog
from rabbit_cbf.control.virtual_constraints import (
    VirtualConstraints,
    check_torque_limit,
    tick_state,
)
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.model.robot import Rabbit


class IoPd:
    """IO-linearising controller with PD on the outputs (paper eq. 5-8).

    epsilon: time constant of the output error dynamics, s: Kp = 1/epsilon^2, Kd = 2/epsilon
    (critically damped ddy + Kd dy + Kp y = 0). torque_limit: N m, symmetric clip.
    Its `log` (`TickLog`) has a row per tick: outcome `NO_QP`, the evaluation's and the whole
    tick's time (no QP: no iterations, slack, V, update or solve time).
    """

    name = "io-pd"

    def __init__(self, robot: Rabbit, gait: Gait, epsilon: float = 0.1,
                 torque_limit: float = par.TORQUE_LIMIT):
        if not epsilon > 0:
            raise ValueError(f"epsilon must be > 0 s, got {epsilon}")
        self.torque_limit = check_torque_limit(torque_limit)
        self.vc = VirtualConstraints(robot, gait)
        self.kp, self.kd = 1.0 / epsilon**2, 2.0 / epsilon
        self.log = TickLog()

    def set_gait(self, gait: Gait) -> None:
        """Track `gait` from now on (a step planner calls this at the start of each step)."""
        self.vc.set_gait(gait)

    def begin_step(self, index: int, stance_x: float, q=None, dq=None) -> None:
        """Called at the start of each step; step 0 restarts the records."""
        if index == 0:
            self.reset_records()

    def touchdown(self) -> None:
        """Nothing to do when the swing foot touches down (see `Controller.touchdown`)."""

    def reset_records(self) -> None:
        self.log.reset()

    @property
    def ticks(self) -> int:
        """Ticks since the records were last reset."""
        return self.log.n

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        clock = time.perf_counter
        t0 = clock()
        out = self.vc.evaluate(*tick_state(q, dq))
        t1 = clock()
        mu = -self.kp * out["y"] - self.kd * out["dy"]
        u = out["u_star"] + np.linalg.solve(out["LgLf_y"], mu)
        u = np.clip(u, -self.torque_limit, self.torque_limit)
        t2 = clock()
        self.log.append(NO_QP, 0, math.nan, math.nan, t1 - t0, math.nan, math.nan, t2 - t0)
        return u

    def report(self) -> dict:
        return {"ticks": self.log.n, "failures": 0}
