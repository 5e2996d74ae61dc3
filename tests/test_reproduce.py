"""`udeslung reproduce --smoke`: the whole study pipeline with tiny settings (the
figures are not judged here; `--smoke` is documented in docs/reproduce.md)."""

import json

import pytest

from udeslung.cli import main


@pytest.mark.slow
def test_reproduce_smoke_runs_every_step(tmp_path):
    out = tmp_path / "study"
    assert main(["--quiet", "reproduce", "--smoke", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    names = [s["name"] for s in summary["steps"]]
    assert names == ["data", "data_closed_loop", "data_mass", "paper_direct", "paper_ude",
                     "paper_ude_closed_loop", "generalise_train", "generalise_eval",
                     "cable_mass_train", "cable_mass_eval", "engine_check", "gradcheck", "sweep", "control"]
    truth_data = {"data_closed_loop", "data_mass"}  # the smoke steps train on the flatness circle
    assert all(s["status"] == ("not run in smoke mode" if s["name"] in truth_data else "ok")
               for s in summary["steps"]), summary["steps"]
    targets = [t for s in summary["steps"] for t in s.get("targets", [])]
    assert len(targets) == summary["targets_total"] >= 15
    assert all(t["value"] is not None for t in targets), [t for t in targets if t["value"] is None]
    report = (out / "report.md").read_text()
    assert "paper_ude" in report and "![loss.png](paper_ude/loss.png)" in report
    assert (out / "paper_ude" / "metrics.json").exists()
    assert (out / "gradcheck" / "report.png").exists()
