"""Hybrid walking simulator: flow (stance dynamics), guard (swing-foot touchdown), reset (impact).

    flow:  M ddq + bias + F = B u, u held over each 1 ms control tick (zero-order hold),
           integrated by the generated RK4 step with `substeps` steps per tick
    guard: the swing-foot height crosses zero moving down, located by bisection on the RK4
           step to `GUARD_TIME_TOL` (1e-9 s)
    reset: rigid impact map + leg relabelling (`Rabbit.impact`), then validity checks

A run ends early, with a reason, on: a fall (hip below `MIN_HIP_HEIGHT` or a knee or the head
below the ground), a scuff (the swing foot reaches the ground less than `MIN_STEP_LENGTH` in
front of the stance foot), an invalid impact (normal impulse <= 0, |t/n| > 0.6, or the trailing
foot not lifting off), a missed foothold (when footholds are given), the stance foot lifting
off or slipping, theta not progressing (a step longer than `max_step_duration`), or a
non-finite state or torque.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from rabbit_model import parameters as par
from rabbit_model import state as st
from rabbit_cbf.sim import monitors
from rabbit_cbf.sim.monitors import MIN_HIP_HEIGHT, SWING_FOOT_PENETRATION, Failure
from rabbit_cbf.model.robot import Rabbit, as_vector
from rabbit_cbf.sim.model_error import ModelError
from rabbit_cbf.sim.loop import (Recorder, Resume, SimConfig, StepRecord,
                                 WalkResult, measured_controller, start_step)

GUARD_TIME_TOL = 1e-12
"""s, width of the bracket the touchdown time is located to."""



def stance_failure(check: list) -> Failure | None:
    """Why a state is not a valid walking state, from its `stance_check` values (7,): the
    heights of the stance knee, hip, torso top, swing knee and swing foot (m above the stance
    foot) and the stance foot's reaction (F_t, F_n) (N); None if it is valid."""
    stance_knee, hip, head, swing_knee, swing_foot, f_t, f_n = check
    if hip < MIN_HIP_HEIGHT:
        return monitors.hip_too_low(hip)
    for name, z in (("stance_knee", stance_knee), ("torso_top", head),
                    ("swing_knee", swing_knee)):
        if z < 0:
            return monitors.below_ground(name, z)
    if swing_foot < -SWING_FOOT_PENETRATION:
        return monitors.swing_foot_below_ground(-swing_foot)
    if f_n <= 0:
        return monitors.lift_off(f_n)
    if abs(f_t) > par.GROUND_FRICTION * f_n:
        return monitors.slip_ratio(abs(f_t) / f_n)
    return None


