"""Fine-tuning settings shared by :mod:`transfer.finetune` and :mod:`transfer.report`.

:class:`FinetuneConfig` holds the settings of a ``transfer.finetune`` run that shape its result (stored with the run,
and a resume must repeat them), :class:`FinetuneControl` those that leave it as it is; the command line of
``transfer.finetune`` is made from their fields (:func:`infra.cli.add_options`).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, replace
from pathlib import Path

from fidelity.machine import PAPER_MACHINE_FILE, machine_file
from infra import cli
from policies.config import PPOConfig

ROOT = Path(__file__).resolve().parents[1]
#: Evaluation and DAgger budget of the defaults (``make demo``) and of ``--full`` (the full fine-tuning runs).
DEMO_BUDGET = {"episodes": 16, "dagger_rounds": 2, "dagger_episodes": 16, "anchor_episodes": 128}
FULL_BUDGET = {"episodes": 64, "dagger_rounds": 5, "dagger_episodes": 64, "anchor_episodes": 1024}
#: Help-text group of the ``--method dagger`` settings.
DAGGER_GROUP = "--method dagger (transfer.dagger)"


class BudgetFlag(argparse.Action):
    """A budget flag (:data:`FULL_BUDGET`): stores its value and notes that it was given, so that ``--full`` (before
    or after it) keeps it. Its help text can name the full budget's value as ``%(full)s``."""

    def __init__(self, option_strings, dest, **kwargs) -> None:
        super().__init__(option_strings, dest, **kwargs)
        self.full = FULL_BUDGET[dest]

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, values)
        namespace.budget_flags_given = getattr(namespace, "budget_flags_given", frozenset()) | {self.dest}


class FullBudget(argparse.Action):
    """``--full``: :data:`FULL_BUDGET` for every budget flag not given on the command line. Its help text can list
    that budget as ``%(budget)s``."""

    def __init__(self, option_strings, dest, default=False, **kwargs) -> None:
        super().__init__(option_strings, dest, nargs=0, default=default, **kwargs)
        self.budget = ", ".join(f"{cli.flag_name(k)} {v}" for k, v in FULL_BUDGET.items())

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        setattr(namespace, self.dest, True)
        given = getattr(namespace, "budget_flags_given", frozenset())
        for key, value in FULL_BUDGET.items():
            if key not in given:
                setattr(namespace, key, value)


