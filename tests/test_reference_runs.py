"""Behaviour held bit for bit by the reference walks and campaign (tests/reference/record.py
has the cases and how they were recorded), and held to 1e-9 at every impact across the change
that made the inertial parameters runtime inputs of the generated code."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from rabbit_cbf.gaits.gait import Gait
from tests.reference import record as ref

RECORDED = json.loads(ref.RECORD.read_text())
BEFORE = json.loads(ref.BEFORE_RUNTIME_PARAMS.read_text())


@pytest.fixture(scope="module")
def gait() -> Gait:
    return Gait.load()


@pytest.fixture(scope="module")
def walks(robot, gait) -> dict:
    """{case: walk_record} of every reference case, run once for both tests."""
    return {name: ref.walk_record(*ref.run_case(name, robot, gait)) for name in ref.CASES}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ref.CASES))
def test_a_reference_walk_is_bit_identical(name, walks):
    expected, got = RECORDED["walks"][name], walks[name]
    assert (got["completed"], got["failure"]) == (expected["completed"], expected["failure"])
    for array in ref.IMPACT_ARRAYS:
        assert np.array_equal(np.asarray(got["impacts"][array]),
                              np.asarray(expected["impacts"][array])), array
    assert got["step_lengths"] == expected["step_lengths"]
    assert got["ticks"] == expected["ticks"]


def _outcome(record: dict):
    """(completed, steps, the failure's kind and step) of a walk record."""
    failure = record["failure"]
    kind = None if failure is None else re.sub(r"[-+\d.]+", "#", failure.split("(step")[0])
    step = None if failure is None else re.search(r"\(step (\d+)", failure).group(1)
    return record["completed"], len(record["step_lengths"]), kind, step


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BEFORE["walks"]))
def test_a_walk_equals_the_walk_of_compiled_in_parameters(name, walks):
    """Today's walk against the same case at c6c8c33, whose C had the link masses, COMs and
    inertias compiled in: every impact within 1e-9 (`ref.EQUAL_TO`), or for `NEAR_CASES`
    within the measured bound, or the same outcome."""
    expected, got = BEFORE["walks"][name], walks[name]
    assert _outcome(got) == _outcome(expected)
    bound = ref.NEAR_CASES.get(name, ref.EQUAL_TO)
    if bound is None:
        return
    for array in ref.IMPACT_ARRAYS:
        difference = np.abs(np.asarray(got["impacts"][array])
                            - np.asarray(expected["impacts"][array])).max()
        assert difference <= bound, (array, difference)
    assert np.abs(np.subtract(got["step_lengths"], expected["step_lengths"])).max() <= bound


@pytest.mark.slow
def test_the_reference_campaign_is_identical_apart_from_timing(tmp_path):
    assert ref.run_reference_campaign(tmp_path / "campaign") == RECORDED["campaign"]
