"""The paper-experiment scripts run end to end on a tiny CPU budget and write their tables."""

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import curriculum_comparison  # noqa: E402
import generalization  # noqa: E402


def test_curriculum_comparison_and_generalization(tmp_path):
    out = tmp_path / "cc.json"
    curriculum_comparison.main(["--configs", "r1r2r3", "--w", "10", "--seeds", "0", "--iterations", "2",
                                "--num-envs", "8", "--episodes", "4", "--chunk", "1", "--device", "cpu",
                                "--runs", str(tmp_path / "runs"), "--json", str(out)])
    data = json.loads(out.read_text())
    (row,) = data["rows"]
    assert row["config"] == "r1r2r3" and row["w"] == 10 and 0 <= row["success_rate_paper"] <= 1
    assert (tmp_path / "cc_success.png").stat().st_size > 3000 and "r1r2r3" in (tmp_path / "cc.md").read_text()
    # configurations trained in parallel processes are merged into one table
    other = json.loads(out.read_text())
    other["rows"] = [{**row, "config": "r1+r2+r3", "w": 5.0, "success_rate_paper": 0.5}]
    (tmp_path / "part2.json").write_text(json.dumps(other))
    curriculum_comparison.main(["--merge", str(out), str(tmp_path / "part2.json"), "--json", str(tmp_path / "m.json")])
    merged = json.loads((tmp_path / "m.json").read_text())
    assert len(merged["rows"]) == 2 and merged["merged_from"] == [str(out), str(tmp_path / "part2.json")]
    table = (tmp_path / "m.md").read_text()
    assert "| r1+r2+r3 | 5 | 1 | 0.500 |" in table and "| r1r2r3 | 10 | 1 |" in table
    ckpt = tmp_path / "runs" / "r1r2r3_w10_s0" / "best_stage0.pt"
    gout = tmp_path / "gen.json"
    generalization.main(["--checkpoint", str(ckpt), "--episodes", "4", "--device", "cpu", "--json", str(gout),
                         "--only", "nominal", "log radius -50 %", "rough terrain (cubes ≤ 0.3 m)"])
    rows = json.loads(gout.read_text())["rows"]
    assert [r["scenario"] for r in rows] == ["nominal", "log radius -50 %", "rough terrain (cubes ≤ 0.3 m)"]
    assert rows[1]["paper_success"] == 0.18 and all(r["episodes"] == 4 for r in rows)
