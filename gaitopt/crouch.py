"""Crouched gaits for walking under a ceiling or past an overhead obstacle
(`make crouch-library`; paper Section 4.2, eq. 35-38).

Why: the head of a walking gait peaks at mid-stance (the nominal gait's at 1.4215 m), so a
barrier that lowers it there must bend the very motion that vaults the robot over its stance
leg; the robot then falls (the same zero-dynamics limit as on the footholds). Planned crouched
steps leave the barrier a centimetre-scale correction instead.

A crouch level is a head bound h (m above the stance foot, `LEVELS`). Each level is a family
of gaits designed by `gaitopt.design.StepNlp` with `gaitopt.sweep`'s bounds plus
the head bound at every grid point:

- P_h(L): periodic crouched gaits for L in the level's step grid (their touchdown poses and
  post-impact states are the family's step ends and starts);
- enter: T(L_prev, c_in, L_next) from the normal library's P(L_prev) post-impact state (c_in
  times its velocity) to P_h(L_next)'s touchdown pose (c_out times its velocity); no head
  bound inside (the step before a ceiling is not under it), but it ends crouched, so the
  first step under the ceiling starts with the head below it;
- within: from P_h(L_prev) to P_h(L_next), head <= h throughout;
- leave: from P_h(L_prev) to the normal library's P(L_next); no head bound inside.

Speed factors: `enter` rows use the normal library's c_in grid; `within` and `leave` rows use
the c_out range that `enter` produced into each L (padded by `SPEED_PAD`, `N_SPEEDS` values).
Every finished solve is cached (`out/crouch-library-cache/`), so an interrupted build resumes;
the levels are built one after the other and the file is rewritten after each.

    python -m gaitopt.crouch --out rabbit_cbf/gaits/crouch.json --jobs 2
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import multiprocessing as mp
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from gaitopt import library as gl
from gaitopt import sweep as sw
from rabbit_model.contract import REPO_ROOT, model_hash

DEFAULT_OUT = REPO_ROOT / "rabbit_cbf" / "gaits" / "crouch.json"
DEFAULT_CACHE = REPO_ROOT / "out" / "crouch-library-cache"

LEVELS = {
    1.35: (0.40, 0.45, 0.50),
    1.32: (0.40, 0.45, 0.50),
    1.38: (0.25, 0.30, 0.40, 0.45, 0.50, 0.60),
}
"""Head bound h (m) -> the level's step grid (m), in build order. 1.38 m is 4.2 cm below the nominal head peak
(1.4215 m) and serves ceilings down to 1.39 m (the default ceiling, `CEILING_MARGIN`
above it) on random footholds, so its grid spans the terrain's 0.25-0.60 m; the deeper levels
(7.2 and 10.2 cm below the peak) serve the 0.45 m steps of the ceiling and obstacle
scenarios. Every grid length is one of the normal library's (`gaitopt.sweep.STEP_GRID`)."""
TABLES = ("enter", "within", "leave")
SPEED_PAD = sw.SPEED_PAD
N_SPEEDS = sw.N_SPEEDS


def level_key(h: float, kind: str) -> str:
    """Cache key of a level's solves of `kind` ("periodic", or a table name): the normal
    library's key of the same NLP kind, the head bound and the level's grid."""
    nlp_kind = "periodic" if kind == "periodic" else "transition"
    text = json.dumps({"base": sw.cache_key(nlp_kind), "head_max": h, "grid": LEVELS[h],
                       "table": kind}, sort_keys=True)
    return f"{kind}-{h:.3f}-{hashlib.sha256(text.encode()).hexdigest()[:16]}"


def _log(msg: str) -> None:
    print(f"crouch-library: {msg}", flush=True)


def _speed_grid(entries: dict, grid) -> dict:
    """Per L: N_SPEEDS c_in values spanning the c_out of the converged transitions into L."""
    speeds = {}
    for L in grid:
        c = [r["speed_factor"] for r in entries.values()
             if r["index"]["L_next"] == L and sw.converged(r)]
        lo, hi = (min(c) - SPEED_PAD, max(c) + SPEED_PAD) if c else (1 - SPEED_PAD,
                                                                     1 + SPEED_PAD)
        speeds[L] = [round(float(x), 4) for x in np.linspace(lo, hi, N_SPEEDS)]
    return speeds


def build(cache_root: Path, jobs: int, normal: dict, out: Path | None = None) -> dict:
    """Solve every level, one after the other (`LEVELS` order); return the crouch library
    record. normal: the normal library's record (its periodic gaits and c_in grid are the
    `enter` starts and `leave` ends). out: after each level, the record of the levels done
    so far is written there (a usable library while the next level builds)."""
    started = time.perf_counter()
    P_normal = {p["step_length"]: p for p in normal["periodic"]}
    normal_speeds = {float(k): v for k, v in normal["speed_grid"].items()}
    root = Path(cache_root)
    ctx = mp.get_context("spawn")
    levels = []
    with ctx.Pool(jobs) as pool:
        for h, grid in LEVELS.items():
            levels.append(_build_level(pool, root, h, grid, P_normal, normal_speeds, started))
            record = _assemble(levels, normal, time.perf_counter() - started, jobs)
            if out is not None:
                gl.write_library(record, out)
                _log(f"h = {h} m: {levels[-1]['converged']}; wrote {out}")
    return record


