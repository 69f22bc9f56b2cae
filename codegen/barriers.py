"""Position barriers of the CLF-CBF-QP (paper Section 4, eq. 34-45), symbolic.

Each safety condition is a position constraint g(q) >= 0 of relative degree two, made relative
degree one by h = gamma_b g + dg/dt (eq. 34). Along the stance dynamics ddq = drift + Minv_B u,

    dh/dt = Lf_h + Lg_h u,   Lf_h = gamma_b dg + d(J_g dq)/dq dq + J_g drift,  Lg_h = J_g Minv_B

With the reciprocal barrier B = 1/h (eq. 25) the CBF condition dB/dt <= gamma / B (eq. 30)
reads -dh/dt / h^2 <= gamma h, i.e. (for h > 0, multiplying by h^2)

    dh/dt >= -gamma h^3,

which is the row generated here, in mu coordinates (u = u* + LgLf_y^-1 mu, eq. 27-29):

    -(Lg_h LgLf_y^-1) mu <= Lf_h + Lg_h u* + gamma h^3.

After row normalisation it is the same row as eq. 33's [Lg_B, 0] x <= -Lf_B + gamma/B (that
row is this one divided by h^2 > 0). This form is also defined where h <= 0, where it asks
dh/dt >= gamma |h|^3 and drives h back to the safe set instead of dividing by zero.

Geometry (stance foot at the origin, x forward, z up; `state.BARRIER_PARAM_NAMES`):
- foothold_far (eq. 42, g_ST1, generalised): the swing foot F = (l_f, h_f) inside the circle
  of radius rho = R1 + l_max through (l_max, 0) whose centre is rho behind that point along
  the direction `far_tilt` (beta) below the horizontal: c = (l_max - rho cos beta,
  -rho sin beta), g = rho - |F - c| >= 0, so the foot reaches the ground at or before l_max.
  beta = 0 is the paper's circle, centred (-R1, 0), whose boundary is vertical at l_max: the
  h-form then allows a touchdown near l_max only with a forward foot speed below gamma_b
  times the distance left (at the single gait's 26 1/s, almost none; the library's 100 1/s
  lands a foot at 1 m/s 1 cm short of l_max, `rabbit_cbf.control.barriers.LIBRARY_GAINS`). A
  beta > 0 tilts the boundary at (l_max, 0) to descend forward at angle beta from the
  vertical. With beta set to the gait's touchdown direction (`BarrierGains.far_tilt`), a foot
  arriving the way the gait lands it runs tangent to the boundary.
- foothold_near (eq. 42, g_ST2): F outside the circle of centre (l_min/2, -R2) through (0, 0)
  and (l_min, 0): |F - (l_min/2, -R2)| - sqrt(R2^2 + l_min^2/4) >= 0, so it cannot touch the
  ground in (0, l_min). Only while the foot is short of l_min (l_f < l_min): beyond it the
  circle runs on just below the ground at the shallow angle atan(l_min / (2 R2)) (5 degrees
  for a 0.15 m step), where it has nothing left to keep out, but a foot descending onto the
  foothold makes g small and dg/dt large and negative, and the row would brake the landing
  (measured: seed 25 over [0.15, 0.75] m, 0.15 m step, every joint at +-150 N m in the last
  2 ms and a touchdown impulse of |t/n| 0.56 against 0.24 without the row).
- ceiling (eq. 35): the head H (torso top) below z = ceiling_height.
- obstacle (eq. 37-38): H outside the circle of radius R centred (obstacle_x, obstacle_z + R),
  i.e. above the obstacle's lowest point (obstacle_x, obstacle_z).
- swing_clearance (ours): the swing foot above the ground, g = h_f >= 0, only while it is
  behind the stance foot (l_f < 0; in front of it the near foothold circle takes over). At
  lift-off g = 0 and h = dg/dt > 0 (the impact map's trailing foot rises), and the barrier
  keeps the trailing foot from falling back onto the ground.
"""

from __future__ import annotations

import casadi as ca

from codegen.model import kinematics
from rabbit_model import state as st

HEAD, SWING_FOOT = st.POINT_NAMES.index("torso_top"), st.POINT_NAMES.index("swing_foot")


def _param(barrier_params, name):
    return barrier_params[st.BARRIER_PARAM_NAMES.index(name)]


