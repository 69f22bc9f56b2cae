"""State layout: the one place that names RABBIT's coordinates and their indices.

Coordinates are the paper's (Fig. 4b), q = (q1, q2, q3, q4, q5):

    q1  stance femur angle relative to the torso (stance hip)
    q2  swing femur angle relative to the torso (swing hip)
    q3  stance knee angle (tibia relative to femur)
    q4  swing knee angle
    q5  absolute torso angle

Sign and zero convention (see docs/angle_convention.png, made by `rabbit-cbf convention`):
x points forward (the walking direction), z up. Every angle is a rotation in the same sense,
*forward pitch*: positive rotates the upward vertical towards +x (clockwise in a figure with x
to the right). All angles are zero when the robot stands straight up: torso vertical, each femur
continuing the torso's line downwards, knees straight. Hence

    q5 > 0     torso leans forward
    q3, q4 > 0 knee flexion (the foot swings behind the knee's line), the natural bend
    q1, q2 < 0 hip flexion (the knee moves in front of the hip)

and the absolute angles (from the vertical, same sense) of the links are
torso q5, stance femur q5 + q1, stance tibia q5 + q1 + q3, swing femur q5 + q2,
swing tibia q5 + q2 + q4. `Rabbit.points(q)` is the ground truth of this convention.
"""

from __future__ import annotations

N_Q = 5
"""Number of configuration coordinates (stance phase, stance foot pinned)."""
N_U = 4
"""Number of actuated joints (the four relative joints q1..q4)."""

Q_NAMES = ("q1_stance_hip", "q2_swing_hip", "q3_stance_knee", "q4_swing_knee", "q5_torso")
U_NAMES = ("u1_stance_hip", "u2_swing_hip", "u3_stance_knee", "u4_swing_knee")

STANCE_HIP, SWING_HIP, STANCE_KNEE, SWING_KNEE, TORSO = range(N_Q)
ACTUATED = (STANCE_HIP, SWING_HIP, STANCE_KNEE, SWING_KNEE)
"""Indices of q driven by the motors, in the order of u."""

RELABEL_PERMUTATION = (SWING_HIP, STANCE_HIP, SWING_KNEE, STANCE_KNEE, TORSO)
"""Leg swap at impact: new q[i] = old q[RELABEL_PERMUTATION[i]] (the old swing leg becomes
the stance leg). It is an involution: applying it twice is the identity."""

U_RELABEL_PERMUTATION = RELABEL_PERMUTATION[:N_U]
"""The same leg swap of a torque u (4,): new u[i] = old u[U_RELABEL_PERMUTATION[i]]. A torque
belongs to a motor: the one that drove the swing hip drives the stance hip after the swap."""

POINT_NAMES = ("stance_foot", "stance_knee", "hip", "torso_top", "swing_knee", "swing_foot")
"""Keys of `Rabbit.points(q)`, in the column order of the generated `points` function."""

LINK_NAMES = ("torso", "stance_femur", "stance_tibia", "swing_femur", "swing_tibia")
"""Link order of the generated `com_kinematics` function."""

BODY_LINKS = ("torso", "femur", "tibia")
"""The kinds of link whose inertial parameters are runtime inputs (`MODEL_PARAM_NAMES`): the
two femurs share one set and the two tibias another, so the model stays the same after the
legs are relabelled at impact (`parameters.TORSO`, `FEMUR`, `TIBIA`)."""
JOINTS = ("hip", "knee")
"""The kinds of actuated joint whose friction is a runtime input: both hips (q1, q2) share one
viscous and Coulomb coefficient, both knees (q3, q4) another."""
LINK_PARAM_FIELDS = ("mass", "com_offset", "inertia")
"""Each body link's runtime parameters, in this order (`parameters.Link`'s fields of the same
names: kg, m from the link's upper joint, kg m^2 about the COM)."""

MODEL_PARAM_NAMES = (
    "reflected_rotor_inertia",
    "hip_viscous",
    "hip_coulomb",
    "knee_viscous",
    "knee_coulomb",
    "friction_smoothing",
) + tuple(f"{link}_{field}" for link in BODY_LINKS for field in LINK_PARAM_FIELDS)
"""Runtime parameter vector of the generated model functions, (15,): the rotor inertia, the
joint friction, then each body link's mass, COM offset and inertia. The geometry (link
lengths) and gravity are compiled in. The simulated robot (the truth) and the controller's
model (its belief) are two such vectors for the same compiled code."""
MODEL_PARAM = {name: i for i, name in enumerate(MODEL_PARAM_NAMES)}
"""Index of each entry of the model parameter vector, by name."""

