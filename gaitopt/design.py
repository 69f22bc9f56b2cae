"""Nominal periodic HZD gait for RABBIT (`make gait`): CasADi + IPOPT on the zero dynamics.

On the zero dynamics surface Z (y = 0, dy = 0) the configuration is a function of theta alone:

    q = Phi(theta) = (y_d(s), theta - y_d1(s) - y_d3(s)/2),   s = (theta - th0) / (thf - th0)

(the last entry inverts theta = q5 + q1 + q3/2), dq = Phi' w and ddq = Phi'' w^2 + Phi' dw/dt,
with w = dtheta/dt. The unactuated fifth row of M ddq + bias + F = B u carries no torque and no
friction (q5 is not a joint), so it gives the 1-DOF zero dynamics; with zeta = w^2 / 2,

    d zeta / d theta = -(2 zeta A(theta) + G5(theta)) / D(theta),
    D = M5 . Phi',  A = M5 . Phi'' + bias5(Phi, Phi') - G5,

linear in zeta and integrated here with RK4 in theta. Decision variables: the Bezier
coefficients alpha (4, 6), the theta bounds (th0, thf) and zeta at the start of the step.
Constraints: hybrid invariance / periodicity (Delta(Phi(thf), Phi'(thf) wf) = (Phi(th0),
Phi'(th0) w0), which fixes alpha's first two columns as usual), the 0.45 m step on the ground,
torques, the stance foot's normal force and friction ratio, a valid impact (normal impulse
> 0, |t/n| <= 0.6, the old stance foot lifting off), swing-foot clearance, theta progressing.
Cost: integral of |u|^2 dt per metre.

`python -m gaitopt.design --out rabbit_cbf/gaits/nominal.json` writes the shipped gait file
(`make gait`); `python -m gaitopt.design --step-length 0.35 [--speed 0.7] --out mine.json`
designs another (every bound of `StepBounds` the nominal gait obeys is an option, its default
the nominal's), which `rabbit-cbf walk --gaits nominal --gait mine.json` walks. The file
records the model it was designed for (`made_by.model_hash`: `rabbit_cbf.gaits.gait.Gait.load`
refuses it under another) and the options it was designed with (`made_by.options`, and
`made_by.arguments`, the command line that rebuilds it).
"""

from __future__ import annotations

import datetime as _dt
import math
import shlex
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.model import model_functions
from codegen.outputs import bezier, bezier_derivative_coeffs
from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_model.contract import model_hash

