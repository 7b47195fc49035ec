"""A failure inside a batch on the Exudyn crane with a faulty vendor FMU on boom_lift (conftest.FAULTS): every world's
scored episode ends at its first end (timeout or solver failure), a broken world counts once as ``solver_failure``,
what it plays after its reset is not scored (no outcome, no solver failure, no stderr line, no energy or pressure),
and the result's numbers agree with each other — in the Exudyn oracle, in ``transfer.evaluation.run_episodes`` and
in ``benchmarks/compare_fidelity.py``.

References: a healthy run (the same mapping without its switch, same seed) is the same up to the fault, so the
scored energy and peak pressure of a broken world are the healthy run's before the failing period; and, where the
batch's resets change the later initial states, a twin run of the faulty env, stepped by hand."""

from __future__ import annotations

import importlib.util
import json
import math
import pathlib
import re

import numpy as np
import pytest
import torch

from fidelity.episodes import OUTCOMES, SOLVER_FAILURE
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config, run_oracle
from fidelity.oracle import Oracle
from fidelity.task import TaskConfig
from transfer.evaluation import run_episodes

REPO = pathlib.Path(__file__).resolve().parents[2]
SHORT = 14  # control periods (1.26 s): the NaN-force world fails in periods 6 and 12, the fail-once one in period 12
DT = TaskConfig().control_dt_s
NAN_PERIOD = math.ceil(0.5 / DT)  # 6: 0.45–0.54 s
STEP_ERROR_PERIOD = math.ceil(1.0 / DT)  # 12: the FMU's doStep from t = 1 s on fails, in 0.99–1.08 s
LINE = "episode ended by solver failure: FMU failure: boom_lift FMU 'vendor_cylinder.fmu'"
NAN_MESSAGE = ("FMU failure: boom_lift FMU 'vendor_cylinder.fmu' output 'force' (rod.force_kN) is nan at t = 0.5 s: "
               "the FMU logged no message")
STEP_ERROR_MESSAGE = re.compile(r"FMU failure: boom_lift FMU 'vendor_cylinder\.fmu' doStep failed at t = 1 s: "
                                r".*solver failure in chamber A at t = 1 s \(test\.fail_at_s = 1\)")


def _env(mapping: pathlib.Path, n: int, steps: int, seed: int = 0) -> ExudynVecEnv:
    return ExudynVecEnv(n, make_sim_config("fmu", fmu_mapping=str(mapping)), workers=0,
                        task_config=TaskConfig(episode_steps=steps), seed=seed)


def _oracle_batch(mapping: pathlib.Path, n: int, steps: int, seed: int = 0) -> dict[str, np.ndarray]:
    """One oracle batch stepped by hand as ``run_oracle`` plays it: per period the pump energy (steps, n) and the
    chamber pressures after it (steps, n, 2, 6), and the outcome of the batch's last step."""
    env = _env(mapping, n, steps, seed)
    try:
        oracle = Oracle(n, env.device, env.spec, env.cfg.control_dt_s)
        env.reset()
        oracle.reset(torch.ones(n, dtype=torch.bool))
        e, p = [], []
        for _ in range(steps):
            env.step(oracle.act(env.sim.state()))
            e.append(env.sim.energy())
            p.append(env.sim.pressures())
        out = {k: v.numpy() for k, v in env.last_outcome.items()}
    finally:
        env.close()
    return {"energy": np.array(e), "pressures": np.array(p), **out}


def _counts(**nonzero: int) -> dict[str, int]:
    return {k: nonzero.get(k, 0) for k in OUTCOMES}


def _consistent(res: dict, scored_failures: int) -> None:
    """Outcomes, success rates and solver failures of a result agree with each other and with the episodes."""
    fr, n = res["failure_reasons"], res["episodes"]
    assert set(fr) == set(OUTCOMES) and sum(fr.values()) == n
    assert fr[SOLVER_FAILURE] == res["solver_failures"] == scored_failures
    assert res.get("nan_resets", scored_failures) == scored_failures
    assert round(res["success_rate_strict"] * n) == fr["success"]