def _build_level(pool, root: Path, h: float, grid: tuple, P_normal: dict,
                 normal_speeds: dict, started: float) -> dict:
    """The periodic gaits, then `enter`, then `within` and `leave` of level h."""
    _log(f"level h = {h} m, step grid {list(grid)} m")
    down = tuple(L for L in grid if L <= 0.45)[::-1]  # from 0.45 m outwards
    up = tuple(L for L in grid if L > 0.45)
    chains = [sw.ChainTask(part, root / level_key(h, "periodic"), h, P_normal[part[0]])
              for part in (down, up) if part]
    sw.run_tasks(pool, sw.periodic_chain, chains, f"h {h}: periodic chain", started, _log)
    cache = sw.Cache(root / level_key(h, "periodic"))
    crouched = {L: cache.get(sw.periodic_name(L)) for L in grid}
    failed = [L for L, rec in crouched.items() if not sw.converged(rec)]
    if failed:
        raise RuntimeError(f"crouched periodic gaits P_{h}(L) did not converge for L = {failed}")
    # Rows nearest 0.45 m first: the ceiling and obstacle scenarios walk 0.45 m steps.
    near = sorted(grid, key=lambda L: abs(L - 0.45))
    tasks = [sw.RowTask(L, c, P_normal, crouched, root / level_key(h, "enter"), crouched,
                        grid, None, False) for L in near for c in normal_speeds[L]]
    sw.run_tasks(pool, sw.transition_row, tasks, f"h {h}: enter row", started, _log)
    cache = sw.Cache(root / level_key(h, "enter"))
    enter = {n: cache.get(n) for n in (sw.transition_name(L, c, Ln) for L in grid
                                       for c in normal_speeds[L] for Ln in grid)}
    speeds = _speed_grid(enter, grid)
    _log(f"h {h}: c_in grid per L: {speeds}")
    # Grouped by NLP (head bound): a worker rebuilds its NLP (~30 s) only when it changes.
    tasks = [sw.RowTask(L, c, crouched, crouched, root / level_key(h, "within"), {}, grid, h)
             for L in near for c in speeds[L]]
    tasks += [sw.RowTask(L, c, crouched, P_normal, root / level_key(h, "leave"), P_normal,
                         grid, None, False) for L in near for c in speeds[L]]
    sw.run_tasks(pool, sw.transition_row, tasks, f"h {h}: within/leave row", started, _log)
    tables = {}
    for table in TABLES:
        cache = sw.Cache(root / level_key(h, table))
        c_grid = normal_speeds if table == "enter" else speeds
        tables[table] = [_entry(cache.get(sw.transition_name(L, c, Ln)), L, c, Ln)
                         for L in grid for c in c_grid[L] for Ln in grid]
    return {
        "head_max": h, "step_grid": list(grid),
        "speed_grid": {f"{L:.2f}": speeds[L] for L in grid},
        "enter_speed_grid": {f"{L:.2f}": normal_speeds[L] for L in grid},
        "periodic": [{"step_length": L, **{k: crouched[L][k] for k in (
            "alpha", "theta_bounds", "q_minus", "dq_minus", "q_plus", "dq_plus", "impulse",
            "zeta")}, **gl._summary(crouched[L])} for L in grid],
        "tables": tables,
        "converged": {t: f"{sum(e['converged'] for e in tables[t])}/{len(tables[t])}"
                      for t in TABLES},
    }


def _entry(rec: dict, L: float, c: float, Ln: float) -> dict:
    return {"L_prev": L, "c_in": c, "L_next": Ln, "converged": sw.converged(rec),
            "alpha": rec["alpha"], "theta_bounds": rec["theta_bounds"],
            "c_out": rec["speed_factor"], "step_length": rec["step_length"],
            **gl._summary(rec)}


def _assemble(levels: list, normal: dict, wall: float, jobs: int) -> dict:
    import casadi as ca

    return {
        "name": "crouch",
        "description": "crouched gait families of RABBIT (head below a bound): periodic gaits "
                       "P_h(L) and transitions entering, within and leaving each family",
        "bezier_degree": 5,
        "levels": levels,
        "made_by": {
            "command": "make crouch-library (python -m gaitopt.crouch)",
            "method": "gaitopt.design.StepNlp with a head-height bound at every grid "
                      "point; the normal library's bounds, grid resolution and speed band",
            "model_hash": model_hash(),
            "normal_library_date": normal["made_by"]["date"],
            "normal_library_cache_keys": normal["made_by"]["cache_keys"],
            "casadi_version": ca.__version__,
            "n_grid": sw.N_GRID,
            "bounds": asdict(sw.LIBRARY_BOUNDS),
            "periodic_bounds": asdict(sw.bounds_for("periodic")),
            "levels": {f"{h:.3f}": list(grid) for h, grid in LEVELS.items()},
            "max_iter": sw.MAX_ITER,
            "speed_band": list(sw.SPEED_BAND),
            "build_wall_time_s": round(wall, 1),
            "jobs": jobs,
            "date": _dt.date.today().isoformat(),
        },
    }


def main(argv: list[str] | None = None) -> int:
    parser = gl.library_parser("python -m gaitopt.crouch", __doc__, DEFAULT_OUT,
                               DEFAULT_CACHE)
    parser.add_argument("--normal", type=Path, default=gl.DEFAULT_OUT,
                        help="the normal gait library the families enter from and leave to")
    args = parser.parse_args(argv)
    normal = json.loads(args.normal.read_text())
    library = build(args.cache, args.jobs, normal, args.out)
    for level in library["levels"]:
        _log(f"h = {level['head_max']} m: {level['converged']}")
    _log(f"{library['made_by']['build_wall_time_s']} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
