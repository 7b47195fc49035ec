"""benchmarks/energy_comparison.py: two policies on the same Exudyn-hydraulic episodes, savings against the first,
goals, and refusals before any work."""

import json
import sys
from argparse import Namespace
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

import energy_comparison as ec  # noqa: E402

DART = ROOT / "policies" / "checkpoints" / "dart_dr.pt"
PPO = ROOT / "policies" / "checkpoints" / "ppo_hydraulic.pt"


def row(energy, relief, cycles, paper=1.0, strict=1.0):
    return {"energy_per_loaded_log_j": energy, "relief_arrivals_per_loaded_log": relief,
            "pressure_cycles_per_loaded_log": cycles, "success_rate_paper": paper, "success_rate_strict": strict}


def test_savings_and_goals_against_the_reference():
    goals = Namespace(goal_energy=0.3, goal_success_points=2.0, goal_relief=0.5, goal_cycles=0.5)
    c = ec.compare_with(row(600e3, 40.0, 200.0), row(400e3, 10.0, 120.0, paper=0.985), goals)
    assert c["saved"] == pytest.approx({"energy": 1 / 3, "relief": 0.75, "cycles": 0.4})
    assert c["success_points"]["paper"] == pytest.approx(-1.5) and c["success_within_goal"]
    assert c["goals_met"] == {"energy": True, "relief": True, "cycles": False} and not c["all_goals_met"]
    # an energy saving bought with more than 2 points of success does not count
    assert not ec.compare_with(row(600e3, 40.0, 200.0), row(300e3, 1.0, 1.0, strict=0.97), goals)["goals_met"]["energy"]
    assert ec.reduction(None, 1.0) is None and ec.reduction(0.0, 1.0) is None


def test_two_policies_on_the_same_exudyn_episodes(tmp_path):
    out = tmp_path / "ec.json"
    assert ec.main(["--checkpoints", str(DART), str(PPO), "--episodes", "1", "--num-envs", "1", "--workers", "0",
                    "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    ref, other = data["policies"]
    assert data["fidelity"] == "exudyn-hydraulic" and data["commit"] and data["command"]
    for r in (ref, other):
        assert sum(r["failure_reasons"].values()) == 1 and r["peak_pressure_max_pa"] > 1e6
        if r["loaded_logs"]:
            assert r["energy_per_loaded_log_j"] > 0 and r["pressure_cycles_per_loaded_log"] >= 0
    (c,) = data["comparisons"]
    assert c["checkpoint"] == str(PPO) and set(c["goals_met"]) == {"energy", "relief", "cycles"}
    assert "per loaded log" in out.with_suffix(".md").read_text()


@pytest.mark.parametrize("argv, message", [
    (["--checkpoints", str(DART)], "at least one policy"),
    (["--checkpoints", str(DART), str(PPO), "--episodes", "4", "--num-envs", "8"], "more than --episodes"),
    (["--checkpoints", str(DART), str(PPO), "--num-envs", "16", "--workers", "1"], "worker"),
    (["--checkpoints", str(DART), "missing.pt"], "missing.pt"),
])
def test_bad_input_is_refused_before_any_work(argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        ec.main([*argv, "--json", str(tmp_path / "x.json")])
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
