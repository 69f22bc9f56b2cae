"""QP data of the CLF-QP with torque saturation (paper eq. 13-20), one generated call per tick.

With the pre-control u = u* + LgLf_y^-1 mu (eq. 5) the outputs obey ddy = mu, so the
transverse state eta = (y, dy) (8,) follows eta' = F eta + G mu (eq. 8-10). The CLF is the
rapidly exponentially stabilising V = eta^T P_eps eta (Ames et al. 2014), P_eps a runtime input
(see `rabbit_cbf.control.clf.ResClf`), and

    LfV = eta^T (F^T P_eps + P_eps F) eta,   LgV = 2 eta^T P_eps G          (eq. 15)

The QP in x = (mu, d1) is  min 1/2 x^T H x  s.t.  A x <= b  with rows

    CLF:    [LgV, c_d]      x <= -LfV - lambda V                           (eq. 19)
    torque: [ LgLf_y^-1, 0] x <= u_max - u*                                 (eq. 20)
            [-LgLf_y^-1, 0] x <= u* - u_min

c_d = -1 relaxes the CLF condition by d1 (eq. 17); c_d = 0 gives the hard condition (eq. 16).

Each row of (A, b) is divided by the Euclidean norm of its row of A: the feasible set is
unchanged and every row has unit size whatever the state. That is the row scaling the solver
needs, done fresh every tick (the runtime's reused solver does no equilibration of its own,
see `rabbit_cbf.control.qp`).
A is returned as its nonzeros in the fixed CSC order of `state.qp_sparsity`; `data_sum` is
the sum of all entries of A and b, finite exactly when all of them are.
"""

from __future__ import annotations

import casadi as ca

from codegen.barriers import barrier_rows, barrier_terms, contact_rows
from codegen.outputs import virtual_constraint_symbols, virtual_constraint_terms
from rabbit_model import state as st

ROW_NORM_FLOOR = 1e-12
"""A row whose norm is below this is left unscaled: a switched-off row (0 <= 1), or the CLF row
at eta = 0 when it is not relaxed (0 <= 0); any scaling of those is harmless."""


def transverse_dynamics():
    """F (8, 8), G (8, 4) of paper eq. 10: the double integrator eta' = F eta + G mu."""
    n = st.N_U
    F = ca.DM.zeros(2 * n, 2 * n)
    F[:n, n:] = ca.DM.eye(n)
    G = ca.DM.zeros(2 * n, n)
    G[n:, :] = ca.DM.eye(n)
    return F, G


def clf_terms(eta, P_eps):
    """(V, LfV, LgV (1, 4)) of paper eq. 13-15 for eta (8,), P_eps (8, 8)."""
    F, G = transverse_dynamics()
    V = ca.dot(eta, P_eps @ eta)
    LfV = ca.dot(eta, (F.T @ P_eps + P_eps @ F) @ eta)
    LgV = 2 * eta.T @ P_eps @ G
    return V, LfV, LgV


def _normalised(rows_mu, row_extra, b):
    """Divide each row (mu part, extra column entry, rhs) by its norm; see the module doc."""
    scaled_mu, scaled_extra, scaled_b = [], [], []
    for mu, extra, rhs in zip(rows_mu, row_extra, b):
        norm = ca.sqrt(ca.sumsqr(mu) + extra**2)
        scale = ca.if_else(norm > ROW_NORM_FLOOR, 1 / norm, 1.0)
        scaled_mu.append(mu * scale)
        scaled_extra.append(extra * scale)
        scaled_b.append(rhs * scale)
    return scaled_mu, scaled_extra, scaled_b


def csc_values(rows_mu, d1_entry):
    """A's nonzeros in `state.qp_sparsity` order: mu columns top to bottom, then d1's entry."""
    columns = [rows_mu[r][c] for c in range(st.N_U) for r in range(len(rows_mu))]
    return ca.vertcat(*columns, d1_entry)


