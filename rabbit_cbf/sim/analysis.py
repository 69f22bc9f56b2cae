"""Stability analysis of a walking gait: the step-to-step (Poincare) return map.

The Poincare section is the guard (touchdown). P maps a pre-impact state x- = (q-, dq-) to the
next one: impact, relabel, one step of the closed loop until the next touchdown. The orbit is
exponentially stable iff the eigenvalues of dP/dx at its fixed point lie inside the unit circle.
"""

from __future__ import annotations

import numpy as np

from rabbit_cbf.sim.hybrid import HybridSimulator


def return_map(sim: HybridSimulator, controller, q_minus, dq_minus):
    """P(x-): the next pre-impact state (q, dq), each (5,); raises if the step fails."""
    post = sim.reset(q_minus, dq_minus, check=False)  # perturbed states leave the guard
    res = sim.run(controller, post.q, post.dq, 1)
    if not res.completed:
        raise RuntimeError(f"return map: the step failed ({res.failure})")
    return res.impact_q[0], res.impact_dq[0]


def fixed_point(sim: HybridSimulator, controller, q_minus, dq_minus, iterations: int = 30):
    """Iterate P from (q-, dq-); returns the last pre-impact state and the last change (inf-norm).

    Kept over `scipy.optimize.root` (measured, issue 22, io-pd nominal gait): 15 iterations
    take 1.0 s to a residual of 6e-7; root (hybr, xtol 1e-12) takes 63 return-map
    evaluations, 2.5 s, to 2e-12. The orbit is a contraction, so iterating is the cheaper
    answer at the accuracy the eigenvalue analysis needs; root is the one for 1e-12."""
    x = np.concatenate([q_minus, dq_minus])
    change = np.inf
    for _ in range(iterations):
        q, dq = return_map(sim, controller, x[:5], x[5:])
        x_next = np.concatenate([q, dq])
        change = float(np.abs(x_next - x).max())
        x = x_next
    return x[:5], x[5:], change


def return_map_jacobian(sim: HybridSimulator, controller, q_minus, dq_minus,
                        delta: float = 1e-5) -> np.ndarray:
    """dP/dx at x- by central differences of each of the 10 coordinates, (10, 10)."""
    x0 = np.concatenate([q_minus, dq_minus])
    J = np.zeros((10, 10))
    for i in range(10):
        e = np.zeros(10)
        e[i] = delta
        plus = np.concatenate(return_map(sim, controller, *np.split(x0 + e, 2)))
        minus = np.concatenate(return_map(sim, controller, *np.split(x0 - e, 2)))
        J[:, i] = (plus - minus) / (2 * delta)
    return J