@dataclass
class FinetuneConfig:
    """The settings of a ``transfer.finetune`` run that shape its result: stored with the run (``progress.json`` →
    ``config``); a resume must repeat them."""

    actuators: str = cli.option("hydraulic", choices=("ideal", "hydraulic", "fmu"))
    """the Exudyn model's actuators: ideal joint drives, the model hydraulic circuit, or FMUs (--fmu-map)"""
    fmu_map: Path | None = cli.option(None, type=Path, metavar="MAP.toml")
    """FMU mapping (implies --actuators fmu): a machine mapping ([functions.<name>]: those functions are FMUs, the
    others on the model) or a single-FMU mapping (all cylinder functions)"""
    fmu: Path | None = cli.option(None, type=Path)
    """the FMU of a single-FMU --fmu-map (replaces its [fmu] path)"""
    method: str = cli.option("dagger", choices=("dagger", "ppo"))
    """dagger: oracle-labelled refits (transfer.dagger, default); ppo: rsl-rl PPO"""
    iterations: int = cli.option(300, type=cli.positive_int)
    """PPO fine-tuning iterations (--method ppo)"""
    num_envs: int = cli.option(16, type=cli.positive_int)
    """Exudyn worlds for fine-tuning and evaluation"""
    seed: int = cli.option(0, type=cli.nonnegative_int)
    """seed of the evaluation episodes and of the fine-tuning (whose worlds draw their episodes from seed +
    transfer.finetune.TRAIN_SEED_OFFSET)"""
    checkpoint: Path | None = cli.option(None, type=Path)
    """low-fi policy (default: the shipped policies/checkpoints/dart_dr.pt)"""
    machine: Path = cli.option(PAPER_MACHINE_FILE, type=machine_file, metavar="FILE")
    """machine file (TOML) describing the crane, bunk and log; see docs/machines.md (recorded by name and content
    hash)"""
    episodes: int = cli.option(DEMO_BUDGET["episodes"], type=cli.positive_int, action=BudgetFlag)
    """evaluation episodes before and after (--full: %(full)s)"""
    episode_steps: int | None = cli.option(None, type=cli.positive_int)
    """override TaskConfig.episode_steps (tests)"""
    chunk: int = cli.option(10, type=cli.positive_int)
    """iterations between checkpoints (resume granularity)"""
    lr: float = cli.option(5e-6, type=cli.positive_float)
    """fine-tuning learning rate (fixed)"""
    critic_warmup: int = cli.option(20, type=cli.nonnegative_int)
    """first N iterations train only the critic (the hydraulic machine's values differ)"""
    mini_batches: int = cli.option(1, type=cli.positive_int)
    """PPO mini-batches per epoch"""
    init_std: float | None = cli.option(None, type=cli.float_in(0.0, 2.0, low_open=True))
    """reset the action std of the starting policy to this (e.g. 0.05 for a clone saved with the imitation's 0.2;
    default: keep the checkpoint's)"""
    num_steps_per_env: int = cli.option(64, type=cli.positive_int)
    """PPO horizon per iteration (control steps)"""
    dagger_rounds: int = cli.option(DEMO_BUDGET["dagger_rounds"], type=cli.positive_int, action=BudgetFlag,
                                    group=DAGGER_GROUP)
    """refit rounds, plus one measuring round (--full: %(full)s)"""
    dagger_episodes: int = cli.option(DEMO_BUDGET["dagger_episodes"], type=cli.positive_int, action=BudgetFlag,
                                      group=DAGGER_GROUP)
    """Exudyn episodes per round (--full: %(full)s)"""
    dagger_epochs: int = cli.option(5, type=cli.positive_int, group=DAGGER_GROUP)
    """refit epochs over the aggregate per round"""
    dagger_lr: float = cli.option(1e-4, type=cli.float_in(0.0, 1.0, low_open=True), group=DAGGER_GROUP)
    """refit learning rate (cosine-decayed per round)"""
    beta0: float = cli.option(0.5, type=cli.float_in(0.0, 1.0), group=DAGGER_GROUP)
    """oracle-driven share of round 0 (halves per round)"""
    anchor_episodes: int = cli.option(DEMO_BUDGET["anchor_episodes"], type=cli.positive_int, action=BudgetFlag,
                                      group=DAGGER_GROUP)
    """low-fi oracle demonstrations kept in the refit data, i.e. what the policy knew (--full: %(full)s)"""
    dagger_repeat: int = cli.option(4, type=cli.positive_int, group=DAGGER_GROUP)
    """weight (repetitions) of the Exudyn samples"""
    adapt_actor_normalizer: bool = cli.option(False)
    """let the actor's observation normalizer adapt to Exudyn states (default: frozen)"""
    lowfi_backend: str = cli.option("mjwarp", choices=("mjwarp", "mjc"))
    """low-fi simulator for the grapple-path comparison"""
    no_video: bool = cli.option(False)
    """no before/after videos in the report"""


@dataclass
class FinetuneControl:
    """The settings of a ``transfer.finetune`` command that leave its result as it is: where it is written, worker
    processes, pausing, the progress display; ``--full`` only sets budget settings of :class:`FinetuneConfig`."""

    out: Path = cli.option(ROOT / "transfer" / "runs" / "finetune", type=Path)
    """the run's folder (rerun the same command to resume the run in it)"""
    full: bool = cli.option(False, action=FullBudget)
    """the full budget: %(budget)s (flags given explicitly keep their value)"""
    force: bool = cli.option(False)
    """overwrite a previous (other or finished) run in --out"""
    workers: int = cli.option(2, type=cli.nonnegative_int)
    """worker processes (0 = in this process)"""
    max_chunks: int = cli.option(0, type=cli.nonnegative_int)
    """stop after this many chunks (resume later)"""
    eval_only: bool = cli.option(False)
    """only evaluate --checkpoint on the seeded episodes (the same ones as a fine-tuning run with the same
    --num-envs/--seed/--episodes) and write --out/eval.json"""
    no_progress: bool = cli.option(False)
    """no progress bars"""


def ppo_config(meta: dict, args: argparse.Namespace | FinetuneConfig) -> PPOConfig:
    """The PPO settings of a fine-tuning run: the checkpoint's own (``meta["ppo"]``) with the fine-tuning overrides
    of ``args`` (learning rate, chunk length, mini-batches, steps per env)."""
    saved = meta.get("ppo", {})
    ppo = PPOConfig(**{k: v for k, v in saved.items() if k in PPOConfig.__dataclass_fields__})
    # Few worlds give small, noisy batches: a fixed small learning rate and one mini-batch (docs/design.md,
    # fine-tuning).
    ppo = replace(ppo, learning_rate=args.lr, save_interval=args.chunk, schedule="fixed",
                  num_mini_batches=args.mini_batches)
    if args.num_steps_per_env:
        ppo = replace(ppo, num_steps_per_env=args.num_steps_per_env)
    return ppo
