"""Shared fixtures: the compiled model (built by `make codegen`), seeded random states."""

from __future__ import annotations

import signal

import numpy as np
import pytest

import rabbit_cbf as rc
from rabbit_cbf.model import generated


def pytest_configure(config):
    """The tests interrupt walks with SIGINT, as Ctrl-C does, and check what is written. A
    suite started as a background job of a script (`cmd &` without job control) inherits
    SIGINT ignored, and so would every walk it starts (in this process or a child): the
    interrupt tests would fail for the launcher's reason. Python's own handler is restored
    (in each xdist worker too: each runs this)."""
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


@pytest.fixture(scope="session")
def robot() -> rc.Rabbit:
    """The full model: rotor inertia and friction on."""
    return rc.Rabbit()


@pytest.fixture(scope="session")
def lib() -> generated.GeneratedLibrary:
    return generated.load()


def random_states(seed: int, n: int):
    """n seeded random (q, dq, u) triples spanning walking-like ranges.

    q: (n, 5) rad, each in [-1.2, 1.2]; dq: (n, 5) rad/s in [-6, 6]; u: (n, 4) N m in +-150.
    """
    rng = np.random.default_rng(seed)
    return (rng.uniform(-1.2, 1.2, (n, 5)), rng.uniform(-6.0, 6.0, (n, 5)),
            rng.uniform(-150.0, 150.0, (n, 4)))


def walking_pre_impact_state(step_length: float = 0.45, knee: float = 0.25,
                             torso: float = 0.05, pitch_rate: float = 1.2,
                             swing_hip_rate: float = 0.0):
    """A typical end-of-step state on the guard, built in closed form (no gait needed).

    Both knees flexed by `knee` rad, so each hip-foot distance is 2*0.4*cos(knee/2); the hip sits
    midway between the feet, the swing foot on the ground `step_length` m ahead. The velocity is
    a forward pitch of the whole robot about the stance foot at `pitch_rate` rad/s (the hip moves
    forward, the swing foot straight down), plus `swing_hip_rate` rad/s on q2.
    Returns (q, dq), each (5,).
    """
    leg = 2 * 0.4 * np.cos(knee / 2)
    half = step_length / 2
    line = np.arcsin(half / leg)  # leg line angle from the vertical
    stance_femur = line - knee / 2
    swing_femur = -line - knee / 2
    q = np.array([stance_femur - torso, swing_femur - torso, knee, knee, torso])
    dq = np.array([0.0, swing_hip_rate, 0.0, 0.0, pitch_rate])
    return q, dq



@pytest.fixture
def full_disk(monkeypatch):
    """A callable that, once called, makes every `Path.write_text` write half its data and
    raise ENOSPC (a full disk, a kill mid-write), through the test's own `monkeypatch`
    (its `undo()` ends it)."""
    from pathlib import Path

    real_write_text = Path.write_text

    def half_then_fail(self, data, *args, **kwargs):
        real_write_text(self, data[: len(data) // 2], *args, **kwargs)
        raise OSError(28, "No space left on device")

    return lambda: monkeypatch.setattr(Path, "write_text", half_then_fail)


LONG_WALK_FIXTURES = {"compared", "walk50", "clf_walk50", "regular_walk", "campaign"}
"""Module fixtures that walk or campaign for seconds before their first test: every test that
uses one is `slow` (`make test-quick` leaves them out, so it never builds them)."""


def pytest_collection_modifyitems(config, items):
    for item in items:
        if LONG_WALK_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.slow)
