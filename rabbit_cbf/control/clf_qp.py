"""ClfQp (paper eq. 13-20): mu from the CLF-QP with torque saturation, solved every tick by a
QP backend (`rabbit_cbf.control.qp`: Clarabel by default, or DAQP), u = u* + LgLf_y^-1 mu.

A tick is one generated C call (all QP data, into the buffers of the controller's
`QpProblem`), one solver data update, one solve (with the answer check), and one row of the
controller's `TickLog`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.control import qp as qpmod
from rabbit_cbf.control.clf import ResClf
from rabbit_cbf.control.estimators import Estimation
from rabbit_cbf.control.problem import QpProblem, RowLayout
from rabbit_cbf.control.tick_log import TickLog
from rabbit_cbf.control.virtual_constraints import (
    VirtualConstraints,
    check_torque_limit,
    tick_state,
)
from rabbit_cbf.gaits.gait import Gait, reanchored
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.timing import percentiles_us


@dataclass(frozen=True)
class QpTuning:
    """How a CLF-QP weighs and relaxes (`ClfQp(tuning=...)`; every field has the paper's
    default).

    clf: the RES-CLF (epsilon, Q, lambda; `rabbit_cbf.control.clf.ResClf`; None: the
        controller's own, `ResClf()` for the CLF-QP, epsilon `CBF_CLF_EPSILON` for the
        CLF-CBF-QP).
    slack_penalty: p1 of eq. 17, the weight of d1^2 against mu^T mu. Large, so the CLF
        condition is only relaxed where the torque limits leave no other choice (d1 has the
        units of dV/dt; normalising the row does not rescale the variable).
    relaxed: True (default) relaxes the CLF row by d1 (eq. 17); False enforces the hard CLF
        condition (eq. 16), which torque limits can make infeasible.
    output_weights: W (4,) of the cost mu^T W mu (default I, the paper's); a small weight
        makes that output the one the QP prefers to move.
    settings: Clarabel's settings for the reused solver (Clarabel only; None: the backend's).
    """

    clf: ResClf | None = None
    slack_penalty: float = 1e6
    relaxed: bool = True
    output_weights: object = None
    settings: object = None


class ClfQp:
    """CLF-QP with torque saturation (paper eq. 17-20) on a reused QP solver.

    tuning: `QpTuning` (the CLF, the slack penalty, the relaxation, the output weights,
        Clarabel's settings).
    reanchor: at the start of every step, re-anchor the outputs on the actual initial state
        (`reanchor_outputs`), so an off-orbit impact leaves no output error to correct.
    torque_limit: u_max = -u_min, N m.
    qp_backend: the QP solver, one of `rabbit_cbf.control.qp.BACKENDS` ("clarabel", the
        default, or "daqp").

    Built once: `vc` (the generated `<qp>_data` function bound with the gait, the CLF and
    the QP parameters), `problem` (the `QpProblem` on its output buffers: H, the row layout,
    the answer check, the row filter) and `qp` (the backend built on it). `evaluate(q, dq)`
    fills the problem's data for a state without solving.

    Failure rule, per tick: if the reused solver's answer is not `Solved` (or fails the
    independent feasibility check of `rabbit_cbf.control.qp`), a freshly built solver solves
    the same data once more; if that fails too the tick is recorded as failed and the
    controller applies the documented fallback (`fallback_torque`): the eps-scaled Riccati
    feedback mu = -K_eps eta (`ResClf.feedback_gain`) through the same pre-control, clipped
    to +-torque_limit, or zero torque if even that is not finite (a singular decoupling
    matrix).

    Per tick `log` (`TickLog`) records the outcome code (`qp.OUTCOMES`), the iterations, the
    slack d1, V, and the times of the C call, the data update, the solve and the whole tick
    (`report()` sums them up).
    """

    name = "clf-qp"
    qp_function = "clf_qp_data"
    row_names = st.CLF_QP_ROWS

    def __init__(self, robot: Rabbit, gait: Gait, torque_limit: float = par.TORQUE_LIMIT,
                 reanchor: bool = False, qp_backend: str = qpmod.DEFAULT_BACKEND,
                 tuning: QpTuning | None = None, estimation: Estimation | None = None):
        torque_limit = check_torque_limit(torque_limit)
        tuning = tuning or QpTuning()
        slack_penalty, relaxed = tuning.slack_penalty, tuning.relaxed
        settings, output_weights = tuning.settings, tuning.output_weights
        self.clf = tuning.clf or self.default_clf()
        self.gait = gait
        self.reanchor = bool(reanchor)
        self.torque_limit = float(torque_limit)
        self.relaxed = bool(relaxed)
        self.vc = VirtualConstraints(robot, gait, self.qp_function)
        inputs = self.vc.inputs
        inputs["P_eps"][:] = self.clf.P_eps.ravel(order="F")
        inputs["qp_params"][:] = self.qp_params()
        self._preload(inputs)
        # The solver is built on a first problem with finite data: the gait's own start state.
        data = self.vc.evaluate(gait.q_plus, gait.dq_plus)
        options = {} if settings is None else {"settings": settings}
        if options and qp_backend != "clarabel":
            raise ValueError(f"settings are Clarabel's; the {qp_backend} backend takes none")
        self.problem = QpProblem.generated(
            robot.lib, self.qp_function, data, qpmod.cost_matrix(slack_penalty, output_weights),
            RowLayout(self.row_names), self.torque_limit)
        self.n_rows = self.problem.n_rows
        self.qp = qpmod.make_backend(qp_backend, self.problem, **options)
        self.fallback_gain = self.clf.feedback_gain
        """K_eps (4, 8) of the fallback law (`fallback_torque`)."""
        # The problem's buffers, held for the tick's hot path (all read-only views).
        p = self.problem
        self._A, self._b, self._data_sum, self._V = p.A_data, p.b, p.data_sum, p.V
        self._u_star, self._LgLf_inv, self._eta = p.u_star, p.LgLf_inv, p.eta
        self._u_out = p.u_answer
        self.log = TickLog(h_source=p.h)
        self.estimation = estimation or Estimation()
        self.disturbance = self.vc.inputs["disturbance"]
        """The estimated generalized force the model lacks (5,), N m, in the QP data's
        stance dynamics (zeros without an estimator)."""
        (self.observer, self.parameters, self._line, self.predictor,
         self.torso_estimator) = self.estimation.build(robot, self.disturbance)
        self.model_params = self.vc.inputs["model_params"]
        """The controller's model (`state.MODEL_PARAM_NAMES`), as its QP data function reads
        it: the robot's, or with the parameter estimator's friction and torso."""
        self._applied = None  # the torque the plant applies this tick (the observer's next)
        self._estimates = []  # the observer's estimate of every tick (`report`)

    def default_clf(self) -> ResClf:
        """The RES-CLF when the tuning gives none."""
        return ResClf()

    def _preload(self, inputs: dict) -> None:
        """Hook for subclasses with more runtime inputs (before the first evaluation)."""

    def qp_params(self) -> np.ndarray:
        """The generated function's `qp_params` vector (`state.CLF_QP_PARAM_NAMES`)."""
        return np.array([self.clf.rate, -1.0 if self.relaxed else 0.0, self.torque_limit])

    def reset_records(self) -> None:
        """Clear the tick log (a run starts)."""
        self.log.reset()
        self._estimates = []

    def set_gait(self, gait: Gait) -> None:
        """Track `gait` from now on: its Bezier coefficients and theta bounds go into the QP
        data function's input buffers (a step planner calls this before `begin_step`, whose
        re-anchoring then starts from this gait)."""
        self.gait = gait
        self.vc.set_gait(gait)

    def begin_step(self, index: int, stance_x: float, q=None, dq=None) -> None:
        """Called with each step's initial state; re-anchors the outputs if asked. Step 0
        starts a new run: the tick log restarts, so it lines up with its trajectory."""
        if index == 0:
            self.reset_records()
        if index == 0:
            self._applied = None
            self._line.reset()
        else:
            self._line.relabel()
        if self.observer is not None and q is not None:
            if self._applied is None:
                self.observer.start(q, dq)
                for estimator in (self.parameters, self.torso_estimator):
                    if estimator is not None:
                        estimator.start()
            else:  # after an impact
                self.observer.relabel(q, dq)
                for estimator in (self.parameters, self.torso_estimator):
                    if estimator is not None:
                        estimator.relabel()
        if self.reanchor and q is not None:
            self.reanchor_outputs(q, dq)

    def torso_inertia_estimate(self) -> tuple[float, float] | None:
        """(ratio, standard error): the estimated hip inertia of the robot's torso relative to
        its model's, per the links' overall scale (`identification.TorsoInertiaEstimator`), for
        the step planner; None without that estimator."""
        if self.torso_estimator is None:
            return None
        return self.torso_estimator.estimate()

    def touchdown(self) -> None:
        """The swing foot has touched down and the impact takes time (see
        `Controller.touchdown`): the estimator holds its estimate until the next step begins.
        Two feet on a compliant ground are not the model's pinned stance foot, and the
        observer would take the landing foot's load for a disturbance (measured in MuJoCo:
        the nominal walk landed 223/600 steps with it, 600/600 without)."""
        if self.observer is not None:
            self.observer.hold()

    def reanchor_outputs(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """Make y = dy = 0 at the step's initial state (q, dq) (`gait.reanchored`): the
        first two Bezier columns and theta_start come from the state. Skipped (returns False,
        the gait's own coefficients are used) if theta is not increasing."""
        anchored = reanchored(self.gait.alpha, self.gait.theta_bounds, q, dq)
        self.vc.write(*(anchored or (self.gait.alpha, self.gait.theta_bounds)))
        return anchored is not None

    def evaluate(self, q, dq) -> QpProblem:
        """Fill `problem`'s data (A, b, u*, LgLf_y^-1, eta, V, h) for the state (q, dq), as a
        tick does, without solving or logging; returns the problem."""
        self.vc.evaluate(*tick_state(q, dq))
        return self.problem

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        clock = time.perf_counter
        t0 = clock()
        q, dq = tick_state(q, dq)
        if self.observer is not None or self.predictor is not None:
            q, dq = self._estimate(q, dq)
        self.vc.evaluate(q, dq)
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
            self.log.fresh_solves += 1
            outcome = qp.solve_fresh()
        if outcome == qpmod.SOLVED:
            # u = clip(u* + LgLf_y^-1 mu), computed by the answer check's C call (which has
            # just run on this x): the QP's torque rows hold to the solver's tolerance (an
            # active row can land 1e-7 N m past the limit); the clip removes only that.
            u = self._u_out.copy()
            slack = qp.x_list[st.SLACK]
        else:
            u = self.fallback_torque()
            slack = float("nan")
        if self.observer is not None or self.predictor is not None:
            self._applied = self._line.send(u)
        t4 = clock()
        self.log.append(outcome, qp.iterations, slack, self._V[0], t1 - t0, t2 - t1, t3 - t2,
                        t4 - t0)
        return u

    def _estimate(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The observer's update from the measured (q, dq) (its estimate goes into the QP
        data's `disturbance`), then the state the torque computed now will act on (the
        predictor's, or the measured one)."""
        if self.observer is not None:
            if self._applied is not None:
                self.observer.update(q, dq, self._applied)
                if self.parameters is not None and not self.observer.held:
                    self.parameters.update(q, dq, self._applied)
                    self.parameters.apply(self.model_params, self.disturbance)
                if self.torso_estimator is not None and not self.observer.held:
                    self.torso_estimator.update(q, dq, self._applied)
            self._estimates.append(self.disturbance.copy())
        if self.predictor is not None:
            return self.predictor.predict(q, dq)
        return q, dq

    def fallback_torque(self) -> np.ndarray:
        """The documented safe torque for the state last evaluated (see the class docstring)."""
        mu = -self.fallback_gain @ self._eta
        u = self._u_star + self._LgLf_inv @ mu
        if not np.all(np.isfinite(u)):
            return np.zeros(st.N_U)
        return np.clip(u, -self.torque_limit, self.torque_limit)

    def report(self) -> dict:
        """Totals for summary.json plus per-tick arrays (`per_tick`) for trajectory.npz."""
        log = self.log
        outcome = log.outcome.copy()
        counts = np.bincount(outcome, minlength=len(qpmod.OUTCOMES)) if outcome.size else \
            np.zeros(len(qpmod.OUTCOMES), dtype=np.int64)
        slack = log.slack.copy()
        iterations = log.iterations.copy()
        return {
            "backend": self.qp.name,
            "ticks": int(outcome.size),
            "failures": int((outcome != qpmod.SOLVED).sum()),
            "fresh_solves": log.fresh_solves,
            "outcomes": {name: int(n) for name, n in zip(qpmod.OUTCOMES, counts) if n},
            "iterations": ({"mean": float(iterations.mean()), "max": int(iterations.max())}
                           if iterations.size else None),
            "solve_us": percentiles_us(log.solve_s),
            "tick_us": percentiles_us(log.tick_s),
            "max_slack": float(np.nanmax(slack)) if np.isfinite(slack).any() else None,
            "per_tick": {"qp_outcome": outcome, "qp_iterations": iterations, "qp_slack": slack,
                         "clf_V": log.V.copy(),
                         **({"disturbance": np.array(self._estimates).reshape(-1, st.N_Q)}
                            if self.observer is not None else {})},
        }
