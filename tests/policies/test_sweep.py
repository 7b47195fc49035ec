"""Training runs side by side (policies.sweep) and the seed study on a tiny CPU budget."""

import json
import sys
from pathlib import Path

import pytest

from policies import sweep

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import ppo_seeds  # noqa: E402


def test_first_reaching_uses_a_running_mean():
    pts = [{"iteration": i, "env_steps": 100.0 * (i + 1), "wall_s": float(i), "strict": v}
           for i, v in enumerate([0.0, None, 1.0, 0.95, 0.9, 0.85, 0.9, 0.95])]
    # the first window of 3 values with mean >= 0.9: (1.0, 0.95, 0.9) ends at iteration 4
    assert sweep.first_reaching(pts, "strict", 0.9, window=3) == {"iteration": 4, "env_steps": 500.0, "wall_s": 4.0}
    assert sweep.first_reaching(pts, "strict", 0.99, window=3) is None


def test_seed_study_trains_evaluates_summarizes_and_resumes(tmp_path, capsys):
    runs, out = tmp_path / "runs", tmp_path / "seeds.json"
    argv = ["--device", "cpu", "--num-envs", "8", "--seeds", "3", "--stage-iterations", "1", "1", "--chunk", "1",
            "--eval-episodes", "4", "--runs", str(runs), "--json", str(out), "--", "--num-steps-per-env", "8"]
    assert ppo_seeds.main(argv) == 0
    data = json.loads(out.read_text())
    (row,) = data["seeds"]
    assert data["reward_variant"] == "grip-release" and data["commit"] and data["machine"]["cpu"]
    assert row["finished"] and row["env_steps"] == 2 * 8 * 8
    ev = row["evaluation"]
    assert ev["checkpoint"] == "best_stage1.pt" and sum(ev["failure_reasons"].values()) == 4
    assert [p["iteration"] for p in row["curve"]] == [0, 1] and row["curve"][1]["stage"] == 1
    assert data["seeds_meeting_goal"] == (
        f"{int(ev['success_rate_paper'] >= 0.94 and ev['success_rate_strict'] >= 0.9)} of 1")
    meta = json.loads((runs / "grip-release_s3" / "last.json").read_text())
    assert meta["reward_variant"] == "grip-release" and meta["seed"] == 3
    assert (tmp_path / "seeds.png").stat().st_size > 3000
    # rerun: the finished run and its evaluation are kept, the summary is the same
    mtime = (runs / "grip-release_s3" / ev["file"]).stat().st_mtime
    capsys.readouterr()
    assert ppo_seeds.main(argv) == 0
    assert "training" not in capsys.readouterr().out
    assert (runs / "grip-release_s3" / ev["file"]).stat().st_mtime == mtime
    again = json.loads(out.read_text())
    assert again["seeds"][0]["evaluation"] == ev


def test_seed_study_refuses_repeated_seeds(capsys):
    with pytest.raises(SystemExit) as exit_:
        ppo_seeds.main(["--device", "cpu", "--seeds", "1", "1"])
    assert exit_.value.code == 2 and "repeats a seed" in capsys.readouterr().err
