"""Evaluate a policy checkpoint on fresh randomized episodes of the low-fidelity environment.

``python -m policies.evaluate --checkpoint PATH --episodes 1024 --seed S --device cpu|cuda --json OUT.json``
Without ``--checkpoint`` the shipped policy (``policies/checkpoints/policy.pt``) is evaluated.
Scenario flags (generalization tests of the paper §6): ``--log-radius-scale``, ``--log-length-scale``,
``--ground-height`` (m), ``--terrain-roughness`` (max cube height, m), ``--incline-deg`` (machine roll and pitch
of this magnitude, random signs).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

from fidelity.env import ROUGH_TERRAIN_CUBES, Randomization
from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import SimOptions
from fidelity.machine import emit_json, machine_info
from fidelity.task import FAILURE_REASONS, wilson_interval
from policies.checkpoint import CheckpointError, meta_path, validate_checkpoint
from policies.config import PPOConfig
from policies.distributed import DistributedOnPolicyRunner
from policies.envs import RewardScaledEnv

SHIPPED = Path(__file__).resolve().parent / "checkpoints" / "policy.pt"


def load_runner(checkpoint: Path, env):
    """Validate the checkpoint and rebuild an rsl-rl runner with its training config and the checkpoint's weights."""
    validate_checkpoint(checkpoint)
    ppo = PPOConfig()
    mp = meta_path(checkpoint)
    if mp.exists():
        saved = json.loads(mp.read_text()).get("ppo", {})
        ppo = PPOConfig(**{k: v for k, v in saved.items() if k in PPOConfig.__dataclass_fields__})
    runner = DistributedOnPolicyRunner(RewardScaledEnv(env, 1.0), ppo.train_cfg(), log_dir=None,
                                       device=str(env.device))
    runner.load(str(checkpoint), load_cfg={"actor": True, "critic": True, "optimizer": False, "iteration": False,
                                           "rnd": False}, map_location=str(env.device))
    return runner


def load_policy(checkpoint: Path, env) -> torch.nn.Module:
    """The deterministic inference policy (actor mean, with its observation normalizer) of a checkpoint."""
    return load_runner(checkpoint, env).get_inference_policy(device=str(env.device))


def scenario_from_args(args: argparse.Namespace) -> tuple[dict, object, int]:
    scen = {"log_radius_scale": args.log_radius_scale, "log_length_scale": args.log_length_scale,
            "ground_height_m": args.ground_height, "terrain_roughness_m": args.terrain_roughness,
            "incline_deg": args.incline_deg, "actuator_rate_scale": args.actuator_rate_scale,
            "actuator_lag_s": args.actuator_lag_s}
    for k, v in scen.items():
        if v is None:
            continue
        if k.startswith("actuator"):
            if (k == "actuator_rate_scale" and not 0.05 <= v <= 1.0) or (k == "actuator_lag_s" and not 0 <= v <= 2.0):
                raise SystemExit(f"scenario value {k}={v} is outside the supported range")
            continue
        if ("scale" in k and not 0.2 <= v <= 3.0) or (k != "incline_deg" and "scale" not in k and not 0 <= v <= 2.0) \
                or (k == "incline_deg" and not 0 <= v <= 30):
            raise SystemExit(f"scenario value {k}={v} is outside the supported range")
    r = Randomization(
        log_radius_scale=(args.log_radius_scale,) * 2 if args.log_radius_scale else (1.0, 1.0),
        log_length_scale=(args.log_length_scale,) * 2 if args.log_length_scale else (1.0, 1.0),
        ground_z_m=(args.ground_height,) * 2 if args.ground_height else (0.0, 0.0),
        rough_height_m=(0.0, args.terrain_roughness) if args.terrain_roughness else (0.0, 0.0),
        incline_deg=(args.incline_deg,) * 2 if args.incline_deg else (0.0, 0.0),
        actuator_rate_scale=(args.actuator_rate_scale,) * 2 if args.actuator_rate_scale else (1.0, 1.0),
        actuator_lag_s=(args.actuator_lag_s,) * 2 if args.actuator_lag_s else (0.0, 0.0),
    )

    cubes = ROUGH_TERRAIN_CUBES if args.terrain_roughness else 0
    return {k: v for k, v in scen.items() if v is not None} or {"nominal": True}, r, cubes