STEP_LENGTH = 0.45
"""m, the paper's nominal step."""
N_GRID = 60
"""RK4 steps in theta over a step (the constraints are enforced at every grid point)."""
TORQUE_BOUND = 90.0
"""N m. Below the 150 N m limit, to leave the barrier controllers room."""
MID_STEP_CLEARANCE = 0.06
"""m, minimum swing-foot height at mid-step; a parabola in s below it elsewhere."""
MIN_NORMAL_FORCE = 50.0
"""N, stance-foot normal force floor (the robot weighs 314 N)."""
FRICTION_RATIO = 0.6
STEP_TIME_BOUNDS = (0.45, 0.9)
"""s, step duration range the optimiser may choose from."""
MIN_N_GRID = 10
"""RK4 steps at least (--grid): fewer leave the step's constraints unchecked between points
a tenth of the step apart."""
LEG_REACH = 2 * (par.FEMUR.length + par.TIBIA.length)
"""m: the feet of two straight legs at most this far apart (RABBIT: 1.6 m): no step is longer."""
ROBOT_WEIGHT = par.GRAVITY * (par.TORSO.mass + 2 * (par.FEMUR.mass + par.TIBIA.mass))
"""N (RABBIT: 314 N). Over a periodic step the stance force averages less than the weight
(the impact's impulse carries the rest), so no gait keeps the normal force above it."""
HEAD, SWING_FOOT = st.POINT_NAMES.index("torso_top"), st.POINT_NAMES.index("swing_foot")
DEFAULT_OUT = Path(__file__).resolve().parent.parent / "rabbit_cbf" / "gaits" / "nominal.json"
IPOPT_OPTIONS = {"ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-10, "ipopt.max_iter": 3000,
                 "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}


def _zero_dynamics_pieces(fns: dict):
    """SX functions of (theta, alpha, theta_bounds) on Z: Phi, Phi', Phi'', D, A, G5."""
    theta = ca.SX.sym("theta")
    alpha = ca.SX.sym("alpha", st.N_U, st.N_ALPHA)
    tb = ca.SX.sym("theta_bounds", 2)
    span = tb[1] - tb[0]
    s = (theta - tb[0]) / span
    d1 = bezier_derivative_coeffs(alpha)
    d2 = bezier_derivative_coeffs(d1)
    qa, dqa, ddqa = bezier(alpha, s), bezier(d1, s) / span, bezier(d2, s) / span**2
    # theta = q5 + q1 + q3/2 inverted for q5 (st.THETA_COEFFS).
    phi = ca.vertcat(qa, theta - qa[0] - qa[2] / 2)
    dphi = ca.vertcat(dqa, 1 - dqa[0] - dqa[2] / 2)
    ddphi = ca.vertcat(ddqa, -ddqa[0] - ddqa[2] / 2)
    params = ca.DM(par.model_params())
    M = fns["mass_matrix"](phi, params)
    G = fns["gravity"](phi, params)
    b1 = fns["bias"](phi, dphi, params)  # bias at w = 1: Coriolis is quadratic in w
    D = ca.dot(M[4, :].T, dphi)
    A = ca.dot(M[4, :].T, ddphi) + b1[4] - G[4]
    return ca.Function("zero_dynamics", [theta, alpha, tb], [phi, dphi, ddphi, D, A, G[4]])


def _initial_guess(step_length: float = STEP_LENGTH):
    """A hand-made gait: symmetric pose at impact, swing knee bent more at mid-step."""
    knee, torso = 0.25, 0.05
    line = np.arcsin(step_length / 2 / (0.8 * np.cos(knee / 2)))
    q_end = np.array([line - knee / 2 - torso, -line - knee / 2 - torso, knee, knee, torso])
    q_start = q_end[list(st.RELABEL_PERMUTATION)]
    s = np.linspace(0, 1, st.N_ALPHA)
    alpha = np.outer(q_start[:4], 1 - s) + np.outer(q_end[:4], s)
    alpha[3, 1:-1] += 0.6 * np.sin(np.pi * s[1:-1])  # swing knee flexion for clearance
    th0 = float(np.dot(st.THETA_COEFFS, q_start))
    thf = float(np.dot(st.THETA_COEFFS, q_end))
    return alpha, np.array([th0, thf]), 0.5 * 0.9**2


@dataclass(frozen=True)
class StepBounds:
    """The physical bounds every designed step obeys (units: N m, N, m, s, rad/s).

    clearance: (height m, "phase" | "position"): the swing foot stays above a parabola of that
        height, in the phase s (the nominal gait's) or in the swing foot's horizontal travel
        from its lift-off x to its touchdown x ("position", the library's: a parabola in s
        cannot follow a short step's late, steep descent).
    near_margin_width: m or None: the swing foot also stays outside the foothold barrier's near
        circle (`codegen/barriers.py`, eq. 42 g_near) of a foothold this wide centred on the
        touchdown point, so the CBF has nothing to correct on the gait itself.
    min_dtheta: rad/s, theta keeps progressing at least this fast (momentum margin).
    head_max: m or None: the head (torso top) stays at or below this height above the stance
        foot at every grid point (a crouched gait, for walking under a ceiling); None: no bound.
    """

    torque: float = TORQUE_BOUND
    min_normal_force: float = MIN_NORMAL_FORCE
    friction_ratio: float = FRICTION_RATIO
    impact_friction_ratio: float = FRICTION_RATIO
    clearance: tuple = (MID_STEP_CLEARANCE, "phase")
    near_margin_width: float | None = None
    near_R2: float = 0.8
    duration: tuple = STEP_TIME_BOUNDS
    min_dtheta: float = 0.2
    touchdown_speed: float = 0.05
    head_max: float | None = None


@dataclass(frozen=True)
class Boundary:
    """A fixed step boundary on the zero-dynamics surface: pose q (5,) rad and velocity dq (5,)
    rad/s. At the start the state is exact; at the end dq is a direction, scaled by the free
    speed factor c (the end velocity is c dq) within `speed_band`."""

    q: np.ndarray
    dq: np.ndarray
    speed_band: tuple = (1.0, 1.0)


class StepNlp:
    """One step NLP on the zero dynamics, built once and solved for many boundary values.

    kind "periodic": the post-impact state of the step's own end is its start (hybrid
        invariance), `step_length` on the ground, all of alpha free.
    kind "transition": the step starts exactly at a given state (alpha's first two columns and
        theta_start fixed by it) and ends on a given pose with velocity c times a given
        velocity (the last two columns and theta_end fixed), c free in a band; only alpha's
        interior columns 2..3, c and the speed profile are free.

    The boundary values are Opti parameters, so the expensive part (building the graph and
    its exact Hessian) is paid once per process; `solve(...)` then only runs IPOPT.
    """

    def __init__(self, bounds: StepBounds, kind: str = "periodic", n_grid: int = N_GRID,
                 expand: bool = False, max_iter: int | None = None):
        if kind not in ("periodic", "transition"):
            raise ValueError(f"kind must be 'periodic' or 'transition', got {kind!r}")
        self.bounds, self.kind = bounds, kind
        fns = {f.name(): f for f in model_functions()}
        self._fns = fns
        zd = self._zd = _zero_dynamics_pieces(fns)
        params = ca.DM(par.model_params())
        opti = self.opti = ca.Opti()
        alpha = self.alpha = opti.variable(st.N_U, st.N_ALPHA)
        tb = self.tb = opti.variable(2)
        # Multiple shooting in theta: zeta at every grid point is a variable, RK4 links them.
        zetas = self.zetas = [opti.variable() for _ in range(n_grid + 1)]
        zeta0 = zetas[0]
        self.p_length = opti.parameter()  # m, touchdown x of the swing foot
        self.p_liftoff = opti.parameter()  # m, lift-off x of the swing foot

        def rate(theta, zeta):
            _, _, _, D, A, G5 = zd(theta, alpha, tb)
            return -(2 * zeta * A + G5) / D

        h = (tb[1] - tb[0]) / n_grid
        thetas = self.thetas = [tb[0] + k * h for k in range(n_grid + 1)]
        for k in range(n_grid):
            th, z = thetas[k], zetas[k]
            k1 = rate(th, z)
            k2 = rate(th + h / 2, z + h / 2 * k1)
            k3 = rate(th + h / 2, z + h / 2 * k2)
            k4 = rate(th + h, z + h * k3)
            opti.subject_to(zetas[k + 1] == z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))

        height, clearance_kind = bounds.clearance
        cost, duration = 0, 0
        dts = []
        torques = self.torques = []
        mu_s = bounds.friction_ratio
        for k, (th, z) in enumerate(zip(thetas, zetas)):
            opti.subject_to(z >= 0.5 * bounds.min_dtheta**2)  # theta keeps progressing
            phi, dphi, ddphi, D, A, G5 = zd(th, alpha, tb)
            w = ca.sqrt(2 * z)
            dw = -(2 * z * A + G5) / D  # dw/dt = d zeta / d theta
            q, dq = phi, dphi * w
            ddq = ddphi * w**2 + dphi * dw
            M = fns["mass_matrix"](q, params)
            tau = M @ ddq + fns["bias"](q, dq, params) + fns["friction"](dq, params)
            u = tau[:4]
            torques.append(u)
            opti.subject_to(opti.bounded(-bounds.torque, u, bounds.torque))
            force = fns["stance_force"](q, dq, ddq, params)
            opti.subject_to(force[1] >= bounds.min_normal_force)
            opti.subject_to(opti.bounded(-mu_s * force[1], force[0], mu_s * force[1]))
            s = k / n_grid
            points = fns["points"](q)
            p_swing = points[:, SWING_FOOT]
            if bounds.head_max is not None:
                opti.subject_to(points[1, HEAD] <= bounds.head_max)
            if 0 < k < n_grid:
                if clearance_kind == "phase":
                    opti.subject_to(p_swing[1] >= height * 4 * s * (1 - s))
                else:
                    r = (p_swing[0] - self.p_liftoff) / (self.p_length - self.p_liftoff)
                    opti.subject_to(p_swing[1] >= height * 4 * r * (1 - r))
                    opti.subject_to(p_swing[1] >= 0)
                if bounds.near_margin_width is not None:
                    l_min, R2 = self.p_length - bounds.near_margin_width / 2, bounds.near_R2
                    g_near = (ca.sqrt((R2 + p_swing[1]) ** 2 + (p_swing[0] - l_min / 2) ** 2)
                              - ca.sqrt(R2**2 + (l_min / 2) ** 2))
                    opti.subject_to(g_near >= 0)
            opti.subject_to(opti.bounded(0.0, q[2:4], 1.4))  # no knee hyperextension
            opti.subject_to(opti.bounded(-0.2, q[4], 0.4))  # torso within a sane lean
            if k < n_grid:
                w_next = ca.sqrt(2 * zetas[k + 1])
                dt = 2 * h / (w + w_next)  # exact for w linear in theta
                dts.append(dt)
                duration += dt
        for k in range(n_grid):
            cost += dts[k] * 0.5 * (ca.sumsqr(torques[k]) + ca.sumsqr(torques[k + 1]))
        opti.subject_to(opti.bounded(bounds.duration[0], duration, bounds.duration[1]))
        self.duration, self.cost = duration, cost / self.p_length

        # End of step: the swing foot on the ground, step_length ahead, moving down.
        phi_f, dphi_f, _, _, _, _ = zd(tb[1], alpha, tb)
        q_minus, dq_minus = phi_f, dphi_f * ca.sqrt(2 * zetas[-1])
        p_sw, v_sw, _ = fns["swing_foot"](q_minus, dq_minus)
        opti.subject_to(v_sw[1] <= -bounds.touchdown_speed)
        q_plus, dq_plus, impulse, dqe_plus = fns["impact"](q_minus, dq_minus, params)
        opti.subject_to(impulse[1] >= 5.0)
        mu_i = bounds.impact_friction_ratio
        opti.subject_to(opti.bounded(-mu_i * impulse[1], impulse[0], mu_i * impulse[1]))
        opti.subject_to(dqe_plus[6] >= 0.05)  # the old stance foot lifts off (base z velocity)
        self.boundary = dict(q_minus=q_minus, dq_minus=dq_minus, q_plus=q_plus, dq_plus=dq_plus,
                             impulse=impulse, p_sw=p_sw)
        phi_0, dphi_0, _, _, _, _ = zd(tb[0], alpha, tb)
        self.speed_factor = None
        if kind == "periodic":
            opti.subject_to(p_sw[0] == self.p_length)
            opti.subject_to(p_sw[1] == 0)
            # Hybrid invariance: the post-impact state is the start of the same orbit on Z.
            opti.subject_to(q_plus == phi_0)
            opti.subject_to(dq_plus == dphi_0 * ca.sqrt(2 * zeta0))
            opti.subject_to(tb[1] - tb[0] >= 0.2)
        else:
            # Fixed ends, written through the Bezier end columns: y_d(0) = alpha_0 and
            # dy_d/ds(0) = M (alpha_1 - alpha_0) = span dq_act/dtheta, the same at s = 1.
            self.p_tb = opti.parameter(2)
            self.p_alpha_ends = opti.parameter(st.N_U, 4)  # columns 0, 1, 4, 5
            self.p_zeta0 = opti.parameter()
            self.p_zeta_ref = opti.parameter()  # zeta at the end for c = 1
            self.p_band = opti.parameter(2)
            opti.subject_to(tb == self.p_tb)
            for j, col in enumerate((0, 1, 4, 5)):
                opti.subject_to(alpha[:, col] == self.p_alpha_ends[:, j])
            opti.subject_to(zeta0 == self.p_zeta0)
            c = self.speed_factor = opti.variable()
            opti.subject_to(opti.bounded(self.p_band[0], c, self.p_band[1]))
            opti.subject_to(zetas[-1] == c**2 * self.p_zeta_ref)
        opti.minimize(self.cost)
        # expand: the MX graph becomes one SX graph (slower to build, faster per iteration).
        options = {**IPOPT_OPTIONS, "print_time": False, "expand": expand}
        if max_iter is not None:
            options["ipopt.max_iter"] = int(max_iter)
        opti.solver("ipopt", options)

    def solve(self, step_length: float, *, start: Boundary | None = None,
              end: Boundary | None = None, guess: dict | None = None) -> dict:
        """Solve for these boundary values; return the step record (also when IPOPT fails:
        `ipopt_status` says so). guess: a previous record to warm-start from."""
        opti, fns = self.opti, self._fns
        if (start is None) != (self.kind == "periodic"):
            raise ValueError("a transition needs start and end boundaries; a periodic gait none")
        opti.set_value(self.p_length, step_length)
        if start is None:
            opti.set_value(self.p_liftoff, -step_length)
        else:
            opti.set_value(self.p_liftoff, float(np.array(fns["points"](start.q))[0, SWING_FOOT]))
            th = [float(np.dot(st.THETA_COEFFS, x)) for x in (start.q, end.q, start.dq, end.dq)]
            th_start, th_end, w_start, w_end = th
            span = th_end - th_start
            act = list(st.ACTUATED)
            ends = np.column_stack([
                start.q[act], start.q[act] + span / st.BEZIER_DEGREE * start.dq[act] / w_start,
                end.q[act] - span / st.BEZIER_DEGREE * end.dq[act] / w_end, end.q[act]])
            opti.set_value(self.p_tb, [th_start, th_end])
            opti.set_value(self.p_alpha_ends, ends)
            opti.set_value(self.p_zeta0, 0.5 * w_start**2)
            opti.set_value(self.p_zeta_ref, 0.5 * w_end**2)
            opti.set_value(self.p_band, list(end.speed_band))
        if guess is None:
            alpha0, tb0, zeta00 = _initial_guess(step_length)
            if start is not None:
                s_ = np.linspace(0, 1, st.N_ALPHA)
                alpha0 = np.outer(start.q[act], 1 - s_) + np.outer(end.q[act], s_)
                alpha0[:, [0, 1, 4, 5]] = ends
                alpha0[3, 2:4] += 0.3
                tb0 = np.array([th_start, th_end])
                zeta00 = 0.5 * w_start**2
            zeta_guess = [zeta00] * len(self.zetas)
        else:
            alpha0, tb0 = np.array(guess["alpha"]), np.array(guess["theta_bounds"])
            zeta_guess = np.interp(np.linspace(0, 1, len(self.zetas)),
                                   np.linspace(0, 1, len(guess["zeta"])), guess["zeta"])
        opti.set_initial(self.alpha, alpha0)
        opti.set_initial(self.tb, tb0)
        for z, z0 in zip(self.zetas, zeta_guess):
            opti.set_initial(z, z0)
        if self.speed_factor is not None:
            opti.set_initial(self.speed_factor,
                             (guess or {}).get("speed_factor") or float(np.mean(end.speed_band)))
        t_start = time.perf_counter()
        try:
            val = opti.solve().value
        except RuntimeError:  # not converged: the record says so, with the last iterate
            val = opti.debug.value
        wall = time.perf_counter() - t_start
        return self._record(val, wall, step_length)

    def _record(self, val, wall: float, step_length: float) -> dict:
        stats = self.opti.stats()
        fns, zd, bd = self._fns, self._zd, self.boundary
        torque_profile = np.array([np.ravel(val(u)) for u in self.torques])
        T = float(val(self.duration))
        alpha, tb = val(self.alpha), val(self.tb)
        forces = []
        for th, z in zip(self.thetas, self.zetas):
            phi, dphi, ddphi, D, A, G5 = zd(val(th), alpha, tb)
            zv = float(val(z))
            w = np.sqrt(2 * max(zv, 0.0))
            dw = -(2 * zv * float(A) + float(G5)) / float(D)
            forces.append(np.ravel(fns["stance_force"](phi, dphi * w, ddphi * w**2 + dphi * dw,
                                                          par.model_params())))
        forces = np.array(forces)
        imp = np.ravel(val(bd["impulse"]))
        length = float(np.ravel(val(bd["p_sw"]))[0])
        return {
            "alpha": np.asarray(alpha).tolist(),
            "theta_bounds": np.ravel(tb).tolist(),
            "zeta": [float(val(z)) for z in self.zetas],
            **{k: np.ravel(val(bd[k])).tolist() for k in ("q_minus", "dq_minus", "q_plus",
                                                          "dq_plus")},
            "step_length": length,
            "period": T,
            "speed": length / T,
            "speed_factor": None if self.speed_factor is None else float(val(self.speed_factor)),
            "peak_torque": np.abs(torque_profile).max(axis=0).tolist(),
            "min_normal_force": float(forces[:, 1].min()),
            "max_friction_ratio": float(np.abs(forces[:, 0] / forces[:, 1]).max()),
            "impulse": imp.tolist(),
            "impact_friction_ratio": float(abs(imp[0] / imp[1])),
            "ipopt_status": stats["return_status"],
            "iterations": int(stats["iter_count"]),
            "cost_torque_sq_per_m": float(val(self.cost)),
            "wall_time_s": round(wall, 2),
        }


