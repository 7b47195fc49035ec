"""DAgger fine-tuning in Exudyn (``transfer.finetune --method dagger``): the scripted oracle labels the states the
low-fidelity policy reaches on the high-fidelity machine, and the actor is refit on them.

Why (measured in Exudyn-hydraulic, CPU): PPO fine-tuning at ≤ 10 % of the low-fi budget made the policies worse
(87.5 → 71.9 % and 87.5 → 81.2 % for the slow-actuator clone; ≈ 59 → 58 % on 128 fresh episodes for the
session-5 policy) — a few hundred noisy 1024-sample batches and a critic that starts on other dynamics. The
memoryless oracle (:mod:`fidelity.oracle`), a feedback law on the observed state, loads 100 % of the logs on the
hydraulic machine (``benchmarks/results/exudyn_oracle_memoryless.json``), so it can say what the policy should have
done in every state it reaches there.

Rounds (Ross et al. 2011): round k plays ``--dagger-episodes`` Exudyn episodes; each world is driven by the oracle
with probability β = ``--beta0``·½^k (per episode), otherwise by the actor's mean action; every visited state gets
the oracle's action as its label. The actor (weights and frozen low-fi observation normalizer from the checkpoint)
is then refit (MSE, ``--dagger-epochs`` epochs, cosine-decayed ``--dagger-lr``) on the aggregate: an *anchor* of
``--anchor-episodes`` DART demonstrations of the oracle in the low-fidelity env (the checkpoint's own
randomization; they keep what the policy knew) plus every Exudyn sample so far, repeated ``--dagger-repeat`` times.
A last round with β = 0 measures the final refit. Deployed: the best measured policy (paper + strict success of
its learner-driven episodes; ties go to the later one).

Budget: the Exudyn env steps of all rounds count against the low-fi budget (``report.json`` → ``finetune``);
the anchor's low-fi steps are reported beside them.
"""

from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import torch
from tqdm import tqdm

from policies.checkpoint import save_checkpoint_meta, validate_checkpoint
from policies.distributed import DistributedOnPolicyRunner, freeze_actor_normalizer, seed_everything
from policies.envs import RewardScaledEnv, make_training_env
from policies.pretrain import behaviour_clone, collect_demonstrations, rollout_labelled


