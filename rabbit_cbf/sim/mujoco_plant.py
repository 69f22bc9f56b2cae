"""MuJoCo as the second simulator: the same controllers and planners, a physics engine nobody
here wrote (compliant contact, a real friction cone, impacts as contact events).

`MujocoSimulator.run` has the interface of `HybridSimulator.run` and returns the same
`WalkResult`, so `run_walk`'s summaries and figures work unchanged. Per 1 ms control tick:

1. (q, dq) of the hybrid model are read from MuJoCo's state for the current stance leg
   (`mujoco_model.from_mujoco`) and the controller gives u (4,);
2. u goes to the motors of the stance and swing legs (`CTRL_ORDER`), the smoothed Coulomb
   joint friction of the hybrid model (`parameters`) is applied as a generalised force (the
   viscous part is the joints' damping), and the tick's MuJoCo steps of
   `codegen.mjcf.TIMESTEP` run in one `mj_step(model, data, nstep)` call with both held;
3. touchdown is the swing foot's first contact with the floor (found at the end of a tick,
   by one vectorised scan of MuJoCo's contact list) after it has risen `LIFT_HEIGHT` above
   it: the legs swap roles when the impact has settled (no impact map: MuJoCo's contact
   resolves the impact), the step's length is the new stance foot's x minus the old one's,
   and the planner and controller start the next step from the state MuJoCo reached.

A run ends early on a fall (hip below `simulator.MIN_HIP_HEIGHT`, or the torso top below the
ground), a scuff (touchdown less than `simulator.MIN_STEP_LENGTH` in front), the stance foot
sliding more than `MAX_STANCE_SLIP` during a step, a missed foothold, a step longer than
`max_step_duration`, a non-finite state or torque, or an interrupt.

Per tick the stance foot's contact force (tangential, normal; N) is recorded in
`extra["per_tick"]["mujoco_contact_force"]` (N, 2).
"""

from __future__ import annotations

import math

import numpy as np

from rabbit_cbf.sim import mujoco_model as mjm
from rabbit_model import state as st
from rabbit_cbf.sim import monitors
from rabbit_model import parameters as par
from rabbit_cbf.sim.monitors import MIN_HIP_HEIGHT
from rabbit_cbf.model.robot import Rabbit, as_vector, finite_number
from rabbit_cbf.sim.loop import (Recorder, Resume, SimConfig, StepRecord, WalkResult,
                                 measured_controller, start_step)
from rabbit_cbf.sim.model_error import ModelError

LIFT_HEIGHT = 0.005
"""m: the swing foot must rise this far above the ground before a contact counts as its
touchdown (right after a touchdown the trailing foot is still on the ground)."""
SETTLE_SPEED = 0.02
"""m/s: a landing foot slower than this has finished its impact."""
SETTLE_TIME = 0.02
"""s: the longest an impact is given to settle. Until it settles the step goes on (the
controller still on the old stance leg); then the legs swap roles and the planner and the
controller start the next step from the settled state, as they do from the hybrid model's
post-impact state. Swapping at the first contact instead hands them the pre-impact
velocities: the library planner then plans ever faster steps (seed 0 over footholds ended in
step 9 with 0.53 s steps, against 0.75-0.9 s in the hybrid model)."""
MAX_STANCE_SLIP = 0.02
"""m: the stance foot sliding farther than this along the ground in one step ends the run."""


