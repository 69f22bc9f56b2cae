"""Estimators between the measurement and the controller: what the controller's model lacks.

`MomentumObserver` is a generalized-momentum disturbance observer (De Luca et al.; the
residual of Haddadin's collision detection). With p = M(q) dq of the controller's model (the
belief), the stance dynamics M ddq + bias + F = B u + tau_d give

    dp/dt = B u + beta(q, dq) + tau_d,    beta = dM/dt dq - bias - F

(generated `momentum`: p and beta). The residual

    r(t) = K (p(t) - p(0) - integral_0^t (B u + beta + r) ds)

obeys dr/dt = K (tau_d - r): r tracks the unmodelled generalized force tau_d (friction that
is not the model's, a heavier link, a payload, a late torque) with the time constant 1/K,
from the measured state and the applied torque alone; no acceleration is measured. The
controllers add r, through one more low-pass filter against measurement noise
(`OUTPUT_FILTER`), to their model's stance dynamics (the generated functions' `disturbance`
input), so the CLF row, the barrier rows and the contact rows plan with the reaction the
robot will produce.

At an impact the legs swap roles: r is relabelled with them, and the integral restarts at
the post-impact momentum so that r carries on where it was (the impulse is the impact's, not
a disturbance). The discrete update sums the integral one control tick dt at a time: the
torque applied over the tick (held, so exact), beta by the trapezoid rule, r at the tick's
start.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rabbit_cbf.control.identification import (FrictionEstimator, ParameterEstimator,
                                               TorsoInertiaEstimator)
from rabbit_cbf.model.robot import Rabbit, finite_number
from rabbit_model import state as st

ESTIMATORS = ("none", "momentum", "momentum-friction", "momentum-friction-torso",
              "momentum-params")
"""The estimators a controller can run (`--estimator`): none, `MomentumObserver`, or the
observer and an estimator of `identification` on its residual (of the joints' friction, or of
the friction and the torso: `identification.ESTIMATED_BY`); momentum-friction-torso is
momentum-friction and a `TorsoInertiaEstimator` for the step planner."""
OUTPUT_FILTER = 50.0
"""1/s: what the controller's model takes is r through one more first-order filter of this
bandwidth. r = K (p - I) carries the measured momentum's noise times K (20 mrad/s of rate
noise is about 5 N m on r at K = 50 1/s); the filter cuts that to about 1 N m for 20 ms more
lag."""
OBSERVER_GAIN = 50.0
"""1/s, K of `MomentumObserver`: r follows a step of tau_d with a 20 ms time constant, short
next to a step (0.5-1 s) and long next to a tick (1 ms), so a tick's noise is averaged over
about 20 ticks."""


class MomentumObserver:
    """The generalized-momentum observer of the module docstring.

    robot: the controller's model (its `model_params` are the belief). gain: K, 1/s.
    dt: s, the control tick over which each applied torque acts.

    `start(q, dq)` at a run's start; `relabel(q, dq)` at each later step's start (after the
    impact); `update(q, dq, u_applied)` every tick with the measured state and the torque
    applied since the last update, which writes the estimate into `out` (5,), N m (for
    instance a controller's `disturbance` input buffer).
    """

    def __init__(self, robot: Rabbit, out: np.ndarray, gain: float = OBSERVER_GAIN,
                 dt: float = 1e-3):
        self.gain = finite_number(gain, "observer gain", unit="1/s")
        self.output_filter = OUTPUT_FILTER
        self.dt = finite_number(dt, "dt", unit="s")
        self.out = out
        # One tick is one call of the generated `momentum_observer`, its state (integral,
        # beta of the last tick, r, filtered r: `state.OBSERVER_STATE`) carried in its input.
        self._tick = robot.lib.bind("momentum_observer")
        self._q, self._dq, self._u, params, self._state, gains = self._tick.inputs
        params[:] = robot.model_params
        gains[:] = (self.gain, self.output_filter, self.dt)
        self._state_next = self._tick.outputs[0]
        blocks = [self._state[i * st.N_Q:(i + 1) * st.N_Q] for i in range(len(st.OBSERVER_STATE))]
        self._integral, self._beta_before, self.r, self.filtered = blocks
        """r: the residual (5,), N m. Every coordinate's is fed (through the output filter),
        the torso's too (a mass error's share on the unactuated coordinate): fed only on the
        actuated joints, a 3 kg payload 0.2 m above the torso's COM slipped sooner (measured,
        seeds 0 and 7). filtered: r through the output filter (`OUTPUT_FILTER`), N m: what
        `out` gets."""
        self._momentum = robot.lib.bind("momentum")  # p and beta at a (re)start
        self._momentum.inputs[2][:] = robot.model_params
        self._p, self._beta = self._momentum.outputs
        self._started = False
        self._restart_state = None  # the state of the last (re)start, until the next update
        self.held = False
        self._permutation = list(st.RELABEL_PERMUTATION)

    def start(self, q, dq) -> None:
        """A run starts at (q, dq): r = 0."""
        self.r[:] = 0.0
        self.filtered[:] = 0.0
        self._restart(q, dq)

    def relabel(self, q, dq) -> None:
        """A step starts at (q, dq) after an impact: r in the new legs' roles, kept."""
        self.r[:] = self.r[self._permutation]
        self.filtered[:] = self.filtered[self._permutation]
        self._restart(q, dq)

    def _restart(self, q, dq) -> None:
        momentum = self._momentum
        momentum.inputs[0][:] = q
        momentum.inputs[1][:] = dq
        momentum.call()
        # r = K (p - I) holds at the restart: I = p - r / K.
        self._integral[:] = self._p - self.r / self.gain
        self.out[:] = self.filtered
        self._beta_before[:] = self._beta
        self._started = True
        self.held = False
        self._restart_state = np.concatenate([q, dq])

    def hold(self) -> None:
        """Keep the estimate as it is until the next `relabel` (or `start`): an impact that
        takes time (two feet on the ground) is no stance phase of the model."""
        self.held = True

    def update(self, q, dq, u_applied) -> np.ndarray:
        """The estimate r (5,) N m at the measured state (q, dq), the torque u_applied (4,)
        having acted since the last update (or the start); held after `hold`."""
        if not self._started:
            raise RuntimeError("MomentumObserver.update before start(q, dq)")
        if self.held:
            return self.out
        if self._restart_state is not None:
            restart, self._restart_state = self._restart_state, None
            if np.array_equal(restart[: st.N_Q], q) and np.array_equal(restart[st.N_Q:], dq):
                return self.out  # the tick of the restart itself: no time has passed
        self._q[:] = q
        self._dq[:] = dq
        self._u[:] = u_applied
        self._tick.call()
        self._state[:] = self._state_next
        self.out[:] = self.filtered
        return self.out


