"""The control layer's public seams: the tick log, the QP problem, the controller protocol."""

from __future__ import annotations

import numpy as np
import pytest

from rabbit_model import state as st
from rabbit_cbf.control import CONTROLLERS, Controller, QpProblem, RowLayout, TickLog
from rabbit_cbf.control import qp as qpmod
from rabbit_cbf.control.tick_log import NO_QP
from rabbit_cbf.gaits.gait import Gait


@pytest.fixture(scope="module")
def gait():
    return Gait.load()


def test_tick_log_grows_by_doubling_and_keeps_every_row():
    h = np.zeros(3)
    log = TickLog(h_source=h, capacity=2)
    for i in range(9):
        h[:] = (i, -i, np.inf)
        log.append(i % 3, i, 0.5 * i, 2.0 * i, 1e-6, 2e-6, 3e-6, 1e-5 * i)
    assert len(log) == 9 and log.capacity == 16
    assert log.outcome.tolist() == [i % 3 for i in range(9)]
    assert log.outcome.dtype == np.int64 and log.iterations.tolist() == list(range(9))
    assert log.slack.tolist() == [0.5 * i for i in range(9)]
    assert log.V.tolist() == [2.0 * i for i in range(9)]
    assert log.tick_s.tolist() == [1e-5 * i for i in range(9)]
    assert np.array_equal(log.eval_s, np.full(9, 1e-6))
    assert log.h.shape == (9, 3) and log.h[4].tolist() == [4.0, -4.0, np.inf]
    with pytest.raises(ValueError):
        log.outcome[0] = 5  # the views are read-only


def test_tick_log_reset_starts_afresh_and_leaves_old_views_alone():
    log = TickLog(capacity=4)
    log.append(0, 3, 0.1, 1.0, 1e-6, 1e-6, 1e-6, 1e-6)
    log.fresh_solves += 1
    before = log.iterations
    log.reset()
    assert len(log) == 0 and log.fresh_solves == 0 and log.soft_fallbacks == 0
    assert log.h is None and log.outcome.size == 0
    log.append(1, 7, 0.2, 2.0, 1e-6, 1e-6, 1e-6, 1e-6)
    assert before.tolist() == [3] and log.iterations.tolist() == [7]
    with pytest.raises(ValueError, match="capacity"):
        TickLog(capacity=0)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_meets_the_protocol_and_logs_each_tick(robot, gait, name):
    ctrl = CONTROLLERS[name](robot, gait)
    assert isinstance(ctrl, Controller) and ctrl.name == name
    ctrl.begin_step(0, 0.0, gait.q_plus, gait.dq_plus)
    for _ in range(3):
        ctrl(gait.q_plus, gait.dq_plus)
    ctrl.touchdown()
    assert len(ctrl.log) == 3 == ctrl.report()["ticks"]
    assert np.all(ctrl.log.tick_s > 0)
    if name == "io-pd":
        assert np.all(ctrl.log.outcome == NO_QP)
    else:
        assert np.all(ctrl.log.outcome == qpmod.SOLVED)
        assert np.array_equal(ctrl.report()["per_tick"]["clf_V"], ctrl.log.V)
    ctrl.reset_records()
    assert len(ctrl.log) == 0


def test_qp_problem_row_layout(robot, gait):
    ctrl = CONTROLLERS["clf-cbf-qp"](robot, gait)
    rows = ctrl.problem.rows
    assert rows.names == st.CLF_CBF_QP_ROWS and ctrl.problem.n_rows == 17
    assert rows.rows("clf") == slice(0, 1) and rows.rows("barrier") == slice(1, 6)
    assert rows.rows("contact") == slice(6, 9) and rows.rows("torque") == slice(9, 17)
    assert RowLayout(st.CLF_QP_ROWS).rows("barrier") == slice(0, 0)
    with pytest.raises(ValueError, match="one block"):
        RowLayout(("clf", "foothold_far", "u1_stance_hip_max", "ceiling"))
    # The soft-barrier QP relaxes the barrier rows only, with the problem's own data.
    H, A, b = ctrl.soft_qp.data()
    assert np.array_equal(A[:, :5], ctrl.problem.A_dense()) and np.array_equal(b, ctrl.problem.b)
    assert A[1:6, 5].tolist() == [-1.0] * 5 and not A[6:, 5].any() and A[0, 5] == 0
    assert np.array_equal(H[:5, :5], ctrl.problem.H) and H[5, 5] == 2e8
    with pytest.raises(ValueError):
        ctrl.problem.b[0] = 1.0  # read-only
    standalone = QpProblem.from_data(ctrl.problem.H, ctrl.problem.A_data, ctrl.problem.b)
    assert standalone.check is None and standalone.row_filter((1.0, 10.0)) is None
