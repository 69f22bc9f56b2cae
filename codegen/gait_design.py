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

`python -m codegen.gait_design --out rabbit_cbf/gaits/nominal.json` writes the gait file.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import sys
import time
from pathlib import Path

import casadi as ca
import numpy as np

from codegen.model import model_functions
from codegen.outputs import bezier, bezier_derivative_coeffs
from rabbit_cbf import parameters as par
from rabbit_cbf import state as st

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
    G = fns["gravity"](phi)
    b1 = fns["bias"](phi, dphi)  # bias at w = 1: Coriolis is quadratic in w
    D = ca.dot(M[4, :].T, dphi)
    A = ca.dot(M[4, :].T, ddphi) + b1[4] - G[4]
    return ca.Function("zero_dynamics", [theta, alpha, tb], [phi, dphi, ddphi, D, A, G[4]])


def _initial_guess():
    """A hand-made gait: symmetric pose at impact, swing knee bent more at mid-step."""
    knee, torso = 0.25, 0.05
    line = np.arcsin(STEP_LENGTH / 2 / (0.8 * np.cos(knee / 2)))
    q_end = np.array([line - knee / 2 - torso, -line - knee / 2 - torso, knee, knee, torso])
    q_start = q_end[list(st.RELABEL_PERMUTATION)]
    s = np.linspace(0, 1, st.N_ALPHA)
    alpha = np.outer(q_start[:4], 1 - s) + np.outer(q_end[:4], s)
    alpha[3, 1:-1] += 0.6 * np.sin(np.pi * s[1:-1])  # swing knee flexion for clearance
    th0 = float(np.dot(st.THETA_COEFFS, q_start))
    thf = float(np.dot(st.THETA_COEFFS, q_end))
    return alpha, np.array([th0, thf]), 0.5 * 0.9**2