OBSERVER_STATE = ("integral", "rate_before", "residual", "filtered")
"""The momentum observer's state (generated `momentum_observer`), each block (N_Q,) in this
order: the integral of dp/dt's known part (N m s), that part's beta at the last tick (N m), the
residual r and r through the output filter (N m)."""
OBSERVER_GAINS = ("gain", "output_filter", "dt")
"""The generated `momentum_observer`'s constants: K and the output filter's bandwidth (1/s),
the tick (s)."""


FRICTION_PARAMS = ("hip_viscous", "hip_coulomb", "knee_viscous", "knee_coulomb")
"""The joint friction coefficients of `MODEL_PARAM_NAMES` (N m s/rad, N m), in the column order
of the friction estimator's regressor (generated `friction_estimator`)."""
FRICTION_ESTIMATOR_STATE = (("regressor_filtered", (N_Q, len(FRICTION_PARAMS))),
                            ("regressor_filtered_twice", (N_Q, len(FRICTION_PARAMS))),
                            ("normal_matrix", (len(FRICTION_PARAMS), len(FRICTION_PARAMS))),
                            ("normal_vector", (len(FRICTION_PARAMS), 1)))
"""The friction estimator's state (generated `friction_estimator`), blocks of these shapes
in this order, each column-major: the regressor through the observer's lag and through its
output filter too, and the normal equations summed with forgetting
(`rabbit_cbf.control.identification.FrictionEstimator`)."""
TORSO_FIT_COLUMNS = ("torso_mass", "torso_first_moment", "torso_hip_inertia", "link_scale"
                     ) + FRICTION_PARAMS
"""The unknowns of the torso estimator's fit (generated `torso_estimator`), in units of the
model's values: the torso's (m, m c, I + m c^2) beyond a scale of every link's mass and
inertia, that scale, and the joints' friction coefficients
(`rabbit_cbf.control.identification.TorsoInertiaEstimator`)."""
TORSO_ESTIMATOR_STATE = (("regressor_filtered", (N_Q, len(TORSO_FIT_COLUMNS))),
                         ("normal_matrix", (len(TORSO_FIT_COLUMNS), len(TORSO_FIT_COLUMNS))),
                         ("normal_vector", (len(TORSO_FIT_COLUMNS), 1)),
                         ("residual_squares", (1, 1)), ("samples", (1, 1)))
"""The torso estimator's state (generated `torso_estimator`), blocks of these shapes in this
order, each column-major: the regressor through the observer's lag, the normal equations, the
residual's sum of squares and the number of samples, all summed with forgetting."""
TORSO_ESTIMATOR_CONSTANTS = ("lag", "keep")
"""The generated `torso_estimator`'s constants: the regressor's first-order lag over one
sample (r's, 1 - exp(-K dt)) and the forgetting factor per sample."""
FRICTION_ESTIMATOR_CONSTANTS = ("nominal", "lowest", "friction_smoothing", "gain",
                                "output_filter", "dt", "keep", "prior", "prior_floor")
"""The generated `friction_estimator`'s constants, in this order: the model's coefficients
(4,) and the least fraction of them an estimate may take (4,), then scalars: the smoothing
k of atan(k dq), the observer's K and output filter (1/s), the tick (s), the forgetting
factor per tick, the prior's relative weight and its floor ((N m)^2)."""


THETA_COEFFS = (1.0, 0.0, 0.5, 0.0, 1.0)
"""theta(q) = THETA_COEFFS . q = q5 + q1 + q3/2, rad: the angle from the vertical of the line
from the stance foot to the hip (forward pitch positive). It is exactly linear in q because the
femur and the tibia are equally long (0.4 m). It increases monotonically through a step: negative
at touchdown of the new stance foot (hip behind it), positive at the end (hip in front)."""

BEZIER_DEGREE = 5
"""Degree of the virtual-constraint Bezier polynomials: 6 coefficients per actuated joint."""
N_ALPHA = BEZIER_DEGREE + 1