def solve_step(bounds: StepBounds, step_length: float, *, verbose: bool = False,
               n_grid: int = N_GRID) -> dict:
    """Build and solve one periodic step NLP (`StepNlp`, n_grid RK4 steps)."""
    nlp = StepNlp(bounds, "periodic", n_grid=n_grid)
    if verbose:
        nlp.opti.solver("ipopt", {**IPOPT_OPTIONS, "ipopt.print_level": 5})
    return nlp.solve(step_length)


def _check(ok: bool, problem: str) -> None:
    if not ok:
        raise ValueError(problem)


def check_design(step_length: float, speed: float | None, bounds: StepBounds,
                 n_grid: int) -> None:
    """Refuse (ValueError, one line: the option, what is wrong, what to give) a gait design
    no gait can meet or the NLP cannot express: a step length outside (0, `LEG_REACH`) m, a
    speed <= 0, a torque bound outside (0, par.TORQUE_LIMIT] N m, a normal force floor outside
    [0, `ROBOT_WEIGHT`) N, a friction ratio <= 0, a clearance outside [0, leg length) m, a
    period range not 0 < min <= max s, fewer than `MIN_N_GRID` grid steps."""
    def finite(x):
        return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

    leg = par.FEMUR.length + par.TIBIA.length
    _check(finite(step_length), f"--step-length {step_length}: give a finite step length in m")
    _check(0 < step_length < LEG_REACH,
           f"--step-length {step_length}: RABBIT's {leg:.2f} m legs put its feet at most "
           f"{LEG_REACH:.2f} m apart; give a step length in (0, {LEG_REACH:.2f}) m (the gait "
           f"libraries span 0.15-0.75 m)")
    _check(speed is None or (finite(speed) and speed > 0),
           f"--speed {speed}: give a walking speed > 0 m/s (the nominal gait: "
           f"{STEP_LENGTH / 0.9:.2f}-{STEP_LENGTH / 0.45:.2f} m/s, its period free in "
           f"{STEP_TIME_BOUNDS[0]}-{STEP_TIME_BOUNDS[1]} s)")
    _check(finite(bounds.torque) and 0 < bounds.torque <= par.TORQUE_LIMIT,
           f"--torque-bound {bounds.torque}: give a bound in (0, {par.TORQUE_LIMIT:g}] N m "
           f"(RABBIT's actuators stop at {par.TORQUE_LIMIT:g} N m)")
    _check(finite(bounds.min_normal_force) and 0 <= bounds.min_normal_force < ROBOT_WEIGHT,
           f"--min-normal-force {bounds.min_normal_force}: give a floor in [0, "
           f"{ROBOT_WEIGHT:.0f}) N (the stance force averages less than the robot's "
           f"{ROBOT_WEIGHT:.0f} N weight over a step)")
    _check(finite(bounds.friction_ratio) and bounds.friction_ratio > 0,
           f"--friction-ratio {bounds.friction_ratio}: give a ratio |t/n| > 0")
    height = bounds.clearance[0]
    _check(finite(height) and 0 <= height < leg,
           f"--clearance {height}: give a mid-step swing-foot height in [0, {leg:.2f}) m")
    low, high = bounds.duration
    _check(finite(low) and finite(high) and 0 < low <= high,
           f"--period {low} {high}: give a step duration range 0 < MIN <= MAX s")
    _check(isinstance(n_grid, int) and n_grid >= MIN_N_GRID,
           f"--grid {n_grid}: give at least {MIN_N_GRID} RK4 steps per step")


