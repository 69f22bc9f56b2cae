"""The step-to-step gait library (`make gait-library`): IPOPT on the zero dynamics, offline.

Why: one periodic gait bent by barriers cannot walk random footholds of 0.25-0.60 m (the
unactuated zero dynamics of one slow gait: docs/method.md, and docs/results.md). The library
plans every step instead, as the paper's follow-ups did (gait library + CBF, one-step preview).

What it holds (all steps designed by `gaitopt.design.StepNlp` with `LIBRARY_BOUNDS`):

1. Periodic gaits P(L) for every L of the grid (`STEP_GRID`, 0.20-0.65 m, for the shipped
   library; `--grid A:B` for another, e.g. `WIDE_GRID`, 0.15-0.75 m): their touchdown poses and
   velocity directions are the library's step ends, their post-impact states its step starts.
2. Transitions T(L_prev, c_in, L_next): a step that starts exactly at P(L_prev)'s post-impact
   pose with c_in times its velocity, and ends exactly at P(L_next)'s touchdown pose with c_out
   times its velocity, c_out chosen by the optimiser within `SPEED_BAND` and recorded. The
   impact map is linear in velocity, so the next step then starts at P(L_next)'s post-impact
   pose with c_out times its velocity: transitions chain exactly, indexed by (L, c).
   The speed-factor grid is made from the library's own transitions: pass 1 solves c_in = 1
   for every pair; the speed factors c_out it produces into each L (their range, padded by
   `SPEED_PAD`) give that L's three c_in values, solved in pass 2.

Build: rows of solves (one L_prev, one c_in, every L_next, each warm-started from its
neighbour; `gaitopt.sweep`) run in `--jobs` processes; every finished solve is written to
the cache directory at once, and a rerun never redoes a cached solve (the cache is keyed by
the model hash and the bounds). The library file records its provenance: model hash, CasADi version, grid,
bounds, and per gait its duration, speed, peak torque, min normal force, max |t/n|, status.

    python -m gaitopt.library --out rabbit_cbf/gaits/library.json --jobs 2
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from gaitopt.sweep import (CHAIN_SPLIT, LIBRARY_BOUNDS, MAX_ITER, N_GRID, N_SPEEDS, SPEED_BAND,
                           SPEED_PAD, STEP_GRID, WIDE_GRID, ChainTask, RowTask, bounds_for,
                           cache_key, converged, periodic_chain, periodic_name, repair,
                           run_tasks, transition_name, transition_row)
from rabbit_cbf.files.outputs import publish_file
from rabbit_model.contract import REPO_ROOT, model_hash

DEFAULT_OUT = REPO_ROOT / "rabbit_cbf" / "gaits" / "library.json"
DEFAULT_CACHE = REPO_ROOT / "out" / "gait-library-cache"


def _log(msg: str) -> None:
    print(f"gait-library: {msg}", flush=True)


def speed_grid(transitions: dict, step_grid: tuple = STEP_GRID) -> dict:
    """Per step length L in `step_grid`: N_SPEEDS c_in values spanning the c_out of the
    converged transitions into L (padded by SPEED_PAD)."""
    grid = {}
    for L in step_grid:
        c = [r["speed_factor"] for r in transitions.values()
             if r["index"]["L_next"] == L and converged(r)]
        lo, hi = (min(c) - SPEED_PAD, max(c) + SPEED_PAD) if c else (1 - SPEED_PAD,
                                                                     1 + SPEED_PAD)
        grid[L] = [round(float(x), 4) for x in np.linspace(lo, hi, N_SPEEDS)]
    return grid


def build(cache_root: Path, jobs: int, grid: tuple = STEP_GRID) -> dict:
    """Every solve of a library over step lengths `grid` (m, ascending), from the cache where
    it holds them (a solve is named by its own (L_prev, c_in, L_next), so a wider grid reuses
    a narrower one's), and the assembled library record."""
    started = time.perf_counter()
    ctx = mp.get_context("spawn")
    with ctx.Pool(jobs) as pool:
        _log(f"periodic gaits P(L), L in {list(grid)} m")
        chains = [tuple(L for L in grid if L <= CHAIN_SPLIT)[::-1],
                  tuple(L for L in grid if L > CHAIN_SPLIT)]
        periodic_dir = Path(cache_root) / cache_key("periodic")
        transition_dir = Path(cache_root) / cache_key("transition")
        periodic_list = run_tasks(pool, periodic_chain,
                             [ChainTask(c, periodic_dir) for c in chains], "periodic chain",
                             started, _log)
        periodic_recs = dict(periodic_list)
        missing = [n for n, r in periodic_list if not converged(r)]
        if missing:
            raise RuntimeError(f"periodic gaits did not converge: {missing}")
        periodic = {L: periodic_recs[periodic_name(L)] for L in grid}
        _log(f"pass 1: transitions with c_in = 1, {len(grid)}^2 solves")
        tasks = [RowTask(L, 1.0, periodic, periodic, transition_dir, {}, grid) for L in grid]
        pass1 = dict(run_tasks(pool, transition_row, tasks, "pass 1 row", started, _log))
        speeds = speed_grid(pass1, grid)
        _log(f"speed-factor grid (c_in per L): {speeds}")
        tasks = []
        for L in grid:
            for c in speeds[L]:
                seeds = {Ln: pass1[transition_name(L, 1.0, Ln)] for Ln in grid
                         if converged(pass1[transition_name(L, 1.0, Ln)])}
                tasks.append(RowTask(L, c, periodic, periodic, transition_dir, seeds, grid))
        _log(f"pass 2: {len(tasks)} rows of {len(grid)} transitions")
        pass2 = dict(run_tasks(pool, transition_row, tasks, "pass 2 row", started, _log))
        failed = [(n, r) for n, r in pass2.items() if not converged(r)]
        # A start below the speed band is never reached by chaining the library's own steps
        # (each leaves at c_out >= SPEED_BAND[0]): its row only widens the interpolation, and
        # a failed corner there is replaced by its nearest converged one at run time. Repairs
        # of such starts never converged in the standard build (12 of 12) and cost ~1 min each.
        unreachable = [n for n, r in failed if r["index"]["c_in"] < SPEED_BAND[0]]
        failed = [(n, r) for n, r in failed if n not in unreachable]
        if unreachable:
            _log(f"repair: {len(unreachable)} failed transitions start below the speed band "
                 f"(c_in < {SPEED_BAND[0]}), unreachable by chained steps: not repaired")
        if failed:
            _log(f"repair: {len(failed)} failed transitions, warm-started from their "
                 f"neighbours in c_in, then in L_prev")
            tasks = []
            for name, rec in failed:
                L, c, Ln = (rec["index"][k] for k in ("L_prev", "c_in", "L_next"))
                near = sorted((abs(c2 - c), transition_name(L, c2, Ln)) for c2 in speeds[L]
                              if c2 != c)
                by_speed = [(n, pass2[n]) for _, n in near if converged(pass2[n])]
                i, j = grid.index(L), speeds[L].index(c)
                rows = sorted((abs(k - i), grid[k]) for k in range(len(grid)) if 0 < abs(k - i) <= 2)
                by_length = [(n, pass2[n]) for _, L2 in rows
                             for n in [transition_name(L2, speeds[L2][j], Ln)]
                             if converged(pass2[n])]
                tasks.append((name, L, c, Ln, periodic, transition_dir, by_speed, by_length))
            pass2.update(run_tasks(pool, repair, tasks, "repair", started, _log))
    wall = time.perf_counter() - started
    return assemble(periodic, speeds, pass2, wall, jobs, grid)


def _summary(rec: dict) -> dict:
    return {k: rec[k] for k in ("period", "speed", "peak_torque", "min_normal_force",
                                "max_friction_ratio", "impact_friction_ratio",
                                "ipopt_status", "iterations", "wall_time_s")}


def assemble(periodic: dict, speeds: dict, transitions: dict, wall: float, jobs: int,
             grid: tuple = STEP_GRID) -> dict:
    """The library file over step lengths `grid`: grid, gaits, provenance."""
    import casadi as ca

    entries = []
    for L in grid:
        for c in speeds[L]:
            for Ln in grid:
                rec = transitions[transition_name(L, c, Ln)]
                entries.append({
                    "L_prev": L, "c_in": c, "L_next": Ln, "converged": converged(rec),
                    "alpha": rec["alpha"], "theta_bounds": rec["theta_bounds"],
                    "c_out": rec["speed_factor"], "step_length": rec["step_length"],
                    **_summary(rec)})
    n_ok = sum(e["converged"] for e in entries)
    return {
        "name": "library" if tuple(grid) == STEP_GRID else f"library {grid[0]:.2f}-{grid[-1]:.2f} m",
        "description": "step-to-step gait library of RABBIT: transitions T(L_prev, c_in, "
                       "L_next) between the touchdown poses of periodic gaits P(L)",
        "bezier_degree": 5,
        "step_grid": list(grid),
        "speed_grid": {f"{L:.2f}": speeds[L] for L in grid},
        "periodic": [{"step_length": L, "alpha": periodic[L]["alpha"],
                      "theta_bounds": periodic[L]["theta_bounds"],
                      **{k: periodic[L][k] for k in ("q_minus", "dq_minus", "q_plus",
                                                     "dq_plus", "impulse", "zeta")},
                      **_summary(periodic[L])} for L in grid],
        "transitions": entries,
        "made_by": {
            "command": ("make gait-library (python -m gaitopt.library)"
                        if tuple(grid) == STEP_GRID else
                        "make gait-library-wide (python -m gaitopt.library --grid "
                        f"{grid[0]:.2f}:{grid[-1]:.2f})" if tuple(grid) == WIDE_GRID else
                        f"python -m gaitopt.library --grid {grid[0]:.2f}:{grid[-1]:.2f}"),
            "method": "gaitopt.design.StepNlp: zero-dynamics RK4 in theta, IPOPT "
                      "(CasADi Opti, expanded to SX), exact Hessian; transitions with fixed "
                      "boundary poses and a free outgoing speed factor",
            "model_hash": model_hash(),
            "cache_keys": [cache_key("periodic"), cache_key("transition")],
            "casadi_version": ca.__version__,
            "n_grid": N_GRID,
            "bounds": asdict(LIBRARY_BOUNDS),
            "periodic_bounds": asdict(bounds_for("periodic")),
            "max_iter": MAX_ITER,
            "speed_band": list(SPEED_BAND),
            "speed_pad": SPEED_PAD,
            "converged": f"{n_ok}/{len(entries)} transitions, {len(grid)} periodic",
            "build_wall_time_s": round(wall, 1),
            "jobs": jobs,
            "date": _dt.date.today().isoformat(),
        },
    }


def write_library(record: dict, out: Path) -> None:
    """Write a library file whole or not at all (`outputs.publish_file`): a reader never sees
    half a library."""
    out.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(record, indent=1) + "\n"
    publish_file(out, lambda tmp: Path(tmp).write_text(text))


def library_parser(prog: str, doc: str, out: Path, cache: Path) -> argparse.ArgumentParser:
    """The command line of a library builder: --out, --cache, --jobs (checked: >= 1)."""

    def jobs(text: str) -> int:
        value = int(text)
        if value < 1:
            raise argparse.ArgumentTypeError(f"--jobs must be >= 1, got {value}")
        return value

    parser = argparse.ArgumentParser(prog=prog, description=doc,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=out)
    parser.add_argument("--cache", type=Path, default=cache,
                        help="directory of finished solves (a rerun reuses them)")
    parser.add_argument("--jobs", type=jobs, default=os.cpu_count() or 1)
    return parser


GRID_SPACING = 0.05
"""m: the spacing of a `--grid A:B` step-length grid."""


def step_grid_arg(text: str) -> tuple:
    """`--grid A:B` (m): every GRID_SPACING from A to B, e.g. 0.15:0.75 (`WIDE_GRID`)."""
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--grid takes A:B in m (e.g. 0.15:0.75), got "
                                         f"{text!r}") from None

    def on_grid(x: float) -> bool:  # a multiple of GRID_SPACING
        return abs(x / GRID_SPACING - round(x / GRID_SPACING)) < 1e-9

    if not (0.05 <= lo < hi <= 1.0 and on_grid(lo) and on_grid(hi)):
        raise argparse.ArgumentTypeError(
            f"--grid {text}: need 0.05 <= A < B <= 1.0 m, both multiples of {GRID_SPACING} m")
    n = round((hi - lo) / GRID_SPACING)
    return tuple(round(lo + GRID_SPACING * i, 2) for i in range(n + 1))


def main(argv: list[str] | None = None) -> int:
    parser = library_parser("python -m gaitopt.library", __doc__, DEFAULT_OUT,
                            DEFAULT_CACHE)
    parser.add_argument("--grid", type=step_grid_arg, default=STEP_GRID,
                        help="step lengths A:B in m, every 0.05 (default: the shipped "
                             f"library's {STEP_GRID[0]:.2f}:{STEP_GRID[-1]:.2f}; "
                             f"make gait-library-wide: {WIDE_GRID[0]:.2f}:{WIDE_GRID[-1]:.2f})")
    args = parser.parse_args(argv)
    library = build(args.cache, args.jobs, args.grid)
    write_library(library, args.out)
    _log(f"{library['made_by']['converged']} converged, "
         f"{library['made_by']['build_wall_time_s']} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