def test_oracle_nan_force_counts_each_broken_world_once(faulty_fmu_mappings, capsys):
    """NaN force from 0.5 s, 2 worlds × 2 episodes of 1.26 s: each world breaks in period 6 and, rebuilt, again in
    period 12; the result has 2 solver failures (not 4), 2 stderr lines, and the energy and peak pressure of
    periods 1–5, those of the healthy run."""
    res = run_oracle(2, actuators="fmu", workers=0, num_envs=2, episode_steps=SHORT, progress=False,
                     fmu_mapping=str(faulty_fmu_mappings["nan_force"]))
    err = capsys.readouterr().err
    ref = _oracle_batch(faulty_fmu_mappings["healthy"], 2, SHORT)
    assert res["solver_failures"] == 2 and res["solver_failure_reasons"] == {NAN_MESSAGE: 2}
    assert err.count(LINE) == 2
    assert "2 more solver failure(s) in this batch, of worlds whose scored episode had ended" in err
    scored = slice(0, NAN_PERIOD - 1)  # periods 1–5; the failing period 6 has no energy (the world's step failed)
    assert res["hydraulic_energy_j"] == pytest.approx(ref["energy"][scored].sum(), rel=1e-9)
    _consistent(res, 2)
    assert res["failure_reasons"] == _counts(solver_failure=2)
    assert res["success_rate_paper"] == res["success_rate_strict"] == 0.0 and res["loaded_logs"] == 0
    assert res["hydraulic_energy_j"] < 0.8 * ref["energy"][:SHORT - 1].sum()
    assert res["peak_pressure_max_pa"] == pytest.approx(ref["pressures"][scored].max(), rel=1e-12)
    assert res["hydraulic_energy_per_loaded_log_j"] is None


def test_oracle_failure_once_never_scores_the_restarted_episode(faulty_fmu_mappings, capsys):
    """doStep error once after 1 s, 2 worlds × 2 full episodes (27 s): world 0 breaks in period 12 and, rebuilt,
    plays on (loading its log, unscored); world 1 never fails. The result: world 0 a solver failure, world 1 the
    healthy run's outcome; the energy that of world 1's episode and world 0's periods 1–11 (the healthy run's), per
    log loaded by world 1."""
    res = run_oracle(2, actuators="fmu", workers=0, num_envs=2, progress=False,
                     fmu_mapping=str(faulty_fmu_mappings["step_error_once"]))
    err = capsys.readouterr().err
    steps = res["episode_steps"]
    ref = _oracle_batch(faulty_fmu_mappings["healthy"], 2, steps)
    assert ref["success_paper"][1] and ref["success_strict"][1]  # the healthy world 1 loads its log
    energy = ref["energy"][:, 1].sum() + ref["energy"][:STEP_ERROR_PERIOD - 1, 0].sum()
    assert res["hydraulic_energy_j"] == pytest.approx(energy, rel=1e-9)
    assert res["success_rate_paper"] == res["success_rate_strict"] == 0.5 and res["loaded_logs"] == 1
    assert res["hydraulic_energy_per_loaded_log_j"] == pytest.approx(energy, rel=1e-9)
    _consistent(res, 1)
    assert res["failure_reasons"] == _counts(**{SOLVER_FAILURE: 1, OUTCOMES[int(ref["reason"][1])]: 1})
    assert list(res["solver_failure_reasons"].values()) == [1]
    assert STEP_ERROR_MESSAGE.match(next(iter(res["solver_failure_reasons"])))
    assert err.count(LINE) == 1 and "more solver failure" not in err
    peak = max(ref["pressures"][:steps - 1, 1].max(), ref["pressures"][:STEP_ERROR_PERIOD - 1, 0].max())
    assert res["peak_pressure_max_pa"] == pytest.approx(peak, rel=1e-12)


ACTION = torch.tensor([[0.3, 0.6, -0.4, 0.5, 0.2, 0.0]]).repeat(2, 1)  # every function moving, boom up


