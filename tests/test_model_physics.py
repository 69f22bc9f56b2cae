"""Physical invariants of the stance-phase model: inertia, Lagrangian structure, energy."""

from __future__ import annotations

import numpy as np
import pytest

import rabbit_cbf as rc
from conftest import random_states
from rabbit_model import parameters as par
from rabbit_model import state as st
from tolerances import assert_close


def test_mass_matrix_symmetric_positive_definite(robot):
    qs, _, _ = random_states(seed=1, n=200)
    for q in qs:
        M = robot.mass_matrix(q)
        assert_close(M, M.T, rtol=0, atol=0, what="M - M^T")  # symmetric to the bit
        assert np.linalg.eigvalsh(M).min() > 0.05, "M(q) must be positive definite"


def test_rotor_inertia_changes_exactly_the_actuated_diagonal(robot):
    without = rc.Rabbit(rotor_inertia=False)
    qs, _, _ = random_states(seed=2, n=50)
    expected = np.zeros((5, 5))
    for j in st.ACTUATED:
        expected[j, j] = par.REFLECTED_ROTOR_INERTIA
    assert par.REFLECTED_ROTOR_INERTIA == pytest.approx(0.83, abs=1e-3)
    for q in qs:
        assert_close(robot.mass_matrix(q) - without.mass_matrix(q), expected, rtol=0,
                     atol=1e-12, what="M(rotor on) - M(rotor off)")


def test_input_matrix_is_actuated_selector(robot):
    B = robot.input_matrix()
    assert B.shape == (5, 4)
    assert_close(B, np.vstack([np.eye(4), np.zeros((1, 4))]), rtol=0, what="B")


def _mass_matrix_derivatives(robot, q, h):
    """dM/dq_k by central differences, (5, 5, 5) with the last axis k."""
    dM = np.zeros((5, 5, 5))
    for k in range(5):
        e = np.zeros(5)
        e[k] = h
        dM[:, :, k] = (robot.mass_matrix(q + e) - robot.mass_matrix(q - e)) / (2 * h)
    return dM


def test_bias_is_lagrangian(robot):
    """bias - G = dM/dt dq - 1/2 d(dq^T M dq)/dq, the right side by central differences of M.

    Tolerance 1e-6 relative: central differences with h = 1e-5 are accurate to ~1e-9 here.
    """
    qs, dqs, _ = random_states(seed=3, n=30)
    for q, dq in zip(qs, dqs):
        dM = _mass_matrix_derivatives(robot, q, h=1e-5)
        Mdot = dM @ dq
        grad_kinetic = np.array([dq @ dM[:, :, k] @ dq for k in range(5)])
        expected = Mdot @ dq - 0.5 * grad_kinetic
        actual = robot.bias(q, dq) - robot.gravity(q)
        assert_close(actual, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max(),
                     what="C(q,dq)dq")


def test_gravity_is_gradient_of_potential(robot):
    """G = dV/dq by central differences of the potential energy (tolerance 1e-7 N m)."""
    qs, _, _ = random_states(seed=4, n=20)
    h = 1e-6
    for q in qs:
        fd = np.array([(robot.energy(q + h * e, np.zeros(5))[1]
                        - robot.energy(q - h * e, np.zeros(5))[1]) / (2 * h)
                       for e in np.eye(5)])
        assert_close(robot.gravity(q), fd, rtol=0, atol=1e-7, what="G")


def test_stance_dynamics_solves_equation_of_motion(robot):
    qs, dqs, us = random_states(seed=5, n=20)
    for q, dq, u in zip(qs, dqs, us):
        ddq = robot.stance_dynamics(q, dq, u)
        residual = (robot.mass_matrix(q) @ ddq + robot.bias(q, dq) + robot.friction(dq)
                    - robot.input_matrix() @ u)
        assert_close(residual, np.zeros(5), rtol=0, atol=1e-9, what="M ddq + bias + F - B u")


def test_friction_matches_formula_and_dissipates(robot):
    _, dqs, _ = random_states(seed=6, n=20)
    fv = np.array([par.HIP_VISCOUS] * 2 + [par.KNEE_VISCOUS] * 2 + [0.0])
    fs = np.array([par.HIP_COULOMB] * 2 + [par.KNEE_COULOMB] * 2 + [0.0])
    for dq in dqs:
        expected = fv * dq + fs * (2 / np.pi) * np.arctan(par.FRICTION_SMOOTHING * dq)
        assert_close(robot.friction(dq), expected, rtol=1e-14, atol=1e-14, what="friction")
        assert robot.friction(dq) @ dq >= 0.0
    assert_close(rc.Rabbit(friction=False).friction(dqs[0]), np.zeros(5), rtol=0,
                 what="friction off")


def _rk4_energy(robot, q, dq, duration, dt):
    """Integrate the stance dynamics with u = 0 by classical RK4; total energy at each step."""
    u = np.zeros(4)
    x = np.concatenate([q, dq])

    def f(x):
        return np.concatenate([x[5:], robot.stance_dynamics(x[:5], x[5:], u)])

    energies = [sum(robot.energy(x[:5], x[5:]))]
    for _ in range(int(round(duration / dt))):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        energies.append(sum(robot.energy(x[:5], x[5:])))
    return np.array(energies)


INITIAL_STATES = [
    (np.array([-0.3, 0.3, 0.2, 0.4, 0.1]), np.array([0.5, -1.0, 0.3, 1.0, 0.8])),
    (np.array([0.2, -0.5, 0.6, 0.1, -0.1]), np.array([-1.0, 2.0, -0.5, 0.5, -0.4])),
]


@pytest.mark.parametrize("q0, dq0", INITIAL_STATES)
def test_energy_conserved_without_input_and_friction(q0, dq0):
    """Relative drift < 1e-8 over 0.5 s (RK4, dt = 2e-4 s; rotor inertia on, friction off)."""
    robot = rc.Rabbit(friction=False)
    energies = _rk4_energy(robot, q0, dq0, duration=0.5, dt=2e-4)
    drift = np.max(np.abs(energies - energies[0])) / abs(energies[0])
    assert drift < 1e-8, f"relative energy drift {drift:.2e} >= 1e-8"
    assert robot.energy(q0, dq0)[0] > 20.0, "the test needs a state that really moves"


@pytest.mark.parametrize("q0, dq0", INITIAL_STATES)
def test_energy_never_increases_with_friction(q0, dq0, robot):
    """With friction on (u = 0), E(t) is non-increasing up to the integrator's error (1e-9 J)."""
    energies = _rk4_energy(robot, q0, dq0, duration=0.5, dt=2e-4)
    assert np.all(np.diff(energies) <= 1e-9), f"energy rose by {np.diff(energies).max():.2e} J"
    assert energies[-1] < energies[0] - 1.0, "friction should dissipate a visible amount"
