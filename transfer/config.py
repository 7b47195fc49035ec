"""Fine-tuning settings shared by :mod:`transfer.finetune` and :mod:`transfer.report`."""

from __future__ import annotations

import argparse
from dataclasses import replace

from policies.config import PPOConfig


def ppo_config(meta: dict, args: argparse.Namespace) -> PPOConfig:
    """The PPO settings of a fine-tuning run: the checkpoint's own (``meta["ppo"]``) with the fine-tuning overrides
    from the command line (learning rate, chunk length, mini-batches, steps per env)."""
    saved = meta.get("ppo", {})
    ppo = PPOConfig(**{k: v for k, v in saved.items() if k in PPOConfig.__dataclass_fields__})
    # Few worlds give small, noisy batches: a fixed small learning rate and one mini-batch (measured on CPU with the
    # earlier defaults — lr 1e-4, 4 mini-batches of 32 samples — 300 iterations took the shipped policy from
    # 6/16 to 0/16 successes in the hydraulic model; with lr 2e-5 and 16 worlds the training success fell from 0.61
    # to 0.34 over 240 iterations, with 5e-6 it rose to 0.68 and the deployed chunk went 51.6 % → 70.3 %).
    ppo = replace(ppo, learning_rate=args.lr, save_interval=args.chunk, schedule="fixed",
                  num_mini_batches=args.mini_batches)
    if args.num_steps_per_env:
        ppo = replace(ppo, num_steps_per_env=args.num_steps_per_env)
    return ppo
