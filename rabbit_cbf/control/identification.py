"""Identification from the momentum observer's residual (`estimators.MomentumObserver`): what
the controller's model has wrong, by least squares on the stance dynamics, which are linear in
the parameters fitted.

    FrictionEstimator       the joints' friction coefficients, into the QP's model
                            (`momentum-friction`; each tick one generated C call)
    ParameterEstimator      the friction and the torso's mass, COM and inertia, into the QP's
                            model (`momentum-params`, experimental)
    TorsoInertiaEstimator   the torso's inertia about the hip relative to the rest of the
                            robot, for the step planner only (`momentum-friction-torso`)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rabbit_cbf.model.robot import Rabbit
from rabbit_model import state as st

if TYPE_CHECKING:
    from rabbit_cbf.control.estimators import MomentumObserver

PARAMETER_MEMORY = 2.0
"""s: the parameter estimate weighs the last this many seconds of walking (exponential
forgetting), a few steps."""
PARAMETER_PRIOR = 1e-2
"""Ridge weight of the parameter estimate's prior (the model's own numbers), relative to the
mean diagonal of its normal equations in relative units: a parameter the walk does not excite
stays near the model's."""
PRIOR_FLOOR = 1e3
"""(N m)^2, the least ridge weight of the prior: a few ticks of a walk's data (a tick adds
10^2-10^3 to the normal equations' diagonal in model-value units), so the first ticks of a
run, with next to no data, keep the model's values instead of fitting the noise. Measured
with rate noise 20 mrad/s: without it three of eight walks slipped in their first 2 ms; at
1e4 the knees' viscous friction was still 14% short of the truth after 5 steps."""
TORSO_PARAMETERS = ("torso_mass", "torso_first_moment", "torso_hip_inertia")
"""The torso's (m, m c, I + m c^2), in which the dynamics are linear (a payload on it)."""
FRICTION_PARAMETERS = st.FRICTION_PARAMS
"""Each joint kind's viscous and Coulomb friction (`state.MODEL_PARAM_NAMES` of the same
names)."""
ESTIMATED = TORSO_PARAMETERS + FRICTION_PARAMETERS
"""What a `ParameterEstimator` can estimate, in the order of its vectors."""
ESTIMATED_BY = {"momentum-friction": FRICTION_PARAMETERS, "momentum-params": ESTIMATED}
"""What each estimator identifies besides the observer's residual (`FrictionEstimator`, in
generated C, and `ParameterEstimator`). The friction alone stands rate noise; with the torso
too, the torso's regressor (through the model's acceleration, which the noise moves) lets the
noise into the fit: with 2 mrad / 20 mrad/s of noise, 20 seeds x 30 steps, the friction alone
lands 600/600 (docs/results.md), the friction and the torso 211/240 over 8 seeds."""
LOWEST = {"torso_mass": 0.5, "hip_viscous": 0.1, "hip_coulomb": 0.1, "knee_viscous": 0.1,
          "knee_coulomb": 0.1}
"""The smallest fraction of the model's value an estimate may take (a mass or a friction
coefficient stays positive)."""


def with_prior(A: np.ndarray) -> np.ndarray:
    """The normal matrix A (n, n), in units of the model's values, plus the ridge prior of
    no error: `PARAMETER_PRIOR` of its mean diagonal, at least `PRIOR_FLOOR`."""
    n = A.shape[0]
    return A + max(PARAMETER_PRIOR * np.trace(A) / n, PRIOR_FLOOR) * np.eye(n)


def torso_theta(model_params) -> np.ndarray:
    """(m, m c, I + m c^2) of the torso in `model_params` (kg, kg m, kg m^2)."""
    index = st.MODEL_PARAM
    m, c, inertia = (model_params[index[f"torso_{name}"]] for name in st.LINK_PARAM_FIELDS)
    return np.array([m, m * c, inertia + m * c * c])


def _nominal_values(model_params) -> np.ndarray:
    """The `ESTIMATED` numbers of `model_params`, (7,)."""
    index = st.MODEL_PARAM
    friction = [model_params[index[name]] for name in FRICTION_PARAMETERS]
    return np.concatenate([torso_theta(model_params), friction])


