"""ClfCbfQp (paper eq. 31-33, 45): the CLF-QP plus barrier rows (footholds, ceiling, obstacle,
swing-foot clearance) and the stance foot's contact rows, with a soft-barrier fallback QP."""

from __future__ import annotations

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.control import qp as qpmod
from rabbit_cbf.control.barriers import BarrierParams, BarrierSchedule
from rabbit_cbf.control.clf import ResClf
from rabbit_cbf.control.clf_qp import ClfQp
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.terrain import Scenario

CONTACT_FRICTION = 0.55
"""Friction coefficient of the QP's contact rows: a margin below the simulated ground's 0.6
(`parameters.GROUND_FRICTION`), which ends a run when exceeded."""
CONTACT_MIN_NORMAL_FORCE = 30.0
"""N: the QP keeps the stance foot pressed down at least this hard (about 10% of the weight)."""


CBF_CLF_EPSILON = 0.1
"""s: the CLF time scale of the CLF-CBF-QP. Slower than the CLF-QP's 0.05 s: with the outputs
re-anchored at every impact there is no impact error to remove quickly, and a gentler CLF
leaves the barriers and the contact rows more room (tuned on seeded terrain)."""
SOFT_BARRIER_PENALTY = 1e8
"""Weight of d2^2, the barrier relaxation of the soft fallback QP (`ClfCbfQp`)."""


class ClfCbfQp(ClfQp):
    """CLF-CBF-QP with torque saturation (paper eq. 31-33, 45): the CLF-QP plus barrier rows.

    scenario: the `rabbit_cbf.terrain.Scenario` whose barriers it keeps (None: none). Its
        footholds: at the start of step k the two foothold barriers get [l_min, l_max] of
        foothold k relative to the stance foot. Its ceiling: the ceiling barrier is on during
        its steps. Its obstacle: on in every step, placed relative to each step's stance foot.
    contact: (friction coefficient, min normal force N): the contact rows
        (`state.CONTACT_ROWS`) keep the stance foot's reaction in a friction cone narrower
        than the ground's 0.6 and pressed down with at least this force. None switches them
        off (the paper's QP).
    gains: `rabbit_cbf.control.barriers.BarrierGains`.
    Other arguments and the failure rule as `ClfQp`. `barriers` is the `BarrierParams`
    vector of the QP data function, `schedule` the `BarrierSchedule` that writes each
    step's geometry into it, `soft_qp` the soft-barrier QP (`soft_barrier_torque`), built
    once from the row layout. The barrier values h (5,) of every tick are in the log
    (`report()["per_tick"]["barrier_h"]` (N, 5), NaN where a barrier is off).
    """

    name = "clf-cbf-qp"
    qp_function = "clf_cbf_qp_data"
    row_names = st.CLF_CBF_QP_ROWS

    def __init__(self, robot: Rabbit, gait: Gait, scenario: Scenario | None = None,
                 gains=None, contact: tuple | None = (CONTACT_FRICTION, CONTACT_MIN_NORMAL_FORCE),
                 reanchor: bool = True, swing_clearance: bool = True, **options):
        terrain = ((None, None, None) if scenario is None
                   else (scenario.footholds, scenario.ceiling, scenario.obstacle))
        self._terrain = (*terrain, bool(swing_clearance))
        self.gains = gains
        friction_coefficient, min_normal_force = (None, None) if contact is None else contact
        if friction_coefficient is not None and not (
                0 < friction_coefficient <= par.GROUND_FRICTION and min_normal_force is not None
                and np.isfinite(min_normal_force) and min_normal_force >= 0):
            raise ValueError(f"the contact rows need 0 < friction_coefficient <= the ground's "
                             f"{par.GROUND_FRICTION} and a min_normal_force >= 0 N, got "
                             f"({friction_coefficient}, {min_normal_force})")
        self.contact = (None if friction_coefficient is None
                        else (friction_coefficient, min_normal_force))
        super().__init__(robot, gait, reanchor=reanchor, **options)
        self.soft_qp = self.problem.relaxed("barrier", SOFT_BARRIER_PENALTY)

    def default_clf(self) -> ResClf:
        """The CLF-CBF-QP's RES-CLF: epsilon `CBF_CLF_EPSILON`."""
        return ResClf(epsilon=CBF_CLF_EPSILON)

    def _preload(self, inputs: dict) -> None:
        self.barriers = BarrierParams(self.gains, vector=inputs["barrier_params"])
        self.gains = self.barriers.gains
        if self.contact is not None:
            self.barriers.set_contact(*self.contact)
        self.schedule = BarrierSchedule(self.barriers, *self._terrain)

    def begin_step(self, index: int, stance_x: float, q=None, dq=None) -> None:
        """Set step `index`'s barrier geometry relative to the stance foot at `stance_x` m
        (`schedule`; and re-anchor the outputs on (q, dq), see `ClfQp`)."""
        super().begin_step(index, stance_x, q, dq)
        self.schedule.begin_step(index, stance_x)

    def touchdown(self) -> None:
        """The swing foot has touched the ground and the step is over; called by a simulator
        whose impacts take time (MuJoCo) for the ticks until the impact settles and the next
        step begins (`begin_step` switches the barriers on again). The swing foot's barriers
        (the foothold circles and the clearance) are done: a foot on the ground, sunk a
        fraction of a millimetre into a compliant floor, would otherwise read as a violation
        and the QP would fight the landing. The estimator holds its estimate too
        (`ClfQp.touchdown`)."""
        super().touchdown()
        self.schedule.touchdown()

    def fallback_torque(self) -> np.ndarray:
        """On a failed tick: first the soft-barrier QP (`soft_barrier_torque`), which keeps
        the torque and contact limits and violates the barriers as little as it must; if
        that fails too, the saturated Riccati feedback of `ClfQp.fallback_torque`."""
        u = self.soft_barrier_torque()
        if u is not None:
            self.log.soft_fallbacks += 1
            return u
        return super().fallback_torque()

    def soft_barrier_torque(self) -> np.ndarray | None:
        """Solve this tick's QP with the barrier rows relaxed by one more slack d2,
        penalised by `SOFT_BARRIER_PENALTY` d2^2 (torque and contact rows stay hard:
        `soft_qp`), with a fresh solver of the controller's backend. None if that fails or
        the data is not finite."""
        if not qpmod.data_finite(self._A, self._b):
            return None
        x = self.qp.solve_relaxed(*self.soft_qp.data())
        if x is None:
            return None
        x = np.array(x)
        u = self._u_star + self._LgLf_inv @ x[:st.N_U]
        if not np.all(np.isfinite(u)):
            return None
        return np.clip(u, -self.torque_limit, self.torque_limit)

    def report(self) -> dict:
        report = super().report()
        h = self.log.h.copy()
        h[np.isinf(h)] = np.nan  # the generated h is +inf where a barrier is off
        report["per_tick"]["barrier_h"] = h
        report["soft_fallbacks"] = self.log.soft_fallbacks
        return report

    @property
    def footholds(self):
        return self.schedule.footholds

    @property
    def ceiling(self):
        return self.schedule.ceiling

    @property
    def obstacle(self):
        return self.schedule.obstacle

    @property
    def swing_clearance(self) -> bool:
        return self.schedule.swing_clearance
