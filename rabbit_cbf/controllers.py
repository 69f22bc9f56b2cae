"""Controllers: (q, dq) -> u, each built once and called every 1 ms tick.

IoPd (paper eq. 5-8): input-output linearisation of the virtual constraints plus PD on the
linearised outputs, u = u* + LgLf_y^-1 mu with mu = -Kp y - Kd dy, then clipped to the torque
limit (a real actuator saturates; summary.json counts the ticks at the limit).

ClfQp (paper eq. 13-20): mu from the CLF-QP with torque saturation, solved by Clarabel every
tick (`rabbit_cbf.qp`), u = u* + LgLf_y^-1 mu. A tick is one generated C call (all QP data),
one solver data update, one solve.
"""

from __future__ import annotations

import time

import numpy as np

from rabbit_cbf import parameters as par
from rabbit_cbf import qp as qpmod
from rabbit_cbf import state as st
from rabbit_cbf.clf import ResClf
from rabbit_cbf.gait import Gait
from rabbit_cbf.robot import Rabbit
from rabbit_cbf.timing import percentiles_us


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

    def begin_step(self, index: int, stance_x: float) -> None:
        """Called at the start of each step (nothing to do for io-pd)."""

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        out = self.vc.evaluate(q, dq)
        mu = -self.kp * out["y"] - self.kd * out["dy"]
        u = out["u_star"] + np.linalg.solve(out["LgLf_y"], mu)
        self.ticks += 1
        return np.clip(u, -self.torque_limit, self.torque_limit)

    def report(self) -> dict:
        return {"ticks": self.ticks, "failures": 0}