def _clf_and_torque_rows(terms, P_eps, qp_params):
    """(CLF row, torque rows) as lists of (mu part (4,), d1 entry, rhs), plus (V, eta)."""
    clf_rate, slack_coeff, u_max = qp_params[0], qp_params[1], qp_params[2]
    eta = ca.vertcat(terms["y"], terms["dy"])
    u_star = terms["u_star"]
    LgLf_inv = ca.inv(terms["LgLf_y"])  # 4x4, symbolic cofactor inverse: no pivoting branches
    V, LfV, LgV = clf_terms(eta, P_eps)
    clf = [(LgV.T, slack_coeff, -LfV - clf_rate * V)]
    torque = [(LgLf_inv[i, :].T, 0, u_max - u_star[i]) for i in range(st.N_U)]
    torque += [(-LgLf_inv[i, :].T, 0, u_star[i] + u_max) for i in range(st.N_U)]
    return clf, torque, V, eta, LgLf_inv


def _qp_outputs(rows):
    """Normalise rows [(mu, d1 entry, rhs)] (the first is the CLF row) and flatten them into
    (A_data in `state.qp_sparsity` order, b, data_sum, A_rows). A_rows (5, n_rows) is A^T
    dense: its column-major buffer is A (n_rows, 5) row-major, the layout a dense solver
    (DAQP) reads, so no reshuffling happens at run time."""
    rows_mu, extra, b = _normalised(*zip(*rows))
    A_data = csc_values(rows_mu, extra[0])
    A_rows = ca.horzcat(*[ca.vertcat(mu, e) for mu, e in zip(rows_mu, extra)])
    b = ca.vertcat(*b)
    # One number the runtime can test instead of all of them: finite iff every entry is.
    return A_data, b, ca.sum1(A_data) + ca.sum1(b), A_rows


QP_OUTPUTS = ("A_data", "b", "data_sum", "A_rows", "u_star", "LgLf_inv", "eta", "V")


def answer_function(name: str, n_rows: int) -> ca.Function:
    """`<name>`: what a tick does with the solver's answer x (5,), in one C call: the torque
    u = clip(u* + LgLf_y^-1 mu, +-u_max) (4,) and the independent feasibility check
    max(A x - b) (1,), from the QP data of the same tick (A's nonzeros in `state.qp_sparsity`
    order). The clip only removes solver round-off on an active torque row."""
    indptr, indices = st.qp_sparsity(n_rows)
    x = ca.SX.sym("x", st.N_QP_VARIABLES)
    A_data = ca.SX.sym("A_data", len(indices))
    b = ca.SX.sym("b", n_rows)
    u_star = ca.SX.sym("u_star", st.N_U)
    LgLf_inv = ca.SX.sym("LgLf_inv", st.N_U, st.N_U)
    u_max = ca.SX.sym("u_max")
    A = ca.SX(ca.Sparsity(n_rows, st.N_QP_VARIABLES, list(indptr), list(indices)), A_data)
    violation = ca.mmax(A @ x - b)
    u = u_star + LgLf_inv @ x[: st.N_U]
    u = ca.fmin(ca.fmax(u, -u_max), u_max)
    return ca.Function(name, [x, A_data, b, u_star, LgLf_inv, u_max],
                       [ca.densify(u), ca.densify(violation)],
                       ["x", "A_data", "b", "u_star", "LgLf_inv", "u_max"], ["u", "violation"])


def far_rows_function(name: str, n_rows: int) -> ca.Function:
    """`<name>`: the QP data with the rows that cannot bind written as 0 x <= 1, for an
    interior-point solver that pays for such rows in iterations (the Clarabel backend, which
    owns the rule and its constants: `rabbit_cbf.control.qp.clarabel_backend.FAR_ROW_FACTOR`).

    Rows have unit norm, so a row with b > |x| cannot bind at an answer of size |x|; the bound
    is max(floor, factor * max|x_prev|) for the previous answer x_prev (5,), far_params =
    (floor, factor). Inputs A_data (`state.qp_sparsity` order), b (n_rows,); outputs the
    same shapes (A_kept, b_kept). Only a relaxation: the runtime still checks the answer on the true rows."""
    indptr, indices = st.qp_sparsity(n_rows)
    A_data = ca.SX.sym("A_data", len(indices))
    b = ca.SX.sym("b", n_rows)
    x_prev = ca.SX.sym("x_prev", st.N_QP_VARIABLES)
    far_params = ca.SX.sym("far_params", 2)
    bound = ca.fmax(far_params[0], far_params[1] * ca.mmax(ca.fabs(x_prev)))
    far = [b[i] > bound for i in range(n_rows)]
    row_of = list(indices)  # the row of each nonzero, column by column
    kept_A = ca.vertcat(*[ca.if_else(far[row_of[j]], 0, A_data[j]) for j in range(len(indices))])
    kept_b = ca.vertcat(*[ca.if_else(far[i], 1, b[i]) for i in range(n_rows)])
    return ca.Function(name, [A_data, b, x_prev, far_params], [kept_A, kept_b],
                       ["A_data", "b", "x_prev", "far_params"], ["A_kept", "b_kept"])