class ParameterEstimator:
    """The joints' friction coefficients, and optionally the torso's mass, COM and inertia (a
    payload on it), from the momentum observer's residual, by least squares. estimated: the
    names of `ESTIMATED` to estimate (`ESTIMATED_BY`); the others keep the model's values.

    The stance dynamics are linear in the `ESTIMATED` parameters phi: the torso's through the
    generated `torso_regressor` (5, 3), the friction F(dq) = Fv dq + Fs (2/pi) atan(k dq)
    through its columns dq_j and (2/pi) atan(k dq_j) of the hips (q1, q2) and the knees (q3,
    q4). On a robot whose phi is the model's plus d_phi the model lacks the generalized force
    -Y d_phi; the observer's r follows it through its first-order lag, so r = -Y_f d_phi with
    Y_f the regressor through the same lag. The normal equations of that, in units of the
    model's values (d_phi = phi_0 rho), are summed with forgetting (`PARAMETER_MEMORY`) and a
    prior of no error (`PARAMETER_PRIOR`); the estimate keeps masses and friction positive
    (`LOWEST`).

    `apply(model_params, disturbance)` writes the estimate into the controller's model
    parameters and leaves in `disturbance` only what it does not explain (the observer's
    output plus Y_ff d_phi, Y_ff the regressor through the output filter too). The model then
    has the payload's mass in its ground reaction (the contact rows), which no generalized
    force can give it, and the friction of the joint speeds now, without the observer's lag.
    """

    def __init__(self, robot: Rabbit, observer: MomentumObserver,
                 estimated: tuple = ESTIMATED):
        unknown = sorted(set(estimated) - set(ESTIMATED))
        if unknown or not estimated:
            raise ValueError(f"a ParameterEstimator estimates some of {list(ESTIMATED)}, got "
                             f"{list(estimated)}")
        self.observer = observer
        self.estimated = tuple(name for name in ESTIMATED if name in estimated)
        """The names of what it estimates, in `ESTIMATED`'s order: the columns of its
        regressor and its vectors."""
        self._columns = [ESTIMATED.index(name) for name in self.estimated]
        self._torso = TORSO_PARAMETERS[0] in self.estimated
        if self._torso and not set(TORSO_PARAMETERS) <= set(self.estimated):
            raise ValueError(f"the torso's parameters are estimated together: "
                             f"{list(TORSO_PARAMETERS)}")
        self.nominal = robot.model_params.copy()
        self.phi0 = _nominal_values(self.nominal)[self._columns]
        self._Y = robot.lib.bind("torso_regressor")
        self._Y.inputs[3][:] = self.nominal
        self._ddq = robot.lib.bind("stance_dynamics")
        self._ddq.inputs[3][:] = self.nominal
        self._M = robot.lib.bind("mass_matrix")
        self._M.inputs[1][:] = self.nominal
        self._smoothing = self.nominal[st.MODEL_PARAM["friction_smoothing"]]
        n = len(self.estimated)
        self._Yf = np.zeros((st.N_Q, n))
        self._Yff = np.zeros((st.N_Q, n))  # through the observer's output filter too
        self._A = np.zeros((n, n))
        self._b = np.zeros(n)
        self.d_phi = np.zeros(n)
        """The estimate: the differences of `estimated` from the model's values (n,)."""
        self._rho = np.zeros(n)  # d_phi in units of the model's values
        self._keep = 1.0 - observer.dt / PARAMETER_MEMORY
        self._lowest = np.array([LOWEST.get(name, -np.inf) for name in self.estimated])
        self._permutation = list(st.RELABEL_PERMUTATION)

    def start(self) -> None:
        for array in (self._Yf, self._Yff, self._A, self._b, self.d_phi, self._rho):
            array[...] = 0.0

    def relabel(self) -> None:
        self._Yf[:] = self._Yf[self._permutation]
        self._Yff[:] = self._Yff[self._permutation]

    def _regressor(self, q, dq, u_applied) -> np.ndarray:
        """Y (5, n) at the measured state (the columns of `estimated`); the torso's with the
        robot's acceleration as the model and the observer's r say it is (no acceleration is
        measured)."""
        Y = np.zeros((st.N_Q, len(ESTIMATED)))
        if self._torso:
            ddq_fn = self._ddq
            ddq_fn.inputs[0][:] = q
            ddq_fn.inputs[1][:] = dq
            ddq_fn.inputs[2][:] = u_applied
            ddq_fn.call()
            M = self._M(q, self.nominal)
            ddq = ddq_fn.outputs[0] + np.linalg.solve(M, self.observer.r)
            Y[:, :3] = self._Y(q, dq, ddq, self.nominal)
        coulomb = (2 / np.pi) * np.arctan(self._smoothing * dq)
        for col, joints in ((3, (st.STANCE_HIP, st.SWING_HIP)),
                            (5, (st.STANCE_KNEE, st.SWING_KNEE))):
            for j in joints:
                Y[j, col] = dq[j]
                Y[j, col + 1] = coulomb[j]
        return Y[:, self._columns]

    def update(self, q, dq, u_applied) -> None:
        """After the observer's update at (q, dq), with the torque applied over the last
        tick: the filtered regressors and the estimate."""
        dt, observer = self.observer.dt, self.observer
        Y = self._regressor(q, dq, u_applied) * self.phi0  # in units of the model's values
        self._Yf += observer.gain * dt * (Y - self._Yf)
        self._Yff += observer.output_filter * dt * (self._Yf - self._Yff)
        Yf = self._Yf
        self._A *= self._keep
        self._A += Yf.T @ Yf
        self._b *= self._keep
        self._b -= Yf.T @ observer.r  # r = -Y_f d_phi: the model lacks what the robot needs
        rho = np.linalg.solve(with_prior(self._A), self._b)
        rho = np.maximum(rho, self._lowest - 1.0)
        if self._torso:
            m, first = self.phi0[:2] * (1 + rho[:2])
            hip_inertia = max(self.phi0[2] * (1 + rho[2]), first**2 / m)  # I >= 0
            rho[2] = hip_inertia / self.phi0[2] - 1
        self._rho[:] = rho
        self.d_phi[:] = self.phi0 * rho

    def apply(self, model_params: np.ndarray, disturbance: np.ndarray) -> None:
        phi = self.phi0 + self.d_phi
        index = st.MODEL_PARAM
        if self._torso:
            m, first, hip_inertia = phi[:3]
            c = first / m
            model_params[index["torso_mass"]] = m
            model_params[index["torso_com_offset"]] = c
            model_params[index["torso_inertia"]] = hip_inertia - m * c * c
        for name, value in zip(self.estimated, phi):
            if name in FRICTION_PARAMETERS:
                model_params[index[name]] = value
        disturbance += self._Yff @ self._rho  # (the observer's output is filtered twice)


