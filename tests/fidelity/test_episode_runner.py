"""fidelity.episodes.run_episodes is the one episode runner: the same seeded episodes give the same numbers through
every entry point, and a stateful actor's reset hook sees every world's episode start."""

import numpy as np
import pytest
import torch

from fidelity import episodes, oracle
from fidelity.episodes import OUTCOMES, SOLVER_FAILURE, run_episodes
from fidelity.lowfi.env import make_env
from fidelity.task import TaskConfig
from hydraulics.fatigue import count_cycles
from policies import evaluate
from transfer import evaluation

TIMING = ("wall_time_s", "real_time_factor")


def _same(a: dict, b: dict) -> None:
    assert {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}


def test_policy_scores_alike_through_policies_evaluate_and_transfer_evaluation():
    """The shipped policy on 8 episodes (2 batches of 4 worlds, seed 11): policies.evaluate.play_episodes and
    transfer.evaluation.run_episodes give the same result schema, number for number."""
    results = []
    for play in (lambda env, p: evaluate.play_episodes(env, p, 8, progress=False),
                 lambda env, p: evaluation.run_episodes(env, p, 8)[0]):
        env = make_env(4, device="cpu", seed=11)
        env.set_stage(env.cfg.num_stages - 1)
        results.append(play(env, evaluate.load_policy(evaluate.SHIPPED, env)))
    a, b = results
    _same(a, b)
    assert a["episodes"] == 8 and sum(a["failure_reasons"].values()) == 8 and set(a["failure_reasons"]) == set(OUTCOMES)
    assert round(a["success_rate_paper"] * 8) == a["loaded_logs"]
    assert a["nan_resets"] == a["solver_failures"] == 0 and a["mean_time_to_success_s"] is not None
    assert a["hydraulic_energy_j"] is None and a["peak_pressure_max_pa"] is None  # the servo env has no hydraulics


def test_the_oracle_cli_function_is_the_runner_with_the_oracle_actor():
    """python -m fidelity.oracle's run_oracle and the runner driving fidelity.oracle.OracleActor directly: the same
    8 episodes (2 batches of 4, seed 5), the same numbers."""
    via_cli = oracle.run_oracle(episodes=8, seed=5, num_envs=4, progress=False)
    env = make_env(4, device="cpu", seed=5)
    actor = oracle.OracleActor(oracle.Oracle(4, env.device, env.spec, env.cfg.control_dt_s), env)
    direct = run_episodes(env, actor, 8, reuse_fresh_worlds=True).to_dict()
    _same({k: via_cli[k] for k in direct}, direct)
    assert via_cli["episodes"] == 8 and via_cli["failure_reasons"]["success"] >= 6
    assert round(via_cli["success_rate_strict"] * 8) == via_cli["failure_reasons"]["success"]
    assert via_cli["failure_reasons"][SOLVER_FAILURE] == 0


class _Counting:
    """A constant actor whose reset hook records the masks it gets."""

    def __init__(self, env) -> None:
        self.env, self.resets = env, []

    def __call__(self, obs):
        return torch.zeros(self.env.num_envs, 6)

    def reset(self, mask):
        self.resets.append(mask.clone())


def test_a_stateful_actor_is_reset_per_world_when_its_episode_ends():
    """4 worlds, 20-step episodes, 2 batches; world 2 breaks at step 5 of the first batch: the hook gets every world
    at each batch start, world 2 alone after the step that ended its episode, the others at their timeouts (world 2's
    next episode runs on, unscored) and every world at the second batch's timeouts."""

    env = make_env(4, device="cpu", seed=2, task_config=TaskConfig(episode_steps=20))
    actor = _Counting(env)
    calls = [0]

    def act(obs):
        calls[0] += 1
        if calls[0] == 5:
            env.sim._qvel[2, 2] = float("nan")
        return actor(obs)

    act.reset = actor.reset
    res = run_episodes(env, act, 8)
    masks = [m.tolist() for m in actor.resets]
    every, broken, others = [True] * 4, [False, False, True, False], [True, True, False, True]
    assert masks == [every, broken, others, every, every]
    assert res.failure_reasons[SOLVER_FAILURE] == 1 and res.episodes == 8
    assert res.episode_outcome[2] == SOLVER_FAILURE and res.episode_outcome.count(SOLVER_FAILURE) == 1


def test_relief_arrivals_are_the_upward_crossings_of_the_relief_band(monkeypatch):
    """The hydraulic mujoco-warp env, one world, the oracle for 60 steps: the runner reports the pressures of a
    hydraulic env, and its relief arrivals per function are the samples that enter the band below the relief
    setting from below it, recounted from the traced pressures (world 0, every step of the scored episode). The
    setting is lowered to 8 MPa through the runner's look-up so that the short episode has arrivals to count."""


    relief = 8.0e6
    monkeypatch.setattr(episodes, "relief_pressure_pa", lambda env: relief)
    env = make_env(1, device="cpu", seed=3, task_config=TaskConfig(episode_steps=60), actuators="hydraulic")
    actor = oracle.OracleActor(oracle.Oracle(1, env.device, env.spec, env.cfg.control_dt_s), env)
    res = run_episodes(env, actor, 1, traces=True)
    d = res.to_dict()
    assert res.hydraulic and d["peak_pressure_max_pa"] > relief and d["relief_pressure_pa"] == relief
    at = res.traces["pressures"] >= relief - episodes.RELIEF_BAND_PA  # (T - 1, 2, 6)
    expected = at.copy()
    expected[1:] &= ~at[:-1]
    counts = expected.sum(axis=(0, 1))
    assert d["relief_arrivals"] == {fn: int(n) for fn, n in zip(episodes.FUNCTIONS, counts)}
    assert sum(d["relief_arrivals"].values()) > 0
    per_log = d["relief_arrivals_per_loaded_log"]
    assert (per_log is None) == (d["loaded_logs"] == 0)
    if per_log is not None:
        assert per_log == {fn: n / d["loaded_logs"] for fn, n in d["relief_arrivals"].items()}
    assert np.isfinite(d["hydraulic_energy_j"]) and d["hydraulic_energy_j"] > 0
    # pressure cycles: the rainflow count above 5 MPa of every chamber's traced samples of the scored episode
    cycles = [sum(count_cycles(res.traces["pressures"][:, c, j], episodes.PRESSURE_CYCLE_RANGE_PA)
                  for c in range(2)) for j in range(6)]
    assert d["pressure_cycles"] == {fn: n for fn, n in zip(episodes.FUNCTIONS, cycles)}
    assert d["pressure_cycle_range_pa"] == 5.0e6 and res.episode_pressure_cycles == [sum(cycles)]
    assert sum(cycles) > 0
    if d["loaded_logs"]:
        assert d["pressure_cycles_per_loaded_log_total"] == pytest.approx(sum(cycles) / d["loaded_logs"])


def test_a_servo_env_counts_no_relief_arrivals():
    env = make_env(1, device="cpu", seed=3)
    d = run_episodes(env, lambda obs: torch.zeros(1, 6), 1).to_dict()
    assert d["relief_arrivals"] is None and d["relief_arrivals_per_loaded_log"] is None
    assert d["pressure_cycles"] is None and d["pressure_cycles_per_loaded_log_total"] is None
