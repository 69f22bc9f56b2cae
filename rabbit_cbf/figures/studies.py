"""Figures of studies over many walks or gaits: the gait library on its grid, a campaign's
steps landed and failures, and the same walks in two simulators. Uses matplotlib's Agg
backend (no screen needed)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402
import numpy as np  # noqa: E402

from rabbit_model import state as st  # noqa: E402
from rabbit_cbf.terrain import spacing_label  # noqa: E402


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


def plot_campaign(campaign: dict, path, options=()) -> Path:
    """campaign.png from a campaign.json record (`rabbit_cbf.runs.campaign`), two panels,
    titled with `options`: the labels of the options that differ from the defaults
    (`rabbit_cbf.runs.campaign_options.changed_options`, e.g. "mass x1.1").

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
    spacings = spec.get("spacings")
    terrain = spacing_label(spacings, spec["min_step"], spec["max_step"])
    ax_bar.set_title(f"{spec['controller']} ({spec['gaits']} gaits), {terrain}, width "
                     f"{spec['width']} m: {t['steps_landed']}/{t['runs'] * steps} steps landed "
                     f"({rate}), {t['runs_completed']}/{t['runs']} runs completed\n"
                     f"options: {', '.join(options) or 'the defaults'}", fontsize=9)
    failed = [r for r in runs if r["failing_step"] is not None
              and r["failing_step"]["target_spacing"] is not None]
    reasons = sorted({r["failure_reason"] for r in failed})
    colours = plt.get_cmap("tab10")
    for i, reason in enumerate(reasons):
        mine = [r["failing_step"] for r in failed if r["failure_reason"] == reason]
        ax_fail.plot([f["previous_step_length"] for f in mine],
                     [f["target_spacing"] for f in mine], "o", color=colours(i % 10), ms=5,
                     alpha=0.8, label=f"{reason} ({len(mine)})")
    lo, hi = ((min(spacings), max(spacings)) if spacings is not None
              else (spec["min_step"], spec["max_step"]))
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


def plot_option_sweep(points: list, option: str, path) -> Path:
    """Steps landed (%) against one option across campaigns (`campaign-table --plot`).
    points: [(the option's value, steps landed in %, the campaign's label), ...]. Numbers are
    drawn on a numeric axis in order; other values (gaits, a noise pair) one tick each."""
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v, _, _ in points)
    ordered = sorted(points, key=lambda p: p[0]) if numeric else list(points)
    fig, ax = plt.subplots(figsize=(7, 4.5))
    if numeric:
        x = [v for v, _, _ in ordered]
    else:
        x = list(range(len(ordered)))
        ax.set_xticks(x, [" ".join(map(str, v)) if isinstance(v, (list, tuple)) else str(v)
                          for v, _, _ in ordered])
    y = [rate for _, rate, _ in ordered]
    ax.plot(x, y, "o-" if numeric else "o", color="tab:blue")  # (categories: no line)
    ax.margins(x=0.15)
    for xi, (_, rate, label) in zip(x, ordered):
        ax.annotate(label, (xi, rate), textcoords="offset points", xytext=(4, 6), fontsize=8)
    ax.set_ylim(0, 108)
    ax.set_xlabel(option)
    ax.set_ylabel("steps landed (%)")
    ax.set_title(f"steps landed against {option}")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


FAILURE_ABBREVIATIONS = {"stance foot slips": "slip", "missed foothold": "missed",
                         "invalid impact": "impact", "stance foot lifts off": "lift-off",
                         "theta not progressing": "stalled"}
"""How a map cell names a failure reason (`monitors.REASONS`; others by their first word)."""


def landed_grid(record: dict, variant: int) -> tuple[np.ndarray, list]:
    """(landed fraction (ny, nx), failures [[{reason: count}]]) of one variant of a map
    record (map.json, `runs.robustness_map`); NaN where a point has no result."""
    xs, ys = record["x"]["values"], record["y"]["values"]
    grid = np.full((len(ys), len(xs)), np.nan)
    failures = [[{} for _ in xs] for _ in ys]
    for point in record["points"]:
        if point["variant"] != variant:
            continue
        row, col = ys.index(point["y"]), xs.index(point["x"])
        grid[row, col] = point["steps_landed"] / point["steps_planned"]
        failures[row][col] = point["failures_by_reason"]
    return grid, failures


def plot_robustness_map(record: dict, path) -> Path:
    """A robustness map (`runs.robustness_map`): per variant, a heatmap of the steps landed
    (%) at each point of the grid, each cell annotated with its percentage and its most
    frequent failure reason and count; the variants side by side, on one colour scale."""
    path = Path(path)
    x, y, variants = record["x"], record["y"], record["variants"]
    fig, axes = plt.subplots(1, len(variants), figsize=(0.9 * len(x["values"]) * len(variants)
                                                        + 2.5, 0.7 * len(y["values"]) + 2.2),
                             squeeze=False, layout="constrained")
    image = None
    for i, (ax, variant) in enumerate(zip(axes[0], variants)):
        grid, failures = landed_grid(record, i)
        image = ax.imshow(100 * grid, origin="lower", cmap="RdYlGn", vmin=0, vmax=100,
                          aspect="auto")
        for row in range(grid.shape[0]):
            for col in range(grid.shape[1]):
                if np.isnan(grid[row, col]):
                    continue
                text = f"{100 * grid[row, col]:.0f}%"
                if failures[row][col]:
                    reason, count = max(failures[row][col].items(), key=lambda kv: kv[1])
                    short = FAILURE_ABBREVIATIONS.get(reason, reason.split()[0])
                    text += f"\n{short} {count}"
                ax.text(col, row, text, ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(x["values"])), [f"{v:g}" for v in x["values"]])
        ax.set_yticks(range(len(y["values"])), [f"{v:g}" for v in y["values"]])
        ax.set_xlabel(f"--{x['option']}")
        if i == 0:
            ax.set_ylabel(f"--{y['option']}")
        ax.set_title(variant["label"], fontsize=10)
    corner = record["corner_campaigns"][0]
    fig.suptitle(f"steps landed of {len(corner['seeds'])} seeds x {corner['steps']} steps per "
                 f"point (cell: the most frequent failure and its runs)", fontsize=10)
    fig.colorbar(image, ax=axes[0].tolist(), label="steps landed (%)", shrink=0.9)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