class DelayLine:
    """The torques a controller has sent and the plant has not applied yet, under an input
    delay of `delay_ticks` ticks: the torque computed `delay_ticks` ticks before, until there
    is one the first one. The plant's delay (`sim.loop.MeasuredController`) and a controller's
    knowledge of it (`DelayPredictor`) are both this line. `send(u)` returns the torque the
    plant applies this tick; `upcoming()` the torques it applies in the next `delay_ticks`
    ticks, before the one computed now."""

    def __init__(self, delay_ticks: int):
        self.delay_ticks = int(delay_ticks)
        self._sent: list[np.ndarray] = []

    def reset(self) -> None:
        self._sent.clear()

    def relabel(self) -> None:
        """The legs swapped roles: the torques in flight swap with them (they belong to the
        motors, `state.U_RELABEL_PERMUTATION`)."""
        self._sent = [u[list(st.U_RELABEL_PERMUTATION)] for u in self._sent]

    def send(self, u: np.ndarray) -> np.ndarray:
        self._sent.append(u)
        if len(self._sent) > self.delay_ticks:
            return self._sent.pop(0)
        return self._sent[0]

    def upcoming(self) -> list:
        if not self._sent:
            return []  # the first tick: the plant will hold the torque computed now
        return [self._sent[0]] * (self.delay_ticks - len(self._sent)) + self._sent


class DelayPredictor:
    """Predictor feedback for a known input delay (Molnar, Kiss, Ames, Orosz): the measured
    state propagated over the delay with the torques already sent (`DelayLine.upcoming`), by
    one RK4 step of the controller's model per tick, with the observer's estimate (if any)
    added to the actuated joints' torque. The controller then computes its torque for the
    state in which it will act."""

    def __init__(self, robot: Rabbit, line: DelayLine, dt: float = 1e-3,
                 disturbance: np.ndarray | None = None):
        self.line = line
        self.disturbance = disturbance
        self._rk4 = robot.lib.bind("rk4_step")
        self._rk4.inputs[3][:] = finite_number(dt, "dt", unit="s")
        self._rk4.inputs[4][:] = robot.model_params
        self._actuated = list(st.ACTUATED)

    def predict(self, q: np.ndarray, dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        upcoming = self.line.upcoming()
        if not upcoming:
            return q, dq
        rk4 = self._rk4
        q_in, dq_in, u_in = rk4.inputs[:3]
        q_in[:] = q
        dq_in[:] = dq
        extra = 0.0 if self.disturbance is None else self.disturbance[self._actuated]
        for u in upcoming:
            u_in[:] = u + extra
            rk4.call()
            q_in[:] = rk4.outputs[0]
            dq_in[:] = rk4.outputs[1]
        return q_in.copy(), dq_in.copy()


@dataclass(frozen=True)
class Estimation:
    """What a QP controller estimates besides its measurement. estimator: one of
    `ESTIMATORS`. predict_delay: the input delay in ticks its `DelayPredictor` predicts over
    (0: none). control_dt: s, the tick."""

    estimator: str = "none"
    predict_delay: int = 0
    control_dt: float = 1e-3

    def __post_init__(self):
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"unknown estimator {self.estimator!r}; choose from "
                             f"{list(ESTIMATORS)}")

    def build(self, robot: Rabbit, disturbance: np.ndarray):
        """(observer or None, parameter estimator or None, delay line, predictor or None,
        torso inertia estimator or None), the observer writing into `disturbance`."""
        observer = (MomentumObserver(robot, disturbance, dt=self.control_dt)
                    if self.estimator != "none" else None)
        parameters = {"momentum-friction": FrictionEstimator,
                      "momentum-friction-torso": FrictionEstimator,
                      "momentum-params": ParameterEstimator}.get(self.estimator)
        if parameters is not None:
            parameters = parameters(robot, observer)
        torso = (TorsoInertiaEstimator(robot, observer)
                 if self.estimator == "momentum-friction-torso" else None)
        line = DelayLine(self.predict_delay)
        predictor = (DelayPredictor(robot, line, self.control_dt,
                                    disturbance if observer is not None else None)
                     if self.predict_delay else None)
        return observer, parameters, line, predictor, torso
