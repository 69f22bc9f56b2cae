"""Run directories: one run owns its `--out` while it runs, its files appear whole or not at
all, and it deletes only what it can prove a rabbit-cbf run wrote.

`RunDirectory(path, record=..., record_format=..., outputs=...)` is taken before a run
simulates anything:

- the path (a non-empty path; created, parents too) must be a writable directory: a file, a
  read-only place or `/proc/...` is refused at once (`OutputError`, an OSError), not after the
  walk; so is a directory or other non-file where one of the run's output files goes;
- it is locked (`LOCK_NAME`, an advisory `flock`, released by the kernel if the process
  dies): a second run writing to the same directory at the same time is refused with a
  message naming the directory, so two writers can never interleave their files;
- under the lock, the leftovers of runs that died (staging folders, temporary files of the
  run's own output names) are reclaimed: no live run can own them;
- its record (a walk's summary.json, a campaign's campaign.json), if there is one, must carry
  the record format (`"format": "rabbit-cbf/summary/1"`): a record rabbit-cbf did not write is
  refused, never overwritten or trusted.

`publish(summary, write_files)` then writes a walk:

1. `write_files(staging)` writes every file into a private staging directory inside `path`
   (an error here leaves the previous run untouched);
2. the previous run's files go: its record first (so the directory never holds a record beside
   files that are not its own), then the files it listed, and only those of them that are
   this kind of run's output names (`outputs`), never a path outside the directory;
3. the staged files are renamed into place (a rename within one file system is atomic), and
   the record, with `format` and `files` listing every file of the run, is written last: its
   presence means the run's files are complete.

Every file is written through a temporary name in the same directory (`temp_path`), fsynced,
renamed into place and the directory fsynced (`publish_file`); a failed write removes its
temporary file.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import re
import shutil
from pathlib import Path

LOCK_NAME = ".rabbit-cbf.lock"
SUMMARY_NAME = "summary.json"
SUMMARY_FORMAT = "rabbit-cbf/summary/1"
"""summary.json's `format`: the marker that proves a walk's record was written by rabbit-cbf."""
CAMPAIGN_FORMAT = "rabbit-cbf/campaign/1"
"""campaign.json's `format`."""
STAGING_PREFIX = ".rabbit-cbf-staging-"
_TEMP = re.compile(r"^\.(?P<stem>.+?)\.(?:\d+|stream)\.tmp(?P<suffix>\.\w+)?$")
"""Temporary names of `temp_path` (".campaign.123.tmp.json") and of earlier versions
(".campaign.json.123.tmp", ".summary.json.stream.tmp")."""
HEAD_BYTES = 1 << 16
"""A record longer than this is identified from its head (`read_record_head`): a streamed
walk's summary.json can be hundreds of MB."""
_HEAD = re.compile(r'^\{\s*"format":\s*("(?:[^"\\]|\\.)*"),\s*"files":\s*(\[[^\]]*\])')


class OutputError(OSError):
    """The output directory cannot be used; the message names it and what to do."""


def check_out_path(path) -> Path:
    """`path` as a Path, or ValueError for an empty one (Path("") would silently mean the
    working directory)."""
    if path is None or not str(path).strip():
        raise ValueError(f"the output directory must be a non-empty path, got {str(path)!r}; "
                         f"give e.g. --out out/walk (use --out . for the working directory)")
    return Path(path)


def temp_path(path: Path) -> Path:
    """A temporary name for `path` in its directory, private to this process; it keeps the
    suffix, so writers that choose a format by it (matplotlib) still do."""
    path = Path(path)
    return path.with_name(f".{path.stem}.{os.getpid()}.tmp{path.suffix}")


