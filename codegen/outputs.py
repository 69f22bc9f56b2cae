"""Virtual constraints (paper eq. 2-6): y = H0 q - y_d(s(theta(q))), with H0 = [I4 0].

y_d(s) is a Bezier polynomial of degree `state.BEZIER_DEGREE` in the normalised phase
s = (theta - theta_start) / (theta_end - theta_start), s in [0, 1] over a step. The coefficients
alpha (4, 6) and the bounds (theta_start, theta_end) are runtime inputs of the generated
functions, so a new gait needs no regeneration.

Along the stance dynamics ddq = M^-1 (B u - bias - F), with f including friction,

    dy    = J_y dq,                               J_y = dy/dq (4, 5)
    ddy   = Lf2_y + LgLf_y u,                     (eq. 4)
    Lf2_y = d(J_y dq)/dq dq + J_y M^-1 (-bias - F),  LgLf_y = J_y M^-1 B
    u*    = -LgLf_y^-1 Lf2_y                      (eq. 6)
"""

from __future__ import annotations

from math import comb

import casadi as ca

from rabbit_model import state as st


def bezier(alpha, s):
    """Bezier polynomial value at s: alpha (n, M+1) -> (n,)."""
    m = alpha.shape[1] - 1
    basis = [comb(m, k) * s**k * (1 - s) ** (m - k) for k in range(m + 1)]
    return sum(alpha[:, k] * basis[k] for k in range(m + 1))


def bezier_derivative_coeffs(alpha):
    """Coefficients of d/ds of the Bezier polynomial: (n, M+1) -> (n, M)."""
    m = alpha.shape[1] - 1
    return ca.horzcat(*[m * (alpha[:, k + 1] - alpha[:, k]) for k in range(m)])


def theta_of(q):
    """theta(q) = q5 + q1 + q3/2 (see `state.THETA_COEFFS`), rad."""
    return sum(c * q[i] for i, c in enumerate(st.THETA_COEFFS) if c)


def phase(q, theta_bounds):
    """Normalised phase s(q) = (theta - theta_start) / (theta_end - theta_start)."""
    return (theta_of(q) - theta_bounds[0]) / (theta_bounds[1] - theta_bounds[0])


def desired_outputs(q, alpha, theta_bounds):
    """y_d(s(q)), (4,), rad."""
    return bezier(alpha, phase(q, theta_bounds))


def outputs(q, alpha, theta_bounds):
    """y(q) = H0 q - y_d(s(q)), (4,), rad."""
    return q[list(st.ACTUATED)] - desired_outputs(q, alpha, theta_bounds)


def virtual_constraint_terms(sym: dict, mass_matrix: ca.Function, bias: ca.Function,
                             friction: ca.Function) -> dict:
    """Symbolic y, dy, Lf2_y, LgLf_y, u*, theta, dtheta, s, plus the stance dynamics' split
    ddq = drift + Minv_B u (drift (5,), Minv_B (5, 4)), which the barrier rows reuse.
    sym: the inputs q, dq, alpha, theta_bounds, model_params, disturbance
    (`virtual_constraint_symbols`).

    disturbance (5,), N m: a generalised force the model lacks, as an estimator measured it
    (`rabbit_cbf.control.estimators`), in the stance dynamics M ddq + bias + F = B u +
    disturbance; zeros give the model's own dynamics (adding 0.0 changes no bit)."""
    q, dq, alpha, theta_bounds, model_params, disturbance = (sym[name] for name in (
        "q", "dq", "alpha", "theta_bounds", "model_params", "disturbance"))
    y = outputs(q, alpha, theta_bounds)
    J_y = ca.jacobian(y, q)
    dy = J_y @ dq
    M = mass_matrix(q, model_params)
    B = ca.SX.zeros(st.N_Q, st.N_U)
    for col, row in enumerate(st.ACTUATED):
        B[row, col] = 1.0
    drift = ca.solve(M, -bias(q, dq, model_params) - friction(dq, model_params) + disturbance)
    Minv_B = ca.solve(M, B)
    Lf2_y = ca.jtimes(dy, q, dq) + J_y @ drift
    LgLf_y = J_y @ Minv_B
    return {"y": y, "dy": dy, "Lf2_y": Lf2_y, "LgLf_y": LgLf_y,
            "u_star": -ca.solve(LgLf_y, Lf2_y), "theta": theta_of(q),
            "dtheta": ca.dot(ca.DM(st.THETA_COEFFS), dq), "s": phase(q, theta_bounds),
            "drift": drift, "Minv_B": Minv_B}


def virtual_constraint_symbols():
    """The shared input symbols (q, dq, alpha, theta_bounds, model_params, disturbance) of
    the control functions, with their generated-input names."""
    return {"q": ca.SX.sym("q", st.N_Q), "dq": ca.SX.sym("dq", st.N_Q),
            "alpha": ca.SX.sym("alpha", st.N_U, st.N_ALPHA),
            "theta_bounds": ca.SX.sym("theta_bounds", 2),
            "model_params": ca.SX.sym("model_params", len(st.MODEL_PARAM_NAMES)),
            "disturbance": ca.SX.sym("disturbance", st.N_Q)}


VC_OUTPUTS = ("y", "dy", "Lf2_y", "LgLf_y", "u_star", "theta", "dtheta", "s")


def virtual_constraint_functions(mass_matrix: ca.Function, bias: ca.Function,
                                 friction: ca.Function) -> list[ca.Function]:
    """Generated functions of the virtual constraints, built on the model's functions."""
    sym = virtual_constraint_symbols()
    terms = virtual_constraint_terms(sym, mass_matrix, bias, friction)
    return [
        ca.Function("virtual_constraints", list(sym.values()),
                    [ca.densify(terms[name]) for name in VC_OUTPUTS], list(sym), list(VC_OUTPUTS)),
    ]
