"""The simulator's hot path in one generated call per control tick (`sim_tick`).

A 1 ms tick of the hybrid simulator (`rabbit_cbf.sim.hybrid`) checks the tick's start state
and integrates the stance dynamics over `TICK_SUBSTEPS` RK4 substeps with the torque held.
Done from Python that is about 16 calls into the generated library per tick (0.7 us of ctypes
each, more than the C they run); `sim_tick` does the same work in one call:

    inputs:  q (5,), dq (5,), u (4,), h (substep length, s), model_params, limits (3,) =
             (lowest hip height m, deepest swing-foot penetration m, ground friction
             coefficient), the simulator's own thresholds (`rabbit_cbf.sim.hybrid` owns them)
    check    (7,): `stance_check` of the start state with u
    status   (3,): (1 if `check` passes every test of `simulator.stance_failure` else 0,
             the substep 1..N whose end first finds the swing foot at or below the ground
             moving down after being above it (0: none; the height before substep 1 is the
             start state's), 1 if u is finite else 0)
    q_sub, dq_sub (5, N): the state at the end of each substep
    guard    (2N,): the swing foot's height at the end of each substep (m), then its vertical
             velocity there (m/s): what the touchdown guard tests
    end_sum  (1,): the sum of the last substep's q and dq: finite iff every entry is

`stance_check` (q, dq, u, model_params) -> check (7,) is the validity data of one state: the
heights of the stance knee, the hip, the torso top, the swing knee and the swing foot
(`CHECK_POINTS`, m above the stance foot) and the stance foot's reaction (F_t, F_n) (N) under u.

Both call the model's own `rk4_step`, `swing_foot`, `points`, `stance_dynamics` and
`stance_force` (MX calls of the SX functions), so every number equals, bit for bit, what
the per-substep Python path computes with those functions; a test compares the two paths
over a walk. Not a model input: adding or changing it does not invalidate the gait libraries.
"""

from __future__ import annotations

import casadi as ca

from rabbit_model import state as st

TICK_SUBSTEPS = 4
"""RK4 substeps of one `sim_tick` call: `SimConfig`'s default. A simulator configured with
another count integrates substep by substep instead (the same arithmetic, slower)."""
CHECK_POINTS = ("stance_knee", "hip", "torso_top", "swing_knee", "swing_foot")
"""The points whose heights `check` returns, in this order (`state.POINT_NAMES`)."""


def simulation_functions(model: dict[str, ca.Function]) -> list[ca.Function]:
    """[`stance_check`, `sim_tick`] built from the model functions by name (`codegen.model.model_functions`)."""
    rk4, swing, points = model["rk4_step"], model["swing_foot"], model["points"]
    ddq_fn, force_fn = model["stance_dynamics"], model["stance_force"]
    q = ca.MX.sym("q", st.N_Q)
    dq = ca.MX.sym("dq", st.N_Q)
    u = ca.MX.sym("u", st.N_U)
    h = ca.MX.sym("h")
    model_params = ca.MX.sym("model_params", len(st.MODEL_PARAM_NAMES))
    limits = ca.MX.sym("limits", 3)
    min_hip, penetration, friction = limits[0], limits[1], limits[2]

    pts = points(q)
    heights = [pts[1, st.POINT_NAMES.index(name)] for name in CHECK_POINTS]
    force = force_fn(q, dq, ddq_fn(q, dq, u, model_params), model_params)
    stance_check = ca.Function("stance_check", [q, dq, u, model_params],
                               [ca.vertcat(*heights, force[0], force[1])],
                               ["q", "dq", "u", "model_params"], ["check"])
    check = stance_check(q, dq, u, model_params)
    knee, hip, head, swing_knee, foot, f_t, f_n = (check[i] for i in range(7))
    valid = ca.logic_and(hip >= min_hip, ca.logic_and(knee >= 0, head >= 0))
    valid = ca.logic_and(valid, ca.logic_and(swing_knee >= 0, foot >= -penetration))
    valid = ca.logic_and(valid, ca.logic_and(f_n > 0, ca.fabs(f_t) <= friction * f_n))
    u_finite = ca.fabs(ca.sum1(u)) < ca.inf  # false for NaN and for +-inf

    z_start = swing(q, dq)[0][1]
    q_k, dq_k = q, dq
    q_sub, dq_sub, heights, speeds = [], [], [], []
    for _ in range(TICK_SUBSTEPS):
        q_k, dq_k = rk4(q_k, dq_k, u, h, model_params)
        p_sw, v_sw, _ = swing(q_k, dq_k)
        q_sub.append(q_k)
        dq_sub.append(dq_k)
        heights.append(p_sw[1])
        speeds.append(v_sw[1])
    end_sum = ca.sum1(q_k) + ca.sum1(dq_k)
    crossing = 0
    before = [z_start, *heights[:-1]]
    for i in reversed(range(TICK_SUBSTEPS)):  # the first substep that crosses wins
        crosses = ca.logic_and(before[i] > 0, ca.logic_and(heights[i] <= 0, speeds[i] < 0))
        crossing = ca.if_else(crosses, i + 1, crossing)
    status = ca.vertcat(ca.if_else(valid, 1, 0), crossing, ca.if_else(u_finite, 1, 0))
    return [stance_check, ca.Function(
        "sim_tick", [q, dq, u, h, model_params, limits],
        [check, status, ca.horzcat(*q_sub), ca.horzcat(*dq_sub),
         ca.vertcat(*heights, *speeds), end_sum],
        ["q", "dq", "u", "h", "model_params", "limits"],
        ["check", "status", "q_sub", "dq_sub", "guard", "end_sum"])]
