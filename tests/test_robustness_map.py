"""robustness-map: a campaign per point of a grid of two walk options, resumable, and its
input checks."""

from __future__ import annotations

import json

import pytest

from rabbit_cbf.cli import EXIT_BAD_ARGS, main
from rabbit_cbf.figures.studies import landed_grid
from rabbit_cbf.runs.robustness_map import MAP_NAME, parse_axis

MAP = ["robustness-map", "--x", "mass-scale=1.0:1.1:2", "--y", "friction-scale=1.0:1.3:2",
       "--seeds", "0", "--steps", "2", "--gaits", "nominal", "--controller", "clf-cbf-qp",
       "--jobs", "1"]
"""2 x 2 points of one 2-step walk of the nominal gait: a few seconds."""


def _status(argv) -> int:
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own refusals
        return exc.code


def _points(record: dict) -> list:
    keep = ("variant", "x", "y", "campaign", "steps_landed", "steps_planned", "runs_completed",
            "runs", "failures_by_reason")
    return [{k: p[k] for k in keep} for p in record["points"]]


def test_a_map_runs_every_point_twice_with_compare_and_draws_them(tmp_path, capsys):
    out = tmp_path / "map"
    status = main([*MAP, "--estimator", "momentum", "--compare", "estimator=none", "--out",
                   str(out)])
    assert status in (0, 1)
    record = json.loads((out / MAP_NAME).read_text())
    assert record["status"] == "done" and len(record["points"]) == 8
    assert [v["label"] for v in record["variants"]] == ["estimator momentum", "estimator none"]
    assert record["x"] == {"option": "mass-scale", "values": [1.0, 1.1]}
    for point in record["points"]:
        campaign = json.loads((out / point["campaign"]).read_text())
        spec = campaign["spec"]
        assert spec["estimator"] == ("momentum" if point["variant"] == 0 else "none")
        error = spec["model_error"] or {}
        assert error.get("mass_scale", 1.0) == point["x"]
        assert error.get("friction_scale", 1.0) == point["y"]
        assert point["steps_planned"] == 2
    grid, failures = landed_grid(record, 1)
    assert grid.shape == (2, 2) and 0 <= grid.min() <= grid.max() <= 1
    assert (out / "map.png").stat().st_size > 10_000
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("map: [8/8] estimator none: mass-scale 1.1, friction-scale 1.3")
               for line in lines)


def test_a_map_resumes_and_never_redoes_a_finished_point(tmp_path, capsys):
    """A map stopped after some points (here: the last point's campaign and its entry
    removed, as a kill leaves it) finishes with the same command: the finished points are
    read, only the missing one runs, and map.json equals one that ran without a stop."""
    out = tmp_path / "map"
    main([*MAP, "--out", str(out)])
    first = json.loads((out / MAP_NAME).read_text())
    last = first["points"][-1]
    (out / last["campaign"]).unlink()
    stopped = dict(first, status="running", points=first["points"][:-1])
    (out / MAP_NAME).write_text(json.dumps(stopped))
    kept = {p["campaign"]: (out / p["campaign"]).stat().st_mtime_ns for p in stopped["points"]}
    capsys.readouterr()
    main([*MAP, "--out", str(out)])
    lines = capsys.readouterr().out.splitlines()
    assert sum("done before, kept" in line for line in lines) == 3
    again = json.loads((out / MAP_NAME).read_text())
    assert again["status"] == "done" and _points(again) == _points(first)
    for campaign, mtime in kept.items():
        assert (out / campaign).stat().st_mtime_ns == mtime  # never rerun, never rewritten


def test_a_map_in_out_of_other_options_is_refused(tmp_path, capsys):
    out = tmp_path / "map"
    main([*MAP, "--out", str(out)])
    before = (out / MAP_NAME).read_bytes()
    other = [a if a != "friction-scale=1.0:1.3:2" else "friction-scale=1.0:1.5:2" for a in MAP]
    assert main([*other, "--out", str(out)]) == EXIT_BAD_ARGS
    assert "is another map (y differs)" in capsys.readouterr().err
    assert (out / MAP_NAME).read_bytes() == before


@pytest.mark.parametrize("change, message", [
    (("--x", "stiffness=1:2:3"), "--stiffness is not an option walk takes"),
    (("--x", "seeds=0:3:4"), "--seeds is not an option walk takes"),
    (("--x", "mass-scale=1:2"), "an axis is OPTION=START:STOP:N"),
    (("--x", "mass-scale=1:2:1"), "N from 2 to 25"),
    (("--x", "gaits=1:2:3"), "--gaits is not a number"),
    (("--x", "mass-scale=-1:1:3"), "mass_scale must be a finite number > 0"),
    (("--x", "delay-ticks=0:5:6"), "--delay-ticks 4: choose from 0, 1, 2, 3"),
    (("--x", "delay-ticks=0:1:3"), "--delay-ticks takes whole numbers"),
    (("--x", "friction-scale=1:2:2"), "--x and --y both vary --friction-scale"),
    (("--compare", "estimator=kalman"), "--estimator kalman: choose from none, momentum"),
    (("--compare", "mass-scale=1.2"), "--compare mass-scale: it is an axis of the map"),
    (("--compare", "estimator"), "--compare is OPTION=VALUE"),
    (("--mass-scale", "1.2"), "--mass-scale is an axis of the map; do not give it"),
])
def test_bad_map_input_is_refused_before_anything_runs(tmp_path, capsys, change, message):
    out = tmp_path / "map"
    argv = [*MAP, *change, "--out", str(out)]
    assert _status(argv) == EXIT_BAD_ARGS
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_an_axis_is_n_evenly_spaced_values():
    assert parse_axis("mass-scale=0.7:1.3:7") == ("mass-scale",
                                                   (0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3))
    assert parse_axis("--friction-scale=0.5:1.5:5")[1] == (0.5, 0.75, 1.0, 1.25, 1.5)