def design_gait(step_length: float = STEP_LENGTH, verbose: bool = True) -> dict:
    """Solve the gait NLP; return the gait record written to the gait file."""
    fns = {f.name(): f for f in model_functions()}
    zd = _zero_dynamics_pieces(fns)
    params = ca.DM(par.model_params())
    opti = ca.Opti()
    alpha = opti.variable(st.N_U, st.N_ALPHA)
    tb = opti.variable(2)
    # Multiple shooting in theta: zeta at every grid point is a variable, RK4 links them.
    zetas = [opti.variable() for _ in range(N_GRID + 1)]
    zeta0 = zetas[0]

    def rate(theta, zeta):
        _, _, _, D, A, G5 = zd(theta, alpha, tb)
        return -(2 * zeta * A + G5) / D

    h = (tb[1] - tb[0]) / N_GRID
    thetas = [tb[0] + k * h for k in range(N_GRID + 1)]
    for k in range(N_GRID):
        th, z = thetas[k], zetas[k]
        k1 = rate(th, z)
        k2 = rate(th + h / 2, z + h / 2 * k1)
        k3 = rate(th + h / 2, z + h / 2 * k2)
        k4 = rate(th + h, z + h * k3)
        opti.subject_to(zetas[k + 1] == z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4))

    cost, duration = 0, 0
    dts = []
    torques = []
    for k, (th, z) in enumerate(zip(thetas, zetas)):
        opti.subject_to(z >= 0.5 * 0.2**2)  # theta keeps progressing: w >= 0.2 rad/s
        phi, dphi, ddphi, D, A, G5 = zd(th, alpha, tb)
        w = ca.sqrt(2 * z)
        dw = -(2 * z * A + G5) / D  # dw/dt = d zeta / d theta
        q, dq = phi, dphi * w
        ddq = ddphi * w**2 + dphi * dw
        M = fns["mass_matrix"](q, params)
        tau = M @ ddq + fns["bias"](q, dq) + fns["friction"](dq, params)
        u = tau[:4]
        torques.append(u)
        opti.subject_to(opti.bounded(-TORQUE_BOUND, u, TORQUE_BOUND))
        force = fns["stance_force"](q, dq, ddq)
        opti.subject_to(force[1] >= MIN_NORMAL_FORCE)
        opti.subject_to(opti.bounded(-FRICTION_RATIO * force[1], force[0],
                                     FRICTION_RATIO * force[1]))
        s = k / N_GRID
        p_swing = fns["points"](q)[:, 5]
        if 0 < k < N_GRID:
            opti.subject_to(p_swing[1] >= MID_STEP_CLEARANCE * 4 * s * (1 - s))
        opti.subject_to(opti.bounded(0.0, q[2:4], 1.4))  # no knee hyperextension
        opti.subject_to(opti.bounded(-0.2, q[4], 0.4))  # torso within a sane lean
        if k < N_GRID:
            w_next = ca.sqrt(2 * zetas[k + 1])
            dt = 2 * h / (w + w_next)  # exact for w linear in theta
            dts.append(dt)
            duration += dt
    for k in range(N_GRID):
        cost += dts[k] * 0.5 * (ca.sumsqr(torques[k]) + ca.sumsqr(torques[k + 1]))
    opti.subject_to(opti.bounded(STEP_TIME_BOUNDS[0], duration, STEP_TIME_BOUNDS[1]))

    # End of step: the swing foot on the ground, step_length ahead, moving down.
    phi_f, dphi_f, _, _, _, _ = zd(tb[1], alpha, tb)
    q_minus, dq_minus = phi_f, dphi_f * ca.sqrt(2 * zetas[-1])
    p_sw, v_sw, _ = fns["swing_foot"](q_minus, dq_minus)
    opti.subject_to(p_sw[0] == step_length)
    opti.subject_to(p_sw[1] == 0)
    opti.subject_to(v_sw[1] <= -0.05)
    q_plus, dq_plus, impulse, dqe_plus = fns["impact"](q_minus, dq_minus, params)
    opti.subject_to(impulse[1] >= 5.0)
    opti.subject_to(opti.bounded(-FRICTION_RATIO * impulse[1], impulse[0],
                                 FRICTION_RATIO * impulse[1]))
    opti.subject_to(dqe_plus[6] >= 0.05)  # the old stance foot lifts off (base z velocity)
    # Hybrid invariance: the post-impact state is the start of the same orbit on Z.
    phi_0, dphi_0, _, _, _, _ = zd(tb[0], alpha, tb)
    opti.subject_to(q_plus == phi_0)
    opti.subject_to(dq_plus == dphi_0 * ca.sqrt(2 * zeta0))
    opti.subject_to(tb[1] - tb[0] >= 0.2)

    opti.minimize(cost / step_length)
    alpha0, tb0, zeta00 = _initial_guess()
    opti.set_initial(alpha, alpha0)
    opti.set_initial(tb, tb0)
    for z in zetas:
        opti.set_initial(z, zeta00)
    opti.solver("ipopt", {**IPOPT_OPTIONS, "ipopt.print_level": 5 if verbose else 0})
    start = time.perf_counter()
    sol = opti.solve()
    wall = time.perf_counter() - start
    stats = opti.stats()

    val = sol.value
    torque_profile = np.array([np.ravel(val(u)) for u in torques])
    T = float(val(duration))
    record = {
        "name": "nominal",
        "description": f"periodic HZD walking gait of RABBIT, {step_length} m step",
        "bezier_degree": st.BEZIER_DEGREE,
        "alpha": np.asarray(val(alpha)).tolist(),
        "theta_bounds": np.ravel(val(tb)).tolist(),
        "q_minus": np.ravel(val(q_minus)).tolist(),
        "dq_minus": np.ravel(val(dq_minus)).tolist(),
        "q_plus": np.ravel(val(q_plus)).tolist(),
        "dq_plus": np.ravel(val(dq_plus)).tolist(),
        "step_length": step_length,
        "period": T,
        "speed": step_length / T,
        "peak_torque": np.abs(torque_profile).max(axis=0).tolist(),
        "impulse": np.ravel(val(impulse)).tolist(),
        "made_by": {
            "command": "make gait (python -m codegen.gait_design)",
            "method": "zero-dynamics RK4 in theta, collocation constraints at grid points, "
                      "IPOPT (CasADi Opti), exact Hessian",
            "casadi_version": ca.__version__,
            "ipopt_status": stats["return_status"],
            "iterations": int(stats["iter_count"]),
            "cost_torque_sq_per_m": float(val(cost / step_length)),
            "n_grid": N_GRID,
            "torque_bound": TORQUE_BOUND,
            "mid_step_clearance": MID_STEP_CLEARANCE,
            "min_normal_force": MIN_NORMAL_FORCE,
            "ipopt_tol": IPOPT_OPTIONS["ipopt.tol"],
            "wall_time_s": round(wall, 2),
            "date": _dt.date.today().isoformat(),
        },
    }
    return record


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m codegen.gait_design", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT)
    parser.add_argument("--quiet", action="store_true")
    args = parser.parse_args(argv)
    print("gait: solving the HZD gait NLP with IPOPT ...", flush=True)
    record = design_gait(verbose=not args.quiet)
    if record["made_by"]["ipopt_status"] != "Solve_Succeeded":
        print(f"gait: error: IPOPT ended with {record['made_by']['ipopt_status']}",
              file=sys.stderr)
        return 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=2) + "\n")
    print(f"gait: period {record['period']:.3f} s, speed {record['speed']:.3f} m/s, peak torques "
          f"{np.round(record['peak_torque'], 1).tolist()} N m, "
          f"{record['made_by']['wall_time_s']} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
