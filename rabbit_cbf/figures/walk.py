"""Figures of one walk: joint angles and torques, the torso's phase portrait, the barrier
values, step lengths against their footholds (paper Fig. 6), the animated GIF, and
`walk_figures`, the set a walk writes. Uses matplotlib's Agg backend (no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rabbit_model import state as st  # noqa: E402

from rabbit_cbf.figures.robot import (  # noqa: E402
    draw_ground, draw_robot, foothold_intervals, nominal_orbit, plot_stick_walk, step_window)

GIF_FPS = 12
"""Frames per second of a walk's GIF."""
GIF_DPI = 60
"""The GIF's resolution, dots per inch (small: about 1 MB for 30 steps)."""


def plot_joints_and_torques(result, path, u_max: float) -> Path:
    """Joint angles (top) and torques (bottom) against time, the torque limits +-u_max (N m)
    dashed and the impacts grey."""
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
    """The torso's phase portrait (q5, dq5) of the walk, with the nominal limit cycle `orbit`
    ((q5, dq5) arrays, `nominal_orbit`) in red."""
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


class FiguresStopped(Exception):
    """Raised inside figure drawing when its `stop()` turned true (an interrupt)."""


def animate_walk(robot, result, path, scenario=None, speed: float = 2.0,
                 max_frames: int = 400, stop=None) -> Path:
    """An animated GIF of the walk (world coordinates, camera following the hip, the
    scenario's footholds as pillars), played `speed` times faster than real time, at
    `GIF_FPS` frames per second and `GIF_DPI` (about 1 MB for 30 steps).
    stop: callable() -> bool, asked before every frame: True abandons the GIF
    (`FiguresStopped`; the half-written file is removed)."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    footholds = foothold_intervals(scenario)
    dt = speed / GIF_FPS
    frames = np.searchsorted(result.t, np.arange(result.t[0], result.t[-1], dt))[:max_frames]
    fig, ax = plt.subplots(figsize=(6.4, 3.2))

    def draw(i):
        if stop is not None and stop():
            raise FiguresStopped
        ax.clear()
        k = frames[i]
        pts = {n: v + np.array([result.stance_x[k], 0.0])
               for n, v in robot.points(result.q[k]).items()}
        draw_ground(ax, footholds)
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
        anim.save(path, writer=Writer(fps=GIF_FPS), dpi=GIF_DPI)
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
    figures = [
        lambda: plot_stick_walk(robot, result, out / "stick_figure.png", scenario=scenario),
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
            robot, result, out / "head_constraint.png", every=0.06, scenario=scenario,
            t_range=(t_start, t_end), show_head_constraints=True,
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
                scenario=scenario, t_range=(result.t[0], t_end),
                title="the first 5 steps over their footholds"))
        figures.append(lambda: animate_walk(robot, result, out / "walk.gif", scenario,
                                            stop=stop))
    written = []
    for draw in figures:
        if stop is not None and stop():
            break
        try:
            written.append(draw())
        except FiguresStopped:
            break
    return written
