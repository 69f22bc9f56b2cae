"""RABBIT as a MuJoCo model (MJCF), written from `rabbit_model/parameters.py` by `make codegen`
into generated/rabbit.xml: a second simulator's view of the same robot.

The robot moves in the x-z plane. Forward pitch (`rabbit_model.state`) is a positive rotation
about +y (it turns the upward vertical towards +x), so every hinge has axis (0, 1, 0).

    torso  (root): slide x, slide z, hinge pitch at the hip; the generalised coordinates are
           qpos = (x_hip, z_hip, torso angle, hip_a, knee_a, hip_b, knee_b) (`MJ_QPOS`), the
           hip and knee angles relative, as in `state` (so the torso angle is q5)
    femur_a / femur_b at the hip, tibia_a / tibia_b at the knees, each hanging along -z at
           zero angle; COM offsets, lengths, masses and inertias of `parameters`
    feet:  spheres of `FOOT_RADIUS` centred on the foot points, friction
           `parameters.GROUND_FRICTION` in an elliptic cone, a stiff contact
           (`CONTACT_SOLREF`); the floor sits FOOT_RADIUS below z = 0, so a foot point
           touches at z = 0 as in the hybrid model
    joints: rotor inertia as armature (`parameters.REFLECTED_ROTOR_INERTIA`), the viscous
           friction as damping; the smoothed Coulomb term is a generalised force the MuJoCo
           simulator applies itself (MuJoCo's frictionloss is the unsmoothed law)
    actuators: a motor per hip and knee, gear 1, control range +-`parameters.TORQUE_LIMIT`

Which leg is the stance leg changes with every step; the runtime maps (qpos, qvel) to the
hybrid model's (q, dq) of the leg in contact.
"""

from __future__ import annotations

from rabbit_model import parameters as par

FOOT_RADIUS = 0.005
"""m: radius of the spherical feet (the hybrid model's feet are points)."""
TIMESTEP = 5e-4
"""s: MuJoCo's integration step, two per 1 ms control tick: a quarter of the contact's time
constant (`CONTACT_SOLREF`). At 1 ms MuJoCo resolved the impact less well (0.118 rad/s from
our impact map 3-5 ms after touchdown, against 0.063 at 0.5 ms and 0.060 with RK4 at 0.25 ms,
tests/test_mujoco.py) for a walk only 12% faster (measured, one session)."""
INTEGRATOR = "implicitfast"
"""MuJoCo's integrator: implicit in the joints' damping (the viscous friction), the one MuJoCo
recommends. Against RK4 at 0.25 ms (four model evaluations per step, 16 per tick) mj_step
takes about a quarter of the time per tick (profiled in one session: 29 against 112 us);
nominal 30-step walks stay within 5.0 mm (io-pd) and 3.7 mm (clf-qp) of the hybrid
simulator's steps (RK4: 4.9 and 3.7 mm)."""
CONTACT_SOLREF = (0.002, 1.0)
"""MuJoCo's contact stiffness (time constant s, damping ratio): a 2 ms, critically damped
contact, 8 integration steps, near the hybrid model's rigid impact. With MuJoCo's default
(0.02 s) the io-pd walk on the nominal gait scuffs in step 5 (the trailing foot sinks and
drags); with 0.005 s it walks 0.4557 m steps, with 0.002 s 0.4542 m and with 0.001 s 0.4538 m
(the hybrid model: 0.4503 m). Measured, 30 steps each."""
CONTACT_SOLIMP = (0.99, 0.999, 0.0005)
"""MuJoCo's contact impedance: nearly rigid within 0.5 mm of penetration."""
MJ_QPOS = ("x_hip", "z_hip", "torso", "hip_a", "knee_a", "hip_b", "knee_b")
"""The MuJoCo model's generalised coordinates, in qpos (and qvel) order."""
MJ_ACTUATORS = ("hip_a", "knee_a", "hip_b", "knee_b")
"""The motors, in ctrl order (each drives the joint of the same name)."""