def _twin(mapping: pathlib.Path, batches: int) -> dict[str, object]:
    """The scored energy and peak pressure of ``run_episodes`` with the constant ACTION on 2 worlds, from a twin env
    stepped by hand: per world and batch, the periods up to its first episode end (energy: that period included;
    pressures: after the periods it still runs)."""
    env = _env(mapping, 2, SHORT)
    energy, peak = 0.0, 0.0
    try:
        env.set_stage(env.cfg.num_stages - 1)
        for _ in range(batches):
            env.reset()
            running = np.ones(2, dtype=bool)
            for _ in range(SHORT):
                _, _, done, _ = env.step(ACTION)
                energy += float(env.sim.energy()[running].sum())
                running &= ~done.numpy().astype(bool)
                if running.any():
                    peak = max(peak, float(env.sim.pressures()[running].max()))
    finally:
        env.close()
    return {"energy": energy, "peak": peak}


@pytest.mark.parametrize("fault,counts", [
    ("nan_force", _counts(solver_failure=4)),
    ("step_error_once", _counts(solver_failure=1, never_reached=3)),
])
def test_run_episodes_scores_each_world_once_per_batch(faulty_fmu_mappings, rearm_failure_once, capsys, fault,
                                                       counts):
    """transfer.evaluation.run_episodes (finetune's eval.json/report.json), 2 worlds × 4 episodes (2 batches) of
    1.26 s with a constant action: NaN force → 4 solver failures (a world breaks twice per batch), 4 stderr lines;
    doStep error once → 1 solver failure, the other 3 episodes never reach the log. nan_resets = solver_failures =
    failure_reasons[solver_failure]; energy and peak pressure of the scored episodes (the twin run's)."""
    mapping = faulty_fmu_mappings[fault]
    env = _env(mapping, 2, SHORT)
    try:
        metrics, traces = run_episodes(env, lambda obs: ACTION, 4)
    finally:
        env.close()
    err = capsys.readouterr().err
    assert metrics["nan_resets"] == metrics["solver_failures"] == counts[SOLVER_FAILURE]
    assert err.count(LINE) == counts[SOLVER_FAILURE]
    _consistent(metrics, counts[SOLVER_FAILURE])
    assert metrics["failure_reasons"] == counts and metrics["success_rate_paper"] == 0.0
    assert traces["p_gb"].shape == (2, SHORT, 3)
    rearm_failure_once()  # the twin fails where the evaluated env did
    twin = _twin(mapping, 2)
    assert metrics["hydraulic_energy_j"] == pytest.approx(twin["energy"], rel=1e-9)
    assert metrics["peak_pressure_max_pa"] == pytest.approx(twin["peak"], rel=1e-12)
    assert metrics["hydraulic_energy_per_loaded_log_j"] is None


def test_compare_fidelity_pools_the_scored_episodes(faulty_fmu_mappings, tmp_path):
    """benchmarks/compare_fidelity.py (run_episodes per seed, pooled): the shipped policy on exudyn-fmu with the
    NaN-force FMU, 2 seeds × 2 episodes of 1.26 s on 2 worlds: 4 solver failures in failure_reasons, nan_resets and
    solver_failures alike, no success."""
    spec = importlib.util.spec_from_file_location("compare_fidelity", REPO / "benchmarks" / "compare_fidelity.py")
    cf = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cf)
    out = tmp_path / "cmp.json"
    cf.main(["--checkpoint", str(REPO / "policies" / "checkpoints" / "dart_dr.pt"), "--fidelities", "exudyn-fmu",
             "--fmu-map", str(faulty_fmu_mappings["nan_force"]), "--episodes", "2", "--seeds", "0", "1",
             "--num-envs", "2", "--episode-steps", str(SHORT), "--workers", "0", "--json", str(out)])
    m = json.loads(out.read_text())["policies"]["lowfi"]["fidelities"]["exudyn-fmu"]
    assert m["episodes"] == 4 and m["solver_failures"] == m["nan_resets"] == 4
    _consistent(m, 4)
    assert m["failure_reasons"] == _counts(solver_failure=4) and m["success_rate_paper"] == 0.0
    assert m["hydraulic_energy_j"] > 0.0 and m["hydraulic_energy_per_loaded_log_j"] is None