def position_constraints(q, barrier_params) -> list[tuple]:
    """[(g(q), on flag (> 0.5: on), gamma_b, gamma)] in `state.BARRIERS` order."""
    p = lambda name: _param(barrier_params, name)  # noqa: E731
    points = kinematics(q).points
    l_f, h_f = points[0, SWING_FOOT], points[1, SWING_FOOT]
    l_h, h_h = points[0, HEAD], points[1, HEAD]
    R1, R2, l_min, l_max = p("foothold_R1"), p("foothold_R2"), p("l_min"), p("l_max")
    rho, tilt = R1 + l_max, p("far_tilt")
    g_far = rho - ca.sqrt((l_f - l_max + rho * ca.cos(tilt)) ** 2
                          + (h_f + rho * ca.sin(tilt)) ** 2)
    g_near = ca.sqrt((R2 + h_f) ** 2 + (l_f - l_min / 2) ** 2) - ca.sqrt(R2**2 + (l_min / 2) ** 2)
    g_ceiling = p("ceiling_height") - h_h
    R, x_m, z_m = p("obstacle_radius"), p("obstacle_x"), p("obstacle_z")
    g_obstacle = ca.sqrt((R + z_m - h_h) ** 2 + (l_h - x_m) ** 2) - R
    on = p("foothold_on")
    return [
        (g_far, on, p("far_gamma_b"), p("far_gamma")),
        (g_near, on * (l_f < l_min), p("near_gamma_b"), p("near_gamma")),
        (g_ceiling, p("ceiling_on"), p("ceiling_gamma_b"), p("ceiling_gamma")),
        (g_obstacle, p("obstacle_on"), p("obstacle_gamma_b"), p("obstacle_gamma")),
        (h_f, p("clearance_on") * (l_f < 0), p("clearance_gamma_b"), p("clearance_gamma")),
    ]


def barrier_terms(q, dq, drift, Minv_B, barrier_params) -> list[dict]:
    """Per barrier: g, dg, h, Lf_h (scalars), Lg_h (1, 4), on, gamma (see the module doc)."""
    terms = []
    for g, on, gamma_b, gamma in position_constraints(q, barrier_params):
        J_g = ca.jacobian(g, q)
        dg = J_g @ dq
        Lf_h = gamma_b * dg + ca.jtimes(dg, q, dq) + J_g @ drift
        terms.append({"g": g, "dg": dg, "h": gamma_b * g + dg, "Lf_h": Lf_h,
                      "Lg_h": J_g @ Minv_B, "on": on, "gamma": gamma})
    return terms


def barrier_rows(terms, u_star, LgLf_inv):
    """CBF rows (mu part (4,), rhs) of eq. 33 in the h form (module doc); a row switched off
    reads 0 mu <= 1."""
    rows_mu, b = [], []
    for t in terms:
        on = t["on"] > 0.5
        row = -(t["Lg_h"] @ LgLf_inv).T
        rhs = t["Lf_h"] + t["Lg_h"] @ u_star + t["gamma"] * t["h"] ** 3
        rows_mu.append(ca.if_else(on, row, ca.SX.zeros(st.N_U)))
        b.append(ca.if_else(on, rhs, 1.0))
    return rows_mu, b


def contact_rows(q, dq, terms, LgLf_inv, barrier_params, model_params, stance_force):
    """Contact rows (mu part (4,), rhs) in `state.CONTACT_ROWS` order. terms: the virtual
    constraints' drift, Minv_B and u_star (`codegen.outputs.virtual_constraint_terms`).

    The ground reaction F = (F_t, F_n) on the stance foot is affine in ddq (`stance_force`),
    and ddq = drift + Minv_B (u* + LgLf_y^-1 mu), so F = F0 + F_mu mu with F0 (2,), F_mu
    (2, 4). Rows: F_n >= F_min; F_t - mu_f F_n <= 0; -F_t - mu_f F_n <= 0. Switched off
    (contact_on = 0) they read 0 mu <= 1.
    """
    p = lambda name: _param(barrier_params, name)  # noqa: E731
    drift, Minv_B, u_star = terms["drift"], terms["Minv_B"], terms["u_star"]
    ddq = ca.SX.sym("ddq", st.N_Q)
    force = stance_force(q, dq, ddq, model_params)
    J_F = ca.jacobian(force, ddq)
    F0 = ca.substitute(force, ddq, drift + Minv_B @ u_star)
    F_mu = J_F @ Minv_B @ LgLf_inv
    mu_f, f_min, on = p("friction_coefficient"), p("min_normal_force"), p("contact_on") > 0.5
    rows = [(-F_mu[1, :].T, F0[1] - f_min),
            ((F_mu[0, :] - mu_f * F_mu[1, :]).T, mu_f * F0[1] - F0[0]),
            ((-F_mu[0, :] - mu_f * F_mu[1, :]).T, mu_f * F0[1] + F0[0])]
    return ([ca.if_else(on, row, ca.SX.zeros(st.N_U)) for row, _ in rows],
            [ca.if_else(on, rhs, 1.0) for _, rhs in rows])
