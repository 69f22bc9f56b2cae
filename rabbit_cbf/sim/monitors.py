"""What ends a walk, judged with one meaning in both plants (`simulator.HybridSimulator`,
`mujoco_sim.MujocoSimulator`): every failure is a `Failure(kind, detail, step, t)`, made here,
written to summary.json as fields (`Failure.record`) beside its one-line message, and counted
by the campaign by `kind` (`REASONS`), not by parsing the message.

The thresholds are owned here: `MIN_HIP_HEIGHT`, `MIN_STEP_LENGTH`, `SWING_FOOT_PENETRATION`
(the hybrid plant's C tick checks the first two and the friction cone at every substep;
`simulator.stance_failure` turns its check values into a Failure).
"""

from __future__ import annotations

from dataclasses import dataclass

from rabbit_model import parameters as par

MIN_STEP_LENGTH = 0.10
"""m: a touchdown closer than this in front of the stance foot is a scuff, not a step."""
SWING_FOOT_PENETRATION = 1e-3
"""m: the swing foot this far below the ground without a touchdown is a scuff."""
MIN_HIP_HEIGHT = 0.45
"""m: the hip below this height (above the stance foot) is a fall."""

REASONS = {
    "interrupted": "interrupted",
    "non-finite": "non-finite state",
    "bad-torque": "controller returned a non-finite or mis-shaped torque",
    "fall": "fall",
    "scuff": "scuff",
    "lift-off": "stance foot lifts off",
    "slip": "stance foot slips",
    "invalid-impact": "invalid impact",
    "invalid-state": "invalid state",
    "missed-foothold": "missed foothold",
    "timeout": "theta not progressing",
}
"""Every failure kind and its reason as campaign.json counts it (`failures_by_reason`): the
message's head, so the one-line message reads as before."""


@dataclass(frozen=True)
class Failure:
    """Why a walk ended. kind: one of `REASONS`. detail: what was measured (the message after
    the reason). step, t: where (the step it belongs to, from 0; s), filled in by `at`.

    `message` is summary.json's `failure` line: "<reason>: <detail> (step k, t = ... s)"."""

    kind: str
    detail: str = ""
    step: int | None = None
    t: float | None = None

    def __post_init__(self):
        if self.kind not in REASONS:
            raise ValueError(f"unknown failure kind {self.kind!r}; one of {list(REASONS)}")

    @property
    def reason(self) -> str:
        return REASONS[self.kind]

    def at(self, step: int, t: float) -> Failure:
        return Failure(self.kind, self.detail, int(step), float(t))

    @property
    def message(self) -> str:
        if self.kind == "interrupted":  # "interrupted at step k, t = ... s (SIGINT)"
            return f"interrupted {self.detail}"
        head = f"{self.reason}: {self.detail}" if self.detail else self.reason
        if self.kind == "bad-torque":
            head = f"{self.reason} {self.detail}"
        if self.step is None:
            return head
        return f"{head} (step {self.step}, t = {self.t:.4f} s)"

    def __str__(self) -> str:
        return self.message

    def record(self) -> dict:
        """summary.json's `failure_record`: {kind, reason, step, t, detail}."""
        return {"kind": self.kind, "reason": self.reason, "step": self.step, "t": self.t,
                "detail": self.detail}


def interrupted(step: int, t: float, why: str) -> Failure:
    """A stop asked for from outside (Ctrl-C, SIGTERM) at the start of a tick."""
    return Failure("interrupted", f"at step {step}, t = {t:.3f} s ({why})")


def non_finite() -> Failure:
    return Failure("non-finite")


def bad_torque(u) -> Failure:
    return Failure("bad-torque", repr(u))


def hip_too_low(hip_z: float) -> Failure:
    return Failure("fall", f"hip height {hip_z:.3f} m < {MIN_HIP_HEIGHT} m")


def below_ground(point: str, z: float) -> Failure:
    """A point of the robot other than the feet (`state.POINT_NAMES`) below the ground."""
    return Failure("fall", f"{point} below the ground (z = {z:.3f} m)")


def short_touchdown(x_sw: float) -> Failure:
    return Failure("scuff", f"swing foot touched the ground at x = {x_sw:.3f} m, less than "
                            f"{MIN_STEP_LENGTH} m in front of the stance foot")


def swing_foot_below_ground(depth: float) -> Failure:
    return Failure("scuff", f"swing foot {depth * 1000:.1f} mm below the ground without a "
                            f"touchdown (it crossed the ground moving up, or started below it)")


def invalid_impact(detail: str) -> Failure:
    """The impact map's answer is not a walking impact (hybrid plant: a normal impulse <= 0,
    an impulse outside the friction cone, a trailing foot that does not lift off)."""
    return Failure("invalid-impact", detail)


def lift_off(normal_force: float) -> Failure:
    return Failure("lift-off", f"normal force {normal_force:.1f} N")


def slip_ratio(ratio: float) -> Failure:
    """The stance reaction outside the friction cone (the hybrid plant: its rigid contact
    cannot slide, so leaving the cone is the slip)."""
    return Failure("slip", f"|tangential/normal| = {ratio:.2f} > {par.GROUND_FRICTION}")


def slip_distance(distance: float, limit: float) -> Failure:
    """The stance foot slid along the ground (MuJoCo: its compliant contact slides, so the
    slip is measured as the distance slid)."""
    return Failure("slip", f"it slid {distance:+.3f} m along the ground (more than {limit} m)")


def missed_foothold(step: int, x_sw: float, limits) -> Failure:
    return Failure("missed-foothold",
                   f"step {step} landed {x_sw:.4f} m ahead of the stance foot, outside its "
                   f"foothold [{limits[0]:.4f}, {limits[1]:.4f}] m")


def timeout(step: int, duration: float, limit: float) -> Failure:
    return Failure("timeout", f"step {step} lasted {duration:.2f} s > {limit} s")


def landed(step: int, x_sw: float, limits) -> Failure | None:
    """The judgement of a touchdown, the same in both plants: a scuff if the swing foot came
    down closer than `MIN_STEP_LENGTH` in front of the stance foot, a missed foothold if
    outside (l_min, l_max) (Nones: no foothold), else None."""
    if x_sw < MIN_STEP_LENGTH:
        return short_touchdown(x_sw)
    if limits[0] is not None and not limits[0] <= x_sw <= limits[1]:
        return missed_foothold(step, x_sw, limits)
    return None