class ClfQp:
    """CLF-QP with torque saturation (paper eq. 17-20) on a reused Clarabel solver.

    clf: the RES-CLF (epsilon, Q, lambda; `rabbit_cbf.clf.ResClf`).
    slack_penalty: p1 of eq. 17, the weight of d1^2 against mu^T mu. Large, so the CLF
        condition is only relaxed where the torque limits leave no other choice (the row is
        normalised, so d1 is in the row's unit-norm scale).
    relaxed: True (default) relaxes the CLF row by d1 (eq. 17); False enforces the hard CLF
        condition (eq. 16), which torque limits can make infeasible.
    torque_limit: u_max = -u_min, N m.

    Failure rule, per tick: if the reused solver's answer is not `Solved` (or fails the
    independent feasibility check of `rabbit_cbf.qp`), a freshly built solver solves the same
    data once more; if that fails too the tick is recorded as failed and the controller applies
    the documented fallback: the eps-scaled Riccati feedback mu = -K_eps eta
    (`ResClf.feedback_gain`) through the same pre-control, clipped to +-torque_limit, or zero
    torque if even that is not finite (a singular decoupling matrix).

    Per tick it records the outcome code (`qp.OUTCOMES`), the slack d1, V, and the times of
    the C call, the data update, the solve and the whole tick (`report()`).
    """

    name = "clf-qp"
    qp_function = "clf_qp_data"

    def __init__(self, robot: Rabbit, gait: Gait, clf: ResClf | None = None,
                 slack_penalty: float = 1e6, relaxed: bool = True,
                 torque_limit: float = par.TORQUE_LIMIT, settings=None):
        if not (np.isfinite(torque_limit) and torque_limit > 0):
            raise ValueError(f"torque_limit must be a finite number > 0 N m, got {torque_limit}")
        self.clf = clf or ResClf()
        self.torque_limit = float(torque_limit)
        self.relaxed = bool(relaxed)
        self.fn = robot.lib.bind(self.qp_function)  # private buffers: the gait stays preloaded
        names = self.fn.input_names
        inputs = dict(zip(names, self.fn.inputs))
        inputs["alpha"][:] = gait.alpha.ravel(order="F")
        inputs["theta_bounds"][:] = gait.theta_bounds
        inputs["model_params"][:] = robot.model_params
        inputs["P_eps"][:] = self.clf.P_eps.ravel(order="F")
        inputs["qp_params"][:] = self.qp_params()
        self._q, self._dq = inputs["q"], inputs["dq"]
        out = dict(zip(self.fn.output_names, self.fn.outputs))
        self._A, self._b = out["A_data"], out["b"]
        self._u_star, self._LgLf_inv, self._eta = out["u_star"], out["LgLf_inv"], out["eta"]
        self._V, self._data_sum = out["V"], out["data_sum"]
        self.n_rows = self._b.size
        # The solver is built on a first problem with finite data: the gait's own start state.
        self._evaluate(gait.q_plus, gait.dq_plus)
        self.qp = qpmod.ReusedQp(qpmod.cost_matrix(slack_penalty), self.n_rows,
                                 self._A.copy(), self._b.copy(), settings)
        self._fallback_gain = self.clf.feedback_gain
        self.reset_records()

    def qp_params(self) -> np.ndarray:
        """The generated function's `qp_params` vector (`state.CLF_QP_PARAM_NAMES`)."""
        return np.array([self.clf.rate, -1.0 if self.relaxed else 0.0, self.torque_limit])

    def reset_records(self) -> None:
        self.outcome: list[int] = []
        self.fresh_solves = 0
        self.slack: list[float] = []
        self.V: list[float] = []
        self.eval_s: list[float] = []
        self.update_s: list[float] = []
        self.solve_s: list[float] = []
        self.tick_s: list[float] = []

    def begin_step(self, index: int, stance_x: float) -> None:
        """Called at the start of each step (the CLF-QP has no per-step data)."""

    def _evaluate(self, q, dq) -> None:
        self._q[:] = q
        self._dq[:] = dq
        self.fn.call()

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        clock = time.perf_counter
        t0 = clock()
        self._evaluate(q, dq)
        t1 = clock()
        qp = self.qp
        if qp.update(self._A, self._b, self._data_sum[0]):
            t2 = clock()
            outcome = qp.solve()
        else:
            t2 = clock()
            outcome = qpmod.NON_FINITE_DATA
        t3 = clock()
        if outcome != qpmod.SOLVED and outcome != qpmod.NON_FINITE_DATA:
            self.fresh_solves += 1
            outcome = qp.solve_fresh()
        if outcome == qpmod.SOLVED:
            x = qp.x
            u = self._u_star + self._LgLf_inv @ x[:st.N_U]
            # The QP's torque rows hold to the solver tolerance (an active row can land 1e-7 N m
            # past the limit); clipping removes only that round-off, so |u| <= u_max exactly.
            u.clip(-self.torque_limit, self.torque_limit, out=u)
            slack = x[st.SLACK]
        else:
            u = self.fallback_torque()
            slack = float("nan")
        t4 = clock()
        self.outcome.append(outcome)
        self.slack.append(slack)
        self.V.append(self._V[0])
        self.eval_s.append(t1 - t0)
        self.update_s.append(t2 - t1)
        self.solve_s.append(t3 - t2)
        self.tick_s.append(t4 - t0)
        return u

    def fallback_torque(self) -> np.ndarray:
        """The documented safe torque for the state last evaluated (see the class docstring)."""
        mu = -self._fallback_gain @ self._eta
        u = self._u_star + self._LgLf_inv @ mu
        if not np.all(np.isfinite(u)):
            return np.zeros(st.N_U)
        return np.clip(u, -self.torque_limit, self.torque_limit)

    def report(self) -> dict:
        """Totals for summary.json plus per-tick arrays (`per_tick`) for trajectory.npz."""
        outcome = np.array(self.outcome, dtype=np.int64)
        counts = np.bincount(outcome, minlength=len(qpmod.OUTCOMES)) if outcome.size else \
            np.zeros(len(qpmod.OUTCOMES), dtype=np.int64)
        slack = np.array(self.slack, dtype=float)
        return {
            "ticks": int(outcome.size),
            "failures": int((outcome != qpmod.SOLVED).sum()),
            "fresh_solves": self.fresh_solves,
            "outcomes": {name: int(n) for name, n in zip(qpmod.OUTCOMES, counts) if n},
            "solve_us": percentiles_us(self.solve_s),
            "tick_us": percentiles_us(self.tick_s),
            "max_slack": float(np.nanmax(slack)) if np.isfinite(slack).any() else None,
            "per_tick": {"qp_outcome": outcome, "qp_slack": slack,
                         "clf_V": np.array(self.V, dtype=float)},
        }
