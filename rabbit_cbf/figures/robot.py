"""Figures of the robot itself: the stick figure (`draw_robot`), the angle-convention
figure, stick figures of a walk over its terrain (footholds, ceiling, obstacle), the gait's
nominal orbit and the paper's Fig. 5 panels. Uses matplotlib's Agg backend (no screen
needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rabbit_model import state as st  # noqa: E402


SAMPLE_Q = np.array([0.2, -0.8, 0.25, 1.0, 0.12])
"""A mid-stride pose where every angle is clearly non-zero, used for the convention figure."""


STANCE_COLOR, SWING_COLOR, TORSO_COLOR = "tab:blue", "tab:red", "black"


def set_margins(fig, left: float = 0.8, right: float = 0.2, top: float = 0.4,
                bottom: float = 0.55, **spacing) -> None:
    """Fixed figure margins, inches (room for the tick labels, axis labels and title), and
    `spacing` (hspace, wspace) between subplots: `tight_layout` measured every text of the
    figure first, about a third of a walk figure's drawing time."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - right / width, top=1 - top / height,
                        bottom=bottom / height, **spacing)


def _direction(angle: float) -> np.ndarray:
    """Unit vector at `angle` from the upward vertical, forward pitch positive, (2,)."""
    return np.array([np.sin(angle), np.cos(angle)])


def _angle_arc(ax, center, start, end, radius, label, color, label_offset=(0.0, 0.0)):
    """Arc from direction `start` to `end` (angles from the upward vertical, forward pitch
    positive) with an arrowhead at `end`: the arrow points the way the angle is measured."""
    t = np.linspace(start, end, 40)
    arc = center[:, None] + radius * np.vstack([np.sin(t), np.cos(t)])
    ax.plot(arc[0], arc[1], color=color, lw=1.2)
    ax.annotate("", xy=arc[:, -1], xytext=arc[:, -4],
                arrowprops=dict(arrowstyle="->", color=color, lw=1.2))
    mid = center + (radius + 0.06) * _direction(0.5 * (start + end)) + np.asarray(label_offset)
    ax.text(mid[0], mid[1], label, color=color, fontsize=9, ha="center", va="center")


def _reference(ax, origin, angle, length=0.22):
    """Dashed reference line from `origin` along `angle` (from the upward vertical)."""
    end = origin + length * _direction(angle)
    ax.plot([origin[0], end[0]], [origin[1], end[1]], ls="--", color="0.5", lw=0.9)


ROBOT_CHAINS = ((("stance_foot", "stance_knee", "hip"), STANCE_COLOR),
                (("hip", "swing_knee", "swing_foot"), SWING_COLOR),
                (("hip", "torso_top"), TORSO_COLOR))
"""The stick figure's polylines (named points of `Rabbit.points`) and their colours."""


def draw_robot(ax, points: dict, *, alpha: float = 1.0, lw: float = 2.5) -> None:
    """Stick figure from `Rabbit.points` output: stance leg blue, swing leg red, torso black."""
    draw_robots(ax, [points], alpha=alpha, lw=lw)


def draw_robots(ax, poses: list[dict], *, alpha: float = 1.0, lw: float = 2.5) -> None:
    """Many stick figures (each a `Rabbit.points` dict, world coordinates) at once: one
    collection per colour and one marker line for every joint (one Line2D per limb cost
    seconds for a walk's hundreds of figures). Updates the axes' data limits."""
    from matplotlib.collections import LineCollection

    if not poses:
        return
    for names, color in ROBOT_CHAINS:
        segments = [np.array([pose[n] for n in names]) for pose in poses]
        ax.add_collection(LineCollection(segments, colors=color, linewidths=lw, alpha=alpha,
                                         capstyle="round", joinstyle="round"))
    joints = np.concatenate([np.array(list(pose.values())) for pose in poses])
    ax.plot(joints[:, 0], joints[:, 1], "o", color="0.2", ms=3, alpha=alpha)


