"""Figures. Uses matplotlib's Agg backend (no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402

from rabbit_model import state as st  # noqa: E402

SAMPLE_Q = np.array([0.2, -0.8, 0.25, 1.0, 0.12])
"""A mid-stride pose where every angle is clearly non-zero, used for the convention figure."""

STANCE_COLOR, SWING_COLOR, TORSO_COLOR = "tab:blue", "tab:red", "black"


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


def draw_robot(ax, points: dict, *, alpha: float = 1.0, lw: float = 2.5) -> None:
    """Stick figure from `Rabbit.points` output: stance leg blue, swing leg red, torso black."""
    chains = [(("stance_foot", "stance_knee", "hip"), STANCE_COLOR),
              (("hip", "swing_knee", "swing_foot"), SWING_COLOR),
              (("hip", "torso_top"), TORSO_COLOR)]
    for names, color in chains:
        xy = np.array([points[n] for n in names])
        ax.plot(xy[:, 0], xy[:, 1], color=color, lw=lw, alpha=alpha, solid_capstyle="round")
    xy = np.array(list(points.values()))
    ax.plot(xy[:, 0], xy[:, 1], "o", color="0.2", ms=3, alpha=alpha)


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
    """Footholds [(x_start, x_end)] as black pillars below the ground line (paper Fig. 7)."""
    for x0, x1 in footholds:
        ax.add_patch(plt.Rectangle((x0, -depth), x1 - x0, depth, color="k", zorder=3))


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


def plot_stick_walk(robot, result, path, every: float = 0.08, footholds=None,
                    t_range=None, title=None, ceiling=None, obstacle=None) -> Path:
    """Stick figures every `every` s along the walk (or within t_range (t0, t1) s), in world
    coordinates; footholds [(x_start, x_end)] are drawn as pillars."""
    fig, ax = plt.subplots(figsize=(12, 3.6))
    if footholds:
        ax.axhline(0.0, color="0.8", lw=0.8, ls=":")
        _draw_footholds(ax, footholds)
    else:
        ax.axhline(0.0, color="saddlebrown", lw=1.2)
    _draw_head_constraints(ax, robot, result, ceiling, obstacle)
    t0, t1 = t_range if t_range is not None else (result.t[0], result.t[-1])
    next_t = t0
    for t, q, x in zip(result.t, result.q, result.stance_x):
        if t > t1:
            break
        if t >= next_t:
            pts = {k: v + np.array([x, 0.0]) for k, v in robot.points(q).items()}
            draw_robot(ax, pts, alpha=0.55, lw=1.4)
            next_t += every
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(title or "RABBIT walking (stance leg blue, swing leg red)")
    if footholds or t_range is not None:
        in_view = (result.t >= t0) & (result.t <= t1)
        xs = result.stance_x[in_view]
        ax.set_xlim(xs.min() - 0.7, xs.max() + 1.0)
    fig.tight_layout()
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
        next_t = t0
        for t, q, x in zip(result.t, result.q, result.stance_x):
            if t0 <= t <= t1 and t >= next_t:
                pts = {k: v + np.array([x, 0.0]) for k, v in robot.points(q).items()}
                draw_robot(ax, pts, alpha=0.45, lw=1.2)
                next_t += every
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


def plot_joints_and_torques(result, path, u_max: float) -> Path:
    fig, (ax_q, ax_u) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for i, name in enumerate(st.Q_NAMES):
        ax_q.plot(result.t, result.q[:, i], lw=1, label=name)
    for t in result.impact_t:
        ax_q.axvline(t, color="0.85", lw=0.6, zorder=0)
    ax_q.set_ylabel("angle (rad)")
    ax_q.legend(fontsize=7, ncol=5, loc="upper right")
    for i, name in enumerate(st.U_NAMES):
        ax_u.plot(result.t, result.u[:, i], lw=0.8, label=name)
    for lim in (-u_max, u_max):
        ax_u.axhline(lim, color="k", ls="--", lw=0.8)
    ax_u.set_ylabel("torque (N m)")
    ax_u.set_xlabel("t (s)")
    ax_u.legend(fontsize=7, ncol=4, loc="upper right")
    ax_q.set_title("joint angles and torques (dashed: torque limits; grey: impacts)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_phase_portrait(result, path, orbit=None) -> Path:
    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(result.q[:, st.TORSO], result.dq[:, st.TORSO], lw=0.8, label="walk")
    if orbit is not None:
        ax.plot(*orbit, color="red", lw=2.5, alpha=0.7, label="nominal limit cycle")
    ax.set_xlabel("torso angle q5 (rad)")
    ax.set_ylabel("torso velocity dq5 (rad/s)")
    ax.set_title("phase portrait of the torso")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_simulator_comparison(runs: dict, path, orbit=None) -> Path:
    """Torso phase portraits and step lengths of the same walks in two simulators.
    runs: {(controller, simulator): WalkResult} for the controllers and simulators compared."""
    controllers = sorted({c for c, _ in runs})
    fig, axes = plt.subplots(2, len(controllers), figsize=(6 * len(controllers), 8.5),
                             squeeze=False)
    for col, controller in enumerate(controllers):
        ax, ax_len = axes[0, col], axes[1, col]
        for (c, simulator), result in sorted(runs.items()):
            if c != controller:
                continue
            style = {"hybrid": dict(lw=0.9), "mujoco": dict(lw=0.9, ls="--")}[simulator]
            ax.plot(result.q[:, st.TORSO], result.dq[:, st.TORSO], label=simulator, **style)
            lengths = [s.step_length for s in result.steps]
            ax_len.plot(range(1, len(lengths) + 1), lengths, "o-", ms=3, label=simulator)
        if orbit is not None:
            ax.plot(*orbit, color="red", lw=2.5, alpha=0.5, label="nominal limit cycle")
        ax.set_xlabel("torso angle q5 (rad)")
        ax.set_ylabel("torso velocity dq5 (rad/s)")
        ax.set_title(f"{controller}: torso phase portrait")
        ax.legend()
        ax_len.set_xlabel("step")
        ax_len.set_ylabel("step length (m)")
        ax_len.set_title(f"{controller}: step lengths")
        ax_len.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_library(library, path) -> Path:
    """The gait library on its grid: the planned outgoing speed factor c_out and the peak
    torque of each transition T(L_prev, c_in, L_next) at the middle c_in, and the periodic
    gaits' durations; crosses mark solves that did not converge."""
    path = Path(path)
    grid = library.step_grid
    j = library.speed_grid.shape[1] // 2
    entries = {(round(e["L_prev"], 3), round(e["L_next"], 3)): e
               for e in library.record["transitions"]
               if any(abs(e["c_in"] - library.speed_grid[i, j]) < 1e-9
                      for i in range(len(grid)) if abs(grid[i] - e["L_prev"]) < 1e-9)}
    c_out = np.full((len(grid), len(grid)), np.nan)
    torque = np.full_like(c_out, np.nan)
    for (a, b), e in entries.items():
        i, m = int(np.argmin(np.abs(grid - a))), int(np.argmin(np.abs(grid - b)))
        if e["converged"]:
            c_out[i, m], torque[i, m] = e["c_out"], max(e["peak_torque"])
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    extent = [grid[0] - 0.025, grid[-1] + 0.025, grid[0] - 0.025, grid[-1] + 0.025]
    for ax, data, label, cmap in ((axes[0], c_out, "c_out (outgoing speed factor)", "coolwarm"),
                                  (axes[1], torque, "peak |u| (N m)", "viridis")):
        im = ax.imshow(data, origin="lower", extent=extent, cmap=cmap, aspect="equal")
        fig.colorbar(im, ax=ax, label=label)
        bad = np.argwhere(np.isnan(data))
        ax.plot(grid[bad[:, 1]], grid[bad[:, 0]], "kx") if bad.size else None
        ax.set_xlabel("L_next (m)")
        ax.set_ylabel("L_prev (m)")
        ax.set_title(f"{label}, middle c_in")
    periods = [p["period"] for p in library.periodic]
    axes[2].plot(grid, periods, "o-", label="duration (s)")
    axes[2].plot(grid, [p["speed"] for p in library.periodic], "s-", label="speed (m/s)")
    axes[2].set_xlabel("step length L (m)")
    axes[2].set_title("periodic gaits P(L)")
    axes[2].legend()
    axes[2].grid(alpha=0.3)
    fig.suptitle(f"gait library: {library.record['made_by']['converged']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_step_lengths(runs, path, title=None) -> Path:
    """Paper Fig. 6: per run, each step's length (dot) against its [l_min, l_max] (bar).

    runs: [(label, steps, tried)] with steps the summary.json step records (dicts) of one
    walk and tried the number of steps it was asked for (a run can end early). A dot is green
    inside its range and red outside.
    """
    fig, axes = plt.subplots(len(runs), 1, figsize=(10, 2.4 * len(runs) + 0.6), sharex=True,
                             squeeze=False)
    # Every run on the same scale, wide enough for its footholds and its landings (the
    # paper's terrain gives the paper's 0.15-0.70 m; wider terrains widen it).
    values = [x for _, steps, _ in runs for s in steps if s["l_min"] is not None
              for x in (s["l_min"], s["l_max"], s["step_length"])]
    y_range = (min([0.15] + [x - 0.02 for x in values]),
               max([0.70] + [x + 0.02 for x in values]))
    for ax, (label, steps, tried) in zip(axes[:, 0], runs):
        with_range = [s for s in steps if s["l_min"] is not None]
        k = np.array([s["index"] + 1 for s in with_range])
        lo = np.array([s["l_min"] for s in with_range])
        hi = np.array([s["l_max"] for s in with_range])
        length = np.array([s["step_length"] for s in with_range])
        inside = (length >= lo) & (length <= hi)
        ax.bar(k, hi - lo, bottom=lo, width=0.6, color="0.75", label="[l_min, l_max]")
        ax.plot(k[inside], length[inside], "o", color="tab:green", ms=4, label="step length")
        if (~inside).any():
            ax.plot(k[~inside], length[~inside], "x", color="tab:red", ms=7, mew=2,
                    label="outside the foothold")
        ax.axhline(0.45, color="0.4", ls=":", lw=0.8)
        ax.set_ylabel("step length (m)")
        ax.set_title(f"{label}: {int(inside.sum())}/{tried} steps on their footholds",
                     fontsize=9)
        ax.set_xlim(0, tried + 1)
        ax.set_ylim(*y_range)
    axes[0, 0].legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("step")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_barriers(result, barrier_h, path, names=st.BARRIERS) -> Path:
    """Each barrier h (paper eq. 34, 43) against time; NaN (switched off) is not drawn."""
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for i, name in enumerate(names):
        if np.isfinite(barrier_h[:, i]).any():
            ax.plot(result.t[: len(barrier_h)], barrier_h[:, i], lw=0.8, label=name)
    ax.axhline(0.0, color="k", lw=0.8)
    for t in result.impact_t:
        ax.axvline(t, color="0.85", lw=0.6, zorder=0)
    ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("h (symlog)")
    ax.set_title("barrier values h = gamma_b g + dg/dt (safe: h >= 0; grey: impacts)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


class FiguresStopped(Exception):
    """Raised inside figure drawing when its `stop()` turned true (an interrupt)."""


def animate_walk(robot, result, path, footholds=None, fps: int = 12, speed: float = 2.0,
                 max_frames: int = 400, dpi: int = 60, stop=None) -> Path:
    """An animated GIF of the walk (world coordinates, camera following the hip), played
    `speed` times faster than real time; small by default (about 1 MB for 30 steps).
    stop: callable() -> bool, asked before every frame: True abandons the GIF
    (`FiguresStopped`; the half-written file is removed)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    dt = speed / fps
    frames = np.searchsorted(result.t, np.arange(result.t[0], result.t[-1], dt))[:max_frames]
    fig, ax = plt.subplots(figsize=(6.4, 3.2))

    def draw(i):
        if stop is not None and stop():
            raise FiguresStopped
        ax.clear()
        k = frames[i]
        pts = {n: v + np.array([result.stance_x[k], 0.0])
               for n, v in robot.points(result.q[k]).items()}
        if footholds:
            ax.axhline(0.0, color="0.8", lw=0.8, ls=":")
            _draw_footholds(ax, footholds)
        else:
            ax.axhline(0.0, color="saddlebrown", lw=1.2)
        draw_robot(ax, pts)
        hip = pts["hip"][0]
        ax.set_xlim(hip - 1.2, hip + 1.2)
        ax.set_ylim(-0.1, 1.5)
        ax.set_aspect("equal")
        ax.set_title(f"t = {result.t[k]:.2f} s", fontsize=9)

    class Writer(PillowWriter):
        def finish(self):  # an abandoned GIF is not encoded
            if stop is None or not stop():
                super().finish()

    anim = FuncAnimation(fig, draw, frames=len(frames))
    try:
        anim.save(path, writer=Writer(fps=fps), dpi=dpi)
    except FiguresStopped:
        Path(path).unlink(missing_ok=True)
        raise
    finally:
        plt.close(fig)
    return Path(path)


def walk_figures(robot, gait, result, out: Path, scenario=None, *, u_max: float,
                 stop=None) -> list[Path]:
    """The PNGs of a walk: stick figure, joints and torques (with the controller's torque
    limit u_max, N m), phase portrait; with footholds also the step lengths against their
    footholds, a 5-step close-up (paper Fig. 7), the barrier values and an animated GIF.
    stop: callable() -> bool, asked before every figure and every GIF frame: once it is
    true (an interrupt) no more figures are drawn, and those already drawn are returned."""
    out = Path(out)
    footholds = scenario.footholds if scenario is not None else None
    intervals = [footholds.start.tolist()] + footholds.intervals.tolist() if footholds else None
    figures = [
        lambda: plot_stick_walk(robot, result, out / "stick_figure.png", footholds=intervals),
        lambda: plot_joints_and_torques(result, out / "joints_torques.png", u_max),
        lambda: plot_phase_portrait(result, out / "phase_portrait.png",
                                    nominal_orbit(robot, gait)),
    ]
    ceiling = getattr(scenario, "ceiling", None)
    obstacle = getattr(scenario, "obstacle", None)
    if ceiling is not None or obstacle is not None:
        steps_shown = ceiling.steps if ceiling is not None else (2, 3, 4)
        t_start, t_end = step_window(result, (max(0, min(steps_shown) - 1),
                                              max(steps_shown) + 1))
        figures.append(lambda: plot_stick_walk(
            robot, result, out / "head_constraint.png", every=0.06, footholds=intervals,
            t_range=(t_start, t_end), ceiling=ceiling, obstacle=obstacle,
            title="head below the ceiling / around the obstacle (yellow), as in the paper's "
                  "Fig. 5"))
    barrier_h = result.extra.get("per_tick", {}).get("barrier_h")
    if barrier_h is not None and len(barrier_h):
        figures.append(lambda: plot_barriers(result, barrier_h, out / "barriers.png"))
    if footholds is not None:
        steps = [{"index": s.index, "l_min": s.l_min, "l_max": s.l_max,
                  "step_length": s.step_length} for s in result.steps]
        tried = len(footholds)
        figures.append(lambda: plot_step_lengths([("this walk", steps, tried)],
                                                 out / "step_lengths.png"))
        if len(result.impact_t) >= 1:
            t_end = result.impact_t[min(4, len(result.impact_t) - 1)]
            figures.append(lambda: plot_stick_walk(
                robot, result, out / "footholds_5_steps.png", every=0.05,
                footholds=intervals, t_range=(result.t[0], t_end),
                title="the first 5 steps over their footholds"))
        figures.append(lambda: animate_walk(robot, result, out / "walk.gif",
                                            footholds=intervals, stop=stop))
    written = []
    for draw in figures:
        if stop is not None and stop():
            break
        try:
            written.append(draw())
        except FiguresStopped:
            break
    return written


def plot_campaign(campaign: dict, path) -> Path:
    """campaign.png from a campaign.json record (`rabbit_cbf.runs.campaign`), two panels.

    Top: steps landed per seed (bar; green: the run completed, red: it ended early), the
    campaign's steps per run dashed. Bottom: for every run that ended early, the length of the
    step before the failing step (m) against the target spacing of the failing step (m),
    coloured by failure reason; the diagonal is "the same step again".
    """
    runs, spec = campaign["runs"], campaign["spec"]
    steps = spec["steps"]
    fig, (ax_bar, ax_fail) = plt.subplots(2, 1, figsize=(10, 7.5),
                                          gridspec_kw={"height_ratios": [1, 1.3]})
    position = np.arange(len(runs))
    ax_bar.bar(position, [r["steps_landed"] for r in runs], width=0.8,
               color=["tab:green" if r["completed"] else "tab:red" for r in runs])
    ax_bar.axhline(steps, color="0.4", ls="--", lw=0.8)
    tick_every = max(1, len(runs) // 25)  # at most ~25 seed labels stay readable
    ax_bar.set_xticks(position[::tick_every], [str(r["seed"]) for r in runs][::tick_every],
                      fontsize=7)
    ax_bar.set_xlim(-0.6, len(runs) - 0.4)
    ax_bar.set_ylim(0, steps * 1.08)
    ax_bar.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax_bar.set_xlabel("seed")
    ax_bar.set_ylabel("steps landed")
    t = campaign["totals"]
    rate = "-" if t["step_success_rate"] is None else f"{100 * t['step_success_rate']:.1f}%"
    ax_bar.set_title(f"{spec['controller']} ({spec['gaits']} gaits), spacing "
                     f"[{spec['min_step']}, {spec['max_step']}] m, width {spec['width']} m: "
                     f"{t['steps_landed']}/{t['runs'] * steps} steps landed ({rate}), "
                     f"{t['runs_completed']}/{t['runs']} runs completed", fontsize=9)
    failed = [r for r in runs if r["failing_step"] is not None
              and r["failing_step"]["target_spacing"] is not None]
    reasons = sorted({r["failure_reason"] for r in failed})
    colours = plt.get_cmap("tab10")
    for i, reason in enumerate(reasons):
        mine = [r["failing_step"] for r in failed if r["failure_reason"] == reason]
        ax_fail.plot([f["previous_step_length"] for f in mine],
                     [f["target_spacing"] for f in mine], "o", color=colours(i % 10), ms=5,
                     alpha=0.8, label=f"{reason} ({len(mine)})")
    lo, hi = spec["min_step"], spec["max_step"]
    shown = [lo, hi] + [v for r in failed for v in (r["failing_step"]["previous_step_length"],
                                                    r["failing_step"]["target_spacing"])]
    limits = (min(shown) - 0.03, max(shown) + 0.03)
    ax_fail.plot(limits, limits, color="0.7", lw=0.8, ls=":", label="same step again")
    ax_fail.axhspan(lo, hi, color="0.93", zorder=0)
    ax_fail.set_xlim(*limits)
    ax_fail.set_ylim(*limits)
    ax_fail.set_xlabel("length of the step before the failing step (m)")
    ax_fail.set_ylabel("target spacing of the failing step (m)")
    if failed:
        ax_fail.legend(fontsize=8, loc="upper left")
    else:
        ax_fail.text(0.5, 0.5, "no run ended early", transform=ax_fail.transAxes, ha="center")
    ax_fail.set_title("where runs ended (grey band: the spacing range)", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