class MujocoSimulator:
    """Simulates the walk in MuJoCo (module docstring). robot: the hybrid model, for the
    point positions the records need; config: `SimConfig` (control_dt must be a whole number
    of MuJoCo steps)."""

    name = "mujoco"

    def __init__(self, robot: Rabbit, config: SimConfig | None = None, generated_dir=None,
                 model_error: ModelError | None = None,
                 actuator_limit: float = par.TORQUE_LIMIT):
        import mujoco

        self._mj = mujoco
        self.robot = robot
        self.config = config or SimConfig()
        self.model_error = model_error or ModelError()
        """How the simulated robot differs from `robot` (`sim.model_error.ModelError`),
        applied to MuJoCo's model: masses, COMs and inertias, damping and Coulomb friction."""
        self.plant_params = self.model_error.plant_params(robot.model_params)
        """The plant's model parameter vector (`state.MODEL_PARAM_NAMES`), as for the hybrid
        simulator; MuJoCo's model is set from it."""
        self.model, self.data = mjm.load_model(generated_dir)
        self.actuator_limit = finite_number(actuator_limit, "actuator_limit", unit="N m")
        """N m: MuJoCo clips every motor's torque at +-this (its actuators' ctrlrange; the
        walk's controller spec's torque limit, `runs.spec.SimulatorSpec.build`)."""
        self.model.actuator_ctrlrange[:] = (-self.actuator_limit, self.actuator_limit)
        self._apply_model_error()
        steps = self.config.control_dt / self.model.opt.timestep
        if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
            raise ValueError(f"control_dt {self.config.control_dt} s is not a whole number of "
                             f"MuJoCo steps of {self.model.opt.timestep} s")
        self.substeps = int(round(steps))
        self.stop_reason = None
        model = self.model
        self._floor = model.geom("floor").id
        self._foot_geom = {leg: model.geom(f"foot_{leg}").id for leg in mjm.LEGS}
        self._foot_site = {leg: model.site(f"foot_{leg}").id for leg in mjm.LEGS}
        # Each foot's contact with the floor as geom1 * ngeom + geom2, either way round.
        self._contact_leg = {key: leg for leg, g in self._foot_geom.items()
                             for key in (g * model.ngeom + self._floor,
                                         self._floor * model.ngeom + g)}
        self._contacts = dict.fromkeys(mjm.LEGS)  # (`_sense`)
        self._sites: list = []
        self._head_site = model.site("torso_top").id
        self._hinges = np.array([mjm.QPOS.index(n) for n in
                                 ("hip_a", "knee_a", "hip_b", "knee_b")])
        p = self.plant_params
        index = st.MODEL_PARAM
        fs = {joint: p[index[f"{joint}_coulomb"]] for joint in st.JOINTS}
        coulomb = np.array([fs["hip"], fs["knee"], fs["hip"], fs["knee"]])
        self._friction_terms = list(zip((-coulomb * (2 / math.pi)).tolist(),
                                        self._hinges.tolist()))
        """(gain N m, qvel index) per hinge: its smoothed Coulomb friction is
        gain * arctan(smoothing * qvel)."""
        self._smoothing = float(p[index["friction_smoothing"]])
        self._force6 = np.zeros(6)

    LINK_BODIES = {"torso": ("torso",), "femur": ("femur_a", "femur_b"),
                   "tibia": ("tibia_a", "tibia_b")}
    """MuJoCo's bodies of each of the model's link kinds (`state.BODY_LINKS`)."""

    def _apply_model_error(self) -> None:
        """MuJoCo's model made the plant's (`ModelError.plant_params`): each body's mass, COM
        along its link and inertia, each joint's damping (the viscous friction; the Coulomb
        friction is applied as a force, `_apply_joint_friction`) and armature (the rotor)."""
        model, p, index = self.model, self.plant_params, st.MODEL_PARAM
        if np.array_equal(p, par.model_params()):
            return  # MuJoCo's model is compiled with these numbers (codegen/mjcf.py)
        for link, bodies in self.LINK_BODIES.items():
            for name in bodies:
                body = model.body(name).id
                model.body_mass[body] = p[index[f"{link}_mass"]]
                model.body_inertia[body][:] = p[index[f"{link}_inertia"]]
                # The COM lies on the link's axis: above the hip (torso), below the joint (legs).
                direction = 1.0 if link == "torso" else -1.0
                model.body_ipos[body][2] = direction * p[index[f"{link}_com_offset"]]
        for joint in st.JOINTS:
            for side in mjm.LEGS:
                dof = model.joint(f"{joint}_{side}").dofadr[0]
                model.dof_damping[dof] = p[index[f"{joint}_viscous"]]
                model.dof_armature[dof] = p[index["reflected_rotor_inertia"]]

    def request_stop(self, reason: str = "stop requested") -> None:
        """As `HybridSimulator.request_stop`."""
        self.stop_reason = reason

    # --- pieces --------------------------------------------------------------------------
    CTRL_ORDER = {"a": np.array([0, 2, 1, 3]), "b": np.array([1, 3, 0, 2])}
    """Which entry of u (u1 stance hip, u2 swing hip, u3 stance knee, u4 swing knee) drives
    each motor (hip_a, knee_a, hip_b, knee_b), by stance leg: ctrl = u[CTRL_ORDER[stance]]."""


    def _sense(self) -> None:
        """What the loop reads of MuJoCo's state, once per physics update (after mj_forward
        and each tick's mj_step), each array read once: the sites' world positions
        (`_sites`, [x, y, z] m per site) and each foot's contact with the floor (`_contacts`
        {leg: (index in data.contact, its frame's 9 numbers, whether the foot is geom1) or
        None})."""
        data = self.data
        self._sites = data.site_xpos.tolist()
        found = dict.fromkeys(mjm.LEGS)
        if data.ncon:
            ngeom, contact_leg = self.model.ngeom, self._contact_leg
            contact = data.contact
            for i, (g1, g2) in enumerate(contact.geom.tolist()):  # (ncon, 2)
                leg = contact_leg.get(g1 * ngeom + g2)
                if leg is not None and found[leg] is None:
                    found[leg] = (i, contact.frame[i].tolist(), g1 == self._foot_geom[leg])
        self._contacts = found

    def _foot_contact(self, leg: str):
        """(tangential, normal) force of the floor on foot `leg` (N), or None without
        contact."""
        found = self._contacts[leg]
        if found is None:
            return None
        i, frame, foot_is_geom1 = found
        self._mj.mj_contactForce(self.model, self.data, i, self._force6)
        # mj_contactForce gives the force in the contact frame (frame's rows: normal,
        # tangent, tangent), exerted on geom2 by geom1; its world x and z:
        f0, f1, f2 = self._force6[:3].tolist()
        x = frame[0] * f0 + frame[3] * f1 + frame[6] * f2
        z = frame[2] * f0 + frame[5] * f1 + frame[8] * f2
        return (-x, -z) if foot_is_geom1 else (x, z)

    @staticmethod
    def _record_step(steps, k, t_step, touchdown, stance_x, limits, progress) -> str | None:
        """Record step k at its first contact; the failure it makes (scuff, missed foothold)
        or None."""
        t, foot_x = touchdown
        x_sw = foot_x - stance_x
        if x_sw < monitors.MIN_STEP_LENGTH:
            return monitors.short_touchdown(x_sw)
        # No impulse: MuJoCo's contact spreads the impact over a few milliseconds.
        steps.append(StepRecord(k, t_step, t, x_sw, None, *limits))
        failure = monitors.landed(k, x_sw, limits)
        if progress:
            progress(steps[-1])
        return failure

    def _site_xz(self, site: int) -> tuple[float, float]:
        """(x, z) of site `site` in the world (m), as last sensed (`_sense`)."""
        x, _, z = self._sites[site]
        return x, z

    def _apply_joint_friction(self) -> None:
        """The hinges' smoothed Coulomb friction (N m) into qfrc_applied, from their qvel now
        (in floats: four numbers, every tick; math.atan is the C library's, as numpy's
        arctan is here: the reference walks are bit-identical)."""
        qvel, s = self.data.qvel.tolist(), self._smoothing
        self.data.qfrc_applied[self._hinges] = [
            gain * math.atan(s * qvel[i]) for gain, i in self._friction_terms]

    # --- the run ---------------------------------------------------------------------------
    def run(self, controller, q0, dq0, n_steps: int, *, footholds=None, progress=None,
            planner=None, resume: Resume | None = None) -> WalkResult:
        """Walk n_steps steps from the hybrid state (q0, dq0), leg "a" on the ground at world
        x resume.stance_x (arguments as `HybridSimulator.run`; a MuJoCo walk is not streamed:
        `resume` gives only its start time and place)."""
        resume = resume or Resume()
        if (resume.step, resume.previous_length) != (0, None):
            raise ValueError("a MuJoCo walk starts at step 0 (its contact state is not a "
                             "hybrid post-impact state to continue from)")
        t0, stance_x0 = resume.t, resume.stance_x

        q = as_vector(q0, "q0", st.N_Q).copy()
        dq = as_vector(dq0, "dq0", st.N_Q).copy()
        if isinstance(n_steps, bool) or not isinstance(n_steps, int) or n_steps < 1:
            raise ValueError(f"n_steps must be a whole number >= 1, got {n_steps!r}")
        mj, model, data = self._mj, self.model, self.data
        mj.mj_resetData(model, data)
        stance = "a"
        data.qpos[:], data.qvel[:] = mjm.to_mujoco(q, dq, stance, stance_x0)
        mj.mj_forward(model, data)
        self._sense()
        cfg = self.config
        tick_dt = self.substeps * model.opt.timestep  # s (control_dt, as MuJoCo steps it)
        qpos, qvel = data.qpos, data.qvel  # (views of MuJoCo's state, read every tick)
        hybrid_coordinates = mjm.leg_indices(stance)
        rec = Recorder()
        contact_force: list = []
        steps: list[StepRecord] = []
        t, t_step, k = t0, t0, 0
        stance_x = self._site_xz(self._foot_site[stance])[0]
        stance_anchor = stance_x
        failure = None
        act = measured_controller(controller, self.model_error)  # noise and delay, if any
        relabel = getattr(act, "relabel", None)
        lifted = False  # the swing foot has risen LIFT_HEIGHT this step
        touchdown = None  # (t, world x) of the swing foot's first contact, while it settles
        steps_recorded = False  # this step's StepRecord is written (at its first contact)
        limits = footholds(0, stance_x) if footholds else (None, None)
        start_step(controller, planner, 0, stance_x, q, dq, None, limits)
        while k < n_steps and failure is None:
            if self.stop_reason is not None:
                failure = monitors.interrupted(k, t, self.stop_reason)
                break
            q, dq = qpos[hybrid_coordinates], qvel[hybrid_coordinates]  # (`from_mujoco`)
            if not math.isfinite(sum(q.tolist()) + sum(dq.tolist())):
                failure = monitors.non_finite()
                break
            u = np.array(act(q, dq), dtype=float)
            if u.shape != (st.N_U,) or not math.isfinite(sum(u.tolist())):
                failure = monitors.bad_torque(u)
                break
            hip_z = float(qpos[1])
            head_z = self._site_xz(self._head_site)[1]
            stance_foot_x = self._site_xz(self._foot_site[stance])[0]
            force = self._foot_contact(stance)
            rec.tick(t, q, dq, u, stance_x)
            contact_force.append(force if force is not None else (0.0, 0.0))
            if hip_z < MIN_HIP_HEIGHT:
                failure = monitors.hip_too_low(hip_z)
                break
            if head_z < 0:
                failure = monitors.below_ground("torso_top", head_z)
                break
            if abs(stance_foot_x - stance_anchor) > MAX_STANCE_SLIP:
                failure = monitors.slip_distance(stance_foot_x - stance_anchor,
                                                 MAX_STANCE_SLIP)
                break
            data.ctrl[:] = u[self.CTRL_ORDER[stance]]
            swing = mjm.SWING_LEG[stance]
            # The tick's substeps in one call, the torque and the joints' Coulomb friction
            # held over them (the friction evaluated at the tick's start, as the torque is).
            self._apply_joint_friction()
            previous = self._site_xz(self._foot_site[swing])
            mj.mj_step(model, data, self.substeps)
            self._sense()
            t += tick_dt
            foot = self._site_xz(self._foot_site[swing])
            if foot[1] > LIFT_HEIGHT:
                lifted = True
            settled = False
            if touchdown is None and lifted and self._contacts[swing] is not None:
                touchdown = (t, foot[0])  # the impact begins
                controller.touchdown()  # e.g. its swing-foot barriers are done
                rec.impact_t.append(t)
                rec.impact_q.append(q)  # the tick's start: the last state before contact
                rec.impact_dq.append(dq)
            elif touchdown is not None:
                speed = float(np.hypot(foot[0] - previous[0], foot[1] - previous[1])
                              ) / cfg.control_dt
                settled = speed < SETTLE_SPEED or t - touchdown[0] >= SETTLE_TIME
            if touchdown is None or (not settled and failure is None):
                if touchdown is None and t - t_step > cfg.max_step_duration:
                    failure = monitors.timeout(k, t - t_step, cfg.max_step_duration)
                if touchdown is not None and not steps_recorded:
                    failure = self._record_step(steps, k, t_step, touchdown, stance_x, limits,
                                                progress)
                    steps_recorded = True
                    if failure:
                        break
                continue
            if not steps_recorded:
                failure = self._record_step(steps, k, t_step, touchdown, stance_x, limits,
                                            progress)
                if failure:
                    break
            # The impact has settled: the legs swap roles and the next step starts here.
            stance, stance_x = swing, touchdown[1]
            hybrid_coordinates = mjm.leg_indices(stance)
            if relabel is not None:
                relabel()  # the torques in flight swap with the legs
            stance_anchor = self._site_xz(self._foot_site[stance])[0]
            x_sw = steps[-1].step_length
            lifted, steps_recorded = False, False
            t_step = touchdown[0]
            touchdown = None
            k += 1
            if k < n_steps and failure is None:
                q, dq = mjm.from_mujoco(data.qpos, data.qvel, stance)
                limits = footholds(k, stance_x) if footholds else (None, None)
                start_step(controller, planner, k, stance_x, q, dq, x_sw, limits)
        if failure is not None and failure.kind != "interrupted":
            failure = failure.at(k, t)
        extra = controller.report()  # (`control.Controller`)
        extra.setdefault("per_tick", {})["mujoco_contact_force"] = np.array(
            contact_force, dtype=float).reshape(-1, 2)
        return rec.result(steps, failure is None and k == n_steps, failure, extra)