def plot_angle_convention(robot, path: Path | str, q=SAMPLE_Q) -> Path:
    """Draw the robot at q with each angle q1..q5 and each named point labelled; save a PNG.

    This figure documents the convention of `rabbit_model.state` (forward pitch positive, zero
    when standing straight); the positions come from `robot.points(q)`, its ground truth.
    """
    q = np.asarray(q, dtype=float)
    pts = robot.points(q)
    a_torso = q[st.TORSO]
    a_femur = {leg: a_torso + q[hip] for leg, hip in (("stance", 0), ("swing", 1))}
    fig, ax = plt.subplots(figsize=(6.4, 7.2))
    ax.axhline(0.0, color="saddlebrown", lw=1.5)
    draw_robot(ax, pts)
    hip = pts["hip"]
    # q5: upward vertical -> torso.  q1, q2: torso's downward extension -> femur.
    _reference(ax, hip, 0.0, 0.35)
    _angle_arc(ax, hip, 0.0, a_torso, 0.30, f"q5 = {q[4]:+.2f}", TORSO_COLOR, (0.22, 0.0))
    _reference(ax, hip, a_torso + np.pi, 0.30)
    _angle_arc(ax, hip, a_torso + np.pi, a_femur["stance"] + np.pi, 0.16,
               f"q1 = {q[0]:+.2f}", STANCE_COLOR, (-0.2, 0.05))
    _angle_arc(ax, hip, a_torso + np.pi, a_femur["swing"] + np.pi, 0.24,
               f"q2 = {q[1]:+.2f}", SWING_COLOR, (0.0, -0.06))
    # q3, q4: femur's extension through the knee -> tibia.
    for knee, leg, qi, color, offset in (("stance_knee", "stance", 2, STANCE_COLOR, (0.2, 0.0)),
                                         ("swing_knee", "swing", 3, SWING_COLOR, (0.2, 0.05))):
        _reference(ax, pts[knee], a_femur[leg] + np.pi, 0.2)
        _angle_arc(ax, pts[knee], a_femur[leg] + np.pi, a_femur[leg] + q[qi] + np.pi, 0.13,
                   f"q{qi + 1} = {q[qi]:+.2f}", color, offset)
    for name, p in pts.items():
        ax.annotate(name, p, xytext=(8, -10), textcoords="offset points", fontsize=8,
                    color="0.25")
    ax.annotate("", xy=(-0.25, -0.09), xytext=(-0.55, -0.09),
                arrowprops=dict(arrowstyle="->", color="0.3"))
    ax.text(-0.55, -0.07, "walking direction (+x)", fontsize=8, color="0.3")
    ax.set_title("RABBIT angle convention (rad): forward pitch positive,\n"
                 "all zero standing straight; arrows point in the positive sense", fontsize=10)
    ax.text(-0.6, 1.5, "q1, q2: femur rel. torso (hip flexion < 0)\n"
                       "q3, q4: knee (flexion > 0)\nq5: torso from vertical (lean fwd > 0)",
            fontsize=8, va="top")
    ax.set_aspect("equal")
    ax.set_xlim(-0.65, 0.75)
    ax.set_ylim(-0.15, 1.6)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def nominal_orbit(robot, gait, n: int = 200):
    """(q5, dq5) along the gait's periodic orbit, by simulating one io-pd step from its
    fixed point (so the cycle is the one the closed loop actually follows)."""
    from rabbit_cbf.control import IoPd
    from rabbit_cbf.sim.hybrid import HybridSimulator

    res = HybridSimulator(robot).run(IoPd(robot, gait), gait.q_plus, gait.dq_plus, 1)
    return res.q[:, st.TORSO], res.dq[:, st.TORSO]


def _draw_footholds(ax, footholds, depth: float = 0.08) -> None:
    """Footholds [(x_start, x_end)] as black pillars below the ground line (paper Fig. 7),
    one collection (a patch each cost a tenth of a second a panel)."""
    ax.broken_barh([(x0, x1 - x0) for x0, x1 in footholds], (-depth, depth), color="k",
                   zorder=3)


def foothold_intervals(scenario) -> list | None:
    """The scenario's footholds as [(x_start, x_end)], the starting foothold first; None
    without footholds (or without a scenario)."""
    footholds = scenario.footholds if scenario is not None else None
    return [footholds.start.tolist()] + footholds.intervals.tolist() if footholds else None


def draw_ground(ax, footholds=None) -> None:
    """The ground line: dotted with the footholds [(x_start, x_end)] as pillars below it, or
    solid brown without footholds."""
    if footholds:
        ax.axhline(0.0, color="0.8", lw=0.8, ls=":")
        _draw_footholds(ax, footholds)
    else:
        ax.axhline(0.0, color="saddlebrown", lw=1.2)


def _draw_head_constraints(ax, robot, result, ceiling=None, obstacle=None) -> None:
    """The ceiling (a yellow slab over the x-span the head covers in the ceiling steps) and
    the obstacle (a yellow disc resting on its lowest point), as in the paper's Fig. 5."""
    if ceiling is not None:
        under = np.isin(result.step_of_tick(), ceiling.steps)
        if under.any():
            head_x = np.array([robot.points(q)["torso_top"][0] for q in result.q[under]])
            head_x += result.stance_x[under]
            ax.add_patch(plt.Rectangle((head_x.min() - 0.05, ceiling.height),
                                       head_x.max() - head_x.min() + 0.1, 0.12,
                                       color="gold", alpha=0.8, zorder=0))
    if obstacle is not None:
        ax.add_patch(plt.Circle(obstacle.center, obstacle.radius, color="gold", alpha=0.8,
                                zorder=0))


