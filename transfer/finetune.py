"""Sim-to-sim transfer: zero-shot evaluation of a low-fidelity policy in Exudyn → fine-tuning there → evaluation.

``python -m transfer.finetune [--actuators ideal|hydraulic|fmu] [--fmu-map MAP.toml [--fmu PATH]] [--method dagger|ppo]
[--iterations N] [--num-envs N] [--workers W] [--seed S] [--checkpoint CKPT] [--out DIR] [--episodes E] [--full]
[--force]``

FMUs (docs/fmu.md): ``--fmu-map`` (implies ``--actuators fmu``) is a machine mapping — the functions it names are
FMUs, the others stay on the model, all on the shared pump — or a single-FMU mapping (that FMU on every cylinder
function); ``--fmu PATH`` replaces a single-FMU mapping's FMU. The mapping and every FMU are validated before any
simulation.

Budget: the defaults are the demo budget (``make demo``: :data:`DEMO_BUDGET`, a few minutes on a 2-core CPU);
``--full`` takes :data:`FULL_BUDGET` for every budget flag not given on the command line.

Phases (each is stored in ``DIR/progress.json``; rerunning the same command after a kill continues where it
stopped — fine-tuning from ``DIR/last.pt`` at its last chunk):

1. ``before``: the checkpoint's deterministic policy on ``--episodes`` seeded Exudyn episodes;
2. ``finetune`` on the vectorized Exudyn env (:class:`fidelity.exudyn.env.ExudynVecEnv`), starting from the
   checkpoint's actor/critic weights and observation normalizers, last curriculum stage: ``--method dagger``
   (default; :mod:`transfer.dagger`: the scripted oracle labels the states the policy reaches in Exudyn, the actor
   is refit) or ``--method ppo`` (rsl-rl-lib PPO; see transfer/README.md);
3. ``after``: the fine-tuned policy on the same seeded episodes;
4. report: ``report.json``, ``report.md``, ``finetuned.pt`` (+ ``.json`` metadata), plots
   (``success_vs_iteration.png``, ``pressure_traces.png``, ``grapple_path.png``) and videos
   (``video_before.mp4``/``video_after.mp4`` when offscreen rendering works; otherwise the reason is in the report).

Usage and outputs: ``transfer/README.md``; measured runs: ``docs/results.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from dataclasses import fields
from pathlib import Path

import numpy as np
from tqdm import tqdm

from fidelity.exudyn.actuation import ActuationConfig, ActuationError, check_actuation
from fidelity.exudyn.env import ExudynVecEnv, make_sim_config
from fidelity.machine import Machine, MachineError, load_machine
from fidelity.task import REWARD_STAGES, TaskConfig
from hydraulics.fmu import FmuError
from infra import cli
from infra.files import atomic_copy, atomic_output, atomic_write_json
from infra.host import configure_torch_threads, provenance
from policies.checkpoint import (
    CheckpointError,
    check_machine,
    chunk_checkpoints,
    file_sha256,
    meta_path,
    newest_intact,
    read_meta,
    save_checkpoint_meta,
    validate_checkpoint,
)
from policies.distributed import (
    DistributedOnPolicyRunner,
    freeze_actor_normalizer,
    seed_everything,
    set_action_std,
    set_actor_trainable,
    use_sync_free_logger,
)
from policies.envs import RewardScaledEnv
from policies.evaluate import SHIPPED, load_policy
from policies.logging import CsvTensorboardWriter, column_mean, metric_rows, truncate_metrics
from transfer.config import DEMO_BUDGET, FULL_BUDGET, ROOT, FinetuneConfig, FinetuneControl, ppo_config  # noqa: F401 - the budgets of the command line (module doc)
from transfer.dagger import dagger_phase
from transfer.evaluation import run_episodes
from transfer.progress import StepProgress
from transfer.progress import bar as progress_bar
from transfer.report import write_report

MAX_WORLDS_PER_WORKER = 8  # beyond this a worker's step time makes the run impractical; raise --workers instead
#: The settings stored with a run (``progress.json`` → ``config``): every field of :class:`FinetuneConfig`, the
#: machine file as ``forwarder`` (its name and content hash).
CONFIG_KEYS = (*(f.name for f in fields(FinetuneConfig) if f.name != "machine"), "forwarder")
#: Flags that leave a run's result as it is: the fields of :class:`FinetuneControl` and ``--verbose``
#: (:func:`infra.cli.add_verbose`); a resume need not repeat them.
RUN_ONLY_FLAGS = frozenset(f.name for f in fields(FinetuneControl)) | {"verbose"}


class TransferError(ValueError):
    """Bad input detected before any simulation."""


def build_parser() -> argparse.ArgumentParser:
    """The command line: one flag per field of :class:`~transfer.config.FinetuneConfig` and
    :class:`~transfer.config.FinetuneControl`, and ``--verbose``."""
    p = cli.ArgumentParser(prog="python -m transfer.finetune",
                           description="Zero-shot eval → fine-tuning → eval of a policy in the Exudyn model.")
    cli.add_options(p, FinetuneConfig)
    cli.add_options(p, FinetuneControl)
    cli.add_verbose(p)
    return p


# ---------------------------------------------------------------------------------------------------- validation
def run_machine(args: argparse.Namespace) -> Machine:
    """The machine of ``--machine``. Raises :class:`TransferError` for a bad file."""
    try:
        return load_machine(args.machine)
    except MachineError as exc:
        raise TransferError(str(exc)) from None


def check_inputs(args: argparse.Namespace) -> tuple[Path, dict]:
    """All bad-input checks; returns (checkpoint, its metadata with ``--machine``'s identity). Raises
    :class:`TransferError`; a checkpoint trained on another machine than ``--machine`` is run with a warning
    (:func:`policies.checkpoint.check_machine`)."""
    machine = run_machine(args)
    if args.fmu is not None or args.fmu_map is not None:
        if args.actuators == "hydraulic":
            args.actuators = "fmu"
        if args.actuators != "fmu":
            raise TransferError("--fmu/--fmu-map need --actuators fmu")
        if args.fmu_map is None:
            raise TransferError("pass both --fmu PATH and --fmu-map MAP.toml (--fmu replaces the FMU of a single-FMU "
                                "mapping)")
        if args.fmu is not None and not args.fmu.is_file():
            raise TransferError(f"FMU {args.fmu} does not exist")
        if not args.fmu_map.is_file():
            raise TransferError(f"FMU mapping {args.fmu_map} does not exist")
        try:  # the mapping parses and every FMU validates (units included), before any simulation
            check_actuation(ActuationConfig(backend="fmu", **fmu_settings(args)))
        except (FmuError, ActuationError) as exc:
            raise TransferError(f"FMU/mapping problem: {exc}") from exc
    if args.init_std is not None and not 0.0 < args.init_std <= 2.0:
        raise TransferError(f"--init-std {args.init_std} must lie in (0, 2]")
    for name in ("iterations", "num_envs", "episodes", "chunk", "dagger_rounds", "dagger_episodes", "dagger_epochs",
                 "anchor_episodes", "dagger_repeat"):
        if getattr(args, name) <= 0:
            raise TransferError(f"--{name.replace('_', '-')} must be positive")
    if not 0.0 <= args.beta0 <= 1.0 or not 0.0 < args.dagger_lr < 1.0:
        raise TransferError(f"--beta0 {args.beta0} must lie in [0, 1] and --dagger-lr {args.dagger_lr} in (0, 1)")
    if args.workers < 0:
        raise TransferError("--workers must be >= 0")
    cap = max(1, args.workers) * MAX_WORLDS_PER_WORKER
    if args.num_envs > cap:
        raise TransferError(f"--num-envs {args.num_envs} is more than {max(1, args.workers)} worker(s) can hold "
                            f"({MAX_WORLDS_PER_WORKER} worlds each = {cap}); raise --workers or lower --num-envs")
    ckpt = args.checkpoint or SHIPPED
    try:
        validate_checkpoint(ckpt)
    except CheckpointError as exc:
        hint = (f" — no shipped low-fidelity policy yet ({SHIPPED.relative_to(ROOT)}); train one with "
                "`python -m policies.train` and pass --checkpoint") if args.checkpoint is None else ""
        raise TransferError(f"{exc}{hint}") from exc
    try:
        meta = read_meta(ckpt)
        check_machine(ckpt, machine.identity())
        cli.refuse_unwritable_dir(args.out)
    except (CheckpointError, cli.CliError) as exc:
        raise TransferError(str(exc)) from None
    return Path(ckpt), {**meta, "forwarder": machine.identity()}  # what the fine-tuned checkpoints record


def _config(args: argparse.Namespace) -> dict:
    """The :class:`FinetuneConfig` settings of ``args`` (JSON values; the machine file as ``forwarder``, its name and
    content hash: the file's place does not count)."""
    config = cli.json_values(cli.options_from(FinetuneConfig, args))
    del config["machine"]
    return {**config, "forwarder": run_machine(args).identity()}


def checkpoint_digests(checkpoint: Path) -> dict:
    """SHA-256 of the checkpoint's content and of its metadata sidecar (None without one), stored with the run: a
    resume whose ``--checkpoint`` file changed is refused."""
    sidecar = meta_path(checkpoint)
    return {"checkpoint_sha256": file_sha256(checkpoint),
            "checkpoint_meta_sha256": file_sha256(sidecar) if sidecar.exists() else None}


def _read_progress(path: Path) -> dict | None:
    """A run's ``progress.json`` (None if there is none); a damaged one raises TransferError."""
    if not path.exists():
        return None
    try:
        progress = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise TransferError(f"{path} is damaged ({exc.__class__.__name__}); pass --force to start the run over") \
            from None
    if not isinstance(progress, dict) or "phase" not in progress:
        raise TransferError(f"{path} is not a fine-tuning progress record; pass --force to start the run over")
    return progress


def _changed_checkpoint(old: dict, digests: dict, checkpoint: Path) -> str | None:
    """What changed in ``checkpoint`` since the run recorded ``old`` began (None: nothing, or a run that recorded no
    digests)."""
    for key, what in (("checkpoint_sha256", "its content"), ("checkpoint_meta_sha256", "its metadata sidecar")):
        if key in old and old[key] != digests[key]:
            before, now = (d[:12] if d else "none" for d in (old[key], digests[key]))
            return f"--checkpoint {checkpoint}: {what} changed since the run started (sha256 {before}... -> {now}...)"
    return None


def _clear(out: Path) -> None:
    """Delete everything in ``out`` but the lock file of the run holding it."""
    for p in out.iterdir():
        if p.name == cli.LOCK_NAME:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def prepare_out(args: argparse.Namespace, checkpoint: Path) -> dict:
    """Create ``--out``; return the progress to resume (or a fresh one). Refuses to overwrite without --force, and
    to resume a run with other settings or another ``checkpoint`` content (naming what differs)."""
    out: Path = args.out
    progress_path = out / "progress.json"
    cfg = _config(args)
    digests = checkpoint_digests(checkpoint)
    if out.exists() and any(p.name != cli.LOCK_NAME for p in out.iterdir()):
        old = None if args.force else _read_progress(progress_path)
        # a setting added since the run started counts as its default
        defaults = cli.json_values(FinetuneConfig())
        diff = [] if old is None else cli.config_differences({**defaults, **old.get("config", {})}, cfg)
        changed = None if old is None else _changed_checkpoint(old, digests, checkpoint)
        if args.force:
            _clear(out)
        elif old is None:
            raise TransferError(f"{out} is not empty and holds no fine-tuning run; pass --force to overwrite it")
        elif diff:
            raise TransferError(f"{out} holds a run with other settings ({'; '.join(diff)}); "
                                "pass --force to overwrite it or use another --out")
        elif changed:
            raise TransferError(f"{changed}; pass the file the run started from, use another --out, or pass "
                                "--force to start it over")
        elif old.get("done"):
            raise TransferError(f"{out} holds a finished run (report.json); pass --force to run it again")
        else:
            return {**old, "config": cfg, **digests}
    out.mkdir(parents=True, exist_ok=True)
    return {"config": cfg, **digests, "phase": "before", "iterations_done": 0, "done": False, "wall_time_s": {}}


# ---------------------------------------------------------------------------------------------------- envs
def task_config(meta: dict, episode_steps: int | None, machine: Machine | None = None) -> TaskConfig:
    """The task the policy of ``meta`` was trained for at its last curriculum stage, with ``machine``'s log start
    region (default: the paper forwarder's)."""
    reward = meta.get("reward", "r1r2+r3")
    kw = dict(reward=reward, reward_variant=meta.get("reward_variant", "paper"), stage=len(REWARD_STAGES[reward]) - 1,
              weight_b=float(meta.get("w", 10.0)))
    if "energy_weight" in meta:  # an energy-aware variant's weight, as trained
        kw["energy_weight_per_kj"] = float(meta["energy_weight"])
    if "relief_weight" in meta:  # a relief-aware variant's weight, as trained
        kw["relief_weight"] = float(meta["relief_weight"])
    if episode_steps:
        kw["episode_steps"] = episode_steps
    return (machine or load_machine()).task_config(TaskConfig(**kw))


#: The fine-tuning worlds draw their episodes from seed + this offset, so they never replay the evaluation episodes
#: (which come from ``--seed``): with the same seed the first batch of training episodes was the evaluation's first
#: batch.
TRAIN_SEED_OFFSET = 10_000


def fmu_settings(args) -> dict:
    """The :class:`~fidelity.exudyn.actuation.ActuationConfig` FMU fields of ``--fmu-map`` / ``--fmu`` (none given:
    the reference circuit FMU for ``--actuators fmu``)."""
    extra = {}
    if args.actuators == "fmu" and args.fmu_map is not None:
        extra["fmu_mapping"] = str(args.fmu_map)
        if args.fmu is not None:
            extra["fmu_path"] = str(args.fmu)
    return extra


def make_exudyn_env(args, task, num_envs: int, seed_offset: int = 0):
    sim_cfg = make_sim_config(args.actuators, **fmu_settings(args))
    return ExudynVecEnv(num_envs, sim_cfg, workers=min(args.workers, num_envs), task_config=task,
                        seed=args.seed + seed_offset, spec=run_machine(args).spec)


def chunk_success(metrics_csv: Path, first_iteration: int) -> float | None:
    """Mean training success (paper criterion) of the iterations from ``first_iteration`` on, or None."""
    return column_mean(metric_rows(metrics_csv, first_iteration), "success_rate_paper")


# ---------------------------------------------------------------------------------------------------- phases
EVAL_TITLES = {"before": "zero-shot evaluation (Exudyn)", "after": "evaluation after fine-tuning (Exudyn)",
               "eval": "evaluation (Exudyn)"}


def evaluate_phase(args, task, checkpoint: Path, name: str) -> dict:
    n = min(args.episodes, args.num_envs)
    env = make_exudyn_env(args, task, n)
    try:
        policy = load_policy(checkpoint, env)
        # control steps of every batch of n worlds
        with progress_bar(-(-args.episodes // n) * env.max_episode_length, EVAL_TITLES.get(name, name), "step",
                          not args.no_progress) as bar:
            def episodes_done(done: int, total: int, paper: float) -> None:
                bar.set_postfix(episodes=f"{done}/{total}", paper=f"{paper:.2f}")

            metrics, traces = run_episodes(StepProgress(env, bar), policy, args.episodes, progress=episodes_done)
    finally:
        env.close()
    with atomic_output(args.out / f"traces_{name}.npz") as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, p_gb=traces["p_gb"],
                            qpos=traces["qpos"] if traces["qpos"] is not None else np.zeros(0),
                            pressures=traces["pressures"] if traces["pressures"] is not None else np.zeros(0),
                            dt=traces["dt"])
    metrics["checkpoint"] = str(checkpoint)
    return metrics


def resume_checkpoint(out: Path, progress: dict) -> Path | None:
    """The checkpoint a PPO fine-tune continues from: ``last.pt``, or — if it is damaged or does not match the
    progress — the newest intact ``model_N.pt`` (``progress`` is then rolled back to it). None for a fresh start."""
    done = int(progress["iterations_done"])
    if done == 0:
        return None
    candidates = [(done, out / "last.pt")] + [(n, p) for n, p in chunk_checkpoints(out) if n <= done]
    found = newest_intact(candidates, print)
    if found is None:
        raise TransferError(f"{out} holds no intact checkpoint to resume from; pass --force to start the run over")
    iterations, path, _ = found
    if path.name != "last.pt":
        print(f"resume: falling back to {path.name} (iteration {iterations}; the run had reached {done})")
        progress["iterations_done"] = iterations
        if progress.get("best", {}).get("iteration", 0) > iterations:
            progress.pop("best")  # a best model of the abandoned chunks: the next chunk replaces best.pt
    return path


def finetune_phase(args, task, meta: dict, checkpoint: Path, progress: dict) -> None:
    out: Path = args.out
    ppo = ppo_config(meta, args)
    seed_everything(args.seed + TRAIN_SEED_OFFSET)  # PPO action noise and minibatches (rsl-rl seeds nothing)
    env = make_exudyn_env(args, task, args.num_envs, seed_offset=TRAIN_SEED_OFFSET)
    try:
        runner = DistributedOnPolicyRunner(RewardScaledEnv(env, ppo.reward_scale), ppo.train_cfg(), log_dir=str(out),
                                           device="cpu")
        use_sync_free_logger(runner)
        last = out / "last.pt"
        resume = resume_checkpoint(out, progress)
        if resume is not None:
            runner.load(str(resume), map_location="cpu")
        else:  # low-fi weights and normalizers; fresh optimizer
            runner.load(str(checkpoint), load_cfg={"actor": True, "critic": True, "optimizer": False,
                                                   "iteration": False, "rnd": False}, map_location="cpu")
            if args.init_std is not None:
                set_action_std(runner, args.init_std)
        if not args.adapt_actor_normalizer:
            freeze_actor_normalizer(runner)  # the low-fi statistics stay (see policies.distributed)
        per_it = ppo.num_steps_per_env * args.num_envs
        done = int(progress["iterations_done"])
        truncate_metrics(out / "metrics.csv", done)  # rows of a chunk killed before its checkpoint
        t0 = time.time() - progress["wall_time_s"].get("finetune", 0.0)
        bar = None
        if not args.no_progress:
            bar = tqdm(total=args.iterations, initial=done, desc="fine-tune PPO (Exudyn)", unit="it")
        chunks = 0
        while done < args.iterations:
            if args.max_chunks and chunks >= args.max_chunks:
                break
            n = min(args.chunk, args.iterations - done)
            if done < args.critic_warmup:
                n = min(n, args.critic_warmup - done)
            warm = done < args.critic_warmup  # critic-only iterations: the actor stays the low-fi one
            set_actor_trainable(runner, not warm)
            CsvTensorboardWriter.default_extra = {"stage": task.stage, "env_steps_per_iteration": per_it}
            # every chunk starts from (seed, iteration): fresh episodes in every world and the global RNG (action
            # noise, minibatches, episode phases) seeded from them, so a resumed run continues exactly
            chunk_seed = args.seed + TRAIN_SEED_OFFSET + done
            seed_everything(chunk_seed)
            env.reset(seed=chunk_seed)
            runner.current_learning_iteration = done
            runner.learn(n, init_at_random_ep_len=True)  # spread the phases of the fresh episodes
            done += n
            chunks += 1
            runner.save(str(last))
            # keep the chunk whose training episodes (exploring policy) succeeded most; ties go to the later one
            score = chunk_success(out / "metrics.csv", done - n)
            best = progress.get("best")
            if score is not None and (best is None or score >= best["score"]):
                runner.save(str(out / "best.pt"))
                save_checkpoint_meta(out / "best.pt", {**meta, "ppo": ppo.as_dict(), "finetuned_from": str(checkpoint),
                                                       "fidelity": f"exudyn-{args.actuators}", "iteration": done,
                                                       "training_success_paper": score})
                progress["best"] = {"iteration": done, "score": score}
            save_checkpoint_meta(last, {**meta, "ppo": ppo.as_dict(), "finetuned_from": str(checkpoint),
                                        "fidelity": f"exudyn-{args.actuators}", "iteration": done,
                                        "finetune_env_steps": done * per_it})
            progress.update(iterations_done=done, env_steps=done * per_it)
            progress["wall_time_s"]["finetune"] = time.time() - t0
            atomic_write_json(out / "progress.json", progress)
            if bar is not None:
                bar.n = done
                bar.refresh()
        if bar is not None:
            bar.close()
    finally:
        env.close()


# ---------------------------------------------------------------------------------------------------- main
def run(args: argparse.Namespace) -> dict:
    """Run (or resume) the fine-tuning of ``args``, holding ``--out``'s lock throughout (another process on the same
    folder is refused: :class:`infra.cli.FolderLock`); returns the progress."""
    checkpoint, meta = check_inputs(args)
    with cli.FolderLock(args.out):
        return _phases(args, checkpoint, meta)


def _phases(args: argparse.Namespace, checkpoint: Path, meta: dict) -> dict:
    progress = prepare_out(args, checkpoint)
    # one torch thread count for every phase and every resumed process: float reductions (policy actions, refits,
    # PPO updates) depend on it, and a resumed run must compute what the uninterrupted one did
    configure_torch_threads("cpu")
    out: Path = args.out
    task = task_config(meta, args.episode_steps, run_machine(args))
    ppath = out / "progress.json"

    def save():
        atomic_write_json(ppath, progress)

    save()
    if progress["phase"] == "before":
        t = time.time()
        progress["before"] = evaluate_phase(args, task, checkpoint, "before")
        progress["wall_time_s"]["before"] = time.time() - t
        progress["phase"] = "finetune"
        save()
    if progress["phase"] == "finetune":
        if args.method == "dagger":
            dagger_phase(args, task, meta, checkpoint, progress, make_exudyn_env, ppo_config(meta, args),
                         TRAIN_SEED_OFFSET)
            total, unit = args.dagger_rounds + 1, "rounds"
        else:
            finetune_phase(args, task, meta, checkpoint, progress)
            total, unit = args.iterations, "iterations"
        if progress["iterations_done"] < total:
            print(f"paused after {progress['iterations_done']} {unit}; rerun the same command to continue")
            return progress
        chosen = out / ("best.pt" if (out / "best.pt").exists() else "last.pt")
        atomic_copy(chosen, out / "finetuned.pt")
        atomic_copy(meta_path(chosen), meta_path(out / "finetuned.pt"))
        progress["finetuned_from_file"] = chosen.name
        progress["phase"] = "after"
        save()
    if progress["phase"] == "after":
        t = time.time()
        progress["after"] = evaluate_phase(args, task, out / "finetuned.pt", "after")
        progress["wall_time_s"]["after"] = time.time() - t
        progress["phase"] = "report"
        save()
    if progress["phase"] == "report":
        t = time.time()
        write_report(args, task, meta, checkpoint, progress)
        progress["wall_time_s"]["report"] = time.time() - t
        progress["phase"] = "done"
        progress["done"] = True
        save()
    return progress


def eval_only(args: argparse.Namespace) -> dict:
    """Evaluate ``--checkpoint`` (or the shipped policy) in Exudyn; writes ``--out/eval.json`` and returns it."""
    checkpoint, meta = check_inputs(args)
    configure_torch_threads("cpu")  # the thread count of a fine-tuning run's evaluations: the same episodes
    with cli.FolderLock(args.out):
        metrics = evaluate_phase(args, task_config(meta, args.episode_steps, run_machine(args)), checkpoint, "eval")
        result = {"fidelity": f"exudyn-{args.actuators}", "seed": args.seed, "num_envs": args.num_envs,
                  "metrics": metrics, **provenance("cpu")}
        with atomic_output(args.out / "eval.json") as tmp:
            tmp.write_text(json.dumps(result, indent=2, default=float) + "\n")
    return result


@cli.entry_point(resumes=True)
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    if args.eval_only:
        with cli.reporting(resumes=False), cli.refusing(TransferError, CheckpointError):  # nothing to resume
            m = eval_only(args)["metrics"]
        print(f"{m['episodes']} episodes: paper {m['success_rate_paper']:.3f}, strict {m['success_rate_strict']:.3f}, "
              f"{m['failure_reasons']}; wrote {args.out / 'eval.json'}")
        return
    with cli.refusing(TransferError, CheckpointError):
        progress = run(args)
    if progress.get("done"):
        print(f"wrote {args.out / 'report.md'}, {args.out / 'report.json'}, {args.out / 'finetuned.pt'}")


if __name__ == "__main__":
    main()
