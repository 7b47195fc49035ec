"""Optional imitation warm start from the scripted oracle (a sample-efficiency aid, not the paper's method).

``python -m policies.pretrain --device cuda --num-envs 4096 --episodes 4096 --dagger-rounds 6 --out runs/bc`` runs
the oracle (:mod:`fidelity.oracle`) in the low-fidelity environment, records (observation, action) pairs, fits the
PPO actor's observation normalizer and regresses its mean action on the oracle's (MSE). With ``--dagger-rounds R``
it then runs DAgger (Ross et al. 2011): R rounds in which the *learner* drives (each world is handed to the oracle
with probability β = ``beta0``·½^round), the oracle labels the very states the learner reaches, and the actor is
refit on the growing data set. Plain cloning only sees the oracle's own states and compounds its errors
(docs/training.md). The expert is the oracle's *memoryless* mode (phase inferred from the state): the default
oracle's phase register and timers make its label depend on the trajectory, so a learner state off the oracle's
own path would get a label from a phase that does not fit the state (docs/design.md, imitation).

Saves an rsl-rl checkpoint ``runs/bc/bc.pt`` (+ metadata with the per-round learner success).
``python -m policies.train ... --init-from runs/bc/bc.pt`` then starts PPO from it. Results from a warm-started
policy must say so (the metadata records ``"init_from"``).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import torch
from tensordict import TensorDict

from fidelity.machine import add_machine, machine_from_args
from fidelity.oracle import CLOSE, RETRACT, Oracle
from fidelity.task import REWARD_STAGES, TaskConfig
from infra import cli
from infra.host import provenance
from policies.checkpoint import save_checkpoint_meta
from policies.config import PPOConfig
from policies.distributed import DistributedOnPolicyRunner, set_action_std
from policies.envs import RewardScaledEnv, make_training_env


def collect_demonstrations(env, episodes: int, progress: bool = True, noise_std: float = 0.0,
                           generator: torch.Generator | None = None,
                           noise_until_phase: int | None = None) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """Oracle rollouts: observations (M, 53), actions (M, 6) and the oracle's success statistics.

    ``noise_std`` > 0: DART (Laskey et al. 2017) — the executed action is the oracle's plus Gaussian noise, the label
    stays the clean oracle action, so the data covers the states just off the oracle's path and what it does there
    (plain cloning only sees the path itself and compounds its errors). ``noise_until_phase``: see
    :func:`rollout_labelled`."""
    obs, act, stats = rollout_labelled(env, None, episodes, 1.0, generator, progress, noise_std, noise_until_phase)
    return obs, act, {"episodes": stats["episodes"], "oracle_success_strict": stats["oracle_success_strict"],
                      "noise_std": noise_std}


def rollout_labelled(env, actor, episodes: int, beta: float, generator: torch.Generator | None,
                     progress: bool = True, noise_std: float = 0.0,
                     noise_until_phase: int | None = None) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """DAgger data: each world is driven by the oracle (probability ``beta``, per episode) or by the actor's mean
    action; every visited state is labelled with the (memoryless) oracle's action. ``beta = 1``: plain oracle
    demonstrations (``actor`` unused). ``noise_std``: Gaussian noise (normalized action units, per step) added to
    the executed crane-function actions (not the grapple) of oracle-driven worlds only (DART), in the oracle phases
    up to ``noise_until_phase`` (default: CLOSE, i.e. until the log is gripped); labels are never noisy. Returns
    (obs, labels, stats) where stats has the learner-driven worlds' paper/strict success (an on-policy evaluation
    for free) and the oracle-driven worlds' strict success (None without oracle-driven worlds)."""
    noise_until_phase = CLOSE if noise_until_phase is None else noise_until_phase
    oracle = Oracle(env.num_envs, env.device, env.spec, env.cfg.control_dt_s, memoryless=True)
    obs_l, act_l = [], []
    n = n_learner = ok_paper = ok_strict = ok_oracle = 0
    everyone = torch.ones(env.num_envs, dtype=torch.bool, device=env.device)
    while n < episodes:
        obs = env.reset()["policy"]
        oracle.reset(everyone)
        expert = everyone if beta >= 1.0 else torch.rand(env.num_envs, generator=generator, device=env.device) < beta
        for _ in range(env.max_episode_length):
            label = oracle.act(env.sim.state())
            obs_l.append(obs.clone())
            act_l.append(label.float())
            drive = label
            if noise_std > 0.0:
                noise = torch.randn(label.shape, generator=generator, device=env.device) * noise_std
                # crane functions only: the jaw angle is the memoryless oracle's memory (how far the grasp or the
                # release has gone); noise on it makes the oracle's labels contradict themselves
                noise[:, 5] = 0.0
                # and only until the log is gripped (approach, descent, closing: where cloned policies fail to
                # grasp); noise in every phase teaches a clone that never releases (docs/training.md, DART table)
                noise = noise * (oracle.phase <= noise_until_phase)[:, None]
                drive = (label + noise).clamp(-1.0, 1.0)
            if beta < 1.0:
                with torch.no_grad():
                    mine = actor(TensorDict({"policy": obs}, batch_size=[env.num_envs]))
                drive = torch.where(expert[:, None], drive, mine)
            obs = env.step(drive)[0]["policy"]
        learner = ~expert
        n_learner += int(learner.sum())
        ok_paper += int((env.last_outcome["success_paper"] & learner).sum())
        ok_strict += int((env.last_outcome["success_strict"] & learner).sum())
        ok_oracle += int((env.last_outcome["success_strict"] & expert).sum())
        n += env.num_envs
        if progress and beta >= 1.0:
            print(f"demonstrations: {n}/{episodes} episodes, oracle strict success {ok_oracle / n:.3f}", flush=True)
        elif progress:
            print(f"dagger rollouts: {n}/{episodes} episodes (beta {beta:.2f}), learner success paper "
                  f"{ok_paper / max(n_learner, 1):.3f} strict {ok_strict / max(n_learner, 1):.3f}", flush=True)
    stats = {"episodes": n, "beta": beta, "learner_episodes": n_learner,
             "learner_success_paper": ok_paper / max(n_learner, 1),
             "learner_success_strict": ok_strict / max(n_learner, 1),
             # None: no oracle-driven episode this round (beta 0), so no rate to report
             "oracle_success_strict": ok_oracle / (n - n_learner) if n > n_learner else None}
    return torch.cat(obs_l), torch.cat(act_l), stats