def world_poses(robot, result, ticks) -> list[dict]:
    """The robot's named points (`Rabbit.points`) at each tick index in `ticks`, in world
    coordinates (the stance foot at its `stance_x`), m."""
    return [{name: p + np.array([result.stance_x[k], 0.0])
             for name, p in robot.points(result.q[k]).items()} for k in ticks]


def ticks_every(t: np.ndarray, every: float, t0: float, t1: float) -> list[int]:
    """Indices of the first tick at or after t0, t0 + every, ... up to t1 (s)."""
    ticks, next_t = [], t0
    for k in np.flatnonzero((t >= t0) & (t <= t1)):
        if t[k] >= next_t:
            ticks.append(int(k))
            next_t += every
    return ticks


def plot_stick_walk(robot, result, path, every: float = 0.08, scenario=None, t_range=None,
                    title=None, show_head_constraints: bool = False) -> Path:
    """Stick figures every `every` s along the walk (or within t_range (t0, t1) s), in world
    coordinates; the scenario's (`rabbit_cbf.terrain.Scenario`) footholds are drawn as
    pillars and, with show_head_constraints, its ceiling and obstacle in yellow."""
    footholds = foothold_intervals(scenario)
    fig, ax = plt.subplots(figsize=(12, 3.6))
    draw_ground(ax, footholds)
    if show_head_constraints and scenario is not None:
        _draw_head_constraints(ax, robot, result, scenario.ceiling, scenario.obstacle)
    t0, t1 = t_range if t_range is not None else (result.t[0], result.t[-1])
    draw_robots(ax, world_poses(robot, result, ticks_every(result.t, every, t0, t1)),
                alpha=0.55, lw=1.4)
    ax.autoscale_view()
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(title or "RABBIT walking (stance leg blue, swing leg red)")
    if footholds or t_range is not None:
        in_view = (result.t >= t0) & (result.t <= t1)
        xs = result.stance_x[in_view]
        ax.set_xlim(xs.min() - 0.7, xs.max() + 1.0)
    set_margins(fig)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


STEPS_PER_PANEL = 5
"""Steps in each panel of the walk's stick figure (`plot_stick_steps`)."""
MAX_PANELS = 6
"""Panels of the walk's stick figure at most: a longer walk shows its last
MAX_PANELS * STEPS_PER_PANEL steps (where it ended)."""
POSES_PER_STEP = 4
"""Stick figures per step: at its start and at a quarter, half and three quarters of it."""


def step_ticks(result) -> dict[int, np.ndarray]:
    """{step index (from 0, as summary.json): the indices of its ticks} for every step of
    `result` with a tick (the last may be unfinished: the walk ended in it)."""
    step = result.step_of_tick()
    return {int(k): np.flatnonzero(step == k) for k in np.unique(step)}


