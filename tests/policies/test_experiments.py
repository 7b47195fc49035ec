"""The paper-experiment scripts run end to end on a tiny CPU budget and write their tables."""

import json
import sys
from pathlib import Path

import pytest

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
    # with this seed the 2 iterations end no episode (training is seeded, so always the same): no outcome → None,
    # not a made-up 0 (the numbers are tested on a written log below)
    assert row["train_reach_rate"] is None and row["train_grasp_rate"] is None
    assert (tmp_path / "cc_grasp.png").exists()
    # configurations trained in parallel processes are merged into one table
    other = json.loads(out.read_text())
    other["rows"] = [{**row, "config": "r1+r2+r3", "w": 5.0, "success_rate_paper": 0.5,
                      "success_rate_strict": 0.25}]
    (tmp_path / "part2.json").write_text(json.dumps(other))
    curriculum_comparison.main(["--merge", str(out), str(tmp_path / "part2.json"), "--json", str(tmp_path / "m.json")])
    merged = json.loads((tmp_path / "m.json").read_text())
    assert len(merged["rows"]) == 2 and [p["file"] for p in merged["parts"]] == [str(out), str(tmp_path / "part2.json")]
    assert merged["conclusion"]["ranking"][0]["config"] == "r1+r2+r3" and merged["commit"]
    assert merged["conclusion"]["cells_total"] == 2 and merged["conclusion"]["complete"]
    table = (tmp_path / "m.md").read_text()
    assert "| r1+r2+r3 | 5 | 1 | 0.500 |" in table and "| r1r2r3 | 10 | 1 |" in table
    meta = json.loads((tmp_path / "runs" / "grip-release" / "r1r2r3_w10_s0" / "last.json").read_text())
    assert data["entropy_coef"] == 0.005 and meta["entropy_coef"] == 0.005 and meta["ppo"]["entropy_coef"] == 0.005
    ckpt = tmp_path / "runs" / "grip-release" / "r1r2r3_w10_s0" / "best_stage0.pt"
    gout = tmp_path / "gen.json"
    generalization.main(["--checkpoint", str(ckpt), "--episodes", "4", "--device", "cpu", "--json", str(gout),
                         "--only", "nominal", "log radius -50 %", "rough terrain (cubes ≤ 0.3 m)"])
    rows = json.loads(gout.read_text())["rows"]
    assert [r["scenario"] for r in rows] == ["nominal", "log radius -50 %", "rough terrain (cubes ≤ 0.3 m)"]
    assert rows[1]["paper_success"] == 0.18 and all(r["episodes"] == 4 for r in rows)


def test_curriculum_conclusion_ranks_with_intervals_and_names_pending_cells():
    rows = [{"config": "r1r2+r3", "w": w, "seed": s, "success_rate_strict": v}
            for (w, s), v in zip([(1, 0), (1, 1), (10, 0), (10, 1)], [0.90, 0.94, 0.92, 0.96])]
    rows += [{"config": "r1r2r3", "w": w, "seed": s, "success_rate_strict": v}
             for (w, s), v in zip([(1, 0), (1, 1), (10, 0), (10, 1)], [0.10, 0.20, 0.0, 0.30])]
    c = curriculum_comparison.conclusion(rows, cells_total=8)
    assert c["complete"] and [e["config"] for e in c["ranking"]] == ["r1r2+r3", "r1r2r3"]
    lo, hi = c["ranking"][0]["ci95"]
    assert lo < 0.93 < hi and c["ranking"][0]["mean_strict"] == pytest.approx(0.93)
    m = c["margin_strict"]
    assert m["difference"] == pytest.approx(0.78) and m["ci95"][0] > 0 and "ahead" in c["text"]
    close = curriculum_comparison.conclusion(rows[:2] + [{**rows[4], "success_rate_strict": 0.93},
                                                         {**rows[5], "success_rate_strict": 0.91}], cells_total=12)
    assert "not distinguishable" in close["text"] and "incomplete: 4 of 12" in close["text"]
    assert not close["complete"]


def test_curriculum_learning_progress_from_training_log(tmp_path):
    """Reach and grasp shares come from the exclusive outcome columns of the last 10 % of iterations."""
    import csv

    cols = ["iteration", "Train/mean_reward", "a_l", "outcome/never_reached", "outcome/never_grasped",
            "outcome/pushed_out_of_reach"]
    run = tmp_path / "runs" / "paper" / "r1r2+r3_w5_s1"
    run.mkdir(parents=True)
    with open(run / "metrics.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols)
        for i in range(20):  # the last 2 rows count: never_reached 0.2/0.4, never_grasped 0.3, pushed 0.1
            late = i >= 18
            w.writerow([i, 100.0 if late else 0.0, 0.5 if late else 0.0, (0.2 if i == 18 else 0.4) if late else 1.0,
                        0.3 if late else 0.0, 0.1 if late else 0.0])
    prog = curriculum_comparison.learning_progress(run / "metrics.csv")
    assert prog["train_reach_rate"] == pytest.approx(0.7) and prog["train_grasp_rate"] == pytest.approx(0.3)
    assert prog["final_return_scaled"] == pytest.approx(100.0) and prog["train_a_l"] == pytest.approx(0.5)
    part = tmp_path / "part.json"
    part.write_text(json.dumps({"benchmark": "curriculum_comparison", "rows": [
        {"config": "r1r2+r3", "w": 5.0, "seed": 1, "success_rate_paper": 0.0, "success_rate_strict": 0.0,
         "final_return_scaled": 1.0}]}))
    out = tmp_path / "m.json"
    curriculum_comparison.main(["--merge", str(part), "--refresh-from-runs", "--runs", str(tmp_path / "runs"),
                                "--json", str(out)])
    (row,) = json.loads(out.read_text())["rows"]
    assert row["train_grasp_rate"] == pytest.approx(0.3) and row["final_return_scaled"] == pytest.approx(100.0)
    assert "| r1r2+r3 | 5 | 1 | 0.000 | 0.000 | 100 | 0.700 | 0.300 |" in (tmp_path / "m.md").read_text()
    with pytest.raises(SystemExit):  # a row whose run folder is missing is an error, not a silent blank
        curriculum_comparison.main(["--merge", str(part), "--refresh-from-runs", "--runs", str(tmp_path / "none"),
                                    "--json", str(out)])


def test_curriculum_comparison_passes_start_states_to_every_run(tmp_path):
    out = tmp_path / "cc.json"
    curriculum_comparison.main(["--configs", "r1r2+r3", "--w", "10", "--seeds", "0", "--iterations", "2",
                                "--num-envs", "8", "--episodes", "4", "--chunk", "1", "--device", "cpu",
                                "--start-state-episodes", "8", "--start-state-fraction", "0.4",
                                "--runs", str(tmp_path / "runs"), "--json", str(out)])
    data = json.loads(out.read_text())
    assert data["start_states"] == {"episodes": 8, "fraction": 0.4, "phase": "grasp"}
    meta = json.loads((tmp_path / "runs" / "grip-release" / "r1r2+r3_w10_s0" / "last.json").read_text())
    assert meta["start_states"]["fraction"] == 0.4 and meta["start_states"]["phase"] == "grasp"
    assert meta["start_states"]["states"] < meta["start_states"]["recorded_states"]  # grasp phase only