class FrictionEstimator:
    """`ParameterEstimator` of the joints' friction alone (`FRICTION_PARAMETERS`), the same
    least squares, with each tick one call of the generated `friction_estimator` (its state
    laid out as `state.FRICTION_ESTIMATOR_STATE`): the `momentum-friction` estimator. The
    friction follows the joint speeds now, without the observer's lag, where it turns at a
    joint's reversal."""

    estimated = FRICTION_PARAMETERS

    def __init__(self, robot: Rabbit, observer: MomentumObserver):
        self.observer = observer
        index = st.MODEL_PARAM
        self.phi0 = np.array([robot.model_params[index[name]] for name in self.estimated])
        self._tick = robot.lib.bind("friction_estimator")
        self._dq, residual, self._state, constants = self._tick.inputs
        self._tick.share_input(1, observer.r)  # the observer's residual, no copy
        constants[:] = np.concatenate([
            self.phi0, [LOWEST[name] for name in self.estimated],
            [robot.model_params[index["friction_smoothing"]], observer.gain,
             observer.output_filter, observer.dt, 1.0 - observer.dt / PARAMETER_MEMORY,
             PARAMETER_PRIOR, PRIOR_FLOOR]])
        self._state_next, self._rho, self._coefficients, self._explained = self._tick.outputs
        self._regressors = self._state[:2 * st.N_Q * len(self.estimated)].reshape(
            (st.N_Q, 2 * len(self.estimated)), order="F")  # Yf | Yff, rows are coordinates
        self._permutation = list(st.RELABEL_PERMUTATION)
        where = [index[name] for name in self.estimated]
        consecutive = where == list(range(where[0], where[0] + len(where)))
        self._in_model = slice(where[0], where[-1] + 1) if consecutive else where

    @property
    def d_phi(self) -> np.ndarray:
        """The estimate: the coefficients' differences from the model's (4,)."""
        return self.phi0 * self._rho

    def start(self) -> None:
        self._state[:] = 0.0
        self._rho[:] = 0.0
        self._coefficients[:] = self.phi0
        self._explained[:] = 0.0

    def relabel(self) -> None:
        self._regressors[:] = self._regressors[self._permutation]

    def update(self, q, dq, u_applied) -> None:
        """After the observer's update at (q, dq): the filtered regressors and the estimate
        (q and u_applied are not needed: the friction depends on dq alone)."""
        self._dq[:] = dq
        self._tick.call()
        self._state[:] = self._state_next

    def apply(self, model_params: np.ndarray, disturbance: np.ndarray) -> None:
        model_params[self._in_model] = self._coefficients  # phi0 (1 + rho)
        disturbance += self._explained  # (the observer's output is filtered twice)

