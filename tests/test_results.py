"""docs/results.md is generated from the shipped campaign files (`rabbit-cbf results`): a
rebuild from them equals the committed page (and the README's headline block), a missing row
names the make target that writes it, and the headline goes only between the README's
markers."""

from __future__ import annotations

import json
import shutil

import pytest

from rabbit_cbf.cli import main
from rabbit_cbf.runs import ControllerSpec, TerrainSpec, WalkSpec
from rabbit_cbf.runs.campaign import CampaignSpec, run_campaign
from rabbit_cbf.runs.results import (CAMPAIGNS_DIR, HEADLINE_END, HEADLINE_START, MAPS, NO_DATE,
                                     README_FILE, RESULTS_FILE, SECTIONS, readme_with_headline,
                                     results_text, row_date, write_results)

ROWS = [row for section in SECTIONS for row, _ in section.rows]


def test_the_committed_results_are_the_shipped_campaigns():
    """docs/results.md rebuilt from docs/results/campaigns/ equals the committed one (rebuild
    it with `make results`, never by hand); so does the README's headline block, if the
    README has the markers (else the rebuild leaves the README as it is)."""
    text, headline = results_text(CAMPAIGNS_DIR)
    assert text == RESULTS_FILE.read_text(), "docs/results.md is stale: run make results"
    readme = README_FILE.read_text()
    assert readme_with_headline(readme, headline) == readme, \
        "the README's headline table is stale: run make results"
    for section in SECTIONS:
        for row, label in section.rows:
            record = json.loads((CAMPAIGNS_DIR / row / "campaign.json").read_text())
            assert label in text and f"`{record['command']}`" in text


MAP = ["robustness-map", "--x", "mass-scale=1.0:1.1:2", "--y", "friction-scale=1.0:1.1:2",
       "--seeds", "0", "--steps", "1", "--gaits", "nominal", "--jobs", "1"]
"""The smallest map: 2 x 2 points of one one-step walk."""


@pytest.fixture(scope="module")
def campaigns(tmp_path_factory):
    """A campaigns directory with every row (the same one-seed, one-step campaign in each),
    and beside it (maps/) every map (the same small map)."""
    root = tmp_path_factory.mktemp("results") / "campaigns"
    for name, _, _ in MAPS:
        main([*MAP, "--out", str(root.parent / "maps" / name)])
    spec = CampaignSpec(WalkSpec(TerrainSpec("footholds"), ControllerSpec("clf-cbf-qp",
                                                                          "nominal"), steps=1),
                        (0,))
    run_campaign(spec, root / ROWS[0], jobs=1, progress=None, figure=False,
                 command="rabbit-cbf campaign --seeds 0 --steps 1 --gaits nominal")
    for row in ROWS[1:]:
        (root / row).mkdir()
        shutil.copy(root / ROWS[0] / "campaign.json", root / row / "campaign.json")
    return root


def test_the_page_has_its_contents_sections_commands_and_dates(campaigns, tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"intro\n{HEADLINE_START}\nold table\n{HEADLINE_END}\nmore\n")
    text = write_results(tmp_path / "results.md", campaigns, readme)
    assert (tmp_path / "results.md").read_text() == text
    record = json.loads((campaigns / ROWS[0] / "campaign.json").read_text())
    for title in ("Headline", "1. Footholds", "2. Under a ceiling",
                  "3. Model error, with and without the estimator",
                  "6. Robustness map: mass x friction"):
        assert f"\n## {title}\n" in text
    assert "![mass-friction](results/maps/mass-friction/map.png)" in text
    assert "| 1.1 | 100 | 100 |" in text  # a map's grid, the top row first
    assert "- [1. Footholds](#1-footholds)" in text
    assert text.count("`rabbit-cbf campaign --seeds 0 --steps 1 --gaits nominal`") == len(ROWS)
    assert row_date(record) != NO_DATE
    for row in ROWS:
        assert f"- `{row}`: {row_date(record)}, `rabbit-cbf campaign" in text
    assert "| steps 1, gaits nominal |" in text  # the options column
    after = readme.read_text()
    assert after.startswith(f"intro\n{HEADLINE_START}\nRandom footholds, 1 seeds x 1 steps")
    assert after.endswith(f"\n{HEADLINE_END}\nmore\n") and "old table" not in after
    assert "| the gait library with barriers | [0.25, 0.60] m, 4 cm | 1/1 (100.0%) |" in after
    unmarked = tmp_path / "unmarked.md"
    unmarked.write_text("no markers here\n")
    write_results(tmp_path / "results.md", campaigns, unmarked)
    assert unmarked.read_text() == "no markers here\n"


def test_a_row_without_a_start_date_says_so():
    assert row_date({"sessions": [{"started_utc": "2026-12-17T20:56:01+00:00"}]}) == \
        "2026-12-17 20:56 UTC"
    assert row_date({"sessions": [{"wall_time_s": 1.0, "runs": 1}]}) == NO_DATE


@pytest.mark.parametrize("row, target", [("library-wide", "make campaigns"),
                                         ("ceiling-nominal", "make ceiling-campaigns"),
                                         ("robust-delay-1", "make robustness-campaigns"),
                                         ("robust-mujoco-nominal", "make mujoco-campaigns")])
def test_a_missing_row_names_the_make_target_that_writes_it(campaigns, tmp_path, capsys, row,
                                                            target):
    partial = tmp_path / "campaigns"
    shutil.copytree(campaigns, partial)
    shutil.copytree(campaigns.parent / "maps", tmp_path / "maps")
    shutil.rmtree(partial / row)
    out = tmp_path / "results.md"
    assert main(["results", "--out", str(out), "--campaigns", str(partial), "--readme",
                 str(tmp_path / "README.md")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and str(partial / row / "campaign.json") in lines[0]
    assert f"`{target}` writes it" in lines[0] and not out.exists()


def test_results_of_other_campaigns_leave_the_repositorys_readme_alone(campaigns, tmp_path):
    """--readme defaults to the repository's README only for the shipped campaigns: a page
    built from a directory of one's own never rewrites the committed headline."""
    before = README_FILE.read_bytes()
    assert main(["results", "--out", str(tmp_path / "results.md"), "--campaigns",
                 str(campaigns)]) == 0
    assert (tmp_path / "results.md").is_file()
    assert README_FILE.read_bytes() == before
