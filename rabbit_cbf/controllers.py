"""Controllers: (q, dq) -> u, each built once and called every 1 ms tick.

IoPd (paper eq. 5-8): input-output linearisation of the virtual constraints plus PD on the
linearised outputs, u = u* + LgLf_y^-1 mu with mu = -Kp y - Kd dy, then clipped to the torque
limit (a real actuator saturates; clipped ticks are counted).
"""

from __future__ import annotations

import numpy as np

from rabbit_cbf import parameters as par
from rabbit_cbf.gait import Gait
from rabbit_cbf.robot import Rabbit


class VirtualConstraints:
    """The generated y, dy, Lf2_y, LgLf_y, u* for a gait, with the gait bound into the buffers.

    evaluate(q, dq) fills `self.out` (views: y (4,), dy (4,), Lf2_y (4,), LgLf_y (4, 4),
    u_star (4,), theta (1,), dtheta (1,), s (1,)).
    """

    def __init__(self, robot: Rabbit, gait: Gait):
        self.fn = robot.lib.bind("virtual_constraints")  # private: the gait stays preloaded
        q_buf, dq_buf, alpha_buf, tb_buf, params_buf = self.fn.inputs
        alpha_buf[:] = gait.alpha.ravel(order="F")
        tb_buf[:] = gait.theta_bounds
        params_buf[:] = robot.model_params
        self._q, self._dq = q_buf, dq_buf
        self.out = dict(zip(self.fn.output_names, self.fn.outputs))

    def evaluate(self, q: np.ndarray, dq: np.ndarray) -> dict:
        self._q[:] = q
        self._dq[:] = dq
        self.fn.call()
        return self.out


class IoPd:
    """IO-linearising controller with PD on the outputs (paper eq. 5-8).

    epsilon: time constant of the output error dynamics, s: Kp = 1/epsilon^2, Kd = 2/epsilon
    (critically damped ddy + Kd dy + Kp y = 0). torque_limit: N m, symmetric clip.
    """

    name = "io-pd"

    def __init__(self, robot: Rabbit, gait: Gait, epsilon: float = 0.1,
                 torque_limit: float = par.TORQUE_LIMIT):
        if not epsilon > 0:
            raise ValueError(f"epsilon must be > 0 s, got {epsilon}")
        self.vc = VirtualConstraints(robot, gait)
        self.kp, self.kd = 1.0 / epsilon**2, 2.0 / epsilon
        self.torque_limit = torque_limit
        self.ticks = 0
        self.saturated_ticks = 0

    def begin_step(self, index: int, stance_x: float) -> None:
        """Called at the start of each step (nothing to do for io-pd)."""

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        out = self.vc.evaluate(q, dq)
        mu = -self.kp * out["y"] - self.kd * out["dy"]
        u = out["u_star"] + np.linalg.solve(out["LgLf_y"], mu)
        self.ticks += 1
        if np.abs(u).max() > self.torque_limit:
            self.saturated_ticks += 1
            u = np.clip(u, -self.torque_limit, self.torque_limit)
        return u

    def report(self) -> dict:
        return {"ticks": self.ticks, "failures": 0, "saturated_ticks": self.saturated_ticks}
