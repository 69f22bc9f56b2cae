"""A campaign's output directory OUT (`rabbit-cbf campaign --out`): taking it, clearing the
previous campaign's outputs, and whether a live run holds a directory.

OUT is a `outputs.RunDirectory` (`campaign_directory`): locked for the campaign, its record
campaign.json (`"format": CAMPAIGN_FORMAT`; a campaign.json without it is refused, never
overwritten), its one other output campaign.png. Writes into it:
  campaign.json  the spec (with `inputs`: the sha256 of every gait file the runs read), one
                 record per seed (sorted by seed), the totals, the sessions that ran it and
                 `files` (the campaign's files there); rewritten atomically after every
                 finished run, so an interrupted campaign keeps its finished runs (`status`:
                 "running", "done", "interrupted", or "error" if a run raised)
  campaign.png   landed steps per seed, and for every failure the length of the step before
                 it against the target spacing of the failing step
  runs/seed_<S>/ each walk's summary.json and trajectory.npz, only with keep_runs

A new campaign refuses to replace a campaign already in OUT (`refuse_existing`) unless told
to (--force); a campaign that replaces one (not --resume) first clears the previous
campaign's outputs that rabbit-cbf provably wrote: campaign.json, the campaign.png it lists,
and every runs/seed_<S>/ whose summary.json carries the walk format (`clear_previous_runs`);
anything else is kept and said so.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from rabbit_cbf.files.outputs import (CAMPAIGN_FORMAT, LOCK_NAME, OutputError, RunDirectory,
                                      read_record)
from rabbit_cbf.runs.walk import walk_directory

CAMPAIGN_NAME = "campaign.json"
FIGURE_NAME = "campaign.png"
RUNS_NAME = "runs"
"""OUT/runs/seed_<S>/: the kept walks (keep_runs)."""


def campaign_directory(out) -> RunDirectory:
    """`out` taken for a campaign (`outputs.RunDirectory`: its record campaign.json with
    `CAMPAIGN_FORMAT`, its output campaign.png; their temporary files left by a campaign that
    died are reclaimed)."""
    return RunDirectory(out, record=CAMPAIGN_NAME, record_format=CAMPAIGN_FORMAT,
                        outputs=(FIGURE_NAME,))


EXISTING = ("refuse", "resume", "replace")
"""What a campaign does with a campaign already in its --out (`campaign.run_campaign`'s
`existing`): refuse it (the default: a finished study is never lost to a repeated command),
resume it (`--resume`) or replace it (`--force`)."""


class CampaignExists(ValueError):
    """A new campaign would replace the campaign already in its --out (neither --resume nor
    --force was given)."""


def refuse_existing(out: Path) -> None:
    """Raise `CampaignExists` if `out` holds a campaign.json rabbit-cbf wrote (finished,
    interrupted, killed or failed), one line naming the directory and the three ways on."""
    previous = read_record(Path(out) / CAMPAIGN_NAME, CAMPAIGN_FORMAT)
    if previous is None:
        return
    status, runs = previous.get("status"), previous.get("runs")
    state = f"'{status}'" if isinstance(status, str) else "of unknown status"
    held = f"{len(runs)} finished runs" if isinstance(runs, list) else "its runs"
    raise CampaignExists(f"{out} already holds a campaign ({state}, {held}); give --resume "
                         f"to continue it (or add seeds), --force to replace it, or another "
                         f"--out")


def clear_previous_runs(runs_dir: Path, seeds) -> list[str]:
    """Delete the kept walks of the previous campaign in `runs_dir` (OUT/runs): of its
    `seeds`, every seed_<S>/ directory is taken as a walk's (`walk.walk_directory`: refused if
    another run holds it or its summary.json lacks the walk format) and its walk cleared
    (summary.json and the files it lists); a directory left with nothing but its lock file
    loses that too (while it is held) and is removed; then runs_dir itself if empty. Returns
    a note for every directory kept; other entries of runs_dir are not touched."""
    runs_dir = Path(runs_dir)
    if runs_dir.is_symlink() or not runs_dir.is_dir():
        return []
    notes = []
    for entry in (runs_dir / f"seed_{seed}" for seed in seeds):
        if not (entry.exists() or entry.is_symlink()):
            continue
        if entry.is_symlink() or not entry.is_dir():
            notes.append(f"kept {entry}: not a directory a campaign wrote")
            continue
        try:
            with walk_directory(entry) as walk:
                walk.clear()
                others = sorted(p.name for p in entry.iterdir() if p.name != LOCK_NAME)
                if not others:
                    (entry / LOCK_NAME).unlink()  # (held: no waiting run has it yet)
        except OutputError as exc:
            notes.append(f"kept {entry}: {exc.strerror}")
            continue
        if others:
            shown = ", ".join(others[:5]) + (", ..." if len(others) > 5 else "")
            notes.append(f"kept {entry}: it holds files rabbit-cbf did not write ({shown})")
        else:
            entry.rmdir()
    try:
        runs_dir.rmdir()
    except OSError:
        pass  # not empty
    return notes


def previous_seeds(out: Path) -> list[int]:
    """The seeds of the (marked) campaign.json in `out` that a new campaign replaces; [] if
    there is none or it lists none readable (its runs/ are then left alone)."""
    previous = read_record(out / CAMPAIGN_NAME, CAMPAIGN_FORMAT)
    spec = previous.get("spec") if previous else None
    seeds = spec.get("seeds") if isinstance(spec, dict) else None
    if not isinstance(seeds, list):
        return []
    return [s for s in seeds if isinstance(s, int) and not isinstance(s, bool) and s >= 0]


def directory_in_use(path: Path) -> bool:
    """Whether a live rabbit-cbf run holds the directory `path` (its `outputs.LOCK_NAME`
    lock, tested without waiting). A lock file that cannot be opened counts as held."""
    try:
        fd = os.open(Path(path) / LOCK_NAME, os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)
