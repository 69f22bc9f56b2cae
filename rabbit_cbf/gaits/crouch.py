"""The crouched gait families at run time (`make crouch-library`, `gaitopt/crouch.py`, shipped as
gaits/crouch.json): per head bound, the gait libraries that walk under a ceiling or an
obstacle (`CrouchLibrary`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rabbit_cbf.errors import GaitLibraryError
from rabbit_cbf.files.records import RecordCheck
from rabbit_cbf.gaits.gait import GAITS_DIR
from rabbit_cbf.gaits.library import GRID_DECIMALS, GaitLibrary, read_library

CROUCH_FILE = GAITS_DIR / "crouch.json"
HEAD_MARGIN = 0.01
"""m: a gait family whose head stays below h serves head room (a ceiling, an obstacle's lowest
point) of h + HEAD_MARGIN or more. The bound holds at the NLP's 31 grid points; the margin
covers the head between them, the interpolation between grid gaits and the tracking error,
and leaves the barrier room to act."""


class CrouchLibrary:
    """The crouched gait families (`make crouch-library`, shipped as gaits/crouch.json):
    per head bound h (m above the stance foot, `levels`, highest first) three transition
    tables over the level's step grid, each a `GaitLibrary`:

        enter   from the normal library's P(L_prev) to the crouched P_h(L_next)
        within  from P_h(L_prev) to P_h(L_next), head <= h throughout
        leave   from P_h(L_prev) to the normal P(L_next)

    `families(head_room)` chooses the family of every step end from the head room of every
    step; the planner then walks enter ... within ... leave through each stretch of steps
    under something.
    """

    def __init__(self, record: dict, normal: GaitLibrary, path: Path | None = None,
                 command: str = "make crouch-library"):
        """Check `record` (the crouch file's) and build its tables over `normal`: levels a
        non-empty list, each with head_max (m, finite > 0), step_grid (strictly increasing,
        lengths the normal library has periodic gaits for), enter_speed_grid, speed_grid,
        periodic and tables {enter, within, leave}, each table checked as a library
        (`GaitLibrary`: its fields named `levels[i]....`). Every fault is one
        GaitLibraryError naming the file, the field and `command`."""
        self.record, self.normal, self.path = record, normal, path
        self.sha256 = None  # of the file, set by `load`
        check = RecordCheck(path, "crouch library", command, GaitLibraryError)
        by_length = {round(float(p["step_length"]), GRID_DECIMALS): p for p in normal.periodic}
        self.tables: dict[float, dict[str, GaitLibrary]] = {}
        levels = check.sequence(record, "levels")
        if not levels:
            check.fail("levels", "is empty, expected one or more head bounds")
        for index, level in enumerate(levels):
            where = f"levels[{index}]"
            check.as_mapping(level, where)
            h = check.number(level, "head_max", where, positive=True)
            grid = check.grid(level, "step_grid", where).tolist()
            missing = [L for L in grid if round(L, GRID_DECIMALS) not in by_length]
            if missing:
                check.fail((where, "step_grid"), f"(head_max {h} m) has step lengths {missing} m "
                                                 f"that the gait library has no periodic gait "
                                                 f"for")
            if h in self.tables:
                check.fail((where, "head_max"), f"is {h}, the head bound of an earlier level")
            normal_p = [by_length[round(L, GRID_DECIMALS)] for L in grid]
            crouched = check.get(level, "periodic", where)
            tables, tables_name = check.mapping(level, "tables", where), f"{where}.tables"
            ours, theirs = f"{where}.periodic", "(the gait library's) periodic"
            pieces = {"enter": ("enter_speed_grid", normal_p, crouched, theirs, ours),
                      "within": ("speed_grid", crouched, crouched, ours, ours),
                      "leave": ("speed_grid", crouched, normal_p, ours, theirs)}
            self.tables[h] = {}
            for name, (speeds, start, end, start_name, end_name) in pieces.items():
                table = {"step_grid": grid, "speed_grid": check.get(level, speeds, where),
                         "periodic": start, "end_periodic": end,
                         "transitions": check.get(tables, name, tables_name)}
                names = {"step_grid": f"{where}.step_grid", "speed_grid": f"{where}.{speeds}",
                         "periodic": start_name, "end_periodic": end_name,
                         "transitions": f"{tables_name}.{name}"}
                self.tables[h][name] = GaitLibrary(table, path, command, "crouch library", names)
        self.levels = tuple(sorted(self.tables, reverse=True))

    @classmethod
    def load(cls, normal: GaitLibrary, path: Path | str | None = None,
             check_model: bool = True) -> CrouchLibrary:
        """Load and check a crouch library file (default: the shipped one) over the normal
        library `normal`; refuse one built for another model (as `GaitLibrary.load`). Its
        sha256 is `.sha256`."""
        path = Path(path) if path is not None else CROUCH_FILE
        command = "make crouch-library"
        record, sha256, _ = read_library(path, "crouch library", command, check_model,
                                          advice=f"give a crouch library built by {command}")
        crouch = cls(record, normal, path, command)
        crouch.sha256 = sha256
        return crouch

    @property
    def lowest_passable(self) -> float:
        """m: the lowest head room any family serves (the lowest level + `HEAD_MARGIN`)."""
        return self.levels[-1] + HEAD_MARGIN

    def level_for(self, room: float) -> float | None:
        """The family for a step end under head room `room` (m; inf: nothing overhead): None
        (the normal gaits) if they pass with `HEAD_MARGIN` to spare, else the highest level
        h with h + HEAD_MARGIN <= room. A ValueError if room is below `lowest_passable`."""
        if not room < np.inf or room - HEAD_MARGIN >= self.normal.head_peak():
            return None
        fitting = [h for h in self.levels if h + HEAD_MARGIN <= room + 1e-12]
        if not fitting:
            raise ValueError(f"head room {room:.4f} m is below what the crouched gaits can "
                             f"pass: the lowest keeps the head below {self.levels[-1]} m, so "
                             f"the lowest passable ceiling or obstacle is "
                             f"{self.lowest_passable:.3f} m")
        return max(fitting)

    def families(self, head_room) -> list:
        """The family (a level, or None: normal) of every step end, from `head_room` (n,):
        per step, the lowest thing over the head in that step (m; inf: nothing).

        Returns (n + 1,): entry k + 1 is step k's end (= step k+1's start), entry 0 the
        walk's start. A step end needs the room of both steps it joins; each stretch of
        crouched step ends takes its tightest level (there are no tables between levels).
        """
        room = [np.inf, *[float(r) for r in head_room], np.inf]  # steps -1 .. n
        families = []
        for k in range(len(room) - 1):  # the end of step k - 1
            try:
                families.append(self.level_for(min(room[k], room[k + 1])))
            except ValueError as exc:
                step = k if room[k + 1] <= room[k] else k - 1
                raise ValueError(f"step {step}: {exc}") from None
        k = 0
        while k < len(families):
            if families[k] is None:
                k += 1
                continue
            end = k
            while end < len(families) and families[end] is not None:
                end += 1
            families[k:end] = [min(families[k:end])] * (end - k)
            k = end
        return families

    def table(self, start, end) -> GaitLibrary:
        """The transition table from family `start` to family `end` (levels or None)."""
        if start is None and end is None:
            return self.normal
        if start is None:
            return self.tables[end]["enter"]
        if end is None:
            return self.tables[start]["leave"]
        if start != end:
            raise ValueError(f"no transitions between crouch levels {start} and {end} m")
        return self.tables[start]["within"]