def anchor_data(meta: dict, task, episodes: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """Oracle DART demonstrations (noise 0.3 until the grasp, clean labels) in the low-fi mujoco-warp env on the CPU,
    with the randomization the checkpoint was trained under (its metadata)."""
    env = make_training_env(min(256, episodes), "cpu", task, seed,
                            domain_randomization=bool(meta.get("domain_randomization")),
                            actuator_randomization=bool(meta.get("actuator_randomization")),
                            dr_max_incline_deg=meta.get("dr_max_incline_deg"))
    gen = torch.Generator().manual_seed(seed + 7)
    obs, act, stats = collect_demonstrations(env, episodes, progress=False, noise_std=0.3, generator=gen)
    return obs, act, {**stats, "env_steps": int(obs.shape[0])}


def _write_round_csv(path: Path, rounds: list[dict]) -> None:
    cols = ["iteration", "success_rate_paper", "success_rate_strict", "beta", "learner_episodes", "env_steps",
            "samples", "mse_last_epoch"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rounds:
            w.writerow({**r, "iteration": r["round"], "success_rate_paper": r["learner_success_paper"],
                        "success_rate_strict": r["learner_success_strict"]})


def dagger_phase(args, task, meta: dict, checkpoint: Path, progress: dict, make_env, ppo, train_seed_offset: int):
    """Run (or resume) the DAgger rounds; writes ``last.pt``/``best.pt`` (+ metadata), ``metrics.csv`` and
    ``dagger_data.pt`` (the aggregate, for resuming) in ``args.out`` and updates ``progress``."""
    out: Path = args.out
    data_path, last, best_path = out / "dagger_data.pt", out / "last.pt", out / "best.pt"
    rounds: list[dict] = progress.setdefault("dagger_rounds", [])
    t0 = time.time() - progress["wall_time_s"].get("finetune", 0.0)

    def save_progress():
        progress["wall_time_s"]["finetune"] = time.time() - t0
        (out / "progress.json").write_text(json.dumps(progress, indent=2))

    if data_path.exists():
        data = torch.load(data_path, weights_only=True)
    else:
        a_obs, a_act, a_stats = anchor_data(meta, task, args.anchor_episodes, args.seed + train_seed_offset)
        data = {"anchor_obs": a_obs, "anchor_act": a_act, "obs": a_obs[:0], "act": a_act[:0]}
        torch.save(data, data_path)
        progress["anchor"] = a_stats
        save_progress()
    seed_everything(args.seed + train_seed_offset)
    env = make_env(args, task, args.num_envs, seed_offset=train_seed_offset)
    try:
        runner = DistributedOnPolicyRunner(RewardScaledEnv(env, ppo.reward_scale), ppo.train_cfg(), log_dir=None,
                                           device="cpu")
        start = last if last.exists() else checkpoint
        validate_checkpoint(start)
        runner.load(str(start), load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": False,
                                          "rnd": False}, map_location="cpu")
        freeze_actor_normalizer(runner)  # the low-fi observation statistics stay, as in the PPO fine-tune
        actor = runner.alg.actor
        meta_out = {**meta, "finetuned_from": str(checkpoint), "fidelity": f"exudyn-{args.actuators}",
                    "finetune_method": "dagger (fidelity.oracle, memoryless) in Exudyn"}
        bar = None
        if not args.no_progress:
            bar = tqdm(total=args.dagger_rounds + 1, initial=len(rounds), desc="fine-tune DAgger (Exudyn)",
                       unit="round")
        done_here = 0
        while len(rounds) <= args.dagger_rounds:
            if args.max_chunks and done_here >= args.max_chunks:
                break
            k = len(rounds)
            final = k == args.dagger_rounds
            beta = 0.0 if final else args.beta0 * 0.5**k
            # every round draws its episodes and oracle worlds from its own seed: a resumed run plays the same ones
            round_seed = args.seed + train_seed_offset + 1 + k
            env.generator.manual_seed(round_seed)
            gen = torch.Generator().manual_seed(round_seed)
            obs, act, stats = rollout_labelled(env, actor, args.dagger_episodes, beta, gen, progress=False)
            steps = int(progress.get("env_steps", 0)) + int(obs.shape[0])
            stats.update(round=k, env_steps=steps)
            score = stats["learner_success_paper"] + stats["learner_success_strict"]
            best = progress.get("best")
            if stats["learner_episodes"] > 0 and (best is None or score >= best["score"]):
                runner.save(str(best_path))  # the policy that drove this round (before its refit)
                save_checkpoint_meta(best_path, {**meta_out, "iteration": k, "dagger_round": k,
                                                 "finetune_env_steps": steps, "training_success_paper":
                                                     stats["learner_success_paper"]})
                progress["best"] = {"iteration": k, "score": score}
            if not final:
                data["obs"], data["act"] = torch.cat([data["obs"], obs]), torch.cat([data["act"], act])
                x = torch.cat([data["anchor_obs"]] + [data["obs"]] * args.dagger_repeat)
                y = torch.cat([data["anchor_act"]] + [data["act"]] * args.dagger_repeat)
                with torch.inference_mode(False):
                    losses = behaviour_clone(actor, x, y, epochs=args.dagger_epochs, batch=4096, lr=args.dagger_lr,
                                             seed=args.seed + k, normalize=False)
                stats.update(samples=int(data["obs"].shape[0]), mse_last_epoch=losses[-1])
                torch.save(data, data_path)
            runner.save(str(last))
            save_checkpoint_meta(last, {**meta_out, "iteration": k + 1, "dagger_round": k + 1,
                                        "finetune_env_steps": steps})
            stats["wall_time_s"] = time.time() - t0
            rounds.append(stats)
            done_here += 1
            progress.update(iterations_done=len(rounds), env_steps=steps)
            _write_round_csv(out / "metrics.csv", rounds)
            save_progress()
            if bar is not None:
                bar.update(1)
                bar.set_postfix(learner=f"{stats['learner_success_paper']:.2f}", beta=f"{beta:.2f}")
        if bar is not None:
            bar.close()
    finally:
        env.close()