def evaluate(checkpoint: Path, episodes: int, seed: int, device: str, scenario_args: argparse.Namespace,
             num_envs: int | None = None, progress: bool = True) -> dict:
    scenario, randomization, cubes = scenario_from_args(scenario_args)
    num_envs = min(episodes, num_envs or (64 if device == "cpu" else 1024))
    env = make_env(num_envs, device=device, seed=seed, randomization=randomization,
                   options=SimOptions(rough_cubes=cubes))
    env.set_stage(env.cfg.num_stages - 1)
    policy = load_policy(checkpoint, env)
    counts = {k: 0 for k in FAILURE_REASONS}
    n_paper = n_strict = n_total = n_nan = 0
    times: list[float] = []
    t0 = time.time()
    with torch.inference_mode():
        while n_total < episodes:
            obs = env.reset()
            first = torch.full((num_envs,), -1.0, device=env.device)
            for k in range(env.max_episode_length):
                obs, _, done, _ = env.step(policy(obs))
                if k < env.max_episode_length - 1:
                    ok = env.task.success_paper(env.sim.state()) & (first < 0)
                    first = torch.where(ok, torch.full_like(first, (k + 1) * env.cfg.control_dt_s), first)
            out = env.last_outcome
            take = min(num_envs, episodes - n_total)
            paper, strict = out["success_paper"][:take], out["success_strict"][:take]
            n_paper += int(paper.sum())
            n_strict += int(strict.sum())
            n_nan += int(out["nan_reset"][:take].sum())
            for i, name in enumerate(FAILURE_REASONS):
                counts[name] += int((out["reason"][:take] == i).sum())
            f = first[:take]
            times += f[paper & (f > 0)].tolist()
            n_total += take
            if progress:
                print(f"evaluate: {n_total}/{episodes} episodes, paper {n_paper / n_total:.3f}, "
                      f"strict {n_strict / n_total:.3f}", file=sys.stderr)
    return {
        "checkpoint": str(checkpoint), "episodes": n_total, "seed": seed, "scenario": scenario,
        "success_rate_paper": n_paper / n_total, "success_rate_strict": n_strict / n_total,
        "ci95_paper": wilson_interval(n_paper, n_total), "ci95_strict": wilson_interval(n_strict, n_total),
        "mean_time_to_success_s": sum(times) / len(times) if times else None,
        "failure_reasons": counts, "nan_resets": n_nan, "machine": machine_info(str(env.device)),
        "wall_time_s": time.time() - t0,
    }


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description="Evaluate a log-loading policy (paper and strict success, Wilson CIs).")
    p.add_argument("--checkpoint", type=Path, default=None, help="rsl-rl checkpoint (default: the shipped policy)")
    p.add_argument("--episodes", type=int, default=1024)
    p.add_argument("--seed", type=int, default=12345)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--num-envs", type=int, default=None)
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--log-radius-scale", type=float, default=None)
    p.add_argument("--log-length-scale", type=float, default=None)
    p.add_argument("--ground-height", type=float, default=None, help="ground under the log raised by this (m)")
    p.add_argument("--terrain-roughness", type=float, default=None, help="max height of terrain cubes (m)")
    p.add_argument("--incline-deg", type=float, default=None, help="machine roll/pitch magnitude (deg)")
    p.add_argument("--actuator-rate-scale", type=float, default=None,
                   help="slow actuators: servo set-point speed as a share of the action speed (0.05–1)")
    p.add_argument("--actuator-lag-s", type=float, default=None, help="slow actuators: set-point lag (s)")
    return p


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    checkpoint = args.checkpoint or SHIPPED
    if args.episodes <= 0:
        raise SystemExit("--episodes must be positive")
    try:
        validate_checkpoint(checkpoint)
    except CheckpointError as exc:
        hint = "" if args.checkpoint else " (no shipped policy found; pass --checkpoint)"
        raise SystemExit(f"error: {exc}{hint}") from exc
    result = evaluate(checkpoint, args.episodes, args.seed, args.device, args, args.num_envs)

    emit_json(result, args.json)


if __name__ == "__main__":
    main()
