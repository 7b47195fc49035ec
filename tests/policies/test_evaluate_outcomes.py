"""policies.evaluate scores a world that breaks mid-episode (NaN state) as ``solver_failure`` and counts it in
``nan_resets``, with the check every step (CPU) and every 16 steps (the GPU's interval); the other worlds keep the
outcomes they have without the fault."""

import json

import pytest

from policies import evaluate as ev

EPISODES, BROKEN_WORLD, BREAK_STEP = 8, 5, 40


def _evaluate(monkeypatch, tmp_path, name: str, check_interval: int, inject: bool) -> dict:
    real = ev.load_policy

    def load_policy(checkpoint, env):
        env.bad_check_interval = check_interval  # 16 = how often the env checks for broken worlds on the GPU
        policy, calls = real(checkpoint, env), [0]

        def act(obs):
            calls[0] += 1
            if inject and calls[0] == BREAK_STEP:
                env.sim._qvel[BROKEN_WORLD, 2] = float("nan")  # the simulator state of one world turns NaN
            return policy(obs)

        return act

    monkeypatch.setattr(ev, "load_policy", load_policy)
    path = tmp_path / f"{name}.json"
    ev.main(["--episodes", str(EPISODES), "--num-envs", str(EPISODES), "--seed", "3", "--json", str(path)])
    return json.loads(path.read_text())


@pytest.mark.parametrize("check_interval", [1, 16])
def test_a_world_broken_mid_episode_is_a_solver_failure(monkeypatch, tmp_path, check_interval):
    clean = _evaluate(monkeypatch, tmp_path, "clean", check_interval, inject=False)
    broken = _evaluate(monkeypatch, tmp_path, "broken", check_interval, inject=True)
    assert clean["nan_resets"] == 0 and clean["failure_reasons"]["solver_failure"] == 0
    assert broken["nan_resets"] == 1 and broken["failure_reasons"]["solver_failure"] == 1
    assert set(broken["failure_reasons"]) == set(ev.OUTCOMES)
    assert sum(broken["failure_reasons"].values()) == sum(clean["failure_reasons"].values()) == EPISODES
    # exactly one world changed its outcome (to solver_failure); the rest are scored as without the fault
    lost = {k: clean["failure_reasons"][k] - broken["failure_reasons"][k] for k in ev.FAILURE_REASONS}
    assert sorted(lost.values()) == [0] * (len(lost) - 1) + [1]
    strict_lost = round((clean["success_rate_strict"] - broken["success_rate_strict"]) * EPISODES)
    assert strict_lost == lost["success"]
    paper_lost = round((clean["success_rate_paper"] - broken["success_rate_paper"]) * EPISODES)
    assert paper_lost in (0, 1)
