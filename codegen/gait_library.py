"""The step-to-step gait library (`make gait-library`): IPOPT on the zero dynamics, offline.

Why: one periodic gait bent by barriers cannot walk random footholds of 0.25-0.60 m (the
unactuated zero dynamics of one slow gait: see the README's "Where it stands"). The library
plans every step instead, as the paper's follow-ups did (gait library + CBF, one-step preview).

What it holds (all steps designed by `codegen.gait_design.StepNlp` with `LIBRARY_BOUNDS`):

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
neighbour) run in `--jobs` processes; every finished solve is written to the cache directory
at once, and a rerun never redoes a cached solve (the cache is keyed by the model hash and
the bounds). The library file records its provenance: model hash, CasADi version, grid,
bounds, and per gait its duration, speed, peak torque, min normal force, max |t/n|, status.

    python -m codegen.gait_library --out rabbit_cbf/gaits/library.json --jobs 2
"""

from __future__ import annotations

import argparse
import datetime as _dt
import hashlib
import json
import multiprocessing as mp
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from codegen.gait_design import Boundary, StepBounds
from rabbit_cbf.outputs import publish_file

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "rabbit_cbf" / "gaits" / "library.json"
DEFAULT_CACHE = REPO / "out" / "gait-library-cache"

STEP_GRID = tuple(round(0.20 + 0.05 * i, 2) for i in range(10))
"""m: the shipped library's step lengths, 0.20-0.65 (the paper's terrain spans 0.25-0.60)."""
WIDE_GRID = tuple(round(0.15 + 0.05 * i, 2) for i in range(13))
"""m: the wide library's step lengths, 0.15-0.75 (`make gait-library-wide`, for terrain
beyond the paper's: spacings in [0.15, 0.75] m)."""
CHAIN_SPLIT = 0.45
"""m: the periodic gaits are solved in two warm-started chains, outwards from here."""
N_GRID = 30
"""RK4 steps in theta per step (the nominal gait uses 60; 30 keeps every solve under ~15 s,
and each library gait is checked in simulation by the tests)."""
SPEED_BAND = (0.8, 1.25)
"""Range the optimiser may choose a transition's outgoing speed factor c_out from. Left free
in (0.5, 1.6) it chose the cheapest, slowest exit (c_out 0.63 from 0.65 m into 0.20 m), and
from there no next step was feasible (measured: T(0.20, 0.58, *) and T(0.25, 0.69, *) all
infeasible): the band keeps every step's end within reach of the next."""
SPEED_PAD = 0.05
"""Padding of each step length's c_in range beyond the c_out values pass 1 produced."""
N_SPEEDS = 3
"""c_in values per step length in pass 2."""

LIBRARY_BOUNDS = StepBounds(
    torque=120.0,  # N m: 30 N m below the 150 N m limit, for the barriers
    min_normal_force=60.0,  # N: about a fifth of the weight
    friction_ratio=0.45,  # stance foot, against the ground's 0.6
    impact_friction_ratio=0.45,
    clearance=(0.05, "position"),  # 5 cm over the swing foot's horizontal travel
    near_margin_width=0.04,  # outside the near barrier circle of a 4 cm foothold
    duration=(0.25, 1.5),
    min_dtheta=0.3,  # rad/s: a momentum margin, so a slow step cannot roll back
    touchdown_speed=0.1,  # m/s downwards at touchdown: a clean guard crossing
)
PERIODIC_DURATION = (0.35, 1.2)
"""s: the periodic gaits' duration range (they choose it by minimising torque^2 per metre)."""
PERIODIC_MIN_DTHETA = 0.5
"""rad/s: the periodic gaits keep more momentum than a transition must (0.3): left to
minimise torque they walk as slowly as the bound allows, and a transition that starts 10-30%
slower than such a gait (c_in < 1, as after a long-to-short step) has no speed left to vault
over the stance leg: measured, T(0.20, c_in 0.72-0.88, 0.20-0.25) were all infeasible when the
periodic gaits had the transitions' 0.3 rad/s."""
MAX_ITER = 200
"""IPOPT iterations per library solve: converged solves take 20-80; an infeasible one would
otherwise run to 3000."""


def bounds_for(kind: str) -> StepBounds:
    if kind == "periodic":
        return StepBounds(**{**asdict(LIBRARY_BOUNDS), "duration": PERIODIC_DURATION,
                             "min_dtheta": PERIODIC_MIN_DTHETA})
    return LIBRARY_BOUNDS


def cache_key(kind: str) -> str:
    """Hash of everything a cached solve of `kind` depends on: the model, the NLP's code,
    its bounds and grid (and, for transitions, the periodic gaits' key and the speed band)."""
    from rabbit_cbf.generated import hash_model_inputs

    parts = {"model": hash_model_inputs(), "bounds": asdict(bounds_for(kind)),
             "max_iter": MAX_ITER, "n_grid": N_GRID,
             "design": (REPO / "codegen" / "gait_design.py").read_text()}
    if kind == "transition":
        parts.update(periodic=cache_key("periodic"), band=SPEED_BAND, pad=SPEED_PAD,
                     n_speeds=N_SPEEDS)
    text = json.dumps(parts, sort_keys=True, default=list)
    return f"{kind}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


