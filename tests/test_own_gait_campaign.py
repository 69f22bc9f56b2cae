"""campaign --gait PATH (`ControllerSpec.gait`): every run walks the gait file, campaign.json
records its path (`spec.gait`) and its sha256 (`spec.inputs.nominal_gait`), and --resume
refuses another gait file."""

from __future__ import annotations

import json
import shutil

from rabbit_cbf.cli import EXIT_BAD_ARGS, main
from rabbit_cbf.gaits.gait import GAITS_DIR, NOMINAL_FILE, file_sha256


def test_a_campaign_walks_and_records_its_gait_file(tmp_path, capsys):
    copy = tmp_path / "copy.json"
    shutil.copy(GAITS_DIR / NOMINAL_FILE, copy)
    base = ["campaign", "--seeds", "0", "--steps", "2", "--gaits", "nominal",
            "--controller", "clf-cbf-qp", "--jobs", "1"]
    assert main([*base, "--out", str(tmp_path / "shipped")]) in (0, 1)
    assert main([*base, "--gait", str(copy), "--out", str(tmp_path / "mine")]) in (0, 1)
    shipped, mine = (json.loads((tmp_path / d / "campaign.json").read_text())
                     for d in ("shipped", "mine"))
    assert shipped["spec"]["gait"] is None and mine["spec"]["gait"] == str(copy)
    assert mine["spec"]["inputs"]["nominal_gait"] == file_sha256(copy)
    for a, b in zip(shipped["runs"], mine["runs"]):  # the same gait: the same walks
        assert {k: v for k, v in a.items() if "wall" not in k} == \
            {k: v for k, v in b.items() if "wall" not in k}
    other = tmp_path / "other.json"
    record = json.loads(copy.read_text())
    record["made_by"]["note"] = "another file"
    other.write_text(json.dumps(record))
    capsys.readouterr()
    assert main([*base, "--gait", str(other), "--resume", "--out", str(tmp_path / "mine")]) \
        == EXIT_BAD_ARGS
    assert "gait differ" in capsys.readouterr().err
