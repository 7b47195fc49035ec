"""PPO hyper-parameters (rsl-rl-lib 5.x ``train_cfg``), starting from the paper's rl_games settings.

Paper (rl_games): γ 0.98, λ 0.95, lr 5e-4, clip 0.2, entropy 0.001, horizon 128, minibatch 2048, 8 epochs, 4096 envs,
MLP [256, 256, 64] tanh + LSTM 32. Here: the same γ/λ/clip/entropy/lr, an MLP actor and critic [256, 256, 128] ELU
with observation normalization, horizon 32 steps × num_envs per iteration (sample efficiency), 4 mini-batches ×
5 epochs, adaptive learning rate (KL target 0.01). Rewards are multiplied by ``reward_scale`` before PPO sees them
(r3 carries b³ = 1000, so raw returns reach 1e4 and their value-loss gradients would otherwise dominate the shared
gradient-norm clip); this does not change the optimal policy.

:class:`TrainConfig` holds the settings of a ``policies.train`` run that shape its result (stored with the run, and
a resume must repeat them), :class:`TrainControl` those that only say where it is written and when it pauses; the
command line of ``policies.train`` is made from their fields (:func:`infra.cli.add_options`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from fidelity.machine import PAPER_MACHINE_FILE, machine_file
from fidelity.task import REWARD_STAGES, REWARD_VARIANTS
from infra import cli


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
                "class_name": "PPO", "learning_rate": self.learning_rate,
                "num_learning_epochs": self.num_learning_epochs,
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


@dataclass
class TrainConfig:
    """The settings of a ``policies.train`` run that shape its result: stored with the run (``progress.json`` →
    ``config``, the checkpoint metadata); a resume must repeat them."""

    reward: str = cli.option("r1r2+r3", choices=tuple(REWARD_STAGES))
    """reward configuration"""
    reward_variant: str = cli.option("paper", choices=tuple(REWARD_VARIANTS))
    """terms added to the configuration: paper (as published), release (r4: pays for a log released at rest in the
    bunk), grip-release (r4 and rg: both jaws on the log), grip-release-energy (r4, rg and re: minus the pump
    energy, --energy-weight per kJ; hydraulic actuators), grip-release-energy-relief (also rr: minus --relief-weight
    per chamber at relief after a control period; hydraulic actuators)"""
    w: float = cli.option(10.0, type=cli.positive_float)
    """weighting factor b (= w)"""
    energy_weight: float = cli.option(10.0, type=cli.nonnegative_float)
    """with an energy-aware --reward-variant (grip-release-energy; needs --actuators hydraulic): reward subtracted
    per kJ of pump energy in a control period"""
    relief_weight: float = cli.option(100.0, type=cli.nonnegative_float)
    """with a relief-aware --reward-variant (grip-release-energy-relief; needs --actuators hydraulic): reward
    subtracted per chamber (of 12) at the relief setting after a control period"""
    num_envs: int = cli.option(4096, type=cli.positive_int)
    """simulated worlds per process"""
    seed: int = cli.option(0, type=cli.nonnegative_int)
    """seed of the weights, the action noise, the mini-batches and the episodes (rank r of a data-parallel run:
    seed + r)"""
    stage_iterations: list[int] = cli.option(default_factory=lambda: [150, 250], type=cli.positive_int, nargs="+")
    """iterations per curriculum stage (one value = same for all)"""
    chunk: int = cli.option(25, type=cli.positive_int)
    """iterations between checkpoints / best-model checks"""
    num_steps_per_env: int | None = cli.option(None, type=cli.positive_int)
    """PPO horizon per iteration in control steps (default: PPOConfig's)"""
    mini_batches: int | None = cli.option(None, type=cli.positive_int)
    """PPO mini-batches per epoch (default: PPOConfig's)"""
    lr: float | None = cli.option(None, type=cli.positive_float)
    """PPO learning rate (default: PPOConfig's)"""
    schedule: str | None = cli.option(None, choices=("adaptive", "fixed"))
    """learning-rate schedule (adaptive: KL-targeted, may raise lr to 1e-2; fixed for fine-tuning)"""
    desired_kl: float | None = cli.option(None, type=cli.positive_float)
    """KL target of the adaptive schedule (default: PPOConfig's)"""
    entropy_coef: float | None = cli.option(None, type=cli.nonnegative_float)
    """PPO entropy bonus coefficient (default: PPOConfig's)"""
    start_stage: int = cli.option(0, type=cli.nonnegative_int)
    """begin at this curriculum stage (only with --init-from: the warm start stands in for the skipped stages)"""
    critic_warmup: int = cli.option(0, type=cli.nonnegative_int)
    """first N iterations train only the critic (use with --init-from; the actor weights stay, its observation
    normalizer keeps adapting)"""
    init_from: Path | None = cli.option(None, type=Path)
    """start the actor from this checkpoint (e.g. policies.pretrain's behaviour clone)"""
    init_critic: bool = cli.option(False)
    """with --init-from: also take the critic (and its normalizer) from that checkpoint, e.g. when continuing a PPO
    policy on the same reward"""
    init_std: float | None = cli.option(None, type=cli.float_in(0.0, 2.0, low_open=True))
    """with --init-from: reset the action std to this"""
    adapt_actor_normalizer: bool = cli.option(False)
    """with --init-from: let the actor's observation normalizer keep adapting (default: frozen)"""
    start_state_episodes: int = cli.option(0, type=cli.nonnegative_int)
    """record the scripted oracle's states in this many nominal episodes and restart a share of the training
    episodes from them (exploration aid; 0 = the paper's resets only)"""
    start_state_fraction: float = cli.option(0.3, type=cli.float_in(0.0, 1.0, low_open=True))
    """with --start-state-episodes: share of the episodes restarted from a recorded state"""
    start_state_phase: str = cli.option("grasp", choices=("grasp", "all"))
    """restart from the oracle's states at the log before the lift (grasp), or from any of them"""
    machine: Path = cli.option(PAPER_MACHINE_FILE, type=machine_file, metavar="FILE")
    """machine file (TOML) describing the crane, bunk and log; see docs/machines.md (recorded by name and content
    hash)"""
    dr: bool = cli.option(False)
    """domain randomization (log size/mass, friction, ground)"""
    actuator_dr: bool = cli.option(False)
    """slow-actuator randomization (set-point rate limit and lag per crane function, for hydraulics)"""
    hydraulic_dr: bool = cli.option(False)
    """hydraulic parameter randomization (pump flow, load-sensing margin, oil bulk modulus, valve bandwidth,
    friction; policies.envs.HYDRAULIC_DR; needs --actuators hydraulic)"""
    actuators: str = cli.option("servo", choices=("servo", "hydraulic"))
    """joint position servos, or the crane's hydraulic functions (valves, cylinders, motors, the load-sensing pump)
    driving the joints"""
    device: str = cli.option("cuda", choices=("cpu", "cuda"))
    """where the environment and the networks run (a GPU computes other rounding than the CPU)"""

    def ppo(self) -> PPOConfig:
        """:class:`PPOConfig` with this run's overrides (a setting left at None keeps PPOConfig's value) and a
        checkpoint every :attr:`chunk` iterations."""
        ppo = PPOConfig()
        if self.num_steps_per_env:
            ppo = replace(ppo, num_steps_per_env=self.num_steps_per_env)
        if self.mini_batches:
            ppo = replace(ppo, num_mini_batches=self.mini_batches)
        if self.lr:
            ppo = replace(ppo, learning_rate=self.lr)
        if self.schedule:
            ppo = replace(ppo, schedule=self.schedule)
        if self.desired_kl:
            ppo = replace(ppo, desired_kl=self.desired_kl)
        if self.entropy_coef is not None:
            ppo = replace(ppo, entropy_coef=self.entropy_coef)
        return replace(ppo, save_interval=self.chunk)


@dataclass
class TrainControl:
    """The settings of a ``policies.train`` command that leave its result as it is: where it is written, whether an
    earlier run there is deleted, when it pauses, how many processes it launches."""

    out: Path = cli.option(type=Path)
    """the run's folder (rerun the same command to resume the run in it)"""
    force: bool = cli.option(False)
    """start over: delete the run in --out (also one with other settings or a finished one)"""
    time_limit_s: float = cli.option(0.0, type=cli.nonnegative_float)
    """pause at the next chunk after this long"""
    max_chunks: int = cli.option(0, type=cli.nonnegative_int)
    """stop after this many chunks (resume later); 0 = no limit"""
    gpus: int = cli.option(0, type=cli.nonnegative_int)
    """launch N data-parallel processes (torchrun)"""
