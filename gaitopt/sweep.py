"""The solves of a gait library (`gaitopt.library`, `gaitopt.crouch`): the step grids and
bounds every library solve uses, the solve cache, and the worker processes that run chains of
periodic gaits and rows of transitions, each solve warm-started from its neighbour.

Every finished solve is one JSON file in a cache directory named by `cache_key`: the model
hash, the NLP's code (gaitopt/design.py), its bounds and grid. A rerun never redoes a cached
solve; a changed model, bound or NLP never reuses an old one.
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import asdict, replace
from pathlib import Path
from typing import NamedTuple

import numpy as np

from gaitopt.design import Boundary, StepBounds
from rabbit_cbf.files.outputs import publish_file
from rabbit_model.contract import model_hash

DESIGN_FILE = Path(__file__).resolve().parent / "design.py"
"""The NLP's code: part of every cache key."""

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
    parts = {"model": model_hash(), "bounds": asdict(bounds_for(kind)),
             "max_iter": MAX_ITER, "n_grid": N_GRID, "design": DESIGN_FILE.read_text()}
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
        from gaitopt.design import StepNlp

        _NLP.clear()  # an expanded NLP holds ~5 GB: one per process at a time
        bounds = replace(bounds_for(kind), head_max=head_max)
        _NLP[key] = StepNlp(bounds, kind, n_grid=N_GRID, expand=True, max_iter=MAX_ITER)
    return _NLP[key]


def boundaries(P_prev: dict, c_in: float, P_next: dict):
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


def periodic_chain(task: ChainTask) -> list[tuple[str, dict]]:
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


def transition_row(task: RowTask) -> list[tuple[str, dict]]:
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
            start, end = boundaries(task.start[L_prev], c_in, task.end[L_next])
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


def repair(args) -> list[tuple[str, dict]]:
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
    start, end = boundaries(periodic[L_prev], c_in, periodic[L_next])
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


def run_tasks(pool, fn, tasks, what: str, started: float, log) -> list:
    """Run `fn` over `tasks` in `pool`; one progress line (through `log`) per finished
    task."""
    results = []
    for i, res in enumerate(pool.imap_unordered(fn, tasks), 1):
        results.extend(res)
        ok = sum(converged(r) for _, r in res)
        elapsed = time.perf_counter() - started
        eta = elapsed / i * (len(tasks) - i)
        log(f"{what} {i}/{len(tasks)}: {ok}/{len(res)} converged "
            f"({elapsed:.0f} s, ETA {eta:.0f} s)")
    return results