def design_gait(step_length: float = STEP_LENGTH, verbose: bool = True, *,
                speed: float | None = None, bounds: StepBounds | None = None,
                n_grid: int = N_GRID, arguments: list[str] | None = None) -> dict:
    """Solve the periodic gait NLP for a step of `step_length` m (the defaults: the shipped
    nominal gait) and return the gait record written to the gait file. speed: m/s, the
    step's period fixed at step_length / speed (None: free within bounds.duration). bounds:
    `StepBounds` (default the nominal's). n_grid: RK4 steps in theta. arguments: the
    command-line options that designed it (recorded: `made_by.arguments`). Bad values are
    refused first (`check_design`, ValueError)."""
    bounds = StepBounds() if bounds is None else bounds
    check_design(step_length, speed, bounds, n_grid)
    if speed is not None:
        bounds = replace(bounds, duration=(step_length / speed, step_length / speed))
    step = solve_step(bounds, step_length, verbose=verbose, n_grid=n_grid)
    keys = ("alpha", "theta_bounds", "q_minus", "dq_minus", "q_plus", "dq_plus")
    options = {"step_length": step_length, "speed": speed, "period": list(bounds.duration),
               "torque_bound": bounds.torque, "min_normal_force": bounds.min_normal_force,
               "friction_ratio": bounds.friction_ratio, "clearance": bounds.clearance[0],
               "n_grid": n_grid}
    record = {
        "name": "nominal",
        "description": (f"periodic HZD walking gait of RABBIT, {step_length} m step"
                        + ("" if speed is None else f" at {speed} m/s")),
        "bezier_degree": st.BEZIER_DEGREE,
        **{k: step[k] for k in keys},
        "step_length": step_length,
        "period": step["period"],
        "speed": step_length / step["period"],
        "peak_torque": step["peak_torque"],
        "impulse": step["impulse"],
        "made_by": {
            "command": ("make gait (python -m gaitopt.design)" if not arguments else
                        shlex.join(["python", "-m", "gaitopt.design", *arguments])),
            "method": "zero-dynamics RK4 in theta, collocation constraints at grid points, "
                      "IPOPT (CasADi Opti), exact Hessian",
            "casadi_version": ca.__version__,
            "ipopt_status": step["ipopt_status"],
            "iterations": step["iterations"],
            "cost_torque_sq_per_m": step["cost_torque_sq_per_m"],
            "n_grid": n_grid,
            "torque_bound": bounds.torque,
            "mid_step_clearance": bounds.clearance[0],
            "min_normal_force": bounds.min_normal_force,
            "ipopt_tol": IPOPT_OPTIONS["ipopt.tol"],
            "wall_time_s": step["wall_time_s"],
            "date": _dt.date.today().isoformat(),
            "model_hash": model_hash(),
            "options": options,
            "arguments": list(arguments or []),
        },
    }
    return record


def main(argv: list[str] | None = None) -> int:
    """`python -m gaitopt.design` (its command line: `gaitopt.design_cli`)."""
    from gaitopt.design_cli import main as design_main

    return design_main(argv)


if __name__ == "__main__":
    sys.exit(main())
