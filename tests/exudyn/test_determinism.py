"""Same seed → same episode: an env that already played other episodes replays a seed exactly as an env built
with that seed (Exudyn ideal / hydraulic / FMU back-ends and the low-fi mujoco-warp env on the CPU).

Each test plays seed S on a freshly built env (the episode drawn at construction), then episodes of other seeds,
then ``reset(seed=S)`` and S again, driven by the scripted oracle, and asserts bit-identical observations (and,
for the hydraulic back-ends, chamber pressures). The worlds run deterministic CPU code in this process, so any
difference means that some state survived the reset (for Exudyn: the loads the co-simulation hook writes, which
the solver's initialization reads before the first hook call of an episode).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fidelity.env import Randomization
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.lowfi.env import make_env
from fidelity.oracle import Oracle
from fidelity.task import TaskConfig

SEED = 7
STEPS = 30  # control steps of the replayed episode (2.7 s: the crane swings towards the log)
OTHER = ((1, 60), (2, 20))  # (seed, control steps) of the episodes in between; the last one ends mid-motion


def _play(env, oracle: Oracle, steps: int, seed: int | None) -> tuple[torch.Tensor, np.ndarray | None]:
    """Observations (steps + 1, N, 53) and, if the sim has hydraulics, chamber pressures (steps, N, 2, 6) Pa of one
    oracle-driven episode; ``seed=None`` plays the episode the env drew at construction."""
    obs = env.get_observations()["policy"] if seed is None else env.reset(seed)["policy"]
    oracle.reset(torch.ones(env.num_envs, dtype=torch.bool, device=env.device))
    out, press = [obs.clone()], []
    for _ in range(steps):
        obs, _, done, _ = env.step(oracle.act(env.sim.state()))
        assert not bool(done.any()), "the episode must not end inside the compared window"
        out.append(obs["policy"].clone())
        if getattr(getattr(env.sim, "cfg", None), "actuation", None) is not None and \
                env.sim.cfg.actuation.backend != "ideal":
            press.append(np.array(env.sim.pressures(), copy=True))
    return torch.stack(out), (np.stack(press) if press else None)


def _replay_after_others(env) -> tuple[tuple, tuple, torch.Tensor]:
    oracle = Oracle(env.num_envs, env.device, env.spec, env.cfg.control_dt_s)
    first = _play(env, oracle, STEPS, None)
    others = [_play(env, oracle, n, s)[0] for s, n in OTHER]
    again = _play(env, oracle, STEPS, SEED)
    return first, again, others[0]


def _assert_same_episode(first, again, other) -> None:
    obs_a, p_a = first
    obs_b, p_b = again
    moved = float((obs_a[-1] - obs_a[0]).abs().max())
    assert moved > 0.05, f"the oracle barely moved the crane (max |Δobs| {moved}): the test would be vacuous"
    assert not torch.equal(other[0], obs_a[0]), "another seed must start from another state"
    diff = float((obs_a - obs_b).abs().max())
    assert torch.equal(obs_a, obs_b), f"seed {SEED} replayed after other episodes differs: max |Δobs| = {diff}"
    if p_a is not None:
        assert p_a.max() > 1e6, "the hydraulic back-end reports chamber pressures"
        np.testing.assert_array_equal(p_a, p_b)


@pytest.mark.parametrize("backend", ["ideal", "hydraulic", "fmu"])
def test_exudyn_same_seed_same_episode_after_other_episodes(backend):
    env = ExudynVecEnv(1, make_sim_config(backend), workers=0, task_config=TaskConfig(), seed=SEED)
    try:
        first, again, other = _replay_after_others(env)
    finally:
        env.close()
    _assert_same_episode(first, again, other)


def test_lowfi_mjwarp_same_seed_same_episode_after_other_episodes():
    # randomized worlds (log size, friction, ground height, actuator rate limits and lags): every reset also
    # re-samples and applies the per-world parameters
    rnd = Randomization(log_radius_scale=(0.8, 1.2), friction_scale=(0.7, 1.3), ground_z_m=(-0.1, 0.1),
                        actuator_rate_scale=(0.7, 1.0), actuator_lag_s=(0.0, 0.2), nominal_fraction=0.25)
    env = make_env(16, "cpu", "mjwarp", seed=SEED, randomization=rnd)
    first, again, other = _replay_after_others(env)
    _assert_same_episode(first, again, other)