def compare_impact(robot: Rabbit, q_minus, dq_minus, duration: float = 0.01) -> dict:
    """MuJoCo's touchdown against the hybrid model's impact map.

    From the pre-impact state (q_minus, dq_minus) (5,) (swing foot on the ground, moving
    down; leg "a" the stance leg), MuJoCo resolves the impact through its stiff contact
    while the hybrid model applies its impact map and then flows. Both run with zero torque
    for `duration` s. Returns {"t_ms": (n,), "dq_difference": (n,) the largest |dq| difference
    (rad/s) at each MuJoCo step, "q_difference": (n,), "dq_plus": our post-impact dq (5,)}, in
    the new stance leg's coordinates."""
    import mujoco

    from rabbit_cbf.sim.hybrid import HybridSimulator

    model, data = mjm.load_model()
    post = robot.impact(q_minus, dq_minus)
    data.qpos[:], data.qvel[:] = mjm.to_mujoco(q_minus, dq_minus, "a", 0.0)
    mujoco.mj_forward(model, data)
    flow = HybridSimulator(robot).flow
    q, dq = post.q.copy(), post.dq.copy()
    dt = model.opt.timestep
    rows = []
    for i in range(int(round(duration / dt))):
        mujoco.mj_step(model, data)
        q, dq = flow(q, dq, np.zeros(st.N_U), dt)
        q_mj, dq_mj = mjm.from_mujoco(data.qpos, data.qvel, "b")
        rows.append(((i + 1) * dt * 1e3, float(np.abs(dq_mj - dq).max()),
                     float(np.abs(q_mj - q).max())))
    t_ms, dq_diff, q_diff = (np.array(c) for c in zip(*rows))
    return {"t_ms": t_ms, "dq_difference": dq_diff, "q_difference": q_diff,
            "dq_plus": post.dq}
