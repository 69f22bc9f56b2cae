"""Symbolic RABBIT: kinematics, stance dynamics and the rigid impact map, in CasADi SX.

Everything here is derived from the link geometry in `rabbit_model/parameters.py` and the angle
convention of `rabbit_model/state.py` (forward pitch positive, all angles zero standing straight).
The link lengths and gravity are compiled in; each link's mass, COM offset and inertia, the
rotor inertia and the friction are symbols of the runtime input `model_params`
(`state.MODEL_PARAM_NAMES`), so the same C simulates a robot unlike the controller's model.
The functions returned by `model_functions()` are what `codegen/emit.py` writes to C.

Derivation
----------
Stance phase (5 DOF, stance foot pinned at the origin): with link COM positions p_i(q) and
absolute link angles phi_i(q), both linear in the angles' sines and cosines,

    T(q, dq) = 1/2 dq^T M(q) dq,   M = sum_i m_i Jp_i^T Jp_i + I_i Jphi_i^T Jphi_i + diag(J_rotor)
    V(q)     = sum_i m_i g z_i(q)

and Lagrange's equations give  M ddq + C(q, dq) dq + G(q) = B u - F(dq), with
C dq = dM/dt dq - 1/2 d(dq^T M dq)/dq and G = dV/dq.

Impact (Westervelt et al. 2007, Sec. 3.4): the extended model adds the stance-foot position
(x_s, z_s) as two more coordinates (7 DOF, rotor inertia included). For a plastic, no-slip
impact at the swing foot with impulse F (on the foot),

    [M_e   -J_e^T] [dqe_plus]   [M_e dqe_minus]
    [J_e    0    ] [F       ] = [0            ],   dqe_minus = (dq_minus, 0, 0),

where J_e is the Jacobian of the swing-foot position in the extended coordinates: the second
row says the landing foot is at rest afterwards. The legs are then relabelled.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from rabbit_model import parameters as par
from rabbit_model import state as st


def _down(angle: ca.SX) -> ca.SX:
    """Unit vector (x, z) from a leg link's upper joint to its lower joint, (2,).

    angle: absolute link angle from the downward vertical, forward pitch positive, rad.
    Forward pitch of a hanging link swings its lower end backwards, hence -sin.
    """
    return ca.vertcat(-ca.sin(angle), -ca.cos(angle))


def _up(angle: ca.SX) -> ca.SX:
    """Unit vector (x, z) from the hip to the torso top for absolute torso angle `angle`, (2,)."""
    return ca.vertcat(ca.sin(angle), ca.cos(angle))


@dataclass
class Kinematics:
    """Symbolic positions of the named points and link COMs, stance foot at the origin.

    points: (2, 6) columns in `state.POINT_NAMES` order, m.
    com: (2, 5) link COM positions in `state.LINK_NAMES` order, m.
    link_angles: (5,) absolute link angles in `state.LINK_NAMES` order, rad.
    links: the `parameters.Link` of each column of `com`.
    """

    points: ca.SX
    com: ca.SX
    link_angles: ca.SX
    links: tuple


def link_parameters(model_params) -> dict[str, par.Link]:
    """{`state.BODY_LINKS` name: Link} with the length compiled in and the mass, COM offset
    and inertia taken from `model_params` (symbols or numbers, `state.MODEL_PARAM_NAMES`)."""
    return {name: par.Link(length=link.length, **{
        field: model_params[st.MODEL_PARAM[f"{name}_{field}"]] for field in st.LINK_PARAM_FIELDS})
        for name, link in par.LINKS.items()}


def kinematics(q: ca.SX, links: dict | None = None) -> Kinematics:
    """Forward kinematics of the stance-phase coordinates q (5,) (see `rabbit_model.state`).
    links: `link_parameters(model_params)` (default: the nominal numbers; the points depend
    only on the compiled lengths, the COM positions also on the COM offsets)."""
    q1, q2, q3, q4, q5 = (q[i] for i in range(st.N_Q))
    links = links or par.LINKS
    torso, femur, tibia = (links[name] for name in st.BODY_LINKS)
    a_torso = q5
    a_stance_femur = q5 + q1
    a_stance_tibia = q5 + q1 + q3
    a_swing_femur = q5 + q2
    a_swing_tibia = q5 + q2 + q4

    stance_foot = ca.SX.zeros(2)
    # Walk up the stance leg (against each link's downward direction), then down the swing leg.
    stance_knee = stance_foot - tibia.length * _down(a_stance_tibia)
    hip = stance_knee - femur.length * _down(a_stance_femur)
    torso_top = hip + torso.length * _up(a_torso)
    swing_knee = hip + femur.length * _down(a_swing_femur)
    swing_foot = swing_knee + tibia.length * _down(a_swing_tibia)
    points = ca.horzcat(stance_foot, stance_knee, hip, torso_top, swing_knee, swing_foot)

    com = ca.horzcat(
        hip + torso.com_offset * _up(a_torso),
        hip + femur.com_offset * _down(a_stance_femur),
        stance_knee + tibia.com_offset * _down(a_stance_tibia),
        hip + femur.com_offset * _down(a_swing_femur),
        swing_knee + tibia.com_offset * _down(a_swing_tibia),
    )
    link_angles = ca.vertcat(a_torso, a_stance_femur, a_stance_tibia, a_swing_femur, a_swing_tibia)
    return Kinematics(points, com, link_angles, (torso, femur, tibia, femur, tibia))


def _inertia_matrix(coords: ca.SX, com: ca.SX, link_angles: ca.SX, links, rotor_inertia) -> ca.SX:
    """Generalised inertia matrix for positions/angles expressed in `coords`, (n, n).

    rotor_inertia: reflected rotor inertia added to the diagonal of the four actuated relative
    joints (the first four coordinates), kg m^2. The torso and base coordinates get none.
    """
    n = coords.numel()
    M = ca.SX.zeros(n, n)
    for i, link in enumerate(links):
        Jp = ca.jacobian(com[:, i], coords)
        Jphi = ca.jacobian(link_angles[i], coords)
        M += link.mass * (Jp.T @ Jp) + link.inertia * (Jphi.T @ Jphi)
    rotor = ca.SX.zeros(n)
    for j in st.ACTUATED:
        rotor[j] = rotor_inertia
    return M + ca.diag(rotor)


def _simplify_symmetric(M: ca.SX) -> ca.SX:
    """Copy the upper triangle into the lower one so M is symmetric to the last bit."""
    n = M.shape[0]
    S = ca.SX(M)
    for i in range(n):
        for j in range(i):
            S[i, j] = M[j, i]
    return S


def friction(dq: ca.SX, model_params: ca.SX) -> ca.SX:
    """Joint friction torques F(dq) = Fv dq + Fs (2/pi) atan(k dq), (5,), N m.

    Hips act on q1, q2, knees on q3, q4; the torso angle q5 is not a joint (zero).
    model_params: (15,) in `state.MODEL_PARAM_NAMES` order.
    """
    hip_fv, hip_fs, knee_fv, knee_fs, k = (model_params[st.MODEL_PARAM[name]] for name in (
        "hip_viscous", "hip_coulomb", "knee_viscous", "knee_coulomb", "friction_smoothing"))
    fv = ca.vertcat(hip_fv, hip_fv, knee_fv, knee_fv, 0)
    fs = ca.vertcat(hip_fs, hip_fs, knee_fs, knee_fs, 0)
    return fv * dq + fs * (2 / ca.pi) * ca.atan(k * dq)


def relabel(q: ca.SX, dq: ca.SX):
    """Swap the legs: returns (q, dq) with old swing leg as the new stance leg, each (5,)."""
    perm = list(st.RELABEL_PERMUTATION)
    return q[perm], dq[perm]


TORSO_THETA = ("mass", "first_moment", "hip_inertia")
"""The torso's inertial parameters in which the dynamics are linear (`torso_regressor`): its
mass m (kg), first moment m c about the hip (kg m) and inertia about the hip I + m c^2
(kg m^2), c the COM offset and I the inertia about the COM."""


def _friction_estimator(dq: ca.SX) -> ca.Function:
    """One tick of the joints' friction estimate from the momentum observer's residual r
    (`rabbit_cbf.control.identification.FrictionEstimator`, which names the steps). The friction
    is linear in its coefficients phi (`state.FRICTION_PARAMS`): F(dq) = Y(dq) phi, Y's
    columns dq_j and (2/pi) atan(k dq_j) of each joint kind's two joints. In units of the
    model's values (phi = phi0 (1 + rho)) the model lacks -Y phi0 rho, which r follows through
    its first-order lag: r = -Y_f rho. Normal equations with forgetting and a ridge prior of
    no error give rho, kept above `lowest` - 1."""
    n = len(st.FRICTION_PARAMS)
    residual = ca.SX.sym("residual", st.N_Q)
    blocks = [ca.SX.sym(name, *shape) for name, shape in st.FRICTION_ESTIMATOR_STATE]
    Yf, Yff, A, b = blocks
    sizes = {"nominal": n, "lowest": n}
    constants = [ca.SX.sym(name, sizes.get(name, 1)) for name in st.FRICTION_ESTIMATOR_CONSTANTS]
    phi0, lowest, k, gain, output_filter, dt, keep, prior, prior_floor = constants
    # The regressor is the friction law's own Jacobian in its coefficients (`friction`).
    coefficients = ca.SX.sym("coefficients", n)
    params = ca.SX.zeros(len(st.MODEL_PARAM_NAMES))
    for i, name in enumerate(st.FRICTION_PARAMS):
        params[st.MODEL_PARAM[name]] = coefficients[i]
    params[st.MODEL_PARAM["friction_smoothing"]] = k
    Y = ca.jacobian(friction(dq, params), coefficients)
    Y = Y @ ca.diag(phi0)  # in units of the model's values
    Yf_next = Yf + gain * dt * (Y - Yf)
    Yff_next = Yff + output_filter * dt * (Yf_next - Yff)
    A_next = keep * A + Yf_next.T @ Yf_next
    b_next = keep * b - Yf_next.T @ residual  # r = -Y_f rho: the model lacks what it needs
    weight = ca.fmax(prior * ca.trace(A_next) / n, prior_floor)
    rho = ca.fmax(ca.solve(A_next + weight * ca.SX.eye(n), b_next), lowest - 1)
    state_next = ca.vertcat(*(ca.vec(x) for x in (Yf_next, Yff_next, A_next, b_next)))
    state = ca.vertcat(*(ca.vec(x) for x in blocks))
    # Purely symbolic inputs: the state and the constants each as one vector.
    state_in = ca.SX.sym("friction_state", state.numel())
    constants_in = ca.SX.sym("friction_constants", sum(c.numel() for c in constants))
    outputs = ca.substitute([state_next, rho, phi0 * (1 + rho), Yff_next @ rho],
                            [state, ca.vertcat(*constants)], [state_in, constants_in])
    return ca.Function("friction_estimator", [dq, residual, state_in, constants_in],
                       [ca.densify(x) for x in outputs],
                       ["dq", "residual", "friction_state", "friction_constants"],
                       ["friction_state_next", "rho", "coefficients", "disturbance_explained"])


def torso_regressor(q, dq, ddq, model_params) -> ca.SX:
    """Y (5, 3): d(M ddq + bias) / d theta for the torso's `TORSO_THETA`, at the links of
    `model_params`. The stance dynamics are linear in theta, so a change d theta of the
    torso's parameters (a payload on it) adds Y d theta to the generalized force."""
    theta = ca.SX.sym("theta", len(TORSO_THETA))
    links = link_parameters(model_params)
    m, first, hip_inertia = theta[0], theta[1], theta[2]
    links["torso"] = par.Link(mass=m, length=par.TORSO.length, com_offset=first / m,
                              inertia=hip_inertia - first**2 / m)
    kin = kinematics(q, links)
    M = _inertia_matrix(q, kin.com, kin.link_angles, kin.links, 0)
    kinetic = 0.5 * ca.dot(dq, M @ dq)
    potential = par.GRAVITY * sum(link.mass * kin.com[1, i] for i, link in enumerate(kin.links))
    bias = ca.jtimes(M @ dq, q, dq) - ca.gradient(kinetic, q) + ca.gradient(potential, q)
    Y = ca.jacobian(M @ ddq + bias, theta)
    p = lambda name: model_params[st.MODEL_PARAM[f"torso_{name}"]]  # noqa: E731
    at = ca.vertcat(p("mass"), p("mass") * p("com_offset"),
                    p("inertia") + p("mass") * p("com_offset") ** 2)
    return ca.substitute(Y, theta, at)


