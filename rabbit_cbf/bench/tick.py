"""The control-tick benchmark (`rabbit-cbf bench`, `make bench`): bench.json of docs/formats.md.

1. A real walk: the clf-qp controller walks `BENCH_START` (the gait's periodic state with the
   torso tilted 0.05 rad forward and every velocity 10% high, so the first steps exercise the
   CLF row and the torque rows) until at least `n_ticks` control ticks have been simulated.
   The controller times itself during the walk (`in_walk_tick_us`).
2. Fast path: a new clf-qp controller is called on every recorded state of that walk, in order,
   timing each tick's parts: generated-code evaluation (one C call), the solver data update,
   the Clarabel solve (with the answer check), and the whole tick (state in, torque out).
3. Naive baseline, on the same states in the same run: the CasADi `virtual_constraints`
   Function evaluated from Python, the QP assembled with numpy and scipy.sparse, and a new
   Clarabel solver built and solved every tick. Its torques are compared with the fast path's.

Both paths run back to back on the same states, so their ratio compares like with like; the
in-walk figure shows what the simulator's work between ticks costs the fast path (caches).

4. The clf-cbf-qp tick, for the record (`clf_cbf_qp` in bench.json): a walk over regular
   footholds, timed the same way (`bench_barrier_tick`).
"""

from __future__ import annotations

import math
import os
import platform
import time

import numpy as np

from rabbit_model import state as st
from rabbit_cbf.control import ClfQp
from rabbit_cbf.control.clf import transverse_dynamics
from rabbit_cbf.control.estimators import Estimation
from rabbit_cbf.control.qp import clarabel_backend
from rabbit_cbf.gaits.gait import Gait
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.sim.hybrid import HybridSimulator
from rabbit_cbf.timing import percentiles_us
from rabbit_cbf.runs.summary import ticks_at_limit

MIN_TICKS = 10_000
"""docs/formats.md: the benchmark covers at least this many ticks of a real walk."""
TORSO_TILT, VELOCITY_SCALE = 0.05, 1.10
"""The benchmark walk's start: the gait's post-impact state, torso +0.05 rad, velocities +10%."""
TARGETS = {"tick_median_us": 40.0, "tick_p99_us": 150.0, "ratio_min": 5.0}
"""The speed goals of issue 4 (the README reports them), reported (never asserted by a timed test)."""


def bench_start(gait: Gait) -> tuple[np.ndarray, np.ndarray]:
    q0, dq0 = gait.q_plus.copy(), gait.dq_plus * VELOCITY_SCALE
    q0[st.TORSO] += TORSO_TILT
    return q0, dq0