class HybridSimulator:
    """Simulates `robot` under `controller`: a callable (q, dq) -> u with
    begin_step(k, stance_x, q, dq), called with each step's initial (post-impact) state."""

    name = "hybrid"

    def __init__(self, robot: Rabbit, config: SimConfig | None = None,
                 model_error: ModelError | None = None):
        self.robot = robot
        self.config = config or SimConfig()
        self.model_error = model_error or ModelError()
        """How the plant differs from `robot`, the controller's model (`ModelError`)."""
        self.stop_reason = None
        """Set by `request_stop`: the run ends at its next tick as interrupted."""
        plant = self.model_error.plant_params(robot.model_params)
        self.plant_params = plant
        """The plant's (the truth's) model parameter vector (`state.MODEL_PARAM_NAMES`);
        the controller's model is `robot.model_params`."""
        # Private bindings: the model parameters stay preloaded in buffers nobody else writes.
        lib = robot.lib
        self._rk4 = lib.bind("rk4_step")
        self._rk4.inputs[4][:] = plant
        self._swing = lib.bind("swing_foot")
        # The substep-by-substep loop's guard reads the RK4 step's result in place.
        self._swing_after = lib.bind("swing_foot")
        self._swing_after.share_input(0, self._rk4.outputs[0])
        self._swing_after.share_input(1, self._rk4.outputs[1])
        self._check = lib.bind("stance_check")
        # One call per tick (codegen/simulation.py): the start state's check and all substeps.
        self._tick = lib.bind("sim_tick")
        self._tick.inputs[4][:] = plant
        self._tick.inputs[5][:] = (MIN_HIP_HEIGHT, SWING_FOOT_PENETRATION, par.GROUND_FRICTION)
        self.tick_substeps = self._tick.output_shapes[2][1]
        """RK4 substeps of the generated `sim_tick`: a `SimConfig` with this many substeps
        runs one C call per tick, any other count integrates substep by substep (the same
        arithmetic, bit for bit: a test compares the two)."""

    def request_stop(self, reason: str = "stop requested") -> None:
        """Stop the current (or next) `run` at its next tick: it returns the walk so far with
        failure "interrupted at step k, t = ... s (reason)". Safe from a signal handler."""
        self.stop_reason = reason

    # --- the hybrid pieces -------------------------------------------------------------------
    def flow(self, q, dq, u, h):
        """One RK4 step of length h s of the plant with u held: returns copies (q, dq)."""
        rk4 = self._rk4
        rk4.inputs[0][:] = q
        rk4.inputs[1][:] = dq
        rk4.inputs[2][:] = u
        rk4.inputs[3][0] = h
        rk4.call()
        return rk4.outputs[0].copy(), rk4.outputs[1].copy()

    def guard(self, q, dq):
        """(swing-foot height m, its vertical velocity m/s, its x m) relative to the stance foot."""
        sw = self._swing
        sw.inputs[0][:] = q
        sw.inputs[1][:] = dq
        sw.call()
        p, v = sw.outputs[0], sw.outputs[1]
        return p[1], v[1], p[0]

    def reset(self, q_minus, dq_minus, check: bool = True):
        """Impact map and relabelling of the plant: `Rabbit.impact` with the plant's model
        parameters (validated, copies; check=False for a state off the guard, e.g. a
        return-map perturbation)."""
        return self.robot.impact(q_minus, dq_minus, check=check, model_params=self.plant_params)

    def _locate_touchdown(self, q, dq, u, h):
        """Bisect the RK4 step length in (0, h] where the swing foot height reaches zero.

        Kept over `scipy.optimize.brentq`, measured (issue 22, nominal io-pd touchdown,
        200 repeats): brentq takes 5 evaluations and 56 us against the bisection's 170 us,
        but that saves 0.3% of a step's compute (about 900 ticks of about 40 us) and moves
        the touchdown time by 5e-10 s (inside GUARD_TIME_TOL), which changes every walk's
        bits: the reference runs (tests/reference) hold them."""
        lo, hi = 0.0, h
        while hi - lo > GUARD_TIME_TOL:
            mid = 0.5 * (lo + hi)
            qm, dqm = self.flow(q, dq, u, mid)
            if self.guard(qm, dqm)[0] > 0:
                lo = mid
            else:
                hi = mid
        q_td, dq_td = self.flow(q, dq, u, hi)
        return hi, q_td, dq_td

    def stance_check(self, q, dq, u) -> Failure | None:
        """Reason the state (finite: `run` checks that first) under torque u is not a valid
        walking state, or None."""
        return stance_failure(self._check(q, dq, u, self.plant_params).tolist())

    def _impact_check(self, post, q_plus, dq_plus):
        t_imp, n_imp = post.impulse
        if n_imp <= 0:
            return monitors.invalid_impact(f"normal impulse {n_imp:.3f} N s <= 0")
        if abs(t_imp) > par.GROUND_FRICTION * n_imp:
            return monitors.invalid_impact(f"foot slips at touchdown, |t/n| = "
                                           f"{abs(t_imp) / n_imp:.2f} > {par.GROUND_FRICTION}")
        _, vz_trailing, _ = self.guard(q_plus, dq_plus)
        if vz_trailing <= 0:
            return monitors.invalid_impact(f"the trailing foot does not lift off (vertical "
                                           f"velocity {vz_trailing:.3f} m/s)")
        return None


    # --- the run -----------------------------------------------------------------------------
    def run(self, controller, q0, dq0, n_steps: int, *, footholds=None, progress=None,
            planner=None, resume: Resume | None = None) -> WalkResult:
        """Walk n_steps steps from (q0, dq0) (typically a post-impact state).

        footholds: optional callable (k, stance_x) -> (l_min, l_max), step k's foothold
        relative to its stance foot at world x stance_x; recorded on each step, and a step that
        lands outside it ends the run ("missed foothold"). progress: optional
        callable(step_record) after each impact. planner: optional step planner
        (`rabbit_cbf.gaits.planner`): at the start of every step its `plan(StepContext)` gives the
        gait handed to `controller.set_gait` before `controller.begin_step`. resume: continue
        a walk (a streamed walk's next part, `Resume`): its time, the stance foot's world x,
        the first step's index and the length of the step before it; the steps are numbered
        on from there.
        """
        q = as_vector(q0, "q0", st.N_Q).copy()
        dq = as_vector(dq0, "dq0", st.N_Q).copy()
        if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral) or n_steps < 1:
            raise ValueError(f"n_steps must be a whole number >= 1, got {n_steps!r}")
        cfg = self.config
        h = cfg.control_dt / cfg.substeps
        rec = Recorder()
        steps: list[StepRecord] = []
        resume = resume or Resume()
        t, stance_x, t_step = resume.t, resume.stance_x, resume.t
        failure = None
        k = first_step = resume.step
        n_steps += first_step  # the index the run stops at
        limits = footholds(k, stance_x) if footholds else (None, None)
        start_step(controller, planner, k, stance_x, q, dq, resume.previous_length, limits)
        rk4, swing = self._rk4, self._swing_after
        q_in, dq_in, u_in, h_in = rk4.inputs[:4]
        q_out, dq_out = rk4.outputs
        p_sw, v_sw = swing.outputs[0], swing.outputs[1]
        tick = self._tick if cfg.substeps == self.tick_substeps else None
        if tick is not None:
            tq, tdq, tu, th = tick.inputs[:4]
            th[0] = h
            check_out, status_out, q_sub, dq_sub, _, end_sum = tick.outputs
            q_end, dq_end = q_sub[:, -1], dq_sub[:, -1]  # views of the last substep's state
        n_sub = cfg.substeps
        u_shape = (st.N_U,)
        act = measured_controller(controller, self.model_error)  # noise and delay, if any
        relabel = getattr(act, "relabel", None)
        isfinite = math.isfinite
        z0 = None  # the swing foot's height at the current state, once known (substep loop)
        state_sum = None  # the sum of the current state's q and dq, once known
        failed_step = None  # the step a failure at an impact belongs to
        while k < n_steps and failure is None:
            if self.stop_reason is not None:
                failure = monitors.interrupted(k, t, self.stop_reason)
                break
            # One sum instead of two isfinite passes: a NaN or inf anywhere makes it non-finite.
            if not isfinite(q.sum() + dq.sum() if state_sum is None else state_sum):
                failure = monitors.non_finite()
                break  # never recorded: every recorded array is finite
            u = act(q, dq)
            if type(u) is not np.ndarray or u.dtype != np.float64:
                u = np.asarray(u, dtype=float)
            if u.shape != u_shape:
                failure = monitors.bad_torque(u)
                break
            crossing = None  # the state at the start of the substep the swing foot lands in
            if tick is not None:
                # One C call: the check, every substep, the touchdown guard (codegen/simulation.py).
                tq[:] = q
                tdq[:] = dq
                tu[:] = u
                tick.call()
                valid, landing, u_finite = status_out.tolist()
                if not u_finite:
                    failure = monitors.bad_torque(u)
                    break
                if not valid:
                    check = check_out.tolist()
                    failure = stance_failure(check) or Failure("invalid-state",
                                                               f"check values {check}")
                rec.tick(t, q, dq, u, stance_x)
                if failure:
                    break
                if landing == 0:
                    for _ in range(n_sub):
                        t += h
                    q, dq = q_end.copy(), dq_end.copy()
                    state_sum = end_sum[0]
                else:
                    i = int(landing) - 1
                    for _ in range(i):
                        t += h
                    crossing = ((q, dq) if i == 0 else
                                (q_sub[:, i - 1].copy(), dq_sub[:, i - 1].copy()))
            else:
                if not isfinite(u.sum()):
                    failure = monitors.bad_torque(u)
                    break
                failure = self.stance_check(q, dq, u)
                rec.tick(t, q, dq, u, stance_x)
                if failure:
                    break
                if z0 is None:  # else: the last substep's swing height, this state's height
                    z0 = self.guard(q, dq)[0]
                # The substeps run on the RK4 buffers: its inputs hold the substep's start, its
                # outputs (read in place by the guard) the end; the same arithmetic as `flow`.
                q_in[:] = q
                dq_in[:] = dq
                for _ in range(n_sub):
                    u_in[:] = u
                    h_in[0] = h
                    rk4.call()
                    swing.call()
                    z1, vz1 = p_sw[1], v_sw[1]
                    if z0 > 0 and z1 <= 0 and vz1 < 0:
                        crossing = (q_in.copy(), dq_in.copy())
                        break
                    q_in[:] = q_out  # the next substep starts where this one ended
                    dq_in[:] = dq_out
                    z0 = z1
                    t += h
                else:
                    q, dq = q_in.copy(), dq_in.copy()
                    state_sum = None
            if crossing is None:
                if t - t_step > cfg.max_step_duration:
                    failure = monitors.timeout(k, t - t_step, cfg.max_step_duration)
                continue
            # Touchdown inside this substep: locate it, then the impact and the next step.
            q, dq = crossing
            dt, q_m, dq_m = self._locate_touchdown(q, dq, u, h)
            t += dt
            x_sw = self.guard(q_m, dq_m)[2]
            if x_sw < monitors.MIN_STEP_LENGTH:
                failure = monitors.short_touchdown(x_sw)
                rec.tick(t, q_m, dq_m, u, stance_x)
                break
            post = self.reset(q_m, dq_m)
            rec.impact_t.append(t)
            rec.impact_q.append(q_m.copy())
            rec.impact_dq.append(dq_m.copy())
            steps.append(StepRecord(k, t_step, t, float(x_sw),
                                    tuple(float(v) for v in post.impulse), *limits))
            failure = self._impact_check(post, post.q, post.dq)
            steps[-1].valid = failure is None
            if failure is None:
                failure = monitors.landed(k, x_sw, limits)
            if failure:
                failed_step = k  # a failure here belongs to the step that just ended
            if progress:
                progress(steps[-1])
            q, dq = post.q, post.dq
            stance_x += x_sw
            t_step = t
            k += 1
            z0 = state_sum = None  # a new stance leg: its swing foot is measured afresh
            if relabel is not None:
                relabel()  # the torques in flight swap with the legs
            if k < n_steps and failure is None:
                limits = footholds(k, stance_x) if footholds else (None, None)
                start_step(controller, planner, k, stance_x, q, dq, x_sw, limits)
        if failure is not None and failure.kind != "interrupted":
            failure = failure.at(k if failed_step is None else failed_step, t)
        extra = controller.report()  # (`control.Controller`)
        if not self.model_error.is_nominal:
            extra["plant"] = {"model_params": self.plant_params}
        return rec.result(steps, failure is None and k == n_steps, failure, extra, first_step)
