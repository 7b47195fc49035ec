"""PPO training with rsl-rl-lib's OnPolicyRunner through the paper's reward curriculum.

``python -m policies.train --reward r1r2+r3 --w 10 --num-envs 4096 --device cuda --seed S --out runs/NAME``

Each curriculum stage of the reward configuration runs for its number of iterations (``--stage-iterations``);
stage k+1 starts from stage k's best model (as in the paper) and the switch is logged. Training is resumable: rerun
the same command after a kill and it continues from ``last.pt`` and ``progress.json`` in ``--out`` (a damaged
``last.pt`` falls back to the newest intact chunk checkpoint ``model_N.pt``, a damaged ``progress.json`` to its copy
in ``last.json``; ``metrics.csv`` is cut back to the resumed iteration). A resume with other settings is refused,
naming them; ``--force`` starts the run over. All input is checked before the environment is built; every file is
written atomically.
Logs: TensorBoard events and ``metrics.csv`` in ``--out``, a progress bar, and ``curve.png`` at the end.
The policy knows no physics: the environment comes from :func:`policies.envs.make_training_env`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import time
from dataclasses import replace
from itertools import accumulate
from pathlib import Path

from tqdm import tqdm

from fidelity import cli
from fidelity.cli import CliError
from fidelity.files import atomic_output, atomic_write_json, atomic_write_text
from fidelity.task import REWARD_STAGES, REWARD_VARIANTS, TaskConfig, TaskError
from policies.checkpoint import (
    CheckpointError,
    chunk_checkpoints,
    newest_intact,
    read_meta,
    save_checkpoint_meta,
    validate_checkpoint,
)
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
from policies.fast_runner import use_fast_ppo
from policies.logging import CsvTensorboardWriter, column_mean, metric_rows, truncate_metrics

#: Settings a resumed run must share with the run it continues (``progress.json`` → ``config``).
CONFIG_KEYS = ("reward", "reward_variant", "w", "num_envs", "seed", "stage_iterations", "chunk", "num_steps_per_env",
               "mini_batches",
               "lr", "schedule", "desired_kl", "entropy_coef", "start_stage", "critic_warmup", "init_from",
               "init_critic", "init_std", "adapt_actor_normalizer", "start_state_episodes", "start_state_fraction",
               "start_state_phase", "dr", "actuator_dr", "actuators")
#: Checkpoint metadata keys of runs whose progress.json has no ``config`` yet (compared on resume instead).
_META_CONFIG = {"reward": "reward", "w": "w", "num_envs": "num_envs", "seed": "seed", "dr": "domain_randomization",
                "actuator_dr": "actuator_randomization", "start_stage": "start_stage", "init_from": "init_from",
                "init_critic": "init_critic", "world_size": "world_size"}
#: What a run writes in ``--out`` (removed by ``--force``); start-state files are per rank.
RUN_FILES = ("progress.json", "metrics.csv", "curve.png", "last.pt", "last.json", "best_stage*.pt", "best_stage*.json",
             "model_*.pt", "model_*.json", "events.out.tfevents.*", "rank*_params.sha256", "validated.pt",
             "validated.json", "selection.json")


def final_stage_score_key(reward_variant: str) -> str:
    """The training metric that picks the final stage's best model: the paper's success for the paper's reward,
    the strict success (released, at rest, in the bunk) for a variant that pays for the release."""
    return "success_rate_paper" if reward_variant == "paper" else "success_rate_strict"


def _rank(score: float | None) -> float:
    """Order of chunk scores; a chunk without a score (no episode ended) ranks lowest."""
    return float("-inf") if score is None else score


def plot_curve(out: Path) -> Path | None:
    """Training curves like the paper's Figures 4–5: reward and success rate vs environment steps."""
    rows = metric_rows(out / "metrics.csv")
    if not rows:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
        if a.get_legend_handles_labels()[0]:
            a.legend(loc="lower right")
        a.grid(alpha=0.3)
    ax[0].set_ylabel("return")
    ax[1].set_ylabel("rate")
    ax[1].set_ylim(0, 1)
    fig.tight_layout()
    path = out / "curve.png"
    with atomic_output(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


# ---------------------------------------------------------------------------------------------------- checks
def stage_iterations(args: argparse.Namespace) -> list[int]:
    """Iterations per curriculum stage (0 for the stages ``--start-stage`` skips)."""
    stages = REWARD_STAGES[args.reward]
    iters = list(args.stage_iterations)
    if len(iters) == 1:
        iters = iters * len(stages)
    if len(iters) != len(stages):
        raise CliError(f"--stage-iterations needs 1 or {len(stages)} values for {args.reward!r}, got {len(iters)}")
    return [0 if k < args.start_stage else n for k, n in enumerate(iters)]


def check_args(args: argparse.Namespace) -> None:
    """The flag combinations, the device and the output folder (before any work). Raises CliError."""
    if args.reward not in REWARD_STAGES:
        raise CliError(f"unknown reward configuration {args.reward!r}; choose one of {list(REWARD_STAGES)}")
    for name in ("num_envs", "chunk"):
        if getattr(args, name) <= 0:
            raise CliError(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    if any(n <= 0 for n in args.stage_iterations):
        raise CliError(f"--stage-iterations must be positive, got {args.stage_iterations}")
    n_stages = len(REWARD_STAGES[args.reward])
    if not 0 <= args.start_stage < n_stages:
        raise CliError(f"--start-stage must be in 0..{n_stages - 1} for {args.reward!r}")
    if args.start_stage and not args.init_from:
        raise CliError("--start-stage skips curriculum stages; it needs a warm start (--init-from)")
    stage_iterations(args)
    if args.start_state_episodes < 0 or not 0.0 < args.start_state_fraction <= 1.0:
        raise CliError("--start-state-episodes must be >= 0 and --start-state-fraction in (0, 1]")
    if args.start_state_episodes and (args.dr or args.actuator_dr):
        raise CliError("--start-state-episodes needs the nominal scene: drop --dr/--actuator-dr")
    if args.actuator_dr and args.actuators != "servo":
        raise CliError("--actuator-dr stands in for hydraulics in the servo env; drop it with --actuators hydraulic")
    for flag in ("init_critic", "init_std", "adapt_actor_normalizer"):
        if getattr(args, flag) and not args.init_from:
            raise CliError(f"--{flag.replace('_', '-')} needs a warm start (--init-from)")
    cli.refuse_missing_cuda(args.device)
    cli.refuse_unwritable_dir(args.out)


def ppo_settings(args: argparse.Namespace) -> PPOConfig:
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
    return replace(ppo, save_interval=args.chunk)


def run_config(args: argparse.Namespace, world_size: int) -> dict:
    """The settings of this command that a resumed run must share (JSON values)."""
    cfg = {k: getattr(args, k) for k in CONFIG_KEYS}
    cfg["init_from"] = str(args.init_from) if args.init_from else None
    cfg["stage_iterations"] = list(args.stage_iterations)
    cfg["world_size"] = world_size
    return cfg


# ---------------------------------------------------------------------------------------------------- resume
def _fresh_progress(args: argparse.Namespace, config: dict) -> dict:
    return {"stage": args.start_stage, "stage_start_iteration": 0, "best": {}, "done": False, "wall_time_s": 0.0,
            "iterations_done": 0, "config": config}


def load_progress(out: Path, log=print) -> dict | None:
    """The run's progress: ``progress.json``, or the copy saved in ``last.json`` with the last checkpoint when that
    one is newer or ``progress.json`` is damaged. None for a folder without a run."""
    path = out / "progress.json"
    progress = None
    if path.exists():
        try:
            progress = json.loads(path.read_text())
            if not isinstance(progress, dict) or "stage" not in progress:
                raise ValueError("not a progress record")
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            log(f"resume: {path} is damaged ({exc.__class__.__name__}); using the copy in last.json")
            progress = None
    try:
        copy = read_meta(out / "last.pt").get("progress")
    except CheckpointError as exc:
        log(f"resume: {exc}")
        copy = None
    if copy and (progress is None or copy.get("iterations_done", 0) > progress.get("iterations_done", 0)):
        progress = copy
    if progress is None and path.exists():
        raise CliError(f"{path} is damaged and last.json holds no copy of it; pass --force to start the run over")
    if progress is None and (out / "last.pt").exists():
        raise CliError(f"{out} holds checkpoints but no progress.json; pass --force to start the run over")
    return progress


def _stored_config(progress: dict, out: Path) -> dict:
    if "config" in progress:
        return progress["config"]
    try:  # a run written before progress.json recorded its settings: compare what its checkpoint metadata says
        meta = read_meta(out / "last.pt")
    except CheckpointError:
        return {}
    return {k: meta[m] for k, m in _META_CONFIG.items() if m in meta}


def roll_back(progress: dict, iterations: int, iters: list[int], per_iteration: int, out: Path) -> dict:
    """``progress`` as it was after ``iterations`` (resuming from an older checkpoint): the stage holding that
    iteration (a stage that ended exactly there still switches), the best models that existed then."""
    ends = list(accumulate(iters))
    stage = next(s for s, end in enumerate(ends) if iters[s] > 0 and iterations <= end)
    best = {}
    for s, entry in progress.get("best", {}).items():
        try:
            on_disk = read_meta(out / entry["path"]).get("iteration")
        except CheckpointError:
            on_disk = None
        if entry["iteration"] <= iterations and on_disk == entry["iteration"]:
            best[s] = entry
    steps = iterations * per_iteration
    switches = [x for x in progress.get("stage_switch_env_steps", []) if x < steps]
    return {**progress, "stage": stage, "best": best, "iterations_done": iterations, "env_steps": steps,
            "done": False, "stage_switch_env_steps": switches}


def prepare_run(args: argparse.Namespace, iters: list[int], world_size: int, per_iteration: int,
                log=print) -> tuple[dict, Path | None]:
    """(progress, checkpoint to resume from or None) — read-only; refuses a resume with other settings and falls
    back from damaged files to the newest intact checkpoint. Raises CliError."""
    out = args.out
    config = run_config(args, world_size)
    if args.force:
        return _fresh_progress(args, config), None
    progress = load_progress(out, log)
    if progress is None:
        return _fresh_progress(args, config), None
    diff = cli.config_differences(_stored_config(progress, out), config)
    if diff:
        raise CliError(f"{out} holds a run with other settings ({'; '.join(diff)}); rerun it with its own settings, "
                       "use another --out, or pass --force to start it over")
    progress["config"] = config
    done = int(progress.get("iterations_done", 0))
    if progress.get("done") or done == 0:
        return progress, None
    candidates = [(done, out / "last.pt")] + [(n, p) for n, p in chunk_checkpoints(out) if n <= done]
    for p in sorted(out.glob("best_stage*.pt")):
        try:
            n = read_meta(p).get("iteration")
        except CheckpointError:
            continue
        if isinstance(n, int) and n <= done:
            candidates.append((n, p))
    found = newest_intact(sorted(candidates, key=lambda c: -c[0]), log)
    if found is None:
        raise CliError(f"{out} holds no intact checkpoint to resume from; pass --force to start the run over")
    iterations, path, _ = found
    if path.name != "last.pt":
        log(f"resume: falling back to {path.name} (iteration {iterations}; the run had reached {done})")
        progress = roll_back(progress, iterations, iters, per_iteration, out)
    return progress, path


def remove_run_files(out: Path, rank: int) -> None:
    """``--force``: delete what a run wrote in ``out`` (rank 0: the shared files; every rank its start states)."""
    if not out.is_dir():
        return
    patterns = [f"start_states_rank{rank}.pt", f"start_states_rank{rank}.json"] + (list(RUN_FILES) if rank == 0 else [])
    for pattern in patterns:
        for p in out.glob(pattern):
            p.unlink()
    if rank == 0 and (out / "git").is_dir():
        shutil.rmtree(out / "git")


# ---------------------------------------------------------------------------------------------------- training
def train(args: argparse.Namespace) -> dict:
    """Run (or resume) the training of ``args`` (the parsed command line); returns the final progress. Bad input
    ends the process (exit code 2, one line on stderr) before the environment is built, and so does an ``--out``
    that another run holds: rank 0 holds its lock (:class:`fidelity.cli.FolderLock`) throughout."""
    with cli.refusing():
        check_args(args)
        lock = cli.FolderLock(args.out).acquire() if world()[1] == 0 else None
    try:
        return _train(args)
    finally:
        if lock is not None:
            lock.release()


def _train(args: argparse.Namespace) -> dict:
    out: Path = args.out
    world_size, rank, _ = world()
    main_rank = rank == 0
    log = print if main_rank else (lambda *_: None)
    with cli.refusing(CheckpointError, TaskError):
        check_args(args)
        ppo = ppo_settings(args)
        stages = REWARD_STAGES[args.reward]
        iters = stage_iterations(args)
        per_iteration = ppo.num_steps_per_env * args.num_envs * world_size
        progress, resume = prepare_run(args, iters, world_size, per_iteration, log)
        if args.init_from and resume is None and not progress.get("done"):  # a wrong warm start fails in seconds
            validate_checkpoint(args.init_from)
    if progress.get("done"):
        print(f"{out} holds a finished run; nothing to do (use another --out, or --force to run it again)")
        return progress
    if args.force:
        remove_run_files(out, rank)
    out.mkdir(parents=True, exist_ok=True)
    progress_path = out / "progress.json"

    task_cfg = TaskConfig(reward=args.reward, reward_variant=args.reward_variant, stage=progress["stage"],
                          weight_b=args.w)
    device = rank_device(args.device)
    seed_everything(args.seed + rank)  # weights, action noise, minibatches, episode-phase spread
    env = make_training_env(args.num_envs, device, task_cfg, args.seed + rank, domain_randomization=args.dr,
                            actuator_randomization=args.actuator_dr, actuators=args.actuators)
    start_info = None
    if args.start_state_episodes:  # before the runner: it reads the first observations
        start_info = attach_start_states(env, args.start_state_episodes, args.start_state_fraction,
                                         out / f"start_states_rank{rank}.pt", args.start_state_phase)
    wrapped = RewardScaledEnv(env, ppo.reward_scale)
    runner = DistributedOnPolicyRunner(wrapped, ppo.train_cfg(), log_dir=str(out) if main_rank else None,
                                       device=str(env.device))
    use_sync_free_logger(runner)
    if args.fast_update:  # the same PPO update with one host sync per update (CUDA graph on a GPU)
        use_fast_ppo(runner)
    if args.init_from and resume is None:  # warm start (e.g. behaviour cloning); recorded in the metadata
        runner.load(str(args.init_from), load_cfg={"actor": True, "critic": args.init_critic, "optimizer": False,
                                                   "iteration": False, "rnd": False}, map_location=str(env.device))
        print(f"actor initialized from {args.init_from}")
        if args.init_std:
            set_action_std(runner, args.init_std)
    if args.init_from and not args.adapt_actor_normalizer:
        freeze_actor_normalizer(runner)  # the warm-started actor keeps its observation statistics
    done = int(progress.get("iterations_done", 0))
    if resume is not None:
        runner.load(str(resume), map_location=str(env.device))
        log(f"resumed from {resume.name} after {done} iterations, stage {progress['stage']}")
    if main_rank:
        dropped = truncate_metrics(out / "metrics.csv", done)  # rows of a chunk that was killed before its checkpoint
        if dropped:
            print(f"resume: dropped {dropped} metrics.csv rows after iteration {done}")
    meta = {"reward": args.reward, "reward_variant": args.reward_variant, "w": args.w, "num_envs": args.num_envs,
            "seed": args.seed, "ppo": ppo.as_dict(),
            "domain_randomization": args.dr, "actuator_randomization": args.actuator_dr, "actuators": args.actuators,
            "world_size": world_size, "start_stage": args.start_stage,
            "init_from": str(args.init_from) if args.init_from else None, "init_critic": args.init_critic,
            "start_states": start_info}
    last = out / "last.pt"

    def save_last(stage: int) -> None:
        """last.pt, then last.json (with a copy of the progress), then progress.json — each atomically."""
        runner.current_learning_iteration = done - 1  # the last finished iteration (resume checks it)
        runner.save(str(last))
        save_checkpoint_meta(last, {**meta, "stage": stage, "iteration": done, "progress": progress})
        atomic_write_json(progress_path, progress)

    total = sum(iters)
    bar = tqdm(total=total, initial=min(total, done), desc="PPO", unit="it")
    t_start = time.time() - progress.get("wall_time_s", 0.0)
    chunks_run, t_started = 0, time.time()
    while progress["stage"] < len(stages):
        if (args.max_chunks and chunks_run >= args.max_chunks) or (
                args.time_limit_s and time.time() - t_started > args.time_limit_s):
            break
        s = progress["stage"]
        env.set_stage(s)
        stage_end = sum(iters[: s + 1])
        while done < stage_end:
            if (args.max_chunks and chunks_run >= args.max_chunks) or (
                    args.time_limit_s and time.time() - t_started > args.time_limit_s):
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
                rows = metric_rows(out / "metrics.csv", done - n)
                key = final_stage_score_key(args.reward_variant) if s == len(stages) - 1 else "Train/mean_reward"
                score = column_mean(rows, key)
                if score is None:
                    score = column_mean(rows, "Train/mean_reward")  # None: no episode ended in the chunk
                best = progress["best"].get(str(s))
                if best is None or _rank(score) >= _rank(best["score"]):
                    path = out / f"best_stage{s}.pt"
                    runner.save(str(path))
                    save_checkpoint_meta(path, {**meta, "stage": s, "iteration": done, "score": score,
                                                "score_key": key})
                    progress["best"][str(s)] = {"score": score, "iteration": done, "path": path.name}
                progress.update(iterations_done=done, env_steps=done * per_iteration,
                                wall_time_s=time.time() - t_start)
                save_last(s)
                bar.set_postfix(stage=s, score="-" if score is None else f"{score:.3f}")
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
            best = progress["best"].get(str(s))
            if best is None:  # resumed at the stage's end from a checkpoint older than its best model
                print(f"\ncurriculum: stage {s} -> {s + 1} ({stages[s]} -> {stages[s + 1]}) from the resumed model "
                      "(its best model is newer than the checkpoint)")
            else:
                best_path = out / best["path"]
                print(f"\ncurriculum: stage {s} -> {s + 1} ({stages[s]} -> {stages[s + 1]}) from {best_path.name}")
                runner.load(str(best_path), load_cfg={"actor": True, "critic": True, "optimizer": True,
                                                      "iteration": False, "rnd": False})
            progress["stage_switch_env_steps"] = progress.get("stage_switch_env_steps", []) + [done * per_iteration]
        progress["stage"] = s + 1
        if main_rank:
            if s + 1 < len(stages):
                save_last(s + 1)  # a resume after the switch continues from the best model, not the stage's last
            else:
                atomic_write_json(progress_path, progress)
    bar.close()
    digest = params_digest(runner.alg.get_policy())
    atomic_write_text(out / f"rank{rank}_params.sha256", digest + "\n")  # identical on every rank (all-reduced grads)
    if not main_rank:
        return progress
    if progress["stage"] < len(stages):
        print(f"paused after {done} iterations (--max-chunks/--time-limit-s); rerun the same command to continue")
        plot_curve(out)
        return progress
    progress["done"] = True
    progress["wall_time_s"] = time.time() - t_start
    atomic_write_json(progress_path, progress)
    plot_curve(out)
    return progress


def build_parser() -> argparse.ArgumentParser:
    p = cli.ArgumentParser(prog="python -m policies.train",
                           description="Train the log-loading policy with PPO (rsl-rl-lib) and the curriculum.")
    p.add_argument("--reward", default="r1r2+r3", choices=list(REWARD_STAGES), help="reward configuration")
    p.add_argument("--reward-variant", default="paper", choices=list(REWARD_VARIANTS),
                   help="terms added to the configuration: paper (as published), release (r4: pays for a log "
                        "released at rest in the bunk), grip-release (r4 and rg: both jaws on the log)")
    p.add_argument("--w", type=cli.positive_float, default=10.0, help="weighting factor b (= w)")
    p.add_argument("--num-envs", type=cli.positive_int, default=4096)
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"])
    p.add_argument("--seed", type=cli.nonnegative_int, default=0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--force", action="store_true",
                   help="start over: delete the run in --out (also one with other settings or a finished one)")
    p.add_argument("--stage-iterations", type=cli.positive_int, nargs="+", default=[150, 250],
                   help="iterations per curriculum stage (one value = same for all)")
    p.add_argument("--chunk", type=cli.positive_int, default=25,
                   help="iterations between checkpoints / best-model checks")
    p.add_argument("--num-steps-per-env", type=cli.positive_int, default=None)
    p.add_argument("--mini-batches", type=cli.positive_int, default=None)
    p.add_argument("--lr", type=cli.positive_float, default=None)
    p.add_argument("--schedule", choices=["adaptive", "fixed"], default=None,
                   help="learning-rate schedule (adaptive: KL-targeted, may raise lr to 1e-2; fixed for fine-tuning)")
    p.add_argument("--desired-kl", type=cli.positive_float, default=None)
    p.add_argument("--entropy-coef", type=cli.nonnegative_float, default=None)
    p.add_argument("--start-stage", type=cli.nonnegative_int, default=0,
                   help="begin at this curriculum stage (only with --init-from: the warm start stands in for the "
                        "skipped stages)")
    p.add_argument("--time-limit-s", type=cli.nonnegative_float, default=0.0,
                   help="pause at the next chunk after this long")
    p.add_argument("--max-chunks", type=cli.nonnegative_int, default=0,
                   help="stop after this many chunks (resume later); 0 = no limit")
    p.add_argument("--gpus", type=cli.nonnegative_int, default=0, help="launch N data-parallel processes (torchrun)")
    p.add_argument("--critic-warmup", type=cli.nonnegative_int, default=0,
                   help="first N iterations train only the critic (use with --init-from; the actor weights stay, "
                        "its observation normalizer keeps adapting)")
    p.add_argument("--init-from", type=Path, default=None,
                   help="start the actor from this checkpoint (e.g. policies.pretrain's behaviour clone)")
    p.add_argument("--init-critic", action="store_true",
                   help="with --init-from: also take the critic (and its normalizer) from that checkpoint, e.g. when "
                        "continuing a PPO policy on the same reward")
    p.add_argument("--init-std", type=cli.float_in(0.0, 2.0, low_open=True), default=None,
                   help="with --init-from: reset the action std to this")
    p.add_argument("--adapt-actor-normalizer", action="store_true",
                   help="with --init-from: let the actor's observation normalizer keep adapting (default: frozen)")
    p.add_argument("--start-state-episodes", type=cli.nonnegative_int, default=0,
                   help="record the scripted oracle's states in this many nominal episodes and restart a share of "
                        "the training episodes from them (exploration aid; 0 = the paper's resets only)")
    p.add_argument("--start-state-fraction", type=cli.float_in(0.0, 1.0, low_open=True), default=0.3,
                   help="with --start-state-episodes: share of the episodes restarted from a recorded state")
    p.add_argument("--start-state-phase", choices=["grasp", "all"], default="grasp",
                   help="restart from the oracle's states at the log before the lift (grasp), or from any of them")
    p.add_argument("--dr", action="store_true", help="domain randomization (log size/mass, friction, ground)")
    p.add_argument("--actuator-dr", action="store_true",
                   help="slow-actuator randomization (set-point rate limit and lag per crane function, for hydraulics)")
    p.add_argument("--actuators", default="servo", choices=["servo", "hydraulic"],
                   help="joint position servos, or the crane's hydraulic functions (valves, cylinders, motors, the "
                        "load-sensing pump) driving the joints")
    p.add_argument("--fast-update", action="store_true",
                   help="PPO update of policies.fast_runner: rsl-rl's algorithm with one host sync per update, each "
                        "mini-batch step replayed from a CUDA graph on a GPU (Adam's rounding differs in the last bits)")
    cli.add_verbose(p)
    return p


@cli.entry_point(resumes=True)
def main(argv: list[str] | None = None) -> None:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    with cli.refusing():
        check_args(args)
    if args.gpus and args.gpus > 1 and int(os.getenv("WORLD_SIZE", "1")) == 1:
        i = argv.index("--gpus")
        return launch(args.gpus, argv[:i] + argv[i + 2:])
    result = train(args)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    sys.exit(main())
