"""Evaluate a policy checkpoint on fresh randomized episodes of the low-fidelity environment.

``python -m policies.evaluate --checkpoint PATH --episodes 1024 --seed S --device cpu|cuda --json OUT.json``
Without ``--checkpoint`` the shipped policy (``policies/checkpoints/dart_dr.pt``) is evaluated.
Scenario flags (generalization tests of the paper §6): ``--log-radius-scale``, ``--log-length-scale``,
``--ground-height`` (m), ``--terrain-roughness`` (max cube height, m), ``--incline-deg`` (machine roll and pitch
of this magnitude, random signs).

Outcomes: every world plays one scored episode per batch; the outcome is that of the episode's end (success or the
reason of :data:`fidelity.task.FAILURE_REASONS`), or ``solver_failure`` for a world the simulator broke (NaN or
overflow, found by the env's check) — that world's episode is not scored as a task failure, and what it plays after
its reset is not scored. All input (flags, checkpoint actor and critic, ``--json`` path, device) is checked before
the environment is built.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

from fidelity.env import ROUGH_TERRAIN_CUBES, Randomization
from fidelity.episodes import OUTCOMES, run_episodes  # noqa: F401 - OUTCOMES: the result's outcomes
from fidelity.lowfi.env import make_env
from fidelity.lowfi.mjcf import SimOptions
from fidelity.machine import Machine, add_machine, load_machine, machine_from_args
from fidelity.task import FAILURE_REASONS, TaskError  # noqa: F401 - beside OUTCOMES
from infra import cli
from infra.cli import CliError
from infra.host import emit_json, provenance
from policies.checkpoint import CheckpointError, check_machine, read_meta, validate_checkpoint
from policies.config import PPOConfig
from policies.distributed import DistributedOnPolicyRunner
from policies.envs import RewardScaledEnv

#: The shipped default policy (imported wherever the default checkpoint is needed).
SHIPPED = Path(__file__).resolve().parent / "checkpoints" / "dart_dr.pt"
#: Supported range of each scenario flag (generalization tests): (low, high).
SCENARIO_RANGES = {"log_radius_scale": (0.2, 3.0), "log_length_scale": (0.2, 3.0), "ground_height_m": (0.0, 2.0),
                   "terrain_roughness_m": (0.0, 2.0), "incline_deg": (0.0, 30.0), "actuator_rate_scale": (0.05, 1.0),
                   "actuator_lag_s": (0.0, 2.0)}


def load_runner(checkpoint: Path, env):
    """Validate the checkpoint and rebuild an rsl-rl runner with its training config and the checkpoint's weights."""
    validate_checkpoint(checkpoint)
    saved = read_meta(checkpoint).get("ppo", {})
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
        lo, hi = SCENARIO_RANGES[k]
        if v is not None and not lo <= v <= hi:  # NaN fails too
            cli.fail(f"scenario value {k}={v} is outside the supported range [{lo:g}, {hi:g}]")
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
             num_envs: int | None = None, progress: bool = True, actuators: str = "servo",
             machine: Machine | None = None) -> dict:
    """``actuators``: ``servo`` (the joint position servos) or ``hydraulic`` (the crane's hydraulic functions).
    ``machine``: the crane, bunk and log start region (default: the shipped paper forwarder); a checkpoint trained
    on another machine is run with a warning (:func:`policies.checkpoint.check_machine`)."""
    machine = machine or load_machine()
    scenario, randomization, cubes = scenario_from_args(scenario_args)
    validate_checkpoint(checkpoint)  # before the env is built
    check_machine(checkpoint, machine.identity())
    num_envs = min(episodes, num_envs or (64 if device == "cpu" else 1024))
    env = make_env(num_envs, device=device, seed=seed, randomization=randomization,
                   options=SimOptions(rough_cubes=cubes), actuators=actuators, spec=machine.spec,
                   task_config=machine.task_config())
    env.set_stage(env.cfg.num_stages - 1)
    policy = load_policy(checkpoint, env)
    stats = play_episodes(env, policy, episodes, progress)
    return {"checkpoint": str(checkpoint), "seed": seed, "scenario": scenario, "actuators": actuators, **stats,
            **provenance(str(env.device)), "forwarder": machine.record()}