def _torso_estimator(q, dq, u, ddq, model_params, M_links, bias) -> ca.Function:
    """One sample of the torso estimator's least squares
    (`rabbit_cbf.control.identification.TorsoInertiaEstimator`, which says why and names the
    steps). ddq: the model's acceleration under u (the expression of `stance_dynamics`);
    M_links, bias: the links' own mass matrix (no rotor inertia) and C dq + G, as expressions
    of (q, dq, model_params). The regressor (5, 8) in units of the model's values
    (`state.TORSO_FIT_COLUMNS`): `torso_regressor` times the model's torso, M_links ddq + bias
    (the stance dynamics are homogeneous of degree one in the links' inertial parameters, so
    this is their derivative in a scale of every link) and the friction law's Jacobian in its
    coefficients times them. It goes through r's first-order lag; the normal equations,
    r^T r and the sample count are summed with forgetting."""
    n = len(st.TORSO_FIT_COLUMNS)
    residual = ca.SX.sym("residual", st.N_Q)
    blocks = [ca.SX.sym(name, *shape) for name, shape in st.TORSO_ESTIMATOR_STATE]
    Yf, A, b, rr, samples = blocks
    lag, keep = (ca.SX.sym(name) for name in st.TORSO_ESTIMATOR_CONSTANTS)
    p = lambda name: model_params[st.MODEL_PARAM[name]]  # noqa: E731
    torso0 = ca.vertcat(p("torso_mass"), p("torso_mass") * p("torso_com_offset"),
                        p("torso_inertia") + p("torso_mass") * p("torso_com_offset") ** 2)
    coefficients = ca.SX.sym("coefficients", len(st.FRICTION_PARAMS))
    params = ca.SX(model_params)
    for i, name in enumerate(st.FRICTION_PARAMS):
        params[st.MODEL_PARAM[name]] = coefficients[i]
    friction0 = ca.vertcat(*(p(name) for name in st.FRICTION_PARAMS))
    Y_friction = ca.substitute(ca.jacobian(friction(dq, params), coefficients), coefficients,
                               friction0)
    Y = ca.horzcat(torso_regressor(q, dq, ddq, model_params) @ ca.diag(torso0),
                   M_links @ ddq + bias, Y_friction @ ca.diag(friction0))
    Yf_next = Yf + lag * (Y - Yf)
    state_next = ca.vertcat(*(ca.vec(x) for x in (
        Yf_next, keep * A + Yf_next.T @ Yf_next,
        keep * b - Yf_next.T @ residual,  # r = -Y_f rho: the model lacks what it needs
        keep * rr + ca.dot(residual, residual), keep * samples + 1)))
    state = ca.vertcat(*(ca.vec(x) for x in blocks))
    state_in = ca.SX.sym("torso_state", state.numel())
    constants_in = ca.SX.sym("torso_constants", 2)
    out = ca.substitute(state_next, ca.vertcat(state, lag, keep), ca.vertcat(state_in,
                                                                             constants_in))
    assert n == Y.shape[1]
    return ca.Function("torso_estimator",
                       [q, dq, u, residual, model_params, state_in, constants_in],
                       [ca.densify(out)],
                       ["q", "dq", "u_applied", "residual", "model_params", "torso_state",
                        "torso_constants"], ["torso_state_next"])


