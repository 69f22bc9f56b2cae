"""Rapidly exponentially stabilising CLF (RES-CLF) of the transverse outputs (paper eq. 11-16).

With the pre-control of eq. 5, eta = (y, dy) (8,) obeys the double integrator eta' = F eta + G mu
(eq. 8-10). Following Ames et al. (2014), P solves the continuous algebraic Riccati equation

    F^T P + P F - P G G^T P + Q = 0,            Q = q_weight * I (8, 8)

and the CLF is  V_eps(eta) = eta^T P_eps eta,  P_eps = I_eps P I_eps,  I_eps = diag(I/eps, I).
Then c1 |eta|^2 <= V_eps <= (c2/eps^2) |eta|^2, and a control exists with

    dV_eps/dt <= -(c3/eps) V_eps,               c3 = lambda_min(Q) / lambda_max(P),

so the default decay rate is lambda = c3/eps; a smaller epsilon (s) means faster convergence
of the outputs, at the price of larger torques. The QP enforces dV/dt + lambda V <= d1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_continuous_are

from rabbit_model import state as st


def transverse_dynamics() -> tuple[np.ndarray, np.ndarray]:
    """F (8, 8), G (8, 4) of paper eq. 10 (the same as `codegen.qp.transverse_dynamics`)."""
    n = st.N_U
    F = np.zeros((2 * n, 2 * n))
    F[:n, n:] = np.eye(n)
    G = np.zeros((2 * n, n))
    G[n:, :] = np.eye(n)
    return F, G


@dataclass(frozen=True)
class ResClf:
    """The RES-CLF V = eta^T P_eps eta and its decay rate.

    epsilon: s, the time scale of the output convergence (> 0). The default 0.05 s gives
        lambda = 7.3 1/s; with 0.1 s (lambda = 3.7 1/s) the min-norm QP corrects the output
        errors each impact leaves too slowly, and a perturbed walk settles on a different,
        shorter-stepping orbit (step 0.395 m instead of 0.450 m, measured).
    q_weight: state weight of the Riccati equation, Q = q_weight * I (> 0).
    clf_rate: lambda, 1/s; None gives the guaranteed-feasible c3/epsilon (module docstring).
    """

    epsilon: float = 0.05
    q_weight: float = 1.0
    clf_rate: float | None = None
    P: np.ndarray = field(init=False, repr=False)
    P_eps: np.ndarray = field(init=False, repr=False)
    rate: float = field(init=False)

    def __post_init__(self):
        if not (np.isfinite(self.epsilon) and self.epsilon > 0):
            raise ValueError(f"epsilon must be a finite number > 0 s, got {self.epsilon}")
        if not (np.isfinite(self.q_weight) and self.q_weight > 0):
            raise ValueError(f"q_weight must be a finite number > 0, got {self.q_weight}")
        if self.clf_rate is not None and not (np.isfinite(self.clf_rate) and self.clf_rate > 0):
            raise ValueError(f"clf_rate must be a finite number > 0 1/s (or None for the "
                             f"default c3/epsilon), got {self.clf_rate}")
        F, G = transverse_dynamics()
        Q = self.q_weight * np.eye(st.ETA_DIM)
        P = solve_continuous_are(F, G, Q, np.eye(st.N_U))
        P = 0.5 * (P + P.T)
        scale = np.concatenate([np.full(st.N_U, 1 / self.epsilon), np.ones(st.N_U)])
        P_eps = scale[:, None] * P * scale[None, :]
        c3 = self.q_weight / np.linalg.eigvalsh(P).max()
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "P_eps", P_eps)
        object.__setattr__(self, "rate",
                           c3 / self.epsilon if self.clf_rate is None else float(self.clf_rate))

    @property
    def feedback_gain(self) -> np.ndarray:
        """K_eps (4, 8): mu = -K_eps eta = -(1/eps^2) K1 y - (1/eps) K2 dy, with [K1 K2] = G^T P
        the Riccati (LQR) gain. It is the LQR loop slowed down by the time scale eps (poles of
        the Riccati loop divided by eps), the same output rate the CLF asks for; the QP
        controllers use its saturated torque as their documented fallback."""
        _, G = transverse_dynamics()
        K = G.T @ self.P
        n = st.N_U
        return np.hstack([K[:, :n] / self.epsilon**2, K[:, n:] / self.epsilon])

    def value(self, eta: np.ndarray) -> float:
        """V_eps(eta) for eta (8,)."""
        eta = np.asarray(eta, dtype=float)
        return float(eta @ self.P_eps @ eta)
