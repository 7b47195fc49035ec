"""The scripted oracle loads logs through the policy's action interface (fixed seeds, CPU)."""

import json

from fidelity import oracle


def test_oracle_loads_logs_on_fixed_seed_set():
    result = oracle.run_oracle(episodes=32, seed=123, device="cpu", num_envs=32, progress=False)
    assert result["episodes"] == 32
    assert result["success_rate_strict"] >= 0.8, result  # the bar is >= 80 % strict over >= 256
    assert result["success_rate_paper"] >= result["success_rate_strict"] - 0.05
    assert sum(result["failure_reasons"].values()) == 32


def test_oracle_cli_writes_json(tmp_path):
    out = tmp_path / "o.json"
    oracle.main(["--episodes", "4", "--seed", "5", "--json", str(out)])
    data = json.loads(out.read_text())
    for key in ("episodes", "success_rate_paper", "success_rate_strict", "failure_reasons"):
        assert key in data
    assert 0.0 <= data["success_rate_strict"] <= 1.0 and data["episodes"] == 4
