"""Optional behaviour-cloning warm start from the scripted oracle (a sample-efficiency aid, not the paper's method).

``python -m policies.pretrain --device cuda --num-envs 1024 --episodes 4096 --out runs/bc`` runs the oracle
(:mod:`fidelity.oracle`) in the low-fidelity environment, records (observation, action) pairs, fits the PPO actor's
observation normalizer and regresses its mean action on the oracle's (MSE), and saves an rsl-rl checkpoint
``runs/bc/bc.pt`` (+ metadata). ``python -m policies.train ... --init-from runs/bc/bc.pt`` then starts PPO from it.
Results from a warm-started policy must say so (the metadata records ``"init_from"``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from tensordict import TensorDict


def collect_demonstrations(env, episodes: int, progress: bool = True) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """Oracle rollouts: observations (M, 53), actions (M, 6) and the oracle's success statistics."""
    from fidelity.oracle import Oracle

    oracle = Oracle(env.num_envs, env.device, env.spec, env.cfg.control_dt_s)
    obs_l, act_l = [], []
    n, ok = 0, 0
    while n < episodes:
        obs = env.reset()["policy"]
        oracle.reset(torch.ones(env.num_envs, dtype=torch.bool, device=env.device))
        for _ in range(env.max_episode_length):
            a = oracle.act(env.sim.state())
            obs_l.append(obs.clone())
            act_l.append(a.clone())
            obs = env.step(a)[0]["policy"]
        ok += int(env.last_outcome["success_strict"].sum())
        n += env.num_envs
        if progress:
            print(f"demonstrations: {n}/{episodes} episodes, oracle strict success {ok / n:.3f}", flush=True)
    return torch.cat(obs_l), torch.cat(act_l), {"episodes": n, "oracle_success_strict": ok / n}


def behaviour_clone(actor, obs: torch.Tensor, act: torch.Tensor, epochs: int = 20, batch: int = 4096,
                    lr: float = 1e-3, seed: int = 0) -> list[float]:
    """Fit the rsl-rl MLP actor's normalizer and mean action to (obs, act); returns the loss per epoch."""
    gen = torch.Generator(device=obs.device).manual_seed(seed)
    for i in range(0, obs.shape[0], batch):
        actor.update_normalization(TensorDict({"policy": obs[i:i + batch]}, batch_size=[min(batch, obs.shape[0] - i)]))
    params = [p for n, p in actor.named_parameters() if "distribution" not in n]
    opt = torch.optim.Adam(params, lr=lr)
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
            total += float(loss.detach()) * idx.numel()
            count += idx.numel()
        losses.append(total / count)
    return losses


def main(argv: list[str] | None = None) -> None:
    from fidelity.env import make_env
    from fidelity.task import TaskConfig
    from policies.checkpoint import save_checkpoint_meta
    from policies.config import PPOConfig
    from policies.distributed import DistributedOnPolicyRunner
    from policies.envs import RewardScaledEnv

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"])
    p.add_argument("--num-envs", type=int, default=1024)
    p.add_argument("--episodes", type=int, default=4096)
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--reward", default="r1r2+r3")
    p.add_argument("--w", type=float, default=10.0)
    p.add_argument("--std", type=float, default=0.2, help="initial PPO action std stored with the clone")
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)
    if args.episodes <= 0 or args.num_envs <= 0:
        p.error("--episodes and --num-envs must be positive")
    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    env = make_env(min(args.num_envs, args.episodes), device=args.device, seed=args.seed,
                   task_config=TaskConfig(reward=args.reward, weight_b=args.w))
    obs, act, stats = collect_demonstrations(env, args.episodes)
    ppo = PPOConfig()
    runner = DistributedOnPolicyRunner(RewardScaledEnv(env, ppo.reward_scale), ppo.train_cfg(), log_dir=None,
                                       device=str(env.device))
    with torch.inference_mode(False):
        losses = behaviour_clone(runner.alg.actor, obs.clone(), act.clone(), epochs=args.epochs, seed=args.seed)
    # a cloned policy is precise: start PPO's exploration noise small, or the first updates undo the imitation
    # (measured on CPU with std 0.8: the return fell from 19.6 to 10 in the first 150 PPO iterations)
    with torch.no_grad():
        runner.alg.actor.distribution.std_param.fill_(args.std)
    path = args.out / "bc.pt"
    runner.save(str(path))
    meta = {"method": "behaviour cloning of fidelity.oracle", "samples": int(obs.shape[0]), **stats,
            "epochs": args.epochs, "mse_per_epoch": losses, "init_std": args.std, "ppo": ppo.as_dict(), "reward": args.reward, "w": args.w,
            "seed": args.seed, "device": str(env.device), "wall_time_s": time.time() - t0,
            "env_steps": int(obs.shape[0])}
    save_checkpoint_meta(path, meta)
    print(json.dumps({k: v for k, v in meta.items() if k != "ppo"}, indent=2))


if __name__ == "__main__":
    main()