def model_functions() -> list[ca.Function]:
    """All model functions to emit, as SX `casadi.Function`s with dense outputs.

    Shapes and units are in each function's input/output names and in generated/manifest.json.
    """
    q = ca.SX.sym("q", st.N_Q)
    dq = ca.SX.sym("dq", st.N_Q)
    u = ca.SX.sym("u", st.N_U)
    model_params = ca.SX.sym("model_params", len(st.MODEL_PARAM_NAMES))
    rotor_inertia = model_params[st.MODEL_PARAM["reflected_rotor_inertia"]]

    kin = kinematics(q, link_parameters(model_params))
    M = _simplify_symmetric(_inertia_matrix(q, kin.com, kin.link_angles, kin.links, rotor_inertia))
    # Rotor inertia is constant, so it cannot enter C(q, dq) dq: derive the bias without it.
    M_links = _inertia_matrix(q, kin.com, kin.link_angles, kin.links, 0)
    kinetic_links = 0.5 * ca.dot(dq, M_links @ dq)
    potential = par.GRAVITY * sum(link.mass * kin.com[1, i] for i, link in enumerate(kin.links))
    gravity = ca.gradient(potential, q)
    coriolis = ca.jtimes(M_links @ dq, q, dq) - ca.gradient(kinetic_links, q)
    bias = coriolis + gravity
    B = ca.DM.zeros(st.N_Q, st.N_U)
    for col, row in enumerate(st.ACTUATED):
        B[row, col] = 1.0
    joint_friction = friction(dq, model_params)
    ddq = ca.solve(M, B @ u - bias - joint_friction)
    kinetic = 0.5 * ca.dot(dq, M @ dq)
    # Generalised momentum p = M dq and its rate without the torque and the unmodelled force:
    # dp/dt = dM/dt dq + M ddq = B u + (dM/dt dq - bias - F) + tau_ext (the momentum observer).
    momentum = M @ dq
    momentum_rate = ca.jtimes(M_links @ dq, q, dq) - bias - joint_friction

    # One tick of the momentum observer (`rabbit_cbf.control.estimators.MomentumObserver`):
    # the integral of dp/dt's known part (the torque held over the tick, beta by the
    # trapezoid, r at the tick's start), r = K (p - integral), r through the output filter.
    observer = ca.SX.sym("observer", len(st.OBSERVER_STATE) * st.N_Q)
    integral, rate_before, residual, filtered = ca.vertsplit(observer, st.N_Q)
    observer_gains = ca.SX.sym("observer_gains", len(st.OBSERVER_GAINS))
    gain, output_filter, tick = ca.vertsplit(observer_gains)
    integral_next = integral + (B @ u + 0.5 * (rate_before + momentum_rate) + residual) * tick
    residual_next = gain * (momentum - integral_next)
    filtered_next = filtered + output_filter * tick * (residual_next - filtered)
    observer_next = ca.vertcat(integral_next, momentum_rate, residual_next, filtered_next)

    friction_estimator = _friction_estimator(dq)

    p_swing_foot = kin.points[:, 5]
    J_swing_foot = ca.jacobian(p_swing_foot, q)
    v_swing_foot = J_swing_foot @ dq

    v_com = ca.reshape(ca.jtimes(ca.vec(kin.com), q, dq), 2, len(kin.links))
    omega = ca.jacobian(kin.link_angles, q) @ dq

    # Extended 7-DOF model: stance-foot position (x_s, z_s) appended to q.
    base = ca.SX.sym("base", 2)
    qe = ca.vertcat(q, base)
    com_e = kin.com + ca.repmat(base, 1, len(kin.links))
    M_e = _inertia_matrix(qe, com_e, kin.link_angles, kin.links, rotor_inertia)
    J_e = ca.jacobian(p_swing_foot + base, qe)
    kkt = ca.blockcat([[M_e, -J_e.T], [J_e, ca.SX.zeros(2, 2)]])
    dqe_minus = ca.vertcat(dq, ca.SX.zeros(2))
    sol = ca.solve(kkt, ca.vertcat(M_e @ dqe_minus, ca.SX.zeros(2)))
    dqe_plus, impulse = sol[: st.N_Q + 2], sol[st.N_Q + 2 :]
    # The extended model's dependence on base drops out (translation invariance).
    M_e, J_e, dqe_plus, impulse = (ca.substitute(x, base, ca.SX.zeros(2)) for x in
                                   (M_e, J_e, dqe_plus, impulse))
    q_plus, dq_plus = relabel(q, dqe_plus[: st.N_Q])

    q_r, dq_r = relabel(q, dq)

    # Ground reaction force on the pinned stance foot: Newton for the whole robot,
    # lambda + m g (0, -1) = sum_i m_i a_com_i, with a_com_i = Jp_i ddq + dJp_i/dt dq.
    ddq_in = ca.SX.sym("ddq", st.N_Q)
    total_mass = sum(link.mass for link in kin.links)
    a_com = ca.jacobian(ca.vec(kin.com), q) @ ddq_in + ca.jtimes(ca.vec(v_com), q, dq)
    a_com = ca.reshape(a_com, 2, len(kin.links))
    stance_force = sum(link.mass * a_com[:, i] for i, link in enumerate(kin.links))
    stance_force += ca.vertcat(0, total_mass * par.GRAVITY)

    # One classical Runge-Kutta step of the stance dynamics with u held (zero-order hold).
    h = ca.SX.sym("h")
    f_ddq = ca.Function("f_ddq", [q, dq, u, model_params], [ddq])

    def flow(x):
        return ca.vertcat(x[st.N_Q:], f_ddq(x[:st.N_Q], x[st.N_Q:], u, model_params))

    x = ca.vertcat(q, dq)
    k1 = flow(x)
    k2 = flow(x + h / 2 * k1)
    k3 = flow(x + h / 2 * k2)
    k4 = flow(x + h * k3)
    x_next = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    dense = ca.densify
    return [
        ca.Function("mass_matrix", [q, model_params], [dense(M)], ["q", "model_params"], ["M"]),
        ca.Function("bias", [q, dq, model_params], [dense(bias)], ["q", "dq", "model_params"],
                    ["bias"]),
        ca.Function("gravity", [q, model_params], [dense(gravity)], ["q", "model_params"],
                    ["G"]),
        ca.Function("friction", [dq, model_params], [dense(joint_friction)],
                    ["dq", "model_params"], ["F"]),
        ca.Function("input_matrix", [], [dense(ca.SX(B))], [], ["B"]),
        ca.Function("stance_dynamics", [q, dq, u, model_params], [dense(ddq)],
                    ["q", "dq", "u", "model_params"], ["ddq"]),
        ca.Function("energy", [q, dq, model_params], [dense(kinetic), dense(potential)],
                    ["q", "dq", "model_params"], ["kinetic", "potential"]),
        ca.Function("points", [q], [dense(kin.points)], ["q"], ["points"]),
        ca.Function("com_kinematics", [q, dq, model_params],
                    [dense(kin.com), dense(v_com), dense(omega)],
                    ["q", "dq", "model_params"], ["p_com", "v_com", "omega"]),
        ca.Function("momentum", [q, dq, model_params], [dense(momentum), dense(momentum_rate)],
                    ["q", "dq", "model_params"], ["p", "p_rate"]),
        ca.Function("momentum_observer",
                    [q, dq, u, model_params, observer, observer_gains],
                    [dense(observer_next)],
                    ["q", "dq", "u_applied", "model_params", "observer", "observer_gains"],
                    ["observer_next"]),
        friction_estimator,
        _torso_estimator(q, dq, u, ddq, model_params,
                         _inertia_matrix(q, kin.com, kin.link_angles, kin.links, 0), bias),
        ca.Function("swing_foot", [q, dq],
                    [dense(p_swing_foot), dense(v_swing_foot), dense(J_swing_foot)],
                    ["q", "dq"], ["p_swing_foot", "v_swing_foot", "J_swing_foot"]),
        ca.Function("extended_model", [q, model_params], [dense(M_e), dense(J_e)],
                    ["q", "model_params"], ["M_e", "J_e"]),
        ca.Function("impact", [q, dq, model_params],
                    [dense(q_plus), dense(dq_plus), dense(impulse), dense(dqe_plus)],
                    ["q_minus", "dq_minus", "model_params"],
                    ["q_plus", "dq_plus", "impulse", "dqe_plus"]),
        ca.Function("relabel", [q, dq], [dense(q_r), dense(dq_r)], ["q", "dq"], ["q_r", "dq_r"]),
        ca.Function("stance_force", [q, dq, ddq_in, model_params], [dense(stance_force)],
                    ["q", "dq", "ddq", "model_params"], ["force"]),
        ca.Function("torso_regressor", [q, dq, ddq_in, model_params],
                    [dense(torso_regressor(q, dq, ddq_in, model_params))],
                    ["q", "dq", "ddq", "model_params"], ["Y"]),
        ca.Function("rk4_step", [q, dq, u, h, model_params],
                    [dense(x_next[: st.N_Q]), dense(x_next[st.N_Q:])],
                    ["q", "dq", "u", "h", "model_params"], ["q_next", "dq_next"]),
    ]