TORSO_SAMPLE_TICKS = 5
"""The `TorsoInertiaEstimator` takes every this many control ticks (5 ms: its estimate is
read once a step, and the observer's residual it fits moves with a 20 ms time constant)."""
TORSO_RATIO_RANGE = (0.5, 2.0)
"""The hip-inertia ratios a `TorsoInertiaEstimator` reports, at most (beyond them the fit is
not a payload a walking robot carries)."""


class TorsoInertiaEstimator:
    """The torso's inertia about the hip, relative to the rest of the robot, as the plant has
    it against the controller's model, and its standard error: the step planner's estimate
    (`estimate`, read at each step's start; `momentum-friction-torso`).

    Why: a gait swings the torso through its pitch, and the hip torque that swings it pushes
    the legs back the other way. A torso heavier about the hip than the gait's design (a
    payload above its COM) pushes them harder: the legs vault over the stance foot faster
    and the torques and the friction the short steps need grow past the limits (measured:
    +3 kg 0.2 m above the torso's COM ran each step 20-45% faster than designed, also with
    the payload known exactly to the controller). `LibraryPlanner` scales the torso's swing
    by 1 / ratio (`gait.torso_swing_scaled`) where the ratio is known well enough.

    The fit: the momentum observer's residual r against the regressor of four unknowns in
    units of the model's values: the torso's (m, m c, I + m c^2) changes rho_t beyond a
    scale of every link's mass and inertia (1 + rho_s), and the joints' viscous and Coulomb
    friction (so that neither is taken for the other). Its columns are the generated
    `torso_regressor` times the model's torso, d(M ddq + bias)/d(scale) = M_links ddq + bias
    (the stance dynamics are homogeneous of degree one in the links' inertial parameters) and
    the friction's columns as `ParameterEstimator`'s, through the observer's lag. The
    acceleration is the model's under the applied torque (none is measured; with r added, as
    `ParameterEstimator` does, the measurement's noise in r would be in its own regressor:
    the ratio read 1.4 on the nominal robot under 20 mrad/s of rate noise). The normal
    equations are summed every `TORSO_SAMPLE_TICKS` ticks with forgetting
    (`PARAMETER_MEMORY`), one call of the generated `torso_estimator` a sample, and solved
    with the ridge prior of no error (`PARAMETER_PRIOR`, `PRIOR_FLOOR`) when the planner asks.
    The ratio is the torso's hip inertia over the links' scale, over the model's:
    (1 + rho_s + rho_I) / (1 + rho_s), 1 for a robot uniformly heavier or lighter than the
    model. The controller's QP never sees it.
    """

    def __init__(self, robot: Rabbit, observer: MomentumObserver,
                 sample_ticks: int = TORSO_SAMPLE_TICKS):
        self.observer = observer
        self.sample_ticks = int(sample_ticks)
        # One sample is one call of the generated `torso_estimator`, its state
        # (`state.TORSO_ESTIMATOR_STATE`) carried in its input.
        self._tick = robot.lib.bind("torso_estimator")
        self._q, self._dq, self._u, residual, params, self._state, constants = self._tick.inputs
        self._tick.share_input(3, observer.r)  # the observer's residual, no copy
        params[:] = robot.model_params
        dt = observer.dt * self.sample_ticks
        self.lag = 1.0 - (1.0 - observer.gain * observer.dt) ** self.sample_ticks
        """r's first-order lag over one sample, which the regressor goes through: the
        observer's own discrete law, r += K dt (tau - r) a tick."""
        self.keep = 1.0 - dt / PARAMETER_MEMORY
        """The forgetting factor per sample."""
        constants[:] = (self.lag, self.keep)
        self._state_next = self._tick.outputs[0]
        n = len(st.TORSO_FIT_COLUMNS)
        sizes = [int(np.prod(shape)) for _, shape in st.TORSO_ESTIMATOR_STATE]
        blocks = np.split(self._state, np.cumsum(sizes)[:-1])
        self._Yf = blocks[0].reshape((st.N_Q, n), order="F")  # rows are coordinates
        self._A = blocks[1].reshape((n, n), order="F")
        self._b, self._rr, self._samples = blocks[2], blocks[3], blocks[4]
        self.rho = np.zeros(n)
        """The last fit (n,), `state.TORSO_FIT_COLUMNS`: the torso's (m, m c, I_hip) beyond
        the links' scale, the scale, then the friction coefficients, each in units of the
        model's value."""
        self._ticks = 0
        self._permutation = list(st.RELABEL_PERMUTATION)

    def fit_state(self) -> dict:
        """The fit's sums so far, copies by `state.TORSO_ESTIMATOR_STATE`'s names: the
        filtered regressor (5, 8), the normal matrix (8, 8) and vector (8,), r^T r and the
        samples (floats), all with forgetting."""
        blocks = (self._Yf, self._A, self._b, float(self._rr[0]), float(self._samples[0]))
        return {name: np.array(block) if isinstance(block, np.ndarray) else block
                for (name, _), block in zip(st.TORSO_ESTIMATOR_STATE, blocks)}

    def start(self) -> None:
        self._state[:] = 0.0
        self.rho[:] = 0.0
        self._ticks = 0

    def relabel(self) -> None:
        self._Yf[:] = self._Yf[self._permutation]

    def update(self, q, dq, u_applied) -> None:
        """After the observer's update at (q, dq), with the torque applied over the last tick:
        every `sample_ticks`-th call adds to the fit (one generated call)."""
        self._ticks += 1
        if self._ticks % self.sample_ticks:
            return
        self._q[:] = q
        self._dq[:] = dq
        self._u[:] = u_applied
        self._tick.call()
        self._state[:] = self._state_next

    def estimate(self) -> tuple[float, float]:
        """(ratio, standard error): the plant's torso hip inertia over its links' scale, over
        the model's (1: as the model; 1.29 for +3 kg 0.2 m above the torso's COM), clipped to
        `TORSO_RATIO_RANGE`, and the ratio's standard error from the fit's residual (inf
        before the fit has data). The ratio reads low under a payload (1.19-1.23 for 1.29):
        the fit's acceleration is the model's, and the prior's floor (`PRIOR_FLOOR`, set for
        the friction's 1 ms samples) weighs more against 5 ms ones (1.24 without it, seed 0
        after 3 steps). Measured on seed 0's walk: 0.001-0.02 under a payload or a
        mass or friction error, 0.09-0.45 under measurement noise of 1-2 mrad / 10-20 mrad/s
        (whose residual the torso's columns take in part: the ratio read 0.75-1.42 there)."""
        n = len(self.rho)
        samples, rr = float(self._samples[0]), float(self._rr[0])
        normal = with_prior(self._A)
        self.rho[:] = np.linalg.solve(normal, self._b)
        scale = max(1.0 + self.rho[3], 0.1)
        ratio = (scale + self.rho[2]) / scale
        error = float("inf")
        dof = samples * st.N_Q - n
        if dof > 0:  # the residual r^T r - b^T rho per sample and coordinate, through the
            # ratio's gradient in (rho_I, rho_s)
            variance = max(rr - float(self._b @ self.rho), 0.0) / dof
            gradient = np.zeros(n)
            gradient[2] = 1.0 / scale
            gradient[3] = -self.rho[2] / scale**2
            error = float(np.sqrt(variance * gradient @ np.linalg.solve(normal, gradient)))
        low, high = TORSO_RATIO_RANGE
        return float(min(max(ratio, low), high)), error
