"""PPO hyper-parameters (rsl-rl-lib 5.x ``train_cfg``), starting from the paper's rl_games settings.

Paper (rl_games): γ 0.98, λ 0.95, lr 5e-4, clip 0.2, entropy 0.001, horizon 128, minibatch 2048, 8 epochs, 4096 envs,
MLP [256, 256, 64] tanh + LSTM 32. Here: the same γ/λ/clip/entropy/lr, an MLP actor and critic [256, 256, 128] ELU
with observation normalization, horizon 32 steps × num_envs per iteration (sample efficiency), 4 mini-batches ×
5 epochs, adaptive learning rate (KL target 0.01). Rewards are multiplied by ``reward_scale`` before PPO sees them
(r3 carries b³ = 1000, so raw returns reach 1e4 and their value-loss gradients would otherwise dominate the shared
gradient-norm clip); this does not change the optimal policy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass
class PPOConfig:
    num_steps_per_env: int = 32
    learning_rate: float = 5e-4
    gamma: float = 0.98
    lam: float = 0.95
    clip_param: float = 0.2
    entropy_coef: float = 0.001
    num_learning_epochs: int = 5
    num_mini_batches: int = 4
    value_loss_coef: float = 1.0
    max_grad_norm: float = 1.0
    schedule: str = "adaptive"
    desired_kl: float = 0.01
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256, 128])
    activation: str = "elu"
    init_std: float = 0.8
    reward_scale: float = 0.01
    save_interval: int = 25

    def train_cfg(self) -> dict:
        """The rsl-rl-lib 5.x runner configuration."""
        model = {"class_name": "MLPModel", "hidden_dims": list(self.hidden_dims), "activation": self.activation,
                 "obs_normalization": True}
        return {
            "num_steps_per_env": self.num_steps_per_env,
            "save_interval": self.save_interval,
            "obs_groups": {"actor": ["policy"], "critic": ["critic"]},
            "check_for_nan": False,  # the env resets broken worlds and returns finite obs/rewards; no per-step sync
            "logger": {"class_name": "policies.logging:CsvTensorboardWriter"},
            "algorithm": {
                "class_name": "PPO", "learning_rate": self.learning_rate, "num_learning_epochs": self.num_learning_epochs,
                "num_mini_batches": self.num_mini_batches, "schedule": self.schedule, "desired_kl": self.desired_kl,
                "gamma": self.gamma, "lam": self.lam, "entropy_coef": self.entropy_coef,
                "value_loss_coef": self.value_loss_coef, "clip_param": self.clip_param, "use_clipped_value_loss": True,
                "max_grad_norm": self.max_grad_norm, "optimizer": "adam",
                "normalize_advantage_per_mini_batch": False, "use_mixed_precision": False, "rnd_cfg": None,
                "symmetry_cfg": None, "share_cnn_encoders": False,
            },
            "actor": {**model, "distribution_cfg": {"class_name": "GaussianDistribution", "init_std": self.init_std,
                                                    "std_type": "scalar", "learn_std": True}},
            "critic": dict(model),
        }

    def as_dict(self) -> dict:
        return asdict(self)
