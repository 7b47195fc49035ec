"""``python -m fidelity.exudyn --oracle`` prints a short summary; the full result goes to --json (or --print-json)."""

from __future__ import annotations

import json

import fidelity.exudyn.env as exudyn_env
from fidelity.task import FAILURE_REASONS

RESULT = {
    "episodes": 50, "actuators": "fmu", "success_rate_paper": 0.98, "success_rate_strict": 1.0,
    "ci95_paper": [0.895, 0.996], "ci95_strict": [0.929, 1.0],
    "failure_reasons": {**dict.fromkeys(FAILURE_REASONS, 0), "success": 49, "pushed_out_of_reach": 1},
    "solver_failures": 0, "peak_pressure_max_pa": 26.0e6, "hydraulic_energy_per_loaded_log_j": 213.4e3,
    "real_time_factor": 11.7, "wall_time_s": 41.0,
}


def _fake_run(*args, **kwargs) -> dict:
    return dict(RESULT)


def test_summary_instead_of_json(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(exudyn_env, "run_oracle", _fake_run)
    out = tmp_path / "oracle.json"
    exudyn_env.main(["--oracle", "--episodes", "50", "--json", str(out)])
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and lines[-1] == f"wrote {out}"
    assert lines[0] == ("exudyn oracle, fmu actuators, 50 episodes: paper 0.980 (95 % CI 0.90–1.00), "
                        "strict 1.000 (95 % CI 0.93–1.00)")
    assert "strict can exceed paper" in lines[1]
    assert "pushed_out_of_reach 1" in lines[2] and "213.4 kJ" in lines[2] and "26.0 MPa" in lines[2]
    full = json.loads(out.read_text())
    assert full["success_rate_paper"] == 0.98 and full["command"].startswith("python -m fidelity.exudyn --oracle")


def test_print_json_keeps_the_full_result_on_stdout(monkeypatch, capsys):
    monkeypatch.setattr(exudyn_env, "run_oracle", _fake_run)
    exudyn_env.main(["--oracle", "--print-json"])
    assert json.loads(capsys.readouterr().out)["failure_reasons"]["success"] == 49