def plot_stick_steps(robot, result, path, scenario=None) -> Path:
    """The walk as stick figures, `POSES_PER_STEP` a step, in panels of `STEPS_PER_PANEL`
    steps at one scale (two columns; at most `MAX_PANELS`, the last steps of a longer
    walk), over the scenario's footholds; under each landing its step's index."""
    ticks = step_ticks(result)
    steps = sorted(ticks)
    first = steps[0] + max(0, -(-len(steps) // STEPS_PER_PANEL) - MAX_PANELS) * STEPS_PER_PANEL
    groups = [steps[i:i + STEPS_PER_PANEL]
              for i in range(steps.index(first), len(steps), STEPS_PER_PANEL)]
    landed = {s.index: s for s in result.steps}
    panels = []
    for group in groups:
        chosen = []
        for k in group:
            picks = ticks[k][(np.arange(POSES_PER_STEP) * len(ticks[k])) // POSES_PER_STEP]
            chosen += sorted(set(picks.tolist()))
        last = ticks[group[-1]][-1]  # the group's last pose: its end
        poses = world_poses(robot, result, chosen + [int(last)])
        xs = np.array([p[0] for pose in poses for p in pose.values()])
        panels.append((group, poses, xs.min(), xs.max()))
    width = max(x1 - x0 for _, _, x0, x1 in panels) + 0.3  # m, every panel's
    columns = 1 if len(panels) == 1 else 2
    rows = -(-len(panels) // columns)
    panel_in = 12.0 / columns
    fig, axes = plt.subplots(rows, columns, squeeze=False,
                             figsize=(12, rows * (panel_in * 1.85 / width + 0.45) + 0.5))
    footholds = foothold_intervals(scenario)
    for ax, (group, poses, x0, _) in zip(axes.flat, panels):
        draw_ground(ax, footholds)
        draw_robots(ax, poses, alpha=0.7, lw=1.4)
        for k in group:
            if k in landed:  # the stance foot of step k + 1: where step k landed
                s = landed[k]
                x = result.stance_x[ticks[k][0]] + s.step_length
                ax.text(x, -0.13, str(k), ha="center", va="top", fontsize=7,
                        color="tab:green" if s.in_range in (True, None) else "tab:red")
        ax.set_xlim(x0 - 0.15, x0 - 0.15 + width)
        ax.set_ylim(-0.25, 1.6)
        ax.set_aspect("equal")
        ax.set_title(f"steps {group[0]}-{group[-1]}" if len(group) > 1 else
                     f"step {group[0]}", fontsize=9)
        ax.tick_params(labelsize=7)
    for ax in axes.flat[len(panels):]:
        ax.set_visible(False)
    shown = sum(len(group) for group, *_ in panels)
    fig.suptitle(f"RABBIT walking: {POSES_PER_STEP} figures a step (stance leg blue, swing leg "
                 f"red); under each landing its step"
                 + (" (red: off its foothold)" if footholds else "")
                 + ("" if shown == len(steps) else f"; the last {shown} of {len(steps)} steps"),
                 fontsize=10)
    fig.supxlabel("x (m)", fontsize=9)
    fig.supylabel("z (m)", fontsize=9)
    set_margins(fig, left=0.75, right=0.15, top=0.65, bottom=0.6, hspace=0.3, wspace=0.12)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _head_track(robot, result, t0: float, t1: float) -> np.ndarray:
    """(n, 2) world head (torso top) positions, m, over the ticks with t0 <= t <= t1."""
    keep = (result.t >= t0) & (result.t <= t1)
    head = np.array([robot.points(q)["torso_top"] for q in result.q[keep]])
    return head + np.column_stack([result.stance_x[keep], np.zeros(keep.sum())])


def step_window(result, steps) -> tuple[float, float]:
    """(t0, t1) s: from the start of the first step in `steps` to the end of the last (step k
    runs from impact k - 1, or t = 0, to impact k)."""
    k0, k1 = min(steps), max(steps)
    t0 = float(result.impact_t[k0 - 1]) if k0 >= 1 and len(result.impact_t) >= k0 else 0.0
    t1 = float(result.impact_t[k1]) if len(result.impact_t) > k1 else float(result.t[-1])
    return t0, t1


def plot_fig5(robot, panels, path, every: float = 0.07) -> Path:
    """The paper's Fig. 5: per panel, stick figures of 3 steps walking under the ceiling or
    past the obstacle (yellow), the head's path (blue) and, dashed, the head's path of a
    baseline walk without barriers or crouched gaits (red), with the smallest clearance.

    panels: [{"result", "scenario" (`walk.Scenario`), "steps" (step indices shown),
    "title", "baseline" (a WalkResult or None), "clearance_m"}].
    """
    fig, axes = plt.subplots(1, len(panels), figsize=(6.5 * len(panels), 4.2), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        result, scenario = panel["result"], panel["scenario"]
        t0, t1 = step_window(result, panel["steps"])
        ax.axhline(0.0, color="saddlebrown", lw=1.2)
        _draw_head_constraints(ax, robot, result, scenario.ceiling, scenario.obstacle)
        draw_robots(ax, world_poses(robot, result, ticks_every(result.t, every, t0, t1)),
                    alpha=0.45, lw=1.2)
        head = _head_track(robot, result, t0, t1)
        ax.plot(head[:, 0], head[:, 1], color="tab:blue", lw=1.8,
                label=f"head, clearance {100 * panel['clearance_m']:+.1f} cm")
        if panel.get("baseline") is not None:
            base = panel["baseline"]
            b0, b1 = step_window(base, panel["steps"])
            track = _head_track(robot, base, b0, b1)
            ax.plot(track[:, 0], track[:, 1], color="tab:red", lw=1.2, ls="--",
                    label=panel.get("baseline_label", "baseline head"))
        ax.set_aspect("equal")
        ax.set_xlim(head[:, 0].min() - 0.6, head[:, 0].max() + 0.5)
        ax.set_ylim(-0.05, 1.75)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("z (m)")
        ax.set_title(panel["title"], fontsize=10)
        ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