class Cache:
    """One JSON file per finished solve, in `directory` (named by a cache key, e.g.
    `cache_key(kind)`): a changed model, bound or NLP never reuses an old solve."""

    def __init__(self, directory: Path):
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)

    def path(self, name: str) -> Path:
        return self.dir / f"{name}.json"

    def get(self, name: str) -> dict | None:
        p = self.path(name)
        return json.loads(p.read_text()) if p.is_file() else None

    def put(self, name: str, record: dict) -> None:
        text = json.dumps(record)  # whole or not at all: an interrupted build never leaves half
        publish_file(self.path(name), lambda tmp: Path(tmp).write_text(text))  # a file


def periodic_name(L: float) -> str:
    return f"P_{L:.3f}"


def transition_name(L_prev: float, c_in: float, L_next: float) -> str:
    return f"T_{L_prev:.3f}_{c_in:.4f}_{L_next:.3f}"


def converged(record: dict | None) -> bool:
    return record is not None and record["ipopt_status"] in ("Solve_Succeeded",
                                                             "Solved_To_Acceptable_Level")


# --- worker processes ----------------------------------------------------------------------
_NLP = {}


def _nlp(kind: str, head_max: float | None = None):
    """This process's NLP of `kind` (with the head bound `head_max`, m, or none), built once
    (building costs ~30 s, a solve ~5-15 s)."""
    key = (kind, head_max)
    if key not in _NLP:
        from codegen.gait_design import StepNlp

        _NLP.clear()  # an expanded NLP holds ~5 GB: one per process at a time
        bounds = replace(bounds_for(kind), head_max=head_max)
        _NLP[key] = StepNlp(bounds, kind, n_grid=N_GRID, expand=True, max_iter=MAX_ITER)
    return _NLP[key]


def _boundaries(P_prev: dict, c_in: float, P_next: dict):
    start = Boundary(np.array(P_prev["q_plus"]), c_in * np.array(P_prev["dq_plus"]))
    end = Boundary(np.array(P_next["q_minus"]), np.array(P_next["dq_minus"]), SPEED_BAND)
    return start, end


class ChainTask(NamedTuple):
    """Periodic gaits P(L) for `lengths` in order, each warm-started from the previous one
    (the first from `guess`, or cold), with the head bound `head_max` (m, or None)."""

    lengths: tuple
    cache_dir: Path
    head_max: float | None = None
    guess: dict | None = None


def _periodic_chain(task: ChainTask) -> list[tuple[str, dict]]:
    cache = Cache(task.cache_dir)
    nlp = _nlp("periodic", task.head_max)
    out, guess = [], task.guess
    for L in task.lengths:
        name = periodic_name(L)
        rec = cache.get(name)
        if rec is None:
            rec = nlp.solve(L, guess=guess)
            if not converged(rec) and guess is not None:
                rec = nlp.solve(L)  # cold start
            cache.put(name, rec)
        out.append((name, rec))
        if converged(rec):
            guess = rec
    return out


class RowTask(NamedTuple):
    """One row of transitions T(L_prev, c_in, L_next), L_next over `grid`, from the periodic
    gait start[L_prev]'s post-impact state to end[L_next]'s touchdown pose (start and end:
    {L: periodic record}; the same family unless `same_family` is False), with the head
    bound `head_max` (m, or None) and warm starts `seeds` ({L_next: record})."""

    L_prev: float
    c_in: float
    start: dict
    end: dict
    cache_dir: Path
    seeds: dict
    grid: tuple = STEP_GRID
    head_max: float | None = None
    same_family: bool = True


def _transition_row(task: RowTask) -> list[tuple[str, dict]]:
    """Solve the row starting next to L_prev (whose neighbour, for one family, is the periodic
    gait itself: the first warm start) and going outwards."""
    L_prev, c_in = task.L_prev, task.c_in
    cache = Cache(task.cache_dir)
    nlp = _nlp("transition", task.head_max)
    order = sorted(task.grid, key=lambda L: abs(L - L_prev))
    out = []
    last = {}  # side of L_prev (-1, +1) -> the last converged solve there: the next warm start
    for L_next in order:
        name = transition_name(L_prev, c_in, L_next)
        side = 1.0 if L_next >= L_prev else -1.0
        rec = cache.get(name)
        if rec is None:
            start, end = _boundaries(task.start[L_prev], c_in, task.end[L_next])
            own = task.start[L_prev] if L_next == L_prev and task.same_family else None
            guesses = [g for g in (own, last.get(side), task.seeds.get(L_next))
                       if g is not None]
            for guess in guesses[:1] + [None]:  # None: the cold-start guess
                rec = nlp.solve(L_next, start=start, end=end, guess=guess)
                if converged(rec):
                    break
            rec["index"] = {"L_prev": L_prev, "c_in": c_in, "L_next": L_next}
            cache.put(name, rec)
        out.append((name, rec))
        if converged(rec):
            last[side] = rec
            if L_next == L_prev:
                last[-side] = rec
    return out