def play_episodes(env, policy, episodes: int, progress: bool = True) -> dict:
    """Play ``episodes`` episodes with ``policy`` through :func:`fidelity.episodes.run_episodes` (batches of
    ``env.num_envs`` worlds, each reset and stepped ``env.max_episode_length`` times; a world's outcome is that of
    its first episode end in the batch) and return the result schema
    (:meth:`fidelity.episodes.EpisodeResult.to_dict`: episodes, success rates with Wilson CIs, mean time to success,
    ``failure_reasons`` over :data:`OUTCOMES`, ``nan_resets`` = ``solver_failures``, …)."""
    def report(score) -> None:
        print(f"evaluate: {score.episodes}/{episodes} episodes, paper {score.paper / score.episodes:.3f}, "
              f"strict {score.strict / score.episodes:.3f}", file=sys.stderr)

    return run_episodes(env, policy, episodes, progress=report if progress else None).to_dict()


def build_parser() -> argparse.ArgumentParser:
    def supported(key: str) -> str:
        lo, hi = SCENARIO_RANGES[key]
        return f"supported {lo:g}-{hi:g}"

    p = cli.ArgumentParser(prog="python -m policies.evaluate",
                           description="Evaluate a log-loading policy (paper and strict success, Wilson CIs).")
    p.add_argument("--checkpoint", type=Path, default=None, help="rsl-rl checkpoint (default: the shipped policy)")
    p.add_argument("--episodes", type=cli.positive_int, default=1024)
    p.add_argument("--seed", type=cli.nonnegative_int, default=12345)
    p.add_argument("--device", default="cpu", choices=["cpu", "cuda"])
    p.add_argument("--num-envs", type=cli.positive_int, default=None,
                   help="worlds per batch (default: 64 on the CPU, 1024 on the GPU)")
    p.add_argument("--json", type=Path, default=None, help="also write the result JSON here")
    p.add_argument("--log-radius-scale", type=cli.finite_float, default=None,
                   help=f"log radius × this ({supported('log_radius_scale')})")
    p.add_argument("--log-length-scale", type=cli.finite_float, default=None,
                   help=f"log length × this ({supported('log_length_scale')})")
    p.add_argument("--ground-height", type=cli.finite_float, default=None,
                   help=f"ground under the log raised by this (m, {supported('ground_height_m')})")
    p.add_argument("--terrain-roughness", type=cli.finite_float, default=None,
                   help=f"max height of terrain cubes (m, {supported('terrain_roughness_m')})")
    p.add_argument("--incline-deg", type=cli.finite_float, default=None,
                   help=f"machine roll/pitch magnitude (deg, {supported('incline_deg')})")
    p.add_argument("--actuator-rate-scale", type=cli.finite_float, default=None,
                   help="slow actuators: servo set-point speed as a share of the action speed "
                        f"({supported('actuator_rate_scale')})")
    p.add_argument("--actuator-lag-s", type=cli.finite_float, default=None,
                   help=f"slow actuators: set-point lag (s, {supported('actuator_lag_s')})")
    p.add_argument("--actuators", default="servo", choices=["servo", "hydraulic"],
                   help="joint position servos, or the crane's hydraulic functions driving the joints")
    add_machine(p)
    cli.add_verbose(p)
    return p


@cli.entry_point()
def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    checkpoint = args.checkpoint or SHIPPED
    machine = machine_from_args(args)
    with cli.refusing(TaskError):  # everything before the environment is built
        scenario_from_args(args)
        if args.actuators != "servo" and (args.actuator_rate_scale is not None or args.actuator_lag_s is not None):
            cli.fail("--actuator-rate-scale/--actuator-lag-s stand in for hydraulics in the servo env; drop them "
                     "with --actuators hydraulic")
        cli.refuse_missing_cuda(args.device)
        if args.json:
            cli.refuse_unwritable_file(args.json, "--json")
        try:
            validate_checkpoint(checkpoint)
        except CheckpointError as exc:
            hint = "" if args.checkpoint else " (no shipped policy found; pass --checkpoint)"
            raise CliError(f"{exc}{hint}") from None
        try:  # a policy for another observation layout is refused here; evaluate() warns about another machine
            check_machine(checkpoint, machine.identity(), warn=lambda _: None)
        except CheckpointError as exc:
            raise CliError(str(exc)) from None
    result = evaluate(checkpoint, args.episodes, args.seed, args.device, args, args.num_envs,
                      actuators=args.actuators, machine=machine)
    emit_json(result, args.json)


if __name__ == "__main__":
    main()