def fit_normalizer(actor, obs: torch.Tensor, batch: int = 4096) -> None:
    """Feed observations to the actor's running observation normalizer (new samples only: it accumulates)."""
    for i in range(0, obs.shape[0], batch):
        actor.update_normalization(TensorDict({"policy": obs[i:i + batch]}, batch_size=[min(batch, obs.shape[0] - i)]))


def behaviour_clone(actor, obs: torch.Tensor, act: torch.Tensor, epochs: int = 20, batch: int = 4096,
                    lr: float = 1e-3, seed: int = 0, normalize: bool = True) -> list[float]:
    """Fit the rsl-rl MLP actor's normalizer (unless ``normalize`` is False) and mean action to (obs, act);
    returns the loss per epoch."""
    gen = torch.Generator(device=obs.device).manual_seed(seed)
    if normalize:
        fit_normalizer(actor, obs, batch)
    params = [p for n, p in actor.named_parameters() if "distribution" not in n]
    opt = torch.optim.Adam(params, lr=lr)
    steps = epochs * -(-obs.shape[0] // batch)
    # cosine decay to lr/20: the oracle's actions are sharp functions of the state, the last steps refine them
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=steps, eta_min=lr / 20)
    losses = []
    for _ in range(epochs):
        perm = torch.randperm(obs.shape[0], generator=gen, device=obs.device)
        total, count = 0.0, 0
        for i in range(0, obs.shape[0], batch):
            idx = perm[i:i + batch]
            td = TensorDict({"policy": obs[idx]}, batch_size=[idx.numel()])
            loss = torch.nn.functional.mse_loss(actor(td), act[idx])
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * idx.numel()
            count += idx.numel()
        losses.append(total / count)
    return losses


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python -m policies.pretrain", description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"])
    p.add_argument("--num-envs", type=cli.positive_int, default=1024)
    p.add_argument("--episodes", type=cli.positive_int, default=4096)
    p.add_argument("--epochs", type=cli.positive_int, default=20)
    p.add_argument("--seed", type=cli.nonnegative_int, default=0)
    p.add_argument("--reward", default="r1r2+r3", choices=list(REWARD_STAGES))
    p.add_argument("--w", type=cli.positive_float, default=10.0)
    p.add_argument("--std", type=cli.float_in(0.0, 2.0, low_open=True), default=0.2,
                   help="initial PPO action std stored with the clone")
    p.add_argument("--dagger-rounds", type=cli.nonnegative_int, default=0, help="DAgger rounds after the initial clone")
    p.add_argument("--dagger-episodes", type=cli.positive_int, default=None,
                   help="episodes per DAgger round (default --episodes)")
    p.add_argument("--dagger-epochs", type=cli.positive_int, default=10,
                   help="refit epochs over the aggregate per round")
    p.add_argument("--dagger-lr", type=cli.positive_float, default=3e-4, help="refit learning rate (cosine-decayed)")
    p.add_argument("--beta0", type=cli.float_in(0.0, 1.0), default=0.5,
                   help="oracle share in the first DAgger round (halves per round)")
    p.add_argument("--max-samples", type=cli.positive_int, default=12_000_000,
                   help="aggregate cap (oldest oracle-only samples dropped first); bounds memory")
    p.add_argument("--batch", type=cli.positive_int, default=4096, help="regression mini-batch")
    p.add_argument("--noise-std", type=cli.float_in(0.0, 1.0), default=0.0,
                   help="DART: Gaussian noise on the oracle's executed actions (labels stay clean, normalized action "
                        "units), e.g. 0.3")
    p.add_argument("--noise-phases", choices=["grasp", "all"], default="grasp",
                   help="DART noise until the log is gripped (grasp, default) or in every phase (all)")
    p.add_argument("--actuator-dr", action="store_true",
                   help="demonstrations with the slow-actuator randomization (policies.envs.ACTUATOR_DR)")
    p.add_argument("--dr", action="store_true",
                   help="demonstrations under the scene domain randomization (policies.envs, as policies.train --dr)")
    p.add_argument("--dr-max-incline-deg", type=cli.float_in(0.0, 10.0), default=None,
                   help="with --dr: machine inclination drawn from [0, this] (0 = level; the oracle loads few "
                        "logs on an inclined machine, docs/design.md)")
    p.add_argument("--out", type=Path, required=True)
    add_machine(p)
    cli.add_verbose(p)
    args = p.parse_args(argv)
    machine = machine_from_args(args)
    with cli.refusing():  # before the oracle's demonstrations
        if args.dr_max_incline_deg is not None and not args.dr:
            raise cli.CliError("--dr-max-incline-deg needs --dr")
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_dir(args.out)
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    env = make_training_env(min(args.num_envs, args.episodes), args.device,
                            machine.task_config(TaskConfig(reward=args.reward, weight_b=args.w)), args.seed,
                            domain_randomization=args.dr, actuator_randomization=args.actuator_dr,
                            dr_max_incline_deg=args.dr_max_incline_deg, spec=machine.spec)
    noise_gen = torch.Generator(device=env.device).manual_seed(args.seed + 7)
    obs, act, stats = collect_demonstrations(env, args.episodes, noise_std=args.noise_std, generator=noise_gen,
                                             noise_until_phase=CLOSE if args.noise_phases == "grasp" else RETRACT)
    stats["noise_phases"] = args.noise_phases
    ppo = PPOConfig()
    runner = DistributedOnPolicyRunner(RewardScaledEnv(env, ppo.reward_scale), ppo.train_cfg(), log_dir=None,
                                       device=str(env.device))
    actor = runner.alg.actor
    rounds: list[dict] = []
    with torch.inference_mode(False):
        obs, act = obs.clone(), act.clone()
        losses = behaviour_clone(actor, obs, act, epochs=args.epochs, seed=args.seed, batch=args.batch)
        env_steps = int(obs.shape[0])
        gen = torch.Generator(device=env.device).manual_seed(args.seed + 1)
        # Each round's rollout also scores the policy that drove it (learner worlds); the best scored policy is
        # kept (a last rollout with beta = 0 scores the final refit): a refit can lose success, so the result is
        # the best round, not the last (docs/design.md, imitation).
        best = None
        for k in range(args.dagger_rounds + 1 if args.dagger_rounds else 0):
            last = k == args.dagger_rounds
            beta = 0.0 if last else args.beta0 * 0.5**k
            new_obs, new_act, r_stats = rollout_labelled(env, actor, args.dagger_episodes or args.episodes, beta, gen)
            env_steps += int(new_obs.shape[0])
            score = r_stats["learner_success_paper"] + r_stats["learner_success_strict"]
            if best is None or score > best[0]:
                best = (score, k, {n: v.detach().clone() for n, v in actor.state_dict().items()})
            if last:
                rounds.append({**r_stats, "measure_only": True, "wall_time_s": time.time() - t0})
                print(json.dumps(rounds[-1]), flush=True)
                break
            fit_normalizer(actor, new_obs, args.batch)
            obs, act = torch.cat([obs, new_obs])[-args.max_samples:], torch.cat([act, new_act])[-args.max_samples:]
            del new_obs, new_act
            r_losses = behaviour_clone(actor, obs, act, epochs=args.dagger_epochs, seed=args.seed + k + 1,
                                       batch=args.batch, normalize=False, lr=args.dagger_lr)
            rounds.append({**r_stats, "samples": int(obs.shape[0]), "mse_last_epoch": r_losses[-1],
                           "wall_time_s": time.time() - t0})
            print(json.dumps(rounds[-1]), flush=True)
        if best is not None:
            actor.load_state_dict(best[2])
            selected = best[1]  # policy that drove round `selected` (0 = the initial clone)
        else:
            selected = None
    # a cloned policy is precise: start PPO's exploration noise small, or the first updates undo the imitation
    # (docs/design.md, imitation)
    set_action_std(runner, args.std)
    path = args.out / "bc.pt"
    runner.save(str(path))
    method = "DAgger on fidelity.oracle" if args.dagger_rounds else "behaviour cloning of fidelity.oracle"
    meta = {"method": method, "samples": int(obs.shape[0]), **stats,
            "epochs": args.epochs, "mse_per_epoch": losses, "dagger_rounds": rounds, "beta0": args.beta0,
            "dagger_lr": args.dagger_lr, "selected_round": selected,
            "init_std": args.std, "ppo": ppo.as_dict(), "reward": args.reward, "w": args.w,
            "actuator_randomization": args.actuator_dr, "domain_randomization": args.dr,
            "dr_max_incline_deg": args.dr_max_incline_deg, "seed": args.seed, "device": str(env.device),
            **provenance(str(env.device)), "forwarder": machine.identity(),
            "wall_time_s": time.time() - t0, "env_steps": env_steps}
    save_checkpoint_meta(path, meta)
    print(json.dumps({k: v for k, v in meta.items() if k != "ppo"}, indent=2))


if __name__ == "__main__":
    main()
