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
from dataclasses import fields
from itertools import accumulate
from pathlib import Path

from tqdm import tqdm

from fidelity.env import LogLoadingEnv
from fidelity.machine import Machine, MachineError, load_machine
from fidelity.task import REWARD_STAGES, TaskConfig, TaskError, needs_hydraulics
from infra import cli
from infra.cli import CliError
from infra.files import atomic_output, atomic_write_json, atomic_write_text
from policies.checkpoint import (
    CheckpointError,
    check_machine,
    chunk_checkpoints,
    newest_intact,
    read_meta,
    save_checkpoint_meta,
    validate_checkpoint,
)
from policies.config import PPOConfig, TrainConfig, TrainControl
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
from policies.logging import CsvTensorboardWriter, column_mean, metric_rows, truncate_metrics

#: Settings a resumed run must share with the run it continues (``progress.json`` → ``config``): every field of
#: :class:`~policies.config.TrainConfig` and the number of processes.
CONFIG_KEYS = (*(f.name for f in fields(TrainConfig) if f.name != "machine"), "forwarder", "world_size")
#: Checkpoint-metadata names of the settings named otherwise there.
META_NAMES = {"dr": "domain_randomization", "actuator_dr": "actuator_randomization",
              "hydraulic_dr": "hydraulic_randomization"}
#: The checkpoint-metadata key of every :data:`CONFIG_KEYS` setting (a run whose progress.json holds no ``config``
#: yet is compared by the ones its metadata holds).
_META_CONFIG = {k: META_NAMES.get(k, k) for k in CONFIG_KEYS}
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
def settings(args: argparse.Namespace) -> tuple[TrainConfig, TrainControl]:
    """The run settings and the process settings of a command line parsed by :func:`build_parser`."""
    return cli.options_from(TrainConfig, args), cli.options_from(TrainControl, args)


def stage_iterations(cfg: TrainConfig) -> list[int]:
    """Iterations per curriculum stage (0 for the stages ``--start-stage`` skips)."""
    stages = REWARD_STAGES[cfg.reward]
    iters = list(cfg.stage_iterations)
    if len(iters) == 1:
        iters = iters * len(stages)
    if len(iters) != len(stages):
        raise CliError(f"--stage-iterations needs 1 or {len(stages)} values for {cfg.reward!r}, got {len(iters)}")
    return [0 if k < cfg.start_stage else n for k, n in enumerate(iters)]


def train_machine(cfg: TrainConfig) -> Machine:
    """The machine of the run's ``--machine`` file. Raises CliError for a bad file."""
    try:
        return load_machine(cfg.machine)
    except MachineError as exc:
        raise CliError(str(exc)) from None


def check_config(cfg: TrainConfig, control: TrainControl) -> None:
    """The setting combinations, the machine file, the device and the output folder (before any work). Raises
    CliError."""
    train_machine(cfg)
    if cfg.reward not in REWARD_STAGES:
        raise CliError(f"unknown reward configuration {cfg.reward!r}; choose one of {list(REWARD_STAGES)}")
    for name in ("num_envs", "chunk"):
        if getattr(cfg, name) <= 0:
            raise CliError(f"{cli.flag_name(name)} must be positive, got {getattr(cfg, name)}")
    if any(n <= 0 for n in cfg.stage_iterations):
        raise CliError(f"--stage-iterations must be positive, got {cfg.stage_iterations}")
    n_stages = len(REWARD_STAGES[cfg.reward])
    if not 0 <= cfg.start_stage < n_stages:
        raise CliError(f"--start-stage must be in 0..{n_stages - 1} for {cfg.reward!r}")
    if cfg.start_stage and not cfg.init_from:
        raise CliError("--start-stage skips curriculum stages; it needs a warm start (--init-from)")
    stage_iterations(cfg)
    if cfg.start_state_episodes < 0 or not 0.0 < cfg.start_state_fraction <= 1.0:
        raise CliError("--start-state-episodes must be >= 0 and --start-state-fraction in (0, 1]")
    if cfg.start_state_episodes and (cfg.dr or cfg.actuator_dr):
        raise CliError("--start-state-episodes needs the nominal scene: drop --dr/--actuator-dr")
    if needs_hydraulics(cfg.reward_variant) and cfg.actuators != "hydraulic":
        raise CliError(f"--reward-variant {cfg.reward_variant} is computed from the pump energy or the chamber "
                       "pressures, which only the hydraulic actuators have: add --actuators hydraulic")
    if cfg.hydraulic_dr and cfg.actuators != "hydraulic":
        raise CliError("--hydraulic-dr randomizes the hydraulic model's parameters: add --actuators hydraulic")
    if cfg.actuator_dr and cfg.actuators != "servo":
        raise CliError("--actuator-dr stands in for hydraulics in the servo env; drop it with --actuators hydraulic")
    for name in ("init_critic", "init_std", "adapt_actor_normalizer"):
        if getattr(cfg, name) and not cfg.init_from:
            raise CliError(f"{cli.flag_name(name)} needs a warm start (--init-from)")
    cli.refuse_missing_cuda(cfg.device)
    cli.refuse_unwritable_dir(control.out)


