"""The virtual constraints bound to a gait: the generated functions every controller calls.

`VirtualConstraints` binds a generated function whose inputs start with the state (q, dq),
the gait (alpha, theta_bounds) and the model parameters: `virtual_constraints` itself (the
outputs y, dy and the terms of the pre-control, for io-pd) or a QP's data function built on
them (`clf_qp_data`, `clf_cbf_qp_data`, for the QP controllers, which preload their other
inputs through `inputs`). It is the one place a controller writes a gait into generated
buffers (`set_gait`, `write`).
"""

from __future__ import annotations

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.model.robot import Rabbit, as_vector, finite_number

_STATE_SHAPE = (st.N_Q,)


def tick_state(q, dq) -> tuple[np.ndarray, np.ndarray]:
    """(q, dq) of a controller call as (5,) float arrays: arrays of that shape pass as they
    are (the tick's fast path); anything else goes through `robot.as_vector`, so a (1,) or
    scalar state is refused with a message instead of broadcast to every joint."""
    if (type(q) is np.ndarray and type(dq) is np.ndarray and q.shape == _STATE_SHAPE
            and dq.shape == _STATE_SHAPE and q.dtype == dq.dtype == np.float64):
        return q, dq
    return as_vector(q, "q", st.N_Q), as_vector(dq, "dq", st.N_Q)


def check_torque_limit(torque_limit) -> float:
    return finite_number(torque_limit, "torque_limit", unit="N m")


def _readonly(array: np.ndarray) -> np.ndarray:
    view = array.view()
    view.flags.writeable = False
    return view


class VirtualConstraints:
    """A generated function of the virtual constraints with the gait bound into its buffers.

    function: the generated function's name (default "virtual_constraints"; a QP data
    function works the same). Its own binding (`robot.lib.bind`): the gait and the model
    parameters stay preloaded.

    evaluate(q, dq) fills `self.out` (name -> output view; for "virtual_constraints": y (4,),
    dy (4,), Lf2_y (4,), LgLf_y (4, 4), u_star (4,), theta (1,), dtheta (1,), s (1,)).
    `inputs` (name -> input buffer) are the buffers to preload further inputs into;
    `alpha` (24,) and `theta_bounds` (2,) are read-only views of the tracked gait's.
    """

    def __init__(self, robot: Rabbit, gait: Gait, function: str = "virtual_constraints"):
        self.fn = robot.lib.bind(function)  # private: the gait stays preloaded
        self.inputs = dict(zip(self.fn.input_names, self.fn.inputs))
        self._q, self._dq = self.inputs["q"], self.inputs["dq"]
        self._alpha, self._theta_bounds = self.inputs["alpha"], self.inputs["theta_bounds"]
        self.write(gait.alpha, gait.theta_bounds)
        self.inputs["model_params"][:] = robot.model_params
        self.alpha, self.theta_bounds = _readonly(self._alpha), _readonly(self._theta_bounds)
        self.out = dict(zip(self.fn.output_names, self.fn.outputs))

    def set_gait(self, gait: Gait) -> None:
        """Track `gait` from the next evaluation on (its alpha and theta bounds)."""
        self.write(gait.alpha, gait.theta_bounds)

    def write(self, alpha: np.ndarray, theta_bounds) -> None:
        """The tracked outputs: alpha (4, 6) and theta_bounds (2,) into the input buffers."""
        self._alpha[:] = alpha.ravel(order="F")
        self._theta_bounds[:] = theta_bounds

    def evaluate(self, q: np.ndarray, dq: np.ndarray) -> dict:
        self._q[:] = q
        self._dq[:] = dq
        self.fn.call()
        return self.out