def _inertial(link: par.Link, down: bool) -> str:
    """<inertial> of a link: COM `com_offset` below (leg) or above (torso) its upper joint;
    only the pitch inertia (about y) matters in the plane, the others are set equal to it
    (a valid inertia, never excited)."""
    z = -link.com_offset if down else link.com_offset
    i = link.inertia
    return (f'<inertial pos="0 0 {z!r}" mass="{link.mass!r}" '
            f'diaginertia="{i!r} {i!r} {i!r}"/>')


def _leg(side: str) -> str:
    femur, tibia = par.FEMUR, par.TIBIA
    joint = (f'armature="{par.REFLECTED_ROTOR_INERTIA!r}" axis="0 1 0" type="hinge" '
             f'limited="false"')
    return f"""
      <body name="femur_{side}" pos="0 0 0">
        <joint name="hip_{side}" {joint} damping="{par.HIP_VISCOUS!r}"/>
        {_inertial(femur, down=True)}
        <geom type="capsule" fromto="0 0 0 0 0 {-femur.length!r}" size="0.02" contype="0"
              conaffinity="0" mass="0"/>
        <body name="tibia_{side}" pos="0 0 {-femur.length!r}">
          <joint name="knee_{side}" {joint} damping="{par.KNEE_VISCOUS!r}"/>
          {_inertial(tibia, down=True)}
          <geom type="capsule" fromto="0 0 0 0 0 {-tibia.length!r}" size="0.015" contype="0"
                conaffinity="0" mass="0"/>
          <geom name="foot_{side}" type="sphere" pos="0 0 {-tibia.length!r}"
                size="{FOOT_RADIUS!r}" friction="{par.GROUND_FRICTION!r} 0.005 0.0001"
                mass="0"/>
          <site name="foot_{side}" pos="0 0 {-tibia.length!r}"/>
        </body>
      </body>"""


def rabbit_mjcf() -> str:
    """The MJCF text of RABBIT (module docstring)."""
    torso = par.TORSO
    motors = "\n".join(
        f'    <motor name="{name}" joint="{name}" gear="1" ctrllimited="true" '
        f'ctrlrange="{-par.TORQUE_LIMIT!r} {par.TORQUE_LIMIT!r}"/>' for name in MJ_ACTUATORS)
    return f"""<!-- GENERATED by rabbit_cbf codegen (codegen/mjcf.py) from rabbit_model/parameters.py.
     DO NOT EDIT; regenerate with: make codegen -->
<mujoco model="rabbit">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="{TIMESTEP!r}" gravity="0 0 {-par.GRAVITY!r}" integrator="{INTEGRATOR}"
          cone="elliptic" impratio="10"/>
  <default>
    <geom solref="{CONTACT_SOLREF[0]!r} {CONTACT_SOLREF[1]!r}"
          solimp="{CONTACT_SOLIMP[0]!r} {CONTACT_SOLIMP[1]!r} {CONTACT_SOLIMP[2]!r}"/>
  </default>
  <worldbody>
    <geom name="floor" type="plane" pos="0 0 {-FOOT_RADIUS!r}" size="0 0 1"
          friction="{par.GROUND_FRICTION!r} 0.005 0.0001"/>
    <body name="torso" pos="0 0 0">
      <joint name="x_hip" type="slide" axis="1 0 0" limited="false"/>
      <joint name="z_hip" type="slide" axis="0 0 1" limited="false"/>
      <joint name="torso" type="hinge" axis="0 1 0" limited="false"/>
      {_inertial(torso, down=False)}
      <geom type="capsule" fromto="0 0 0 0 0 {torso.length!r}" size="0.03" contype="0"
            conaffinity="0" mass="0"/>
      <site name="torso_top" pos="0 0 {torso.length!r}"/>{_leg("a")}{_leg("b")}
    </body>
  </worldbody>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""
