"""Every gait file read back is checked before it is trusted: the nominal gait (`Gait.load`),
the gait libraries (`GaitLibrary.load`) and the crouch library (`CrouchLibrary.load`).

Each test writes a corrupted copy of a shipped file into tmp_path and checks that loading it
raises one error (GaitFileError for a gait, GaitLibraryError for a library) whose message
names the file, the field and the command that rebuilds the file, and that the CLI refuses
it with exit 2 and one line before anything is simulated.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

import pytest

from rabbit_cbf.errors import GaitFileError, GaitLibraryError
from rabbit_cbf.gaits.gait import GAITS_DIR, Gait
from rabbit_cbf.gaits.library import GaitLibrary, LIBRARY_FILES
from rabbit_cbf.gaits.crouch import CROUCH_FILE, CrouchLibrary

NOMINAL_FILE = GAITS_DIR / "nominal.json"
LIBRARY_FILE = LIBRARY_FILES["standard"][0]


def corrupted(tmp_path: Path, source: Path, mutate=None, text: str | None = None,
              name: str | None = None) -> Path:
    """A copy of shipped file `source` in tmp_path, its record changed in place by
    `mutate(record)` (or its text replaced by `text`)."""
    path = tmp_path / (name or source.name)
    if text is None:
        record = json.loads(source.read_text())
        if mutate is not None:
            mutate(record)
        text = json.dumps(record)  # (NaN and inf as JSON's NaN / Infinity: json.loads reads them)
    path.write_text(text)
    return path


def one_line(capsys) -> str:
    """The one line the CLI printed on stderr."""
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


# ------------------------------------------------------------------ the shipped files

def test_the_shipped_gait_files_load_validated_with_their_sha256(tmp_path):
    """The nominal gait, both libraries and the crouch library pass every check; each loaded
    file records its sha256 (a campaign's provenance); a verbatim copy loads the same (so a
    corrupted copy below fails for its corruption, not for being a copy)."""
    from rabbit_cbf.gaits.gait import file_sha256

    def sha(path):
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()

    gait = Gait.load()
    assert gait.alpha.shape == (4, 6) and gait.step_length == pytest.approx(0.45)
    assert gait.sha256 == sha(NOMINAL_FILE) == file_sha256(NOMINAL_FILE)
    copy = corrupted(tmp_path, NOMINAL_FILE, text=NOMINAL_FILE.read_text())
    assert Gait.load(copy).sha256 == gait.sha256
    # Gait stays a frozen dataclass other code builds directly with the old fields.
    built = Gait(**{k: v for k, v in gait.__dict__.items() if k != "sha256"})
    assert built.sha256 is None
    with pytest.raises(AttributeError):
        gait.sha256 = "0" * 64
    for name, (path, _) in LIBRARY_FILES.items():
        library = GaitLibrary.load(name)
        assert library.sha256 == sha(path)
        assert library.converged.any() and (library.c_out[library.converged] > 0).all()
    standard = GaitLibrary.load()
    library_copy = corrupted(tmp_path, LIBRARY_FILE, text=LIBRARY_FILE.read_text())
    assert GaitLibrary.load(library_copy).sha256 == standard.sha256
    crouch = CrouchLibrary.load(standard)
    assert crouch.sha256 == sha(CROUCH_FILE) and len(crouch.levels) >= 1
    crouch_copy = corrupted(tmp_path, CROUCH_FILE, text=CROUCH_FILE.read_text())
    assert CrouchLibrary.load(standard, crouch_copy).sha256 == crouch.sha256


# ------------------------------------------------------------------ the nominal gait

def _drop(key):
    return lambda r: r.pop(key)


def _set(key, value):
    return lambda r: r.__setitem__(key, value)


NOMINAL_FAULTS = {
    "truncated": (None, "is not valid JSON"),
    "missing key": (_drop("period"), "period is missing"),
    "alpha wrong shape": (lambda r: r["alpha"].pop(), "alpha has shape (3, 6)"),
    "alpha ragged": (lambda r: r["alpha"][2].pop(), "alpha is ragged"),
    "NaN in q_plus": (lambda r: r["q_plus"].__setitem__(1, math.nan), "q_plus is not finite"),
    "theta_bounds reversed": (lambda r: r["theta_bounds"].reverse(),
                              "theta_bounds must increase"),
    "negative period": (_set("period", -0.9), "period is -0.9"),
    "speed a string": (_set("speed", "0.5"), "speed is a string"),
    "not an object": ("[]", "holds a list"),
}


@pytest.mark.parametrize("fault", list(NOMINAL_FAULTS))
def test_a_broken_nominal_gait_is_refused_naming_the_file_and_field(tmp_path, monkeypatch,
                                                                    fault):
    """The default gait file (GAITS_DIR / nominal.json) truncated, with a key missing, an
    alpha of the wrong shape, a NaN, ...: one GaitFileError naming the file, the field and
    `make gait` (today: a JSONDecodeError or KeyError traceback, or accepted)."""
    mutate, expected = NOMINAL_FAULTS[fault]
    text = NOMINAL_FILE.read_text()
    if fault == "truncated":
        path = corrupted(tmp_path, NOMINAL_FILE, text=text[: len(text) // 2])
    elif isinstance(mutate, str):
        path = corrupted(tmp_path, NOMINAL_FILE, text=mutate)
    else:
        path = corrupted(tmp_path, NOMINAL_FILE, mutate)
    monkeypatch.setattr("rabbit_cbf.gaits.gait.GAITS_DIR", tmp_path)  # the default path
    with pytest.raises(GaitFileError) as caught:
        Gait.load()
    message = str(caught.value)
    assert str(path) in message and expected in message and "make gait" in message, message


def test_a_missing_nominal_gait_names_make_gait(tmp_path, monkeypatch):
    """Still a FileNotFoundError (the CLI's OSError handler: exit 2), and a GaitFileError."""
    monkeypatch.setattr("rabbit_cbf.gaits.gait.GAITS_DIR", tmp_path)
    with pytest.raises(GaitFileError, match="nominal.json does not exist.*make gait") as caught:
        Gait.load()
    assert isinstance(caught.value, FileNotFoundError)


def test_a_library_given_as_the_gait_is_refused(tmp_path):
    """A gait library is no gait: said so, and no rebuild over the library is offered."""
    with pytest.raises(GaitFileError, match="is a gait library, not a gait file") as caught:
        Gait.load(LIBRARY_FILE)
    assert f"--out {LIBRARY_FILE}" not in str(caught.value)


def test_the_cli_refuses_a_broken_nominal_gait_with_one_line(tmp_path, monkeypatch, capsys):
    """rabbit-cbf walk with a truncated nominal.json: exit 2, one line naming the file,
    nothing simulated."""
    from rabbit_cbf.cli import EXIT_BAD_ARGS, main

    text = NOMINAL_FILE.read_text()
    path = corrupted(tmp_path, NOMINAL_FILE, text=text[: len(text) // 2])
    monkeypatch.setattr("rabbit_cbf.gaits.gait.GAITS_DIR", tmp_path)
    out = tmp_path / "out"
    assert main(["walk", "--steps", "1", "--out", str(out)]) == EXIT_BAD_ARGS
    line = one_line(capsys)
    assert str(path) in line and "make gait" in line, line
    assert not (out / "summary.json").exists()


def test_make_gait_writes_the_gait_file_whole_or_not_at_all(tmp_path, monkeypatch, full_disk):
    """gaitopt.design writes through `outputs.write_json_atomically`: a write that fails
    half-way leaves the previous gait file whole (today it is left truncated)."""
    import gaitopt.design as gait_design

    record = json.loads(NOMINAL_FILE.read_text())
    record["made_by"]["note"] = "rewritten by the test"
    monkeypatch.setattr(gait_design, "design_gait", lambda *a, **k: record)  # no IPOPT
    out = corrupted(tmp_path, NOMINAL_FILE, text=NOMINAL_FILE.read_text())
    assert gait_design.main(["--out", str(out), "--quiet"]) == 0
    assert Gait.load(out).record == record
    previous = out.read_bytes()

    full_disk()  # every write_text from here on: half its data, then ENOSPC
    record["made_by"]["note"] = "a second rewrite that fails"
    with pytest.raises(OSError, match="No space left on device"):
        gait_design.main(["--out", str(out), "--quiet"])
    monkeypatch.undo()
    assert out.read_bytes() == previous  # the previous gait, whole
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temp file left


# ------------------------------------------------------------------ the gait libraries

def _nan_alpha(r):
    r["transitions"][17]["alpha"][2][3] = math.nan


def _narrow_alpha(r):
    r["transitions"][17]["alpha"] = [row[:5] for row in r["transitions"][17]["alpha"]]


LIBRARY_FAULTS = {
    "missing step_grid": (_drop("step_grid"), "step_grid is missing"),
    "NaN alpha": (_nan_alpha, "transitions[17].alpha is not finite"),
    "reversed step_grid": (lambda r: r["step_grid"].reverse(), "step_grid must increase"),
    "reversed speed_grid": (lambda r: r["speed_grid"]["0.45"].reverse(),
                            'speed_grid["0.45"] must increase'),
    "alpha wrong shape": (_narrow_alpha, "transitions[17].alpha has shape (4, 5)"),
    "transitions a dict": (lambda r: r.__setitem__("transitions", dict(
        enumerate(r["transitions"]))), "transitions is an object, expected a list"),
    "c_in off the speed grid": (lambda r: r["transitions"][5].__setitem__("c_in", 0.8),
                                "transitions[5].c_in is 0.8"),
    "L_next off the step grid": (lambda r: r["transitions"][5].__setitem__("L_next", 0.33),
                                 "transitions[5].L_next is 0.33"),
    "a transition missing": (lambda r: r["transitions"].pop(40),
                             "transitions has 299 transitions, expected 300"),
    "theta_bounds reversed": (lambda r: r["transitions"][3]["theta_bounds"].reverse(),
                              "transitions[3].theta_bounds must increase"),
    "c_out zero": (lambda r: r["transitions"][3].__setitem__("c_out", 0),
                   "transitions[3].c_out is 0"),
    "periodic dq_plus short": (lambda r: r["periodic"][3]["dq_plus"].pop(),
                               "periodic[3].dq_plus has shape (4,)"),
    "model_hash not a string": (lambda r: r["made_by"].__setitem__("model_hash", None),
                                "made_by.model_hash is null"),
}


@pytest.mark.parametrize("fault", list(LIBRARY_FAULTS))
def test_a_broken_gait_library_is_refused_naming_the_file_and_field(tmp_path, fault):
    """A user's library file with a key missing, a NaN, a reversed grid, an alpha of the
    wrong shape, transitions as a dict, ...: one GaitLibraryError naming the file, the field
    and the command that rebuilds the file (today: a KeyError / IndexError traceback, numpy's
    "could not broadcast", or accepted and failing later as a robot "failure")."""
    mutate, expected = LIBRARY_FAULTS[fault]
    shipped = json.loads(LIBRARY_FILE.read_text())["transitions"]
    assert shipped[3]["converged"] and shipped[17]["converged"]  # (else alpha is not read)
    path = corrupted(tmp_path, LIBRARY_FILE, mutate, name="mine.json")
    with pytest.raises(GaitLibraryError) as caught:
        GaitLibrary.load(path)
    message = str(caught.value)
    assert str(path) in message and expected in message, message
    assert "python -m gaitopt.library --grid" in message and f"--out {path}" in message


@pytest.mark.parametrize("fault", ["truncated", "not JSON"])
def test_a_truncated_gait_library_names_the_file_and_its_command(tmp_path, fault):
    text = LIBRARY_FILE.read_text()
    path = corrupted(tmp_path, LIBRARY_FILE, name="mine.json",
                     text=text[: len(text) // 3] if fault == "truncated" else "garbage\n")
    with pytest.raises(GaitLibraryError, match="is not valid JSON") as caught:
        GaitLibrary.load(path)
    assert str(path) in str(caught.value) and f"--out {path}" in str(caught.value)


def test_the_nominal_gait_given_as_a_library_is_not_offered_for_overwriting(tmp_path, capsys):
    """--library rabbit_cbf/gaits/nominal.json: said to be a gait file, not a library; no
    advice to write a library over it (today: "run: python -m gaitopt.library --grid
    A:B --out rabbit_cbf/gaits/nominal.json")."""
    from rabbit_cbf.cli import EXIT_BAD_ARGS, main
    from rabbit_cbf.gaits.library import library_file

    relative = os.path.relpath(NOMINAL_FILE)
    for given in (relative, str(NOMINAL_FILE)):
        with pytest.raises(GaitLibraryError) as caught:
            GaitLibrary.load(given)
        message = str(caught.value)
        assert "is a gait file, not a gait library" in message, message
        assert "python -m gaitopt.library" in message and "standard / wide" in message
        assert f"--out {given}" not in message and "--out rabbit_cbf/gaits/nominal.json" \
            not in message, message
    # No shipped file but a library is ever the --out of a rebuild command.
    for shipped in (NOMINAL_FILE, CROUCH_FILE):
        for given in (shipped, os.path.relpath(shipped)):
            assert shipped.name not in library_file(given)[1]
    assert library_file(LIBRARY_FILE)[1] == "make gait-library"
    out = tmp_path / "o"
    assert main(["walk", "--scenario", "footholds", "--steps", "1", "--library", relative,
                 "--out", str(out)]) == EXIT_BAD_ARGS
    line = one_line(capsys)
    assert "is a gait file, not a gait library" in line
    assert "--out rabbit_cbf/gaits/nominal.json" not in line
    assert not (out / "summary.json").exists()


@pytest.mark.parametrize("fault", ["NaN alpha", "reversed step_grid", "alpha wrong shape"])
def test_the_cli_refuses_a_broken_library_before_walking(tmp_path, capsys, fault):
    """rabbit-cbf walk --library BAD: exit 2, exactly one line on stderr naming the file,
    and nothing simulated (no summary.json)."""
    from rabbit_cbf.cli import EXIT_BAD_ARGS, main

    bad = corrupted(tmp_path, LIBRARY_FILE, LIBRARY_FAULTS[fault][0], name="bad.json")
    out = tmp_path / "o"
    assert main(["walk", "--scenario", "footholds", "--steps", "1", "--library", str(bad),
                 "--out", str(out)]) == EXIT_BAD_ARGS
    line = one_line(capsys)
    assert str(bad) in line and LIBRARY_FAULTS[fault][1] in line, line
    assert not (out / "summary.json").exists()


# ------------------------------------------------------------------ the crouch library

def _crouch_inf(r):
    r["levels"][0]["tables"]["within"][4]["alpha"][0][0] = math.inf


CROUCH_FAULTS = {
    "missing table": (lambda r: r["levels"][1]["tables"].pop("leave"),
                      "levels[1].tables.leave is missing"),
    "inf alpha": (_crouch_inf, "levels[0].tables.within[4].alpha is not finite"),
    "missing head_max": (lambda r: r["levels"][0].pop("head_max"),
                         "levels[0].head_max is missing"),
    "reversed enter speeds": (lambda r: r["levels"][0]["enter_speed_grid"]["0.45"].reverse(),
                              'levels[0].enter_speed_grid["0.45"] must increase'),
    "periodic alpha a number": (lambda r: r["levels"][0]["periodic"][1].__setitem__("alpha", 3),
                                "levels[0].periodic[1].alpha is the number 3"),
    "levels empty": (_set("levels", []), "levels is empty"),
}


@pytest.mark.parametrize("fault", list(CROUCH_FAULTS))
def test_a_broken_crouch_library_is_refused_naming_the_file_and_field(tmp_path, fault):
    mutate, expected = CROUCH_FAULTS[fault]
    path = corrupted(tmp_path, CROUCH_FILE, mutate)
    with pytest.raises(GaitLibraryError) as caught:
        CrouchLibrary.load(GaitLibrary.load(), path)
    message = str(caught.value)
    assert str(path) in message and expected in message and "make crouch-library" in message, \
        message
