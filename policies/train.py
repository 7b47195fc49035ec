"""PPO training with rsl-rl-lib's OnPolicyRunner through the paper's reward curriculum.

``python -m policies.train --reward r1r2+r3 --w 10 --num-envs 4096 --device cuda --seed S --out runs/NAME``

Each curriculum stage of the reward configuration runs for its number of iterations (``--stage-iterations``);
stage k+1 starts from stage k's best model (as in the paper) and the switch is logged. Training is resumable: rerun
the same command after a kill and it continues from ``last.pt`` and ``progress.json`` in ``--out``.
Logs: TensorBoard events and ``metrics.csv`` in ``--out``, a progress bar, and ``curve.png`` at the end.
The policy knows no physics: the environment comes from :func:`policies.envs.make_training_env`.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

from tqdm import tqdm

from fidelity.task import REWARD_STAGES, TaskConfig
from policies.checkpoint import CheckpointError, save_checkpoint_meta, validate_checkpoint
from policies.config import PPOConfig
from policies.distributed import (
    DistributedOnPolicyRunner,
    barrier,
    freeze_actor_normalizer,
    launch,
    params_digest,
    rank_device,
    seed_everything,
    set_action_std,
    set_actor_trainable,
    use_sync_free_logger,
    world,
)
from policies.envs import RewardScaledEnv, attach_start_states, make_training_env
from policies.logging import CsvTensorboardWriter


def _read_rows(csv_path: Path, first_iteration: int) -> list[dict]:
    if not csv_path.exists():
        return []
    with open(csv_path, newline="") as f:
        return [r for r in csv.DictReader(f) if int(float(r["iteration"])) >= first_iteration]


def _mean(rows: list[dict], key: str) -> float | None:
    vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
    return sum(vals) / len(vals) if vals else None


def plot_curve(out: Path) -> Path | None:
    """Training curves like the paper's Figures 4–5: reward and success rate vs environment steps."""
    csv_path = out / "metrics.csv"
    if not csv_path.exists():
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return None

    def col(k):
        return [(float(r["env_steps"]), float(r[k])) for r in rows if r.get(k) not in (None, "") and r.get("env_steps")]

    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for key, axis, label in (("Train/mean_reward", ax[0], "mean episode return (scaled)"),
                             ("success_rate_paper", ax[1], "success (paper criterion)"),
                             ("success_rate_strict", ax[1], "success (strict)")):
        pts = col(key)
        if pts:
            axis.plot([p[0] for p in pts], [p[1] for p in pts], label=label)
    stages = [(float(r["env_steps"]), r["stage"]) for i, r in enumerate(rows)
              if i > 0 and r.get("stage") != rows[i - 1].get("stage")]
    for a in ax:
        for x, s in stages:
            a.axvline(x, color="k", ls="--", lw=0.8)
            a.text(x, a.get_ylim()[1], f" stage {s}", va="top", fontsize=8)
        a.set_xlabel("environment steps")
        a.legend(loc="lower right")
        a.grid(alpha=0.3)
    ax[0].set_ylabel("return")
    ax[1].set_ylabel("rate")
    ax[1].set_ylim(0, 1)
    fig.tight_layout()
    path = out / "curve.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def train(args: argparse.Namespace) -> dict:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    world_size, rank, _ = world()
    main_rank = rank == 0
    device = rank_device(args.device)
    ppo = PPOConfig()
    if args.num_steps_per_env:
        ppo = replace(ppo, num_steps_per_env=args.num_steps_per_env)
    if args.mini_batches:
        ppo = replace(ppo, num_mini_batches=args.mini_batches)
    if args.lr:
        ppo = replace(ppo, learning_rate=args.lr)
    if args.schedule:
        ppo = replace(ppo, schedule=args.schedule)
    if args.desired_kl:
        ppo = replace(ppo, desired_kl=args.desired_kl)
    if args.entropy_coef is not None:
        ppo = replace(ppo, entropy_coef=args.entropy_coef)
    ppo = replace(ppo, save_interval=args.chunk)
    stages = REWARD_STAGES[args.reward]
    iters = list(args.stage_iterations)
    if len(iters) == 1:
        iters = iters * len(stages)
    if len(iters) != len(stages):
        raise SystemExit(f"--stage-iterations needs 1 or {len(stages)} values for {args.reward!r}, got {len(iters)}")
    if not 0 <= args.start_stage < len(stages):
        raise SystemExit(f"--start-stage must be in 0..{len(stages) - 1} for {args.reward!r}")
    if args.start_stage and not args.init_from:
        raise SystemExit("--start-stage skips curriculum stages; it needs a warm start (--init-from)")
    iters = [0 if k < args.start_stage else n for k, n in enumerate(iters)]  # skipped stages run no iterations
    progress_path = out / "progress.json"
    progress = json.loads(progress_path.read_text()) if progress_path.exists() else {
        "stage": args.start_stage, "stage_start_iteration": 0, "best": {}, "done": False, "wall_time_s": 0.0}
    if progress.get("done"):
        print(f"{out} holds a finished run; nothing to do (use another --out)")
        return progress
    task_cfg = TaskConfig(reward=args.reward, stage=progress["stage"], weight_b=args.w)
    seed_everything(args.seed + rank)  # weights, action noise, minibatches, episode-phase spread
    env = make_training_env(args.num_envs, device, task_cfg, args.seed + rank, domain_randomization=args.dr,
                            actuator_randomization=args.actuator_dr)
    start_info = None
    if args.start_state_episodes:  # before the runner: it reads the first observations
        start_info = attach_start_states(env, args.start_state_episodes, args.start_state_fraction,
                                         out / f"start_states_rank{rank}.pt", args.start_state_phase)
    wrapped = RewardScaledEnv(env, ppo.reward_scale)
    runner = DistributedOnPolicyRunner(wrapped, ppo.train_cfg(), log_dir=str(out) if main_rank else None,
                                       device=str(env.device))
    use_sync_free_logger(runner)
    last = out / "last.pt"
    if args.init_from and not last.exists():  # warm start (e.g. behaviour cloning); recorded in the metadata
        validate_checkpoint(args.init_from)
        runner.load(str(args.init_from), load_cfg={"actor": True, "critic": args.init_critic, "optimizer": False,
                                                   "iteration": False, "rnd": False}, map_location=str(env.device))
        print(f"actor initialized from {args.init_from}")
        if args.init_std:
            set_action_std(runner, args.init_std)
    if args.init_from and not args.adapt_actor_normalizer:
        freeze_actor_normalizer(runner)  # the warm-started actor keeps its observation statistics
    if last.exists():
        validate_checkpoint(last)
        runner.load(str(last), map_location=str(env.device))
        print(f"resumed from {last} after {progress.get('iterations_done', 0)} iterations, stage {progress['stage']}")
    meta = {"reward": args.reward, "w": args.w, "num_envs": args.num_envs, "seed": args.seed, "ppo": ppo.as_dict(),
            "domain_randomization": args.dr, "actuator_randomization": args.actuator_dr,
            "world_size": world_size, "start_stage": args.start_stage,
            "init_from": str(args.init_from) if args.init_from else None, "init_critic": args.init_critic,
            "start_states": start_info}
    total = sum(iters)

    bar = tqdm(total=total, initial=min(total, int(progress.get("iterations_done", 0))), desc="PPO", unit="it")
    t_start = time.time() - progress.get("wall_time_s", 0.0)
    done = int(progress.get("iterations_done", 0))
    per_iteration = ppo.num_steps_per_env * args.num_envs * world_size
    chunks_run, t_session = 0, time.time()
    while progress["stage"] < len(stages):
        if (args.max_chunks and chunks_run >= args.max_chunks) or (
                args.time_limit_s and time.time() - t_session > args.time_limit_s):
            break
        s = progress["stage"]
        env.set_stage(s)
        stage_end = sum(iters[: s + 1])
        while done < stage_end:
            if (args.max_chunks and chunks_run >= args.max_chunks) or (
                    args.time_limit_s and time.time() - t_session > args.time_limit_s):
                break
            n = min(ppo.save_interval, stage_end - done)
            if args.critic_warmup and done < args.critic_warmup:
                n = min(n, args.critic_warmup - done)  # end the warm-up exactly at its iteration count
            # critic warm-up (after a warm start): only the value function learns, the actor stays as initialized
            warm = bool(args.critic_warmup) and done < args.critic_warmup
            set_actor_trainable(runner, not warm)
            CsvTensorboardWriter.default_extra = {"stage": s, "env_steps_per_iteration": per_iteration}
            runner.current_learning_iteration = done  # rsl-rl starts the next learn() at this index
            # Spread the episode phases at the first learn() of every process, a resumed one included: the envs
            # start afresh, and with all episodes in step the 32-step batches each hold one task phase only
            # (two resumed runs lost 2–8 points of training success while the fresh run kept rising; likely cause).
            runner.learn(n, init_at_random_ep_len=(chunks_run == 0))
            done += n
            if main_rank:  # rank 0 logs, scores and writes checkpoints
                rows = _read_rows(out / "metrics.csv", done - n)
                key = "success_rate_paper" if s == len(stages) - 1 else "Train/mean_reward"
                score = _mean(rows, key)
                if score is None:
                    score = _mean(rows, "Train/mean_reward") or float("-inf")
                best = progress["best"].get(str(s))
                if best is None or score >= best["score"]:
                    path = out / f"best_stage{s}.pt"
                    runner.save(str(path))
                    save_checkpoint_meta(path, {**meta, "stage": s, "iteration": done, "score": score,
                                                "score_key": key})
                    progress["best"][str(s)] = {"score": score, "iteration": done, "path": path.name}
                runner.save(str(last))
                save_checkpoint_meta(last, {**meta, "stage": s, "iteration": done})
                progress.update(iterations_done=done, env_steps=done * per_iteration,
                                wall_time_s=time.time() - t_start)
                progress_path.write_text(json.dumps(progress, indent=2))
                bar.set_postfix(stage=s, score=f"{score:.3f}")
            barrier()
            chunks_run += 1
            bar.n = done
            bar.refresh()
        if done < stage_end:  # stopped by --max-chunks: resume later
            break
        if s + 1 < len(stages):
            barrier()
            if not main_rank:  # every rank continues from rank 0's best model
                progress = json.loads(progress_path.read_text())
            best_path = out / progress["best"][str(s)]["path"]
            print(f"\ncurriculum: stage {s} -> {s + 1} ({stages[s]} -> {stages[s + 1]}) from {best_path.name}")
            runner.load(str(best_path), load_cfg={"actor": True, "critic": True, "optimizer": True,
                                                  "iteration": False, "rnd": False})
            progress["stage_switch_env_steps"] = progress.get("stage_switch_env_steps", []) + [done * per_iteration]
        progress["stage"] = s + 1
        if main_rank:
            progress_path.write_text(json.dumps(progress, indent=2))
    bar.close()
    digest = params_digest(runner.alg.get_policy())
    (out / f"rank{rank}_params.sha256").write_text(digest + "\n")  # identical on every rank (all-reduced grads)
    if not main_rank:
        return progress
    if progress["stage"] < len(stages):
        print(f"paused after {done} iterations (--max-chunks/--time-limit-s); rerun the same command to continue")
        plot_curve(out)
        return progress
    progress["done"] = True
    progress["wall_time_s"] = time.time() - t_start
    progress_path.write_text(json.dumps(progress, indent=2))
    plot_curve(out)
    return progress


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Train the log-loading policy with PPO (rsl-rl-lib) and the curriculum.")
    p.add_argument("--reward", default="r1r2+r3", help="r1+r2+r3 | r1r2+r3 | r1+r2r3 | r1r2r3")
    p.add_argument("--w", type=float, default=10.0, help="weighting factor b (= w)")
    p.add_argument("--num-envs", type=int, default=4096)
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"])
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--stage-iterations", type=int, nargs="+", default=[150, 250],
                   help="iterations per curriculum stage (one value = same for all)")
    p.add_argument("--chunk", type=int, default=25, help="iterations between checkpoints / best-model checks")
    p.add_argument("--num-steps-per-env", type=int, default=None)
    p.add_argument("--mini-batches", type=int, default=None)
    p.add_argument("--lr", type=float, default=None)
    p.add_argument("--schedule", choices=["adaptive", "fixed"], default=None,
                   help="learning-rate schedule (adaptive: KL-targeted, may raise lr to 1e-2; fixed for fine-tuning)")
    p.add_argument("--desired-kl", type=float, default=None)
    p.add_argument("--entropy-coef", type=float, default=None)
    p.add_argument("--start-stage", type=int, default=0,
                   help="begin at this curriculum stage (only with --init-from: the warm start stands in for the "
                        "skipped stages)")
    p.add_argument("--time-limit-s", type=float, default=0.0, help="pause at the next chunk after this long")
    p.add_argument("--max-chunks", type=int, default=0, help="stop after this many chunks (resume later); 0 = no limit")
    p.add_argument("--gpus", type=int, default=0, help="launch N data-parallel processes (torchrun)")
    p.add_argument("--critic-warmup", type=int, default=0,
                   help="first N iterations train only the critic (use with --init-from; the actor weights stay, its observation normalizer keeps adapting)")
    p.add_argument("--init-from", type=Path, default=None,
                   help="start the actor from this checkpoint (e.g. policies.pretrain's behaviour clone)")
    p.add_argument("--init-critic", action="store_true",
                   help="with --init-from: also take the critic (and its normalizer) from that checkpoint, e.g. when "
                        "continuing a PPO policy on the same reward")
    p.add_argument("--init-std", type=float, default=None, help="with --init-from: reset the action std to this")
    p.add_argument("--adapt-actor-normalizer", action="store_true",
                   help="with --init-from: let the actor's observation normalizer keep adapting (default: frozen)")
    p.add_argument("--start-state-episodes", type=int, default=0,
                   help="record the scripted oracle's states in this many nominal episodes and restart a share of "
                        "the training episodes from them (exploration aid; 0 = the paper's resets only)")
    p.add_argument("--start-state-fraction", type=float, default=0.3,
                   help="with --start-state-episodes: share of the episodes restarted from a recorded state")
    p.add_argument("--start-state-phase", choices=["grasp", "all"], default="grasp",
                   help="restart from the oracle's states at the log before the lift (grasp), or from any of them")
    p.add_argument("--dr", action="store_true", help="domain randomization (log size/mass, friction, ground)")
    p.add_argument("--actuator-dr", action="store_true",
                   help="slow-actuator randomization (set-point rate limit and lag per crane function, for hydraulics)")
    return p


def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    if args.gpus and args.gpus > 1 and int(__import__("os").getenv("WORLD_SIZE", "1")) == 1:
        i = argv.index("--gpus")
        return launch(args.gpus, argv[:i] + argv[i + 2:])

    if args.reward not in REWARD_STAGES:
        raise SystemExit(f"unknown reward configuration {args.reward!r}; choose one of {list(REWARD_STAGES)}")
    if args.num_envs <= 0:
        raise SystemExit("--num-envs must be positive")
    if args.start_state_episodes < 0 or not 0.0 < args.start_state_fraction <= 1.0:
        raise SystemExit("--start-state-episodes must be >= 0 and --start-state-fraction in (0, 1]")
    if args.start_state_episodes and (args.dr or args.actuator_dr):
        raise SystemExit("--start-state-episodes needs the nominal scene: drop --dr/--actuator-dr")
    try:
        result = train(args)
    except CheckpointError as exc:
        raise SystemExit(f"cannot resume: {exc}") from exc
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    sys.exit(main())