def _repair(args) -> list[tuple[str, dict]]:
    """Retry one failed transition from its converged neighbours (name, record): first in c_in
    (same L_prev and L_next: the continuation in speed that the row-wise warm starts did not
    try), then in L_prev (the same speed index, the next step lengths). A guess already tried
    is never tried again (`repair_guesses_tried`; `repair_tried`: an earlier build's mark that
    the c_in neighbours were tried)."""
    name, L_prev, c_in, L_next, periodic, cache_dir, by_speed, by_length = args
    cache = Cache(cache_dir)
    rec = cache.get(name)
    tried = set(rec.get("repair_guesses_tried", []))
    if rec.get("repair_tried"):
        tried |= {n for n, _ in by_speed}
    todo = [(n, g) for n, g in [*by_speed, *by_length] if n not in tried]
    if converged(rec) or not todo:
        return [(name, rec)]
    nlp = _nlp("transition")
    start, end = _boundaries(periodic[L_prev], c_in, periodic[L_next])
    for guess_name, guess in todo:
        tried.add(guess_name)
        fresh = nlp.solve(L_next, start=start, end=end, guess=guess)
        if converged(fresh):
            rec = fresh
            break
    rec["index"] = {"L_prev": L_prev, "c_in": c_in, "L_next": L_next}
    rec["repair_guesses_tried"] = sorted(tried)
    cache.put(name, rec)
    return [(name, rec)]


# --- the build -----------------------------------------------------------------------------
def _log(msg: str) -> None:
    print(f"gait-library: {msg}", flush=True)


def _run(pool, fn, tasks, what: str, started: float, log=None) -> list:
    """Run `fn` over `tasks` in `pool`; one progress line (through `log`, default this
    module's) per finished task."""
    results = []
    for i, res in enumerate(pool.imap_unordered(fn, tasks), 1):
        results.extend(res)
        ok = sum(converged(r) for _, r in res)
        elapsed = time.perf_counter() - started
        eta = elapsed / i * (len(tasks) - i)
        (log or _log)(f"{what} {i}/{len(tasks)}: {ok}/{len(res)} converged "
             f"({elapsed:.0f} s, ETA {eta:.0f} s)")
    return results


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
        periodic_list = _run(pool, _periodic_chain,
                             [ChainTask(c, periodic_dir) for c in chains], "periodic chain",
                             started)
        periodic_recs = dict(periodic_list)
        missing = [n for n, r in periodic_list if not converged(r)]
        if missing:
            raise RuntimeError(f"periodic gaits did not converge: {missing}")
        periodic = {L: periodic_recs[periodic_name(L)] for L in grid}
        _log(f"pass 1: transitions with c_in = 1, {len(grid)}^2 solves")
        tasks = [RowTask(L, 1.0, periodic, periodic, transition_dir, {}, grid) for L in grid]
        pass1 = dict(_run(pool, _transition_row, tasks, "pass 1 row", started))
        speeds = speed_grid(pass1, grid)
        _log(f"speed-factor grid (c_in per L): {speeds}")
        tasks = []
        for L in grid:
            for c in speeds[L]:
                seeds = {Ln: pass1[transition_name(L, 1.0, Ln)] for Ln in grid
                         if converged(pass1[transition_name(L, 1.0, Ln)])}
                tasks.append(RowTask(L, c, periodic, periodic, transition_dir, seeds, grid))
        _log(f"pass 2: {len(tasks)} rows of {len(grid)} transitions")
        pass2 = dict(_run(pool, _transition_row, tasks, "pass 2 row", started))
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
            pass2.update(_run(pool, _repair, tasks, "repair", started))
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

    from rabbit_cbf.generated import hash_model_inputs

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
            "command": ("make gait-library (python -m codegen.gait_library)"
                        if tuple(grid) == STEP_GRID else
                        "make gait-library-wide (python -m codegen.gait_library --grid "
                        f"{grid[0]:.2f}:{grid[-1]:.2f})" if tuple(grid) == WIDE_GRID else
                        f"python -m codegen.gait_library --grid {grid[0]:.2f}:{grid[-1]:.2f}"),
            "method": "codegen.gait_design.StepNlp: zero-dynamics RK4 in theta, IPOPT "
                      "(CasADi Opti, expanded to SX), exact Hessian; transitions with fixed "
                      "boundary poses and a free outgoing speed factor",
            "model_hash": hash_model_inputs(),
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
    parser = library_parser("python -m codegen.gait_library", __doc__, DEFAULT_OUT,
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