class NaiveClfQp:
    """The CLF-QP of `ClfQp`, written the obvious way (the benchmark's baseline).

    Per tick: the symbolic CasADi Function `virtual_constraints` is evaluated from Python, the
    CLF terms and the rows of paper eq. 19-20 are built with numpy, A becomes a
    scipy.sparse CSC matrix, and a new Clarabel solver (default settings) is built and solved.
    """

    def __init__(self, robot: Rabbit, gait: Gait, reference: ClfQp):
        try:
            from codegen import modules
        except ImportError as exc:  # casadi lives in the [codegen] extra
            raise RuntimeError(
                f"the naive baseline needs CasADi ({exc}); install the codegen extra: "
                "pip install -e '.[codegen]' (make setup does)") from None
        control = {f.name(): f for f in modules()["rabbit_control"]}
        self.vc = control["virtual_constraints"]
        self.fixed = {"alpha": gait.alpha, "theta_bounds": gait.theta_bounds,
                      "model_params": robot.model_params}
        self.P_eps = reference.clf.P_eps
        # Constant matrices are built once, as anyone would: the baseline is naive about the
        # per-tick work only (what the issue lists), not deliberately slow.
        F, self.G = transverse_dynamics()
        self.Lf_matrix = F.T @ self.P_eps + self.P_eps @ F
        self.rate = reference.clf.rate
        self.slack_coefficient = -1.0 if reference.relaxed else 0.0
        self.u_max = reference.torque_limit
        self.H = reference.qp.H
        self.n_rows = 1 + 2 * st.N_U
        self.eval_s: list[float] = []
        self.build_s: list[float] = []
        self.solve_s: list[float] = []
        self.tick_s: list[float] = []
        self.failures = 0

    def __call__(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        clock = time.perf_counter
        t0 = clock()
        out = self.vc(q=q, dq=dq, **self.fixed)
        y, dy = np.array(out["y"]).ravel(), np.array(out["dy"]).ravel()
        LgLf_y = np.array(out["LgLf_y"])
        u_star = np.array(out["u_star"]).ravel()
        t1 = clock()
        eta = np.concatenate([y, dy])
        n = st.N_U
        V = eta @ self.P_eps @ eta
        LfV = eta @ self.Lf_matrix @ eta
        LgV = 2 * eta @ self.P_eps @ self.G
        L_inv = np.linalg.inv(LgLf_y)
        A = np.zeros((self.n_rows, st.N_QP_VARIABLES))
        A[0, :n], A[0, n] = LgV, self.slack_coefficient
        A[1:1 + n, :n], A[1 + n:, :n] = L_inv, -L_inv
        b = np.concatenate([[-LfV - self.rate * V], self.u_max - u_star, u_star + self.u_max])
        solver = clarabel_backend.naive_solver(self.H, A, b)
        t2 = clock()
        solution = solver.solve()
        t3 = clock()
        if clarabel_backend.is_solved(solution):
            u = np.clip(u_star + L_inv @ np.array(solution.x)[:n], -self.u_max, self.u_max)
        else:
            self.failures += 1
            u = np.full(n, np.nan)
        t4 = clock()
        self.eval_s.append(t1 - t0)
        self.build_s.append(t2 - t1)
        self.solve_s.append(t3 - t2)
        self.tick_s.append(t4 - t0)
        return u


def bench_barrier_tick(n_ticks: int, robot: Rabbit, gait: Gait, progress=print,
                       estimation: Estimation | None = None) -> dict:
    """The clf-cbf-qp tick (17 rows: CLF, 5 barriers, 3 contact, 8 torque) on a real walk over
    regularly spaced 4 cm footholds (0.45 m, the gait's own step), timed in the walk and
    replayed on its recorded states like the fast path above (no naive baseline)."""
    from rabbit_cbf.control import ClfCbfQp
    from rabbit_cbf.terrain import Footholds, Scenario

    n_steps = _steps_for(n_ticks, gait, HybridSimulator(robot).config.control_dt)
    footholds = Footholds.from_centres(0.45 * np.arange(1, n_steps + 1), 0.04)
    progress(f"bench: walking clf-cbf-qp over {n_steps} regular footholds ...")
    walker = ClfCbfQp(robot, gait, Scenario("footholds", footholds), estimation=estimation)
    walk = HybridSimulator(robot).run(walker, gait.q_plus, gait.dq_plus, n_steps,
                                      footholds=footholds.limits)
    if not walk.completed:
        raise RuntimeError(f"the clf-cbf-qp benchmark walk failed: {walk.failure}")
    n = walker.report()["ticks"]
    progress(f"bench: clf-cbf-qp fast path on the {n} recorded states ...")
    fast = ClfCbfQp(robot, gait, Scenario("footholds", footholds), estimation=estimation)
    _replay(fast, walk, n)
    report = fast.report()
    return {"n_ticks": n, "rows": fast.n_rows, "steps": len(walk.steps),
            "all_steps_on_their_footholds": all(s.in_range for s in walk.steps),
            "tick_us": percentiles_us(fast.log.tick_s), "eval_us": percentiles_us(fast.log.eval_s),
            "update_us": percentiles_us(fast.log.update_s), "solve_us": percentiles_us(fast.log.solve_s),
            "in_walk_tick_us": walker.report()["tick_us"], "failures": report["failures"]}


BACKEND_TERRAIN_SEED = 0
"""The backends' clf-cbf-qp walk: the library over random footholds of this seed."""


def bench_backends(n_ticks: int, robot: Rabbit, gait: Gait, baseline_median_us: float,
                   progress=print) -> dict:
    """bench.json's `backends`: for every QP backend, the clf-qp tick (the benchmark walk from
    `bench_start`) and the clf-cbf-qp tick (a library walk over random footholds, seed
    `BACKEND_TERRAIN_SEED`), each timed by the controller inside a real walk of at least
    `n_ticks` ticks: tick_us (median, p99, max), n_ticks, the solver's iterations per tick,
    the walk's real-time factor, and the naive baseline's median over the tick median."""
    from rabbit_cbf.control.qp import BACKENDS
    from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec
    from rabbit_cbf.runs.walk import Walk

    out = {}
    dt = HybridSimulator(robot).config.control_dt
    q0, dq0 = bench_start(gait)
    for backend in BACKENDS:
        progress(f"bench: {backend} backend: clf-qp walk ...")
        walker = ClfQp(robot, gait, qp_backend=backend)
        start = time.perf_counter()
        walk = HybridSimulator(robot).run(walker, q0, dq0, _steps_for(n_ticks, gait, dt))
        wall = time.perf_counter() - start
        report = walker.report()
        clf_qp = {"tick_us": report["tick_us"], "n_ticks": report["ticks"],
                  "iterations": report["iterations"], "failures": report["failures"],
                  "completed": walk.completed,
                  "real_time_factor": float(walk.t[-1] - walk.t[0]) / wall,
                  "ratio_baseline_over_tick": baseline_median_us / report["tick_us"]["median"]}
        steps = _steps_for(n_ticks, gait, dt)
        progress(f"bench: {backend} backend: clf-cbf-qp library walk, {steps} steps ...")
        spec = WalkSpec(TerrainSpec("footholds", seed=BACKEND_TERRAIN_SEED),
                        ControllerSpec("clf-cbf-qp", qp_backend=backend), steps=steps)
        summary = Walk(spec, robot, gait).run(figures=False).summary
        qp = summary["qp"]
        clf_cbf_qp = {"tick_us": qp["tick_us"], "n_ticks": qp["ticks"],
                      "iterations": qp["iterations"], "failures": qp["failures"],
                      "completed": summary["completed"],
                      "real_time_factor": summary["real_time_factor"],
                      "ratio_baseline_over_tick": baseline_median_us / qp["tick_us"]["median"]}
        out[backend] = {"clf_qp": clf_qp, "clf_cbf_qp": clf_cbf_qp}
    return out


def _steps_for(n_ticks: int, gait: Gait, control_dt: float) -> int:
    return math.ceil(1.25 * n_ticks * control_dt / gait.period) + 1


def _replay(controller, walk, n: int) -> np.ndarray:
    """The torques (n, 4) of `controller` called on the first n recorded states of `walk`,
    in order, each step begun where it began in the walk (`begin_step`: the barriers'
    geometry, the estimator's restart)."""
    step_of_tick = walk.step_of_tick(walk.t[:n])
    torques = np.empty((n, st.N_U))
    for k in range(n):
        if k == 0 or step_of_tick[k] != step_of_tick[k - 1]:
            controller.begin_step(int(step_of_tick[k]), float(walk.stance_x[k]), walk.q[k],
                                  walk.dq[k])
        torques[k] = controller(walk.q[k], walk.dq[k])
    return torques


def bench_control_tick(n_ticks: int = MIN_TICKS, robot: Rabbit | None = None,
                       gait: Gait | None = None, progress=print,
                       qp_backend: str = "clarabel", estimator: str = "none") -> dict:
    """Run the benchmark (module docstring) and return the bench.json record. qp_backend:
    the QP solver of the top-level fast path (`backends` always times every backend).
    estimator: the fast path's and the clf-cbf-qp tick's (`control.estimators.ESTIMATORS`);
    the naive baseline has none."""
    estimation = Estimation(estimator)
    if n_ticks < 1:
        raise ValueError(f"n_ticks must be >= 1, got {n_ticks}")
    robot = robot or Rabbit()
    gait = gait or Gait.load()
    sim = HybridSimulator(robot)
    q0, dq0 = bench_start(gait)

    walker = ClfQp(robot, gait, qp_backend=qp_backend, estimation=estimation)
    n_steps = _steps_for(n_ticks, gait, sim.config.control_dt)
    progress(f"bench: walking clf-qp for up to {n_steps} steps (>= {n_ticks} ticks) ...")
    walk = sim.run(walker, q0, dq0, n_steps)
    if not walk.completed:
        raise RuntimeError(f"the benchmark walk failed: {walk.failure}")
    n = walker.report()["ticks"]
    if n < n_ticks:
        raise RuntimeError(f"the benchmark walk gave {n} ticks < {n_ticks}")
    states = list(zip(walk.q[:n], walk.dq[:n]))

    progress(f"bench: fast path on the {n} recorded states ...")
    fast = ClfQp(robot, gait, qp_backend=qp_backend, estimation=estimation)
    u_fast = _replay(fast, walk, n)
    progress(f"bench: naive baseline on the same {n} states ...")
    naive = NaiveClfQp(robot, gait, fast)
    u_naive = np.array([naive(q, dq) for q, dq in states])

    report = fast.report()
    tick = percentiles_us(fast.log.tick_s)
    baseline = percentiles_us(naive.tick_s)
    outcome = report["outcomes"]
    result = {
        "n_ticks": n,
        "qp_backend": qp_backend,
        "estimator": estimator,
        "walk": {"controller": fast.name, "steps": len(walk.steps),
                 "start": f"gait post-impact state, torso +{TORSO_TILT} rad, velocities "
                          f"x{VELOCITY_SCALE}",
                 "max_abs_torque": float(np.abs(walk.u).max()),
                 "ticks_at_torque_limit": ticks_at_limit(walk.u)},
        "unit": "microseconds per tick",
        "tick_us": tick,
        "eval_us": percentiles_us(fast.log.eval_s),
        "update_us": percentiles_us(fast.log.update_s),
        "solve_us": percentiles_us(fast.log.solve_s),
        "in_walk_tick_us": walker.report()["tick_us"],
        "baseline_tick_us": baseline,
        "baseline_eval_us": percentiles_us(naive.eval_s),
        "baseline_build_us": percentiles_us(naive.build_s),
        "baseline_solve_us": percentiles_us(naive.solve_s),
        "ratio_baseline_over_tick": baseline["median"] / tick["median"],
        "max_torque_difference_fast_vs_baseline": float(np.nanmax(np.abs(u_fast - u_naive))),
        "fast_outcomes": outcome,
        "fast_fresh_solves": report["fresh_solves"],
        "baseline_failures": naive.failures,
        "clf_cbf_qp": bench_barrier_tick(n_ticks, robot, gait, progress, estimation),
        "backends": bench_backends(n_ticks, robot, gait, baseline["median"], progress),
        "targets": TARGETS,
        "targets_met": {
            "tick_median_us": tick["median"] <= TARGETS["tick_median_us"],
            "tick_p99_us": tick["p99"] <= TARGETS["tick_p99_us"],
            "ratio_min": baseline["median"] / tick["median"] >= TARGETS["ratio_min"]},
        "machine": {"platform": platform.platform(), "processor": platform.machine(),
                    "cpus": os.cpu_count(), "python": platform.python_version(),
                    "clarabel": clarabel_backend.VERSION, "numpy": np.__version__},
    }
    return result