def _fsync_directory(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def publish_file(path: Path, write) -> Path:
    """Write `path` whole or not at all: `write(tmp)` writes a temporary file beside it, which
    is fsynced and renamed over `path`, then the directory is fsynced (the rename survives a
    power cut). If anything fails the temporary file is removed and the error re-raised;
    `path` is then as it was."""
    path = Path(path)
    tmp = temp_path(path)
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_directory(path.parent)
    return path


def write_json_atomically(path: Path, record: dict) -> None:
    """Write `record` to `path` as indented JSON, whole or not at all (`publish_file`)."""
    text = json.dumps(record, indent=2) + "\n"
    publish_file(path, lambda tmp: Path(tmp).write_text(text))


def ordered_record(record: dict, record_format: str, files) -> dict:
    """`record` as written: `format` and `files` first (so `read_record_head` finds them
    without reading a long record), then the rest in its order."""
    return {"format": record_format, "files": list(files),
            **{k: v for k, v in record.items() if k not in ("format", "files")}}


def _not_ours(path: Path, record_format: str) -> OutputError:
    return OutputError(errno.EEXIST, f"{path} was not written by rabbit-cbf (it lacks "
                       f"\"format\": \"{record_format}\"; an older rabbit-cbf's record "
                       f"lacks it too), so it is neither trusted nor overwritten: move it "
                       f"away or give another output directory")


def _read(path: Path, size: int = -1) -> str | None:
    """The text of `path` (its first `size` characters), None if there is no such file;
    OutputError naming it if it cannot be read."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return f.read(size)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise OutputError(exc.errno, f"{path}: cannot read it ({exc.strerror}); make it "
                          f"readable, or give another output directory") from None


def read_record_head(path: Path, record_format: str) -> dict | None:
    """{"format", "files"} of the record at `path` (as `read_record`, but a long record is
    identified from its first `HEAD_BYTES`, where `ordered_record` wrote those two keys)."""
    head = _read(path, HEAD_BYTES)
    if head is None or len(head) < HEAD_BYTES:
        record = read_record(path, record_format)
        return None if record is None else {"format": record["format"],
                                            "files": record.get("files", [])}
    match = _HEAD.match(head)
    if match is None or json.loads(match[1]) != record_format:
        raise _not_ours(path, record_format)
    return {"format": record_format, "files": json.loads(match[2])}


def read_record(path: Path, record_format: str) -> dict | None:
    """The JSON record at `path` if it carries `record_format` as its `format`; None if there
    is no such file; OutputError (naming the file) if it is not a record rabbit-cbf wrote, or
    cannot be read."""
    path = Path(path)
    text = _read(path)
    if text is None:
        return None
    try:
        record = json.loads(text)
    except ValueError:
        record = None
    if not isinstance(record, dict) or record.get("format") != record_format:
        raise _not_ours(path, record_format)
    return record


class RunDirectory:
    """`path` created, checked and locked for this run (see the module docstring). Use as a
    context manager, or call `release()`.

    option: the flag named in messages. record: the run's record file name (`SUMMARY_NAME`
    for a walk; None: a run with no record, e.g. bench). record_format: its `format` marker.
    outputs: every other file name this kind of run can write (checked for a non-file in the
    way; the only names a previous run's record can get deleted).
    previous: the previous run's record's head ({"format", "files"}, `read_record_head`), or
    None if there is none.
    """

    def __init__(self, path: Path | str, option: str = "--out", *, record: str | None = None,
                 record_format: str = SUMMARY_FORMAT, outputs=()):
        try:
            self.path = check_out_path(path)
        except ValueError as exc:
            raise OutputError(errno.EINVAL, f"{option}: {exc}") from None
        self.option = option
        self.record_name, self.record_format = record, record_format
        self.outputs = tuple(outputs)
        self._lock_fd = None
        self._scratch: list[Path] = []
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(errno.ENOTDIR, f"{option} {self.path} is an existing file, not a "
                              f"directory; give a directory (it is created if missing)")
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise OutputError(exc.errno, f"{option} {self.path}: cannot write there "
                              f"({exc.strerror}); give a writable directory") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(errno.EBUSY, f"{option} {self.path} is in use by another "
                              f"rabbit-cbf run; wait for it or give another directory") from None
        self._lock_fd = fd
        try:
            self._check_outputs()
            self.previous = self._read_previous()
            self._reclaim()
        except BaseException:
            self.release()
            raise

    def __enter__(self) -> RunDirectory:
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def release(self) -> None:
        """Unlock (the lock file stays: removing it would race with a waiting run)."""
        self._remove_scratch()
        if self._lock_fd is not None:
            fcntl.flock(self._lock_fd, fcntl.LOCK_UN)
            os.close(self._lock_fd)
            self._lock_fd = None

    @property
    def names(self) -> tuple[str, ...]:
        """Every file name this run can write: its outputs and its record."""
        return self.outputs + ((self.record_name,) if self.record_name else ())

    def _check_outputs(self) -> None:
        """A directory (or a FIFO, a socket...) where an output file goes is refused now,
        before the run; a regular file there is replaced (or kept, see `publish`)."""
        for name in self.names:
            target = self.path / name
            if (target.exists() or target.is_symlink()) and not target.is_file():
                raise OutputError(errno.EISDIR, f"{self.option} {self.path}: {target} is in "
                                  f"the way of the run's {name} (it is not a regular file); "
                                  f"move it away or give another directory")

    def _read_previous(self) -> dict | None:
        if self.record_name is None:
            return None
        return read_record_head(self.path / self.record_name, self.record_format)

    def _reclaim(self) -> None:
        """Remove the staging folders and temporary files that runs which died left here
        (this run holds the lock, so no live run owns them)."""
        names = set(self.names)
        for entry in self.path.iterdir():
            if entry.name.startswith(STAGING_PREFIX) and entry.is_dir() \
                    and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
                continue
            match = _TEMP.match(entry.name)
            if match and f"{match['stem']}{match['suffix'] or ''}" in names \
                    and entry.is_file():
                entry.unlink(missing_ok=True)

    def previous_files(self) -> list[Path]:
        """The previous run's files this run may delete: the names its record listed that
        are this kind of run's outputs (`outputs`), inside the directory."""
        if not self.previous:
            return []
        listed = self.previous.get("files", [])
        listed = listed if isinstance(listed, list) else []
        return [self.path / name for name in self.outputs if name in listed]

    def clear(self, keep=()) -> None:
        """Delete the previous run: its record first, then its files (`previous_files`)
        except the names in `keep` (this run replaces them)."""
        if self.previous is None:
            return
        (self.path / self.record_name).unlink(missing_ok=True)
        for target in self.previous_files():
            if target.name not in keep and target.is_file():
                target.unlink()
        self.previous = None

    def scratch(self, name: str) -> Path:
        """A private working directory inside the run directory (same file system, so its
        files can be renamed into place), removed by `publish` / `release`."""
        path = self.path / f"{STAGING_PREFIX}{os.getpid()}-{name}"
        shutil.rmtree(path, ignore_errors=True)
        path.mkdir()
        self._scratch.append(path)
        return path

    def publish(self, summary: dict, write_files, write_summary=None) -> list[Path]:
        """Write the run: `write_files(staging_dir)` writes its files (returning their paths),
        the previous run is cleared (`clear`), the files are renamed into place, then the
        record (summary.json: `summary` with `format` and `files`) last. write_summary:
        callable(path, summary) instead of the plain JSON writer (a streamed walk splices its
        long lists in; it must write through `publish_file`). Returns the paths written."""
        if self._lock_fd is None:
            raise RuntimeError("the run directory was released; take a new RunDirectory")
        if self.record_name is None:
            raise RuntimeError("publish needs a run directory with a record (record=...)")
        staging = self.scratch("files")
        written = [Path(p) for p in write_files(staging)]
        self.clear(keep={p.name for p in written})
        final = []
        for p in written:
            os.replace(p, self.path / p.name)
            final.append(self.path / p.name)
        files = sorted([p.name for p in final] + [self.record_name])
        summary.update(format=self.record_format, files=files)  # (the caller's copy too)
        (write_summary or write_json_atomically)(
            self.path / self.record_name, ordered_record(summary, self.record_format, files))
        self._remove_scratch()
        return [self.path / self.record_name, *final]

    def _remove_scratch(self) -> None:
        for path in self._scratch:
            shutil.rmtree(path, ignore_errors=True)
        self._scratch = []
