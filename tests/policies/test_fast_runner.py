"""FastPPO (policies.fast_runner) runs rsl-rl's PPO update: on the CPU (eager path) the weights after an update are
bit-identical to rsl-rl's ``PPO.update`` from the same state, and the device-side adaptive learning rate follows
rsl-rl's Python rule exactly."""

import copy

import pytest
import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from policies.config import PPOConfig
from policies.fast_runner import FastPPO, adaptive_learning_rate, use_fast_ppo

N, OBS, ACT = 32, 53, 6
torch.set_num_threads(1)  # small CPU ops: threads only contend (see infra.host.configure_torch_threads)


class RandomEnv(VecEnv):
    """Seeded random observations, rewards and episode ends (the update does not care where samples come from)."""

    def __init__(self) -> None:
        self.num_envs, self.num_actions, self.max_episode_length = N, ACT, 20
        self.device, self.cfg = torch.device("cpu"), {}
        self.episode_length_buf = torch.zeros(N, dtype=torch.long)
        self.gen = torch.Generator().manual_seed(5)

    def _obs(self) -> TensorDict:
        o = torch.randn(N, OBS, generator=self.gen) * 3 + 1
        return TensorDict({"policy": o, "critic": o.clone()}, batch_size=[N])

    def get_observations(self) -> TensorDict:
        return self._obs()

    def step(self, actions):
        rew = actions.square().sum(1) * -0.1 + torch.rand(N, generator=self.gen)
        done = (torch.rand(N, generator=self.gen) < 0.05).long()
        return self._obs(), rew, done, {"time_outs": done.bool() & (torch.rand(N, generator=self.gen) < 0.5)}


def _runner(schedule: str) -> OnPolicyRunner:
    torch.manual_seed(0)
    cfg = PPOConfig(num_steps_per_env=16, schedule=schedule, learning_rate=1e-3).train_cfg()
    return OnPolicyRunner(RandomEnv(), cfg, log_dir=None, device="cpu")


def _rollout(runner: OnPolicyRunner) -> None:
    obs = runner.env.get_observations()
    with torch.inference_mode():
        for _ in range(runner.cfg["num_steps_per_env"]):
            actions = runner.alg.act(obs)
            obs, rew, done, extras = runner.env.step(actions)
            runner.alg.process_env_step(obs, rew, done, extras)
        runner.alg.compute_returns(obs)


def _state(alg) -> list[torch.Tensor]:
    return [p.detach().clone() for p in (*alg.actor.parameters(), *alg.critic.parameters())] + \
        [alg.actor.obs_normalizer._mean.clone(), alg.actor.obs_normalizer._std.clone()]


@pytest.mark.parametrize("schedule", ["adaptive", "fixed"])
def test_eager_update_is_bit_identical_to_rsl_rl(schedule):
    runner = _runner(schedule)
    _rollout(runner)
    runner.alg.train_mode()
    alg_fast = copy.deepcopy(runner.alg)
    torch.manual_seed(11)
    losses_ref = runner.alg.update()
    alg_fast.__class__ = FastPPO
    alg_fast._fast_init(use_cuda_graph=True)  # no CUDA here: the eager path
    torch.manual_seed(11)
    losses_fast = alg_fast.update()
    assert alg_fast.last_update_mode == "eager"
    for a, b in zip(_state(runner.alg), _state(alg_fast)):
        assert torch.equal(a, b)
    assert alg_fast.learning_rate == runner.alg.learning_rate
    if schedule == "adaptive":
        assert runner.alg.learning_rate != 1e-3  # the schedule acted (the comparison above is not vacuous)
    for k in losses_ref:
        assert losses_fast[k] == pytest.approx(losses_ref[k], rel=1e-5, abs=1e-7)
    # a second iteration, after the optimizer has state
    _rollout(runner)
    alg_fast.storage = copy.deepcopy(runner.alg.storage)
    torch.manual_seed(12)
    runner.alg.update()
    torch.manual_seed(12)
    alg_fast.update()
    for a, b in zip(_state(runner.alg), _state(alg_fast)):
        assert torch.equal(a, b)


def test_device_learning_rate_rule_matches_rsl_rl():
    desired = 0.01
    for lr0 in (1e-5, 3.3e-5, 5e-4, 6.7e-3, 1e-2):
        for kl in (0.0, -1e-4, 1e-4, 0.005, 0.00499, 0.0051, 0.0199, 0.02, 0.0201, 0.5):
            lr = lr0
            kl_t = torch.tensor(kl, dtype=torch.float32)
            if kl_t > desired * 2.0:
                lr = max(1e-5, lr / 1.5)
            elif kl_t < desired / 2.0 and kl_t > 0.0:
                lr = min(1e-2, lr * 1.5)
            got = adaptive_learning_rate(torch.tensor(lr0, dtype=torch.float64), kl_t, desired)
            assert float(got) == lr, (lr0, kl)


def test_checkpoint_keeps_rsl_rl_form(tmp_path):
    runner = _runner("adaptive")
    use_fast_ppo(runner)
    _rollout(runner)
    runner.alg.update()
    path = tmp_path / "m.pt"
    runner.save(str(path))
    plain = _runner("adaptive")  # stock rsl-rl runner loads it
    plain.load(str(path))
    assert plain.alg.learning_rate == runner.alg.learning_rate
    assert all(g["capturable"] is False
               for g in torch.load(path, weights_only=False)["optimizer_state_dict"]["param_groups"])
    for a, b in zip(_state(runner.alg), _state(plain.alg)):
        assert torch.equal(a, b)
