"""The scripted oracle loads a log in the Exudyn forwarder with the hydraulic crane (grasp, lift, carry, release)."""

from __future__ import annotations

from fidelity.exudyn.env import run_oracle


def test_oracle_loads_a_log_with_hydraulic_actuators():
    res = run_oracle(1, actuators="hydraulic", workers=0, seed=0, progress=False)  # ≈ 15 s on one core
    assert res["episodes"] == 1
    assert res["solver_failures"] == 0
    assert res["success_rate_paper"] == 1.0  # the log centre ends within 0.82 m of the bunk target
    assert res["failure_reasons"]["never_grasped"] == 0
    assert res["peak_pressure_max_pa"] <= 26.0e6 * (1 + 1e-9)  # relief respected


def test_memoryless_oracle_loads_logs_with_hydraulic_actuators():
    """The state-only oracle (the imitation expert that labels Exudyn states when fine-tuning) grasps and loads on the
    hydraulic machine too: before its descent hysteresis it never grasped in 38 of 64 episodes (seed 1), bobbing
    above the log; 4 worlds seed 1 had 3 such failures."""
    res = run_oracle(4, actuators="hydraulic", workers=2, seed=1, num_envs=4, progress=False, memoryless=True)
    assert res["memoryless"] is True and res["solver_failures"] == 0
    assert res["failure_reasons"]["never_grasped"] == 0, res["failure_reasons"]
    assert res["success_rate_paper"] >= 0.75, res
