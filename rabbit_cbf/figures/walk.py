"""Figures of one walk: joint angles and torques, the torso's phase portrait, the barrier
values, step lengths against their footholds (paper Fig. 6), and `walk_figures`, the set a
walk writes (with the stick figures of `figures.robot` and the GIF of `figures.animation`).
Uses matplotlib's Agg backend (no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

from rabbit_model import state as st  # noqa: E402

from rabbit_cbf.figures.animation import FiguresStopped, animate_walk  # noqa: E402
from rabbit_cbf.figures.robot import (  # noqa: E402
    foothold_intervals, nominal_orbit, plot_stick_steps, plot_stick_walk, set_margins,
    step_window)

__all__ = ["FiguresStopped", "animate_walk", "plot_barriers", "plot_joints_and_torques",
           "plot_phase_portrait", "plot_step_lengths", "walk_figure_set", "walk_figures"]


def mark_impacts(ax, impact_t) -> None:
    """The impacts as light grey vertical lines behind the data (one collection)."""
    ax.vlines(impact_t, 0, 1, transform=ax.get_xaxis_transform(), color="0.85", lw=0.6,
              zorder=0)


def plot_joints_and_torques(result, path, u_max: float) -> Path:
    """Joint angles (top) and torques (bottom) against time, the torque limits +-u_max (N m)
    dashed and the impacts grey."""
    fig, (ax_q, ax_u) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for i, name in enumerate(st.Q_NAMES):
        ax_q.plot(result.t, result.q[:, i], lw=1, label=name)
    mark_impacts(ax_q, result.impact_t)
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
    set_margins(fig, hspace=0.06)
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
    # Below the axes: where in the axes the legend hides no data is costly to find (every
    # tick of the walk is a point to avoid).
    fig.legend(loc="lower center", ncol=2, fontsize=9, frameon=False)
    set_margins(fig, left=0.85, bottom=0.85)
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
    mark_impacts(ax, result.impact_t)
    ax.set_yscale("symlog", linthresh=1.0)
    # Plain tick labels (1000, not 10^3 as mathtext: its parser's first use costs ~0.5 s).
    ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.set_xlabel("t (s)")
    ax.set_ylabel("h (symlog)")
    ax.set_title("barrier values h = gamma_b g + dg/dt (safe: h >= 0; grey: impacts)")
    # Beside the axes: finding the place in them that hides no data is costly.
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    set_margins(fig, right=1.6)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_step_lengths(runs, path, title=None) -> Path:
    """Paper Fig. 6: per run, each step's length (dot) against its [l_min, l_max] (bar).

    runs: [(label, steps, tried)] with steps the summary.json step records (dicts) of one
    walk and tried the number of steps it was asked for (a run can end early). A dot is green
    inside its range and red outside. Steps are numbered from 0, as in summary.json.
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
        k = np.array([s["index"] for s in with_range])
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
        ax.set_xlim(-1, tried)
        ax.set_ylim(*y_range)
    axes[0, 0].legend(fontsize=7, loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("step (from 0, as in summary.json)")
    if title:
        fig.suptitle(title, fontsize=10)
    set_margins(fig, top=0.65 if title else 0.35, hspace=0.35)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def walk_figure_set(robot, gait, result, scenario=None, *, u_max: float,
                    gif: bool = True, stop=None) -> dict:
    """The figures of a walk, not yet drawn: {file name: callable(path) -> path drawing it}.
    Stick figures (`plot_stick_steps`), joints and torques (with the controller's torque
    limit u_max, N m), phase portrait; with a ceiling or an obstacle the head's constraints;
    the barrier values; with footholds also the step lengths against their footholds, a
    5-step close-up (paper Fig. 7) and (gif) an animated GIF, which asks stop (callable() ->
    bool) before every frame (`FiguresStopped`). Draw them with `walk_figures`."""
    footholds = scenario.footholds if scenario is not None else None
    figures = {
        "stick_figure.png": lambda path: plot_stick_steps(robot, result, path, scenario),
        "joints_torques.png": lambda path: plot_joints_and_torques(result, path, u_max),
        "phase_portrait.png": lambda path: plot_phase_portrait(result, path,
                                                               nominal_orbit(robot, gait)),
    }
    ceiling = getattr(scenario, "ceiling", None)
    obstacle = getattr(scenario, "obstacle", None)
    if ceiling is not None or obstacle is not None:
        steps_shown = ceiling.steps if ceiling is not None else (2, 3, 4)
        t_start, t_end = step_window(result, (max(0, min(steps_shown) - 1),
                                              max(steps_shown) + 1))
        figures["head_constraint.png"] = lambda path: plot_stick_walk(
            robot, result, path, every=0.06, scenario=scenario, t_range=(t_start, t_end),
            show_head_constraints=True,
            title="head below the ceiling / around the obstacle (yellow), as in the paper's "
                  "Fig. 5")
    barrier_h = result.extra.get("per_tick", {}).get("barrier_h")
    if barrier_h is not None and len(barrier_h):
        figures["barriers.png"] = lambda path: plot_barriers(result, barrier_h, path)
    if footholds is not None:
        steps = [{"index": s.index, "l_min": s.l_min, "l_max": s.l_max,
                  "step_length": s.step_length} for s in result.steps]
        tried = len(footholds)
        figures["step_lengths.png"] = lambda path: plot_step_lengths(
            [("this walk", steps, tried)], path)
        if len(result.impact_t) >= 1:
            # (its own name: the head figure's drawing reads t_end when it is drawn)
            fifth_impact = result.impact_t[min(4, len(result.impact_t) - 1)]
            figures["footholds_5_steps.png"] = lambda path: plot_stick_walk(
                robot, result, path, every=0.05, scenario=scenario,
                t_range=(result.t[0], fifth_impact),
                title="the first 5 steps over their footholds")
        if gif:
            figures["walk.gif"] = lambda path: animate_walk(
                robot, result, path, foothold_intervals(scenario), stop=stop)
    return figures


def walk_figures(figures: dict, out: Path, stop=None, progress=None) -> list[Path]:
    """Draw `figures` (`walk_figure_set`) into directory `out`, in order. stop: callable() ->
    bool, asked before every figure: once it is true (an interrupt) no more figures are
    drawn, and those already drawn are returned. progress: callable(name, number, total),
    before figure `number` (from 1) of `total` is drawn. Returns the paths written."""
    out = Path(out)
    written = []
    for number, (name, draw) in enumerate(figures.items(), 1):
        if stop is not None and stop():
            break
        if progress is not None:
            progress(name, number, len(figures))
        try:
            written.append(draw(out / name))
        except FiguresStopped:
            break
    return written
