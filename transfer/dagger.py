"""DAgger fine-tuning in Exudyn (``transfer.finetune --method dagger``): the scripted oracle labels the states the
low-fidelity policy reaches on the high-fidelity machine, and the actor is refit on them.

Why an oracle-labelled refit rather than PPO: PPO fine-tuning at a small Exudyn budget has to learn from a few
hundred noisy batches with a critic fitted on other dynamics (measurements in docs/results.md and CHANGELOG.md).
The memoryless oracle (:mod:`fidelity.oracle`), a feedback law on the observed state, loads the logs on the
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

Resume: a round is committed when ``progress.json`` records it. Every random draw of round k comes from seeds of
(``--seed``, k) (the Exudyn episodes, the oracle-driven worlds, the refit's minibatches), the Exudyn worlds replay a
seed exactly whatever they played before, and a resumed run drops what a killed round had already written (its
Exudyn samples, its refit in ``last.pt``), so a run killed anywhere and rerun ends with the same weights and
numbers as an uninterrupted one.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import torch
from tqdm import tqdm

from infra.files import atomic_copy, atomic_output, atomic_write_json
from policies.checkpoint import CheckpointError, load_torch, save_checkpoint_meta, save_torch, validate_checkpoint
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


#: ``infos`` key of a round's checkpoint (``last.pt``): the DAgger rounds whose refits it holds
ROUNDS_DONE = "dagger_rounds_done"
#: ``last.pt`` as it was before the running round overwrote it (the round's start, kept until the round is committed)
PREVIOUS = "last_previous.pt"


DATA_KEYS = ("anchor_obs", "anchor_act", "obs", "act")


def _samples_of(rounds: list[dict]) -> int:
    """Exudyn samples in the aggregate after the refits of ``rounds`` (the last refit's cumulative count)."""
    refits = [r for r in rounds if r.get("samples") is not None]
    return int(refits[-1]["samples"]) if refits else 0


def committed_data(data: dict, rounds: list[dict]) -> dict:
    """The aggregate of the committed ``rounds``: Exudyn samples that a round killed before its record in
    ``progress.json`` had already saved are dropped (the resumed round collects them again)."""
    n = _samples_of(rounds)
    if data["obs"].shape[0] < n:
        raise CheckpointError(f"DAgger data holds {data['obs'].shape[0]} Exudyn samples, fewer than the {n} of the "
                              "rounds in progress.json; pass --force to start the run over")
    return {**data, "obs": data["obs"][:n], "act": data["act"][:n]}


def _read_data(path: Path, log) -> dict | None:
    """The aggregate in ``path``; None (reported through ``log``) when there is none or it is damaged."""
    if not path.exists():
        return None
    try:
        data = load_torch(path, "DAgger data")
        if not isinstance(data, dict) or any(k not in data for k in DATA_KEYS):
            raise CheckpointError(f"DAgger data {path} lacks {[k for k in DATA_KEYS if k not in data]}"
                                  if isinstance(data, dict) else f"DAgger data {path} is not a dict")
    except CheckpointError as exc:
        log(f"resume: skipping {path.name}: {exc}")
        return None
    return data


def _round_checkpoints(out: Path, committed: int, log) -> list[tuple[int, Path]]:
    """The intact round checkpoints of ``out`` (``last.pt``, ``last_previous.pt``) as (rounds whose refits they
    hold, path), for at most ``committed`` rounds; a damaged one is reported through ``log`` and left out."""
    found = []
    for path in (out / "last.pt", out / PREVIOUS):
        if not path.exists():
            continue
        try:
            loaded = validate_checkpoint(path)
        except CheckpointError as exc:
            log(f"resume: skipping {path.name}: {exc}")
            continue
        held = (loaded.get("infos") or {}).get(ROUNDS_DONE)
        if held is None and path.name == "last.pt":  # a checkpoint written before rounds were recorded in it
            held = committed
        if held is not None and int(held) <= committed:  # a round ahead: killed before progress.json recorded it
            found.append((int(held), path))
    return found


def resume_state(out: Path, checkpoint: Path, rounds: list[dict], log=print) -> tuple[int, Path, dict | None]:
    """Where the DAgger rounds continue: (rounds kept, the actor the next round starts from, the aggregate cut to
    the kept rounds or None when the anchor is to be collected again). The newest state whose actor and Exudyn
    samples are both intact: the ``rounds`` committed in ``progress.json`` from ``last.pt`` (or
    ``last_previous.pt`` when the run was killed after ``last.pt`` got the next round's refit but before that round
    was recorded); with a damaged file an older round whose start ``last_previous.pt`` holds; else round 0 from the
    low-fi ``checkpoint`` (with the anchor collected again when ``dagger_data.pt`` is damaged). Files passed over
    are reported through ``log``."""
    committed = len(rounds)
    data = _read_data(out / "dagger_data.pt", log)
    held = -1 if data is None else int(data["obs"].shape[0])
    candidates = sorted(_round_checkpoints(out, committed, log), reverse=True) + [(0, checkpoint)]
    r, path = next((r, p) for r, p in candidates if r == 0 or held >= _samples_of(rounds[:r]))
    return r, path, None if data is None else committed_data(data, rounds[:r])


def roll_back(progress: dict, rounds_kept: int) -> None:
    """``progress`` as it was after the first ``rounds_kept`` DAgger rounds (resuming from an older state): their
    records, step count and best measured round."""
    rounds = progress["dagger_rounds"][:rounds_kept]
    progress["dagger_rounds"] = rounds
    progress.update(iterations_done=rounds_kept, env_steps=rounds[-1]["env_steps"] if rounds else 0)
    progress.pop("best", None)
    for r in rounds:  # the rule of dagger_phase: the best learner-driven score, ties to the later round
        score = r["learner_success_paper"] + r["learner_success_strict"]
        if r["learner_episodes"] > 0 and ("best" not in progress or score >= progress["best"]["score"]):
            progress["best"] = {"iteration": r["round"], "score": score}


def _write_round_csv(path: Path, rounds: list[dict]) -> None:
    cols = ["iteration", "success_rate_paper", "success_rate_strict", "beta", "learner_episodes", "env_steps",
            "samples", "mse_last_epoch"]
    with atomic_output(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rounds:
            w.writerow({**r, "iteration": r["round"], "success_rate_paper": r["learner_success_paper"],
                        "success_rate_strict": r["learner_success_strict"]})


def dagger_phase(args, task, meta: dict, checkpoint: Path, progress: dict, make_env, ppo, train_seed_offset: int):
    """Run (or resume) the DAgger rounds; writes ``last.pt``/``best.pt`` (+ metadata), ``metrics.csv``,
    ``dagger_data.pt`` (the aggregate, for resuming) and ``last_previous.pt`` (the running round's start) in
    ``args.out`` and updates ``progress``."""
    out: Path = args.out
    data_path, last, best_path = out / "dagger_data.pt", out / "last.pt", out / "best.pt"
    rounds: list[dict] = progress.setdefault("dagger_rounds", [])
    t0 = time.time() - progress["wall_time_s"].get("finetune", 0.0)

    def save_progress():
        progress["wall_time_s"]["finetune"] = time.time() - t0
        atomic_write_json(out / "progress.json", progress)

    committed = len(rounds)
    kept, start, data = resume_state(out, checkpoint, rounds, print)
    if kept < committed or (data is None and committed):
        again = " with the anchor demonstrations collected again" if data is None else ""
        print(f"resume: falling back to {start.name if kept else 'the low-fi checkpoint'} (DAgger round {kept}"
              f"{again}; the run had reached round {committed})")
        roll_back(progress, kept)
        rounds = progress["dagger_rounds"]
        save_progress()
    if data is not None:
        if "anchor" not in progress and "anchor_stats" in data:  # killed between the anchor and its record
            progress["anchor"] = data["anchor_stats"]
    else:
        a_obs, a_act, a_stats = anchor_data(meta, task, args.anchor_episodes, args.seed + train_seed_offset)
        data = {"anchor_obs": a_obs, "anchor_act": a_act, "obs": a_obs[:0], "act": a_act[:0], "anchor_stats": a_stats}
        save_torch(data, data_path)
        progress["anchor"] = a_stats
        save_progress()
    seed_everything(args.seed + train_seed_offset)
    env = make_env(args, task, args.num_envs, seed_offset=train_seed_offset)
    try:
        runner = DistributedOnPolicyRunner(RewardScaledEnv(env, ppo.reward_scale), ppo.train_cfg(), log_dir=None,
                                           device="cpu")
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
                save_torch(data, data_path)
            if start not in (checkpoint, out / PREVIOUS):  # this round's start stays on disk until the round is
                atomic_copy(start, out / PREVIOUS)  # committed (progress.json)
            runner.save(str(last), infos={ROUNDS_DONE: k + 1})
            start = last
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
