"""Timing of the generated functions as called from Python (`rabbit-cbf bench-model`).

Two numbers per function, each the median (and p99) over `n_calls` calls after a warm-up:

- `hot_us`: `CompiledFunction.call()` on preloaded input buffers: the ctypes call into the
  generated C and nothing else, i.e. what a control tick pays.
- `api_us`: the `Rabbit` method (or the bound function with input copies where `Rabbit` has no
  method): boundary validation + copy-in + C call + copy-out, what an interactive user pays.
"""

from __future__ import annotations

import time

import numpy as np

from rabbit_model import parameters as par
from rabbit_cbf.control.barriers import BarrierParams
from rabbit_cbf.control.clf import ResClf
from rabbit_cbf.model.robot import Rabbit
from rabbit_cbf.timing import percentiles_us

API_CALLS = {
    "mass_matrix": lambda r, q, dq, u: r.mass_matrix(q),
    "bias": lambda r, q, dq, u: r.bias(q, dq),
    "gravity": lambda r, q, dq, u: r.gravity(q),
    "friction": lambda r, q, dq, u: r.friction(dq),
    "input_matrix": lambda r, q, dq, u: r.input_matrix(),
    "stance_dynamics": lambda r, q, dq, u: r.stance_dynamics(q, dq, u),
    "energy": lambda r, q, dq, u: r.energy(q, dq),
    "points": lambda r, q, dq, u: r.points(q),
    "swing_foot": lambda r, q, dq, u: r.swing_foot(q, dq),
    "impact": lambda r, q, dq, u: r.impact(q, dq, check=False),  # random states
    "relabel": lambda r, q, dq, u: r.relabel(q, dq),
}


def _foothold_barrier(l_min: float, l_max: float) -> np.ndarray:
    params = BarrierParams()
    params.set_foothold(l_min, l_max)
    return params.vector


def _time(fn, n_calls: int) -> np.ndarray:
    for _ in range(min(1000, n_calls)):
        fn()
    samples = np.empty(n_calls)
    clock = time.perf_counter
    for i in range(n_calls):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    return samples


def time_model_functions(robot: Rabbit | None = None, n_calls: int = 10_000,
                         seed: int = 0) -> dict:
    """{function name: {"n_instructions", "hot_us": {...}, "api_us": {...} or None}}."""
    robot = robot or Rabbit()
    rng = np.random.default_rng(seed)
    q, dq, u = rng.uniform(-1, 1, 5), rng.uniform(-3, 3, 5), rng.uniform(-100, 100, 4)
    from rabbit_cbf.gaits.gait import Gait

    gait = Gait.load()
    by_name = {"q": q, "q_minus": q, "dq": dq, "dq_minus": dq, "u": u,
               "model_params": robot.model_params, "ddq": rng.uniform(-10, 10, 5),
               "h": np.array([2.5e-4]), "alpha": gait.alpha.ravel(order="F"),
               "theta_bounds": gait.theta_bounds,
               "P_eps": ResClf().P_eps.ravel(order="F"),
               "qp_params": np.array([ResClf().rate, -1.0, par.TORQUE_LIMIT]),
               "barrier_params": _foothold_barrier(0.30, 0.34)}
    results = {}
    for spec in robot.lib.manifest["functions"]:
        name = spec["name"]
        fn = robot.lib.functions[name]
        for buf, input_name in zip(fn.inputs, fn.input_names):
            # QP-answer inputs (x, A_data, b, ...) have function-specific sizes: random data.
            buf[:] = by_name[input_name] if input_name in by_name else rng.uniform(-1, 1, buf.size)
        api = API_CALLS.get(name)
        if api is None:
            args = [buf.copy() for buf in fn.inputs]
            api_fn = lambda fn=fn, args=args: fn(*args)  # noqa: E731
        else:
            api_fn = lambda api=api: api(robot, q, dq, u)  # noqa: E731
        results[name] = {
            "n_instructions": spec["n_instructions"],
            "hot_us": percentiles_us(_time(fn.call, n_calls)),
            "api_us": percentiles_us(_time(api_fn, n_calls)),
        }
    return results