# --- QP layout (paper eq. 18-20) --------------------------------------------------------------
ETA_DIM = 2 * N_U
"""Transverse variables eta = (y, dy), paper eq. 8: 8 entries."""
QP_VARIABLES = ("mu1", "mu2", "mu3", "mu4", "d1")
"""QP decision vector x = (mu, d1): mu (4,) the linearised output accelerations ddy, rad/s^2
(paper eq. 5-7), d1 the CLF relaxation (paper eq. 17)."""
N_QP_VARIABLES = len(QP_VARIABLES)
SLACK = N_QP_VARIABLES - 1
"""Index of d1 in the QP decision vector."""
CLF_ROW = 0
"""Every QP's first constraint row is the relaxed CLF condition (paper eq. 19)."""
TORQUE_ROWS = tuple(f"{n}_max" for n in U_NAMES) + tuple(f"{n}_min" for n in U_NAMES)
"""The eight torque-saturation rows of paper eq. 20 (u <= u_max, then -u <= -u_min), always
the last rows of a QP."""
CLF_QP_ROWS = ("clf",) + TORQUE_ROWS
"""Constraint rows of the CLF-QP, in order: A x <= b, all in one nonnegative cone."""


def qp_sparsity(n_rows: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Fixed CSC sparsity (indptr, indices) of a QP's constraint matrix A (n_rows, 5).

    The mu columns are dense (every row constrains the output accelerations); the d1 column
    has a single entry, in the CLF row. The generated QP-data functions return A's nonzeros in
    exactly this order (column by column, rows ascending), so one tick's data is a flat vector
    that the solver takes without reshaping.
    """
    indptr = [0]
    indices: list[int] = []
    for _ in range(N_U):
        indices.extend(range(n_rows))
        indptr.append(len(indices))
    indices.append(CLF_ROW)
    indptr.append(len(indices))
    return tuple(indptr), tuple(indices)

CLF_QP_PARAM_NAMES = ("clf_rate", "clf_slack_coefficient", "torque_limit")
"""Runtime parameter vector of the generated QP-data functions: lambda (1/s, paper eq. 12), the
coefficient of d1 in the CLF row (-1: relaxed CLF, eq. 17; 0: hard CLF condition, eq. 16) and
the symmetric torque limit u_max = -u_min (N m)."""

BARRIERS = ("foothold_far", "foothold_near", "ceiling", "obstacle", "swing_clearance")
"""The barrier rows of the CLF-CBF-QP, in row order after the CLF row (paper eq. 35-45):
swing foot inside the far circle (lands before l_max), outside the near circle (lands after
l_min), head below the ceiling, head outside the circle above the obstacle; and (ours) the
swing foot above the ground while it is behind the stance foot (no scuff after lift-off)."""
BARRIER_PARAM_NAMES = (
    "foothold_on", "l_min", "l_max", "foothold_R1", "foothold_R2", "far_tilt",
    "far_gamma_b", "far_gamma", "near_gamma_b", "near_gamma",
    "ceiling_on", "ceiling_height", "ceiling_gamma_b", "ceiling_gamma",
    "obstacle_on", "obstacle_x", "obstacle_z", "obstacle_radius", "obstacle_gamma_b",
    "obstacle_gamma",
    "contact_on", "friction_coefficient", "min_normal_force",
    "clearance_on", "clearance_gamma_b", "clearance_gamma",
)
"""Runtime parameter vector of the barrier functions. Lengths in m relative to the stance
foot, gamma_b in 1/s (eq. 34), gamma in 1/(s unit(h)^2) (eq. 30: dh/dt >= -gamma h^3). A row
whose *_on is 0 is written 0 x <= 1 (never b = inf, see rabbit_cbf.qp). The last three
entries parameterise the contact rows (`CONTACT_ROWS`): friction coefficient and N."""
CONTACT_ROWS = ("normal_force", "friction_forward", "friction_backward")
"""Stance-foot contact rows of the CLF-CBF-QP (paper eq. 17's "contact force constraints,
friction constraints"): normal force >= min_normal_force (N), |tangential| <= mu normal."""
CLF_CBF_QP_ROWS = ("clf",) + BARRIERS + CONTACT_ROWS + TORQUE_ROWS
"""Constraint rows of the CLF-CBF-QP, in order."""
