"""Behaviour held bit for bit: the reference walks and campaign recorded at ea0d972, before the
restructure (tests/reference/record.py has the cases and how they were recorded)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rabbit_cbf.gaits.gait import Gait
from tests.reference import record as ref

RECORDED = json.loads(ref.RECORD.read_text())


@pytest.fixture(scope="module")
def gait() -> Gait:
    return Gait.load()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(ref.CASES))
def test_a_reference_walk_is_bit_identical(name, robot, gait):
    expected = RECORDED["walks"][name]
    got = ref.walk_record(*ref.run_case(name, robot, gait))
    assert (got["completed"], got["failure"]) == (expected["completed"], expected["failure"])
    for array in ref.IMPACT_ARRAYS:
        assert np.array_equal(np.asarray(got["impacts"][array]),
                              np.asarray(expected["impacts"][array])), array
    assert got["step_lengths"] == expected["step_lengths"]
    assert got["ticks"] == expected["ticks"]


@pytest.mark.slow
def test_the_reference_campaign_is_identical_apart_from_timing(tmp_path):
    assert ref.run_reference_campaign(tmp_path / "campaign") == RECORDED["campaign"]