def qp_functions(mass_matrix: ca.Function, bias: ca.Function, friction: ca.Function,
                 stance_force: ca.Function) -> list[ca.Function]:
    """The generated `clf_qp_data` and `clf_cbf_qp_data` (all QP data of one tick) and
    `barriers` (g, dg, h and dh/dt of every barrier for a given torque: the independent check
    of the CBF condition)."""
    sym = virtual_constraint_symbols()
    q, dq, model_params, disturbance = (sym[name] for name in
                                        ("q", "dq", "model_params", "disturbance"))
    P_eps = ca.SX.sym("P_eps", st.ETA_DIM, st.ETA_DIM)
    qp_params = ca.SX.sym("qp_params", len(st.CLF_QP_PARAM_NAMES))
    barrier_params = ca.SX.sym("barrier_params", len(st.BARRIER_PARAM_NAMES))
    u = ca.SX.sym("u", st.N_U)
    terms = virtual_constraint_terms(sym, mass_matrix, bias, friction)
    clf, torque, V, eta, LgLf_inv = _clf_and_torque_rows(terms, P_eps, qp_params)
    u_star = terms["u_star"]
    common = [u_star, LgLf_inv, eta, V]
    d = ca.densify

    clf_qp = _qp_outputs(clf + torque)
    bterms = barrier_terms(q, dq, terms["drift"], terms["Minv_B"], barrier_params)
    cbf_mu, cbf_b = barrier_rows(bterms, u_star, LgLf_inv)
    cbf = [(mu, 0, rhs) for mu, rhs in zip(cbf_mu, cbf_b)]
    contact_mu, contact_b = contact_rows(q, dq, terms, LgLf_inv, barrier_params, model_params,
                                         stance_force)
    contact = [(mu, 0, rhs) for mu, rhs in zip(contact_mu, contact_b)]
    clf_cbf_qp = _qp_outputs(clf + cbf + contact + torque)
    # h of a barrier that is switched off is reported as +inf ("infinitely safe").
    h = ca.vertcat(*[ca.if_else(t["on"] > 0.5, t["h"], ca.inf) for t in bterms])

    in_names = [*sym, "P_eps", "qp_params"]
    inputs = [*sym.values(), P_eps, qp_params]
    stack = lambda key: d(ca.vertcat(*[t[key] for t in bterms]))  # noqa: E731
    dh = ca.vertcat(*[t["Lf_h"] + t["Lg_h"] @ u for t in bterms])
    return [
        ca.Function("clf_qp_data", inputs, [d(x) for x in (*clf_qp, *common)], in_names,
                    list(QP_OUTPUTS)),
        ca.Function("clf_cbf_qp_data", [*inputs, barrier_params],
                    [d(x) for x in (*clf_cbf_qp, *common, h)], [*in_names, "barrier_params"],
                    [*QP_OUTPUTS, "h"]),
        answer_function("clf_qp_answer", len(st.CLF_QP_ROWS)),
        answer_function("clf_cbf_qp_answer", len(st.CLF_CBF_QP_ROWS)),
        far_rows_function("clf_qp_far_rows", len(st.CLF_QP_ROWS)),
        far_rows_function("clf_cbf_qp_far_rows", len(st.CLF_CBF_QP_ROWS)),
        ca.Function("barriers", [q, dq, u, barrier_params, model_params, disturbance],
                    [stack("g"), stack("dg"), stack("h"), d(dh)],
                    ["q", "dq", "u", "barrier_params", "model_params", "disturbance"],
                    ["g", "dg", "h", "dh"]),
    ]