def check_args(args: argparse.Namespace) -> None:
    """:func:`check_config` of a command line parsed by :func:`build_parser`. Raises CliError."""
    check_config(*settings(args))


def run_config(cfg: TrainConfig, world_size: int) -> dict:
    """The settings a resumed run must share (:data:`CONFIG_KEYS`; JSON values; the machine file as ``forwarder``,
    its name and content hash, :meth:`fidelity.machine.Machine.identity`: the file's place does not count)."""
    config = cli.json_values(cfg)
    del config["machine"]
    return {**config, "forwarder": train_machine(cfg).identity(), "world_size": world_size}


def checkpoint_meta(config: dict, ppo: PPOConfig, start_states: dict | None) -> dict:
    """The metadata every checkpoint of the run carries: its settings (:func:`run_config`, named as
    :data:`META_NAMES` says), the PPO settings and what the start states hold."""
    return {**{META_NAMES.get(k, k): v for k, v in config.items()}, "ppo": ppo.as_dict(), "start_states": start_states}


# ---------------------------------------------------------------------------------------------------- resume
def _fresh_progress(config: dict) -> dict:
    return {"stage": config["start_stage"], "stage_start_iteration": 0, "best": {}, "done": False, "wall_time_s": 0.0,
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


def prepare_run(cfg: TrainConfig, control: TrainControl, iters: list[int], world_size: int, per_iteration: int,
                log=print) -> tuple[dict, Path | None]:
    """(progress, checkpoint to resume from or None) — read-only; refuses a resume with other settings and falls
    back from damaged files to the newest intact checkpoint. Raises CliError."""
    out = control.out
    config = run_config(cfg, world_size)
    if control.force:
        return _fresh_progress(config), None
    progress = load_progress(out, log)
    if progress is None:
        return _fresh_progress(config), None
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
    """:func:`run_training` of a command line parsed by :func:`build_parser`; returns the final progress."""
    return run_training(*settings(args))


def run_training(cfg: TrainConfig, control: TrainControl) -> dict:
    """Run (or resume) the training ``cfg`` in ``control.out``; returns the final progress. Bad input ends the
    process (exit code 2, one line on stderr) before the environment is built, and so does an ``--out`` that
    another run holds: rank 0 holds its lock (:class:`infra.cli.FolderLock`) throughout."""
    with cli.refusing():
        check_config(cfg, control)
        lock = cli.FolderLock(control.out).acquire() if world()[1] == 0 else None
    try:
        return TrainingRun(cfg, control).learn()
    finally:
        if lock is not None:
            lock.release()


class TrainingRun:
    """This process's part of a training run: the curriculum stages chunk by chunk from the resume point, a
    checkpoint and a best-model check after every chunk, each next stage from the best model of the one before.
    Rank 0 logs, scores and writes the run's files; every rank computes the same update (all-reduced gradients)."""

    def __init__(self, cfg: TrainConfig, control: TrainControl) -> None:
        self.cfg, self.control, self.out = cfg, control, control.out
        self.world_size, self.rank, _ = world()
        self.main_rank = self.rank == 0
        self.log = print if self.main_rank else (lambda *_: None)
        self.ppo = cfg.ppo()
        self.stages = REWARD_STAGES[cfg.reward]
        self.iters = stage_iterations(cfg)
        self.per_iteration = self.ppo.num_steps_per_env * cfg.num_envs * self.world_size
        self.progress_path, self.last = self.out / "progress.json", self.out / "last.pt"
        self.progress: dict = {}
        self.done = 0  # iterations finished
        self.chunks_run = 0  # chunks this process ran

    def learn(self) -> dict:
        """Train from the resume point to the end of the last stage, or until ``--max-chunks`` / ``--time-limit-s``
        pause the run; returns the progress."""
        resume = self.resume_point()
        if self.progress.get("done"):
            print(f"{self.out} holds a finished run; nothing to do (use another --out, or --force to run it again)")
            return self.progress
        self.set_up(resume)
        while self.progress["stage"] < len(self.stages) and not self.paused():
            if not self.run_stage():
                break  # paused within the stage: resume later
            self.next_stage()
        return self.finish()

    # ------------------------------------------------------------------------------------------------ set-up
    def resume_point(self) -> Path | None:
        """Read the progress to continue (a fresh one without a run in ``--out``); returns the checkpoint to resume
        from (None: a fresh start). Refuses a resume with other settings and a warm start that does not fit."""
        with cli.refusing(CheckpointError, TaskError):
            self.progress, resume = prepare_run(self.cfg, self.control, self.iters, self.world_size,
                                                self.per_iteration, self.log)
            if self.cfg.init_from and resume is None and not self.progress.get("done"):  # fails in seconds
                validate_checkpoint(self.cfg.init_from)
                check_machine(self.cfg.init_from, train_machine(self.cfg).identity(), warn=self.log)
        return resume

    def set_up(self, resume: Path | None) -> None:
        """The output folder, the environment and the runner, its warm start or resumed state, the progress bar."""
        if self.control.force:
            remove_run_files(self.out, self.rank)
        self.out.mkdir(parents=True, exist_ok=True)
        self.env, start_states = self.make_env()
        self.runner = self.make_runner()
        if resume is None:
            self.warm_start()
        if self.cfg.init_from and not self.cfg.adapt_actor_normalizer:
            freeze_actor_normalizer(self.runner)  # the warm-started actor keeps its observation statistics
        self.done = int(self.progress.get("iterations_done", 0))
        if resume is not None:
            self.runner.load(str(resume), map_location=str(self.env.device))
            self.log(f"resumed from {resume.name} after {self.done} iterations, stage {self.progress['stage']}")
        if self.main_rank:
            dropped = truncate_metrics(self.out / "metrics.csv", self.done)  # a chunk killed before its checkpoint
            if dropped:
                print(f"resume: dropped {dropped} metrics.csv rows after iteration {self.done}")
        self.meta = checkpoint_meta(run_config(self.cfg, self.world_size), self.ppo, start_states)
        total = sum(self.iters)
        self.bar = tqdm(total=total, initial=min(total, self.done), desc="PPO", unit="it")
        self.t_start = time.time() - self.progress.get("wall_time_s", 0.0)  # of the whole run, resumed parts included
        self.t_started = time.time()  # of this process

    def make_env(self) -> tuple[LogLoadingEnv, dict | None]:
        """The training environment at the progress's stage (seeded per rank), with its start states if any."""
        cfg = self.cfg
        machine = train_machine(cfg)
        task_cfg = machine.task_config(TaskConfig(reward=cfg.reward, reward_variant=cfg.reward_variant,
                                                  stage=self.progress["stage"], weight_b=cfg.w,
                                                  energy_weight_per_kj=cfg.energy_weight,
                                                  relief_weight=cfg.relief_weight))
        device = rank_device(cfg.device)
        seed_everything(cfg.seed + self.rank)  # weights, action noise, minibatches, episode-phase spread
        env = make_training_env(cfg.num_envs, device, task_cfg, cfg.seed + self.rank,
                                domain_randomization=cfg.dr, actuator_randomization=cfg.actuator_dr,
                                hydraulic_randomization=cfg.hydraulic_dr,
                                actuators=cfg.actuators, spec=machine.spec)
        start_states = None
        if cfg.start_state_episodes:  # before the runner: it reads the first observations
            start_states = attach_start_states(env, cfg.start_state_episodes, cfg.start_state_fraction,
                                               self.out / f"start_states_rank{self.rank}.pt", cfg.start_state_phase)
        return env, start_states

    def make_runner(self) -> DistributedOnPolicyRunner:
        runner = DistributedOnPolicyRunner(RewardScaledEnv(self.env, self.ppo.reward_scale), self.ppo.train_cfg(),
                                           log_dir=str(self.out) if self.main_rank else None,
                                           device=str(self.env.device))
        use_sync_free_logger(runner)
        return runner

    def warm_start(self) -> None:
        """``--init-from`` (e.g. behaviour cloning): the actor (and with ``--init-critic`` the critic) of that
        checkpoint; recorded in the metadata."""
        cfg = self.cfg
        if not cfg.init_from:
            return
        self.runner.load(str(cfg.init_from), load_cfg={"actor": True, "critic": cfg.init_critic, "optimizer": False,
                                                       "iteration": False, "rnd": False},
                         map_location=str(self.env.device))
        print(f"actor initialized from {cfg.init_from}")
        if cfg.init_std:
            set_action_std(self.runner, cfg.init_std)

    # ------------------------------------------------------------------------------------------------ stages
    def paused(self) -> bool:
        """Whether ``--max-chunks`` or ``--time-limit-s`` ends this process before the next chunk."""
        c = self.control
        return bool(c.max_chunks and self.chunks_run >= c.max_chunks) or bool(
            c.time_limit_s and time.time() - self.t_started > c.time_limit_s)

    def run_stage(self) -> bool:
        """The chunks of the progress's stage from where the run stands; False when paused before its end."""
        s = self.progress["stage"]
        self.env.set_stage(s)
        stage_end = sum(self.iters[: s + 1])
        while self.done < stage_end and not self.paused():
            self.run_chunk(s, stage_end)
        return self.done >= stage_end

    def run_chunk(self, stage: int, stage_end: int) -> None:
        """Learn one chunk of iterations; rank 0 then scores it, keeps it as the stage's best model if it scored
        highest so far, and saves it as the last checkpoint."""
        cfg, runner = self.cfg, self.runner
        n = min(self.ppo.save_interval, stage_end - self.done)
        # critic warm-up (after a warm start): only the value function learns, the actor stays as initialized
        warm = bool(cfg.critic_warmup) and self.done < cfg.critic_warmup
        if warm:
            n = min(n, cfg.critic_warmup - self.done)  # end the warm-up exactly at its iteration count
        set_actor_trainable(runner, not warm)
        CsvTensorboardWriter.default_extra = {"stage": stage, "env_steps_per_iteration": self.per_iteration}
        runner.current_learning_iteration = self.done  # rsl-rl starts the next learn() at this index
        # Spread the episode phases at the first learn() of every process, a resumed one included: the envs start
        # afresh, and with all episodes in step the 32-step batches each hold one task phase only.
        runner.learn(n, init_at_random_ep_len=(self.chunks_run == 0))
        self.done += n
        if self.main_rank:
            score = self.save_best(stage, n)
            self.progress.update(iterations_done=self.done, env_steps=self.done * self.per_iteration,
                                 wall_time_s=time.time() - self.t_start)
            self.save_last(stage)
            self.bar.set_postfix(stage=stage, score="-" if score is None else f"{score:.3f}")
        barrier()
        self.chunks_run += 1
        self.bar.n = self.done
        self.bar.refresh()

    def save_best(self, stage: int, n: int) -> float | None:
        """Score the chunk of the last ``n`` iterations (the final stage by its success rate, the others by their
        return) and save it as ``best_stage<stage>.pt`` if no earlier chunk of the stage scored higher; returns the
        score (None: no episode ended in the chunk)."""
        rows = metric_rows(self.out / "metrics.csv", self.done - n)
        key = final_stage_score_key(self.cfg.reward_variant) if stage == len(self.stages) - 1 else "Train/mean_reward"
        score = column_mean(rows, key)
        if score is None:
            score = column_mean(rows, "Train/mean_reward")
        best = self.progress["best"].get(str(stage))
        if best is None or _rank(score) >= _rank(best["score"]):
            path = self.out / f"best_stage{stage}.pt"
            self.runner.save(str(path))
            save_checkpoint_meta(path, {**self.meta, "stage": stage, "iteration": self.done, "score": score,
                                        "score_key": key})
            self.progress["best"][str(stage)] = {"score": score, "iteration": self.done, "path": path.name}
        return score

    def save_last(self, stage: int) -> None:
        """last.pt, then last.json (with a copy of the progress), then progress.json — each atomically."""
        self.runner.current_learning_iteration = self.done - 1  # the last finished iteration (resume checks it)
        self.runner.save(str(self.last))
        save_checkpoint_meta(self.last, {**self.meta, "stage": stage, "iteration": self.done,
                                         "progress": self.progress})
        atomic_write_json(self.progress_path, self.progress)

    def next_stage(self) -> None:
        """After a stage's last chunk: every rank continues from rank 0's best model of that stage (logged), or the
        run has reached its last stage's end."""
        s = self.progress["stage"]
        last_stage = s + 1 == len(self.stages)
        if not last_stage:
            barrier()
            if not self.main_rank:
                self.progress = json.loads(self.progress_path.read_text())
            self.load_best(s)
            self.progress["stage_switch_env_steps"] = (self.progress.get("stage_switch_env_steps", [])
                                                       + [self.done * self.per_iteration])
        self.progress["stage"] = s + 1
        if self.main_rank:
            if last_stage:
                atomic_write_json(self.progress_path, self.progress)
            else:
                self.save_last(s + 1)  # a resume after the switch continues from the best model, not the stage's last

    def load_best(self, stage: int) -> None:
        """Load ``stage``'s best model (weights and optimizer) for the next stage."""
        switch = f"curriculum: stage {stage} -> {stage + 1} ({self.stages[stage]} -> {self.stages[stage + 1]})"
        best = self.progress["best"].get(str(stage))
        if best is None:  # resumed at the stage's end from a checkpoint older than its best model
            print(f"\n{switch} from the resumed model (its best model is newer than the checkpoint)")
            return
        best_path = self.out / best["path"]
        print(f"\n{switch} from {best_path.name}")
        self.runner.load(str(best_path), load_cfg={"actor": True, "critic": True, "optimizer": True,
                                                   "iteration": False, "rnd": False})

    # ------------------------------------------------------------------------------------------------ end
    def finish(self) -> dict:
        """Every rank records its policy's digest; rank 0 marks a run that reached its end as done and draws the
        curves. Returns the progress."""
        self.bar.close()
        digest = params_digest(self.runner.alg.get_policy())
        atomic_write_text(self.out / f"rank{self.rank}_params.sha256", digest + "\n")  # identical on every rank
        if not self.main_rank:
            return self.progress
        if self.progress["stage"] < len(self.stages):
            print(f"paused after {self.done} iterations (--max-chunks/--time-limit-s); rerun the same command to "
                  "continue")
        else:
            self.progress["done"] = True
            self.progress["wall_time_s"] = time.time() - self.t_start
            atomic_write_json(self.progress_path, self.progress)
        plot_curve(self.out)
        return self.progress


def build_parser() -> argparse.ArgumentParser:
    """The command line: one flag per field of :class:`~policies.config.TrainConfig` and
    :class:`~policies.config.TrainControl`, and ``--verbose``."""
    p = cli.ArgumentParser(prog="python -m policies.train",
                           description="Train the log-loading policy with PPO (rsl-rl-lib) and the curriculum.")
    cli.add_options(p, TrainConfig)
    cli.add_options(p, TrainControl)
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
