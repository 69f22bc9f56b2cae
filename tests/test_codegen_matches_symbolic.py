"""Compiled C equals CasADi's own symbolic evaluation (relative 1e-12, 100 seeded states)."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from codegen import all_functions
from conftest import random_states
from rabbit_model import parameters as par
from rabbit_model import state as st
from tolerances import max_rel_error

RTOL = 1e-12
N_STATES = 100

FULL_PARAMS = np.array(par.model_params())


def _inputs_for(f: ca.Function, q, dq, u, params, rng):
    by_name = {"q": q, "q_minus": q, "dq": dq, "dq_minus": dq, "u": u, "model_params": params,
               "ddq": rng.uniform(-20, 20, 5), "h": rng.uniform(1e-4, 1e-3),
               "alpha": rng.uniform(-1, 1, (4, 6)), "theta_bounds": np.array([-0.3, 0.3]),
               "P_eps": _random_spd(rng, 8),
               "qp_params": np.array([rng.uniform(1, 10), rng.choice([-1.0, 0.0]), 150.0]),
               "barrier_params": _random_barrier_params(rng)}
    # The answer functions' inputs (x, A_data, b, u_star, LgLf_inv, u_max) are QP data of
    # function-specific sizes: random values of the declared shape (u_max positive).
    return [by_name[f.name_in(i)] if f.name_in(i) in by_name
            else rng.uniform(0.5 if f.name_in(i) == "u_max" else -2.0, 2.0, f.size_in(i))
            for i in range(f.n_in())]


def _random_barrier_params(rng):
    """Walking-like barrier parameters, each barrier switched on or off at random."""
    p = dict(zip(st.BARRIER_PARAM_NAMES, rng.uniform(0.5, 5.0, len(st.BARRIER_PARAM_NAMES))))
    p.update(l_min=rng.uniform(0.2, 0.4), l_max=rng.uniform(0.45, 0.65),
             ceiling_height=rng.uniform(0.9, 1.5), obstacle_x=rng.uniform(-0.3, 0.3),
             obstacle_z=rng.uniform(1.2, 1.6), obstacle_radius=rng.uniform(0.05, 0.5))
    for flag in ("foothold_on", "ceiling_on", "obstacle_on", "contact_on", "clearance_on"):
        p[flag] = float(rng.choice([0.0, 1.0]))
    return np.array([p[name] for name in st.BARRIER_PARAM_NAMES])


def _random_spd(rng, n):
    root = rng.uniform(-1, 1, (n, n))
    return root @ root.T + n * np.eye(n)


@pytest.mark.slow
@pytest.mark.parametrize("function", all_functions(), ids=lambda f: f.name())
def test_compiled_equals_symbolic(function, lib):
    compiled = lib.functions[function.name()]
    qs, dqs, us = random_states(seed=7, n=N_STATES)
    rng = np.random.default_rng(8)
    worst = 0.0
    for q, dq, u in zip(qs, dqs, us):
        params = np.array(FULL_PARAMS)
        params[:5] *= rng.choice([0.0, 1.0], size=5)  # rotor / friction on and off
        params[6:] *= rng.uniform(0.7, 1.4, params.size - 6)  # another robot's links
        args = _inputs_for(function, q, dq, u, params, rng)
        expected = [np.asarray(e) for e in function.call([ca.DM(a) for a in args])]
        actual = compiled(*args)
        actual = [actual] if function.n_out() == 1 else list(actual)
        for a, e in zip(actual, expected):
            worst = max(worst, max_rel_error(np.asarray(a).reshape(e.shape), e))
    assert worst <= RTOL, f"{function.name()}: worst relative error {worst:.2e} > {RTOL}"


def test_manifest_describes_every_function(lib):
    manifest = lib.manifest
    assert manifest["casadi_version"] == ca.__version__
    assert manifest["compiler_flags"] and len(manifest["codegen_inputs_hash"]) == 64
    specs = {f["name"]: f for f in manifest["functions"]}
    assert set(specs) == {f.name() for f in all_functions()}
    for f in all_functions():
        spec = specs[f.name()]
        assert [tuple(i["shape"]) for i in spec["inputs"]] == [f.size_in(i) for i in
                                                                 range(f.n_in())]
        assert [tuple(o["shape"]) for o in spec["outputs"]] == [f.size_out(i) for i in
                                                                  range(f.n_out())]
        assert spec["n_instructions"] == f.n_instructions() > 0
