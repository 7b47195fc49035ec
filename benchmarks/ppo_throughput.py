"""PPO loop throughput beside the environment's own control-step rate, measured in one process on one device.

For each world count the environment of ``policies.train`` (nominal scene, curriculum stage 0, episode lengths
spread as the trainer spreads them, so episodes end and reset in every step) is built once, then measured as:

* ``env``: the environment alone with the PPO actor's inference in the loop (the actor MLP with its observation
  normalizer, sampled actions; no critic, no learning) → ``env_control_steps_per_s``;
* one row per PPO loop variant: ``runner.learn(iterations)`` after warm-up iterations →
  ``ppo_env_steps_per_s`` (environment steps per second of the whole loop: rollout, returns, update, logging) and
  ``ratio`` = ppo_env_steps_per_s / env_control_steps_per_s. Variants:
  ``rsl``: the runner as ``policies.train`` builds it (rsl-rl-lib ``OnPolicyRunner`` via
  ``DistributedOnPolicyRunner``, the sync-free logger, the CSV/TensorBoard writer); ``+tf32``: TF32 matrix
  products; ``+bf16``: rsl-rl's bf16 autocast in the update (``use_mixed_precision``).

Each variant row also holds a profile of its iterations: seconds per iteration of collection, returns, update and
logging (phase boundaries synchronized), and the host synchronizations of one extra iteration found with
``torch.cuda.set_sync_debug_mode`` (source line → count per iteration; warp's own are not seen).

``python benchmarks/ppo_throughput.py --device cuda --num-envs 8192 16384 --json
benchmarks/results/ppo_throughput_h100.json`` (CPU check: ``--device cpu --num-envs 32 --iterations 2``).
"""

from __future__ import annotations

import collections
import contextlib
import gc
import sys
import tempfile
import time
import traceback
import warnings
from pathlib import Path

import torch

from fidelity.task import TaskConfig
from infra import cli
from infra.files import atomic_write_json
from infra.host import machine_info, provenance
from policies.config import PPOConfig
from policies.distributed import DistributedOnPolicyRunner, seed_everything, use_sync_free_logger
from policies.envs import RewardScaledEnv, make_training_env
from policies.logging import CsvTensorboardWriter

ROOT = Path(__file__).resolve().parents[1]  # the checkout (default paths)
VARIANTS = ("rsl", "rsl+tf32", "rsl+bf16")


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


@contextlib.contextmanager
def _tf32(enabled: bool):
    """TF32 matrix products (float32 in and out, 10-bit mantissa inside) while the block runs."""
    before = torch.get_float32_matmul_precision()
    if enabled:
        torch.set_float32_matmul_precision("high")
    try:
        yield
    finally:
        torch.set_float32_matmul_precision(before)


def _runner(env, ppo: PPOConfig, log_dir: str, seed: int) -> DistributedOnPolicyRunner:
    """The runner as policies.train builds it."""
    seed_everything(seed)
    CsvTensorboardWriter.default_extra = {"stage": 0, "env_steps_per_iteration": ppo.num_steps_per_env * env.num_envs}
    runner = DistributedOnPolicyRunner(RewardScaledEnv(env, ppo.reward_scale), ppo.train_cfg(), log_dir=log_dir,
                                       device=str(env.device))
    use_sync_free_logger(runner)
    return runner


def measure_env(env, runner, seconds: float, min_steps: int) -> dict:
    """Control steps per second of the environment with the actor's sampled actions in the loop."""
    dev = env.device
    actor = runner.alg.actor
    env.episode_length_buf = torch.randint_like(env.episode_length_buf, high=int(env.max_episode_length))
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(5):
            obs = env.step(actor(obs, stochastic_output=True))[0]
        _sync(dev)
        n, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds or n < min_steps:
            for _ in range(10):
                obs = env.step(actor(obs, stochastic_output=True))[0]
            n += 10
            _sync(dev)
        dt = time.perf_counter() - t0
    return {"env_control_steps_per_s": env.num_envs * n / dt, "env_steps_timed": n, "env_seconds": dt}


class PhaseTimer:
    """Wraps the runner's phases with synchronized timers: returns, update, logging, the checkpoint and log writer
    that every ``learn`` call opens and closes; collection is the rest of the iteration."""

    def __init__(self, runner, device: torch.device) -> None:
        self.device, self.t = device, collections.defaultdict(float)
        alg, logger = runner.alg, runner.logger
        for obj, name, key in ((alg, "compute_returns", "returns"), (alg, "update", "update"),
                               (logger, "log", "logging"), (runner, "save", "checkpoint"),
                               (logger, "init_logging_writer", "writer"), (logger, "stop_logging_writer", "writer")):
            setattr(obj, name, self._wrap(getattr(obj, name), key))

    def _wrap(self, fn, key):
        def timed(*args, **kwargs):
            _sync(self.device)
            t0 = time.perf_counter()
            out = fn(*args, **kwargs)
            _sync(self.device)
            self.t[key] += time.perf_counter() - t0
            return out
        return timed

    def reset(self) -> None:
        self.t.clear()


def host_syncs(runner, device: torch.device) -> dict:
    """Synchronizing CUDA calls of one learning iteration, by source line (torch's sync debug mode)."""
    if device.type != "cuda":
        return {"note": "CPU run: no device synchronization to find"}
    sites: collections.Counter = collections.Counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            runner.learn(1)
        finally:
            torch.cuda.set_sync_debug_mode("default")
    for w in caught:
        if "synchroniz" in str(w.message):
            f = Path(w.filename)
            parts = f.parts
            short = "/".join(parts[parts.index("site-packages") + 1:]) if "site-packages" in parts else \
                "/".join(parts[-2:])
            sites[f"{short}:{w.lineno}"] += 1
    return {"total_per_iteration": sum(sites.values()), "sites": dict(sites.most_common())}


def measure_variant(env, variant: str, ppo: PPOConfig, env_rate: float, args, log_root: Path) -> dict:
    dev = env.device
    log_dir = tempfile.mkdtemp(prefix=f"{variant}_", dir=log_root)
    with _tf32("tf32" in variant):
        runner = _runner(env, ppo, log_dir, args.seed)
        if "bf16" in variant:
            runner.alg.use_mixed_precision = True
        timer = PhaseTimer(runner, dev)
        runner.learn(args.warmup_iterations, init_at_random_ep_len=True)
        timer.reset()
        _sync(dev)
        t0 = time.perf_counter()
        runner.learn(args.iterations)
        _sync(dev)
        wall = time.perf_counter() - t0
        phases = dict(timer.t)
        syncs = host_syncs(runner, dev)
    steps = args.iterations * ppo.num_steps_per_env * env.num_envs
    rate = steps / wall
    per_it = {k: v / args.iterations for k, v in phases.items()}
    per_it["collection"] = wall / args.iterations - sum(per_it.values())
    row = {"variant": variant, "ppo_env_steps_per_s": rate, "ratio": rate / env_rate,
           "iterations_timed": args.iterations, "seconds_per_iteration": wall / args.iterations,
           "profile_s_per_iteration": per_it, "host_syncs": syncs}
    del runner, timer
    gc.collect()
    if dev.type == "cuda":
        torch.cuda.empty_cache()
    return row


def _top_level_ops(fn) -> int:
    """Torch operators called from Python while ``fn`` runs (each one a kernel launch or more on a GPU)."""
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        fn()
    return sum(1 for e in prof.events() if e.name.startswith("aten::")
               and (e.cpu_parent is None or not e.cpu_parent.name.startswith("aten::")))


def op_counts(env, runner, steps: int = 8) -> dict:
    """Torch operators per environment step, per PPO rollout step (act + step + bookkeeping) and per mini-batch of
    the update — the CPU launch work that a GPU waits for when it outruns it."""
    alg, obs = runner.alg, runner.env.get_observations()

    def env_steps():
        o = obs
        with torch.inference_mode():
            for _ in range(steps):
                o = env.step(alg.actor(o, stochastic_output=True))[0]

    def rollout(n):
        o = runner.env.get_observations()
        with torch.inference_mode():
            for _ in range(n):
                actions = alg.act(o)
                o, rew, done, extras = runner.env.step(actions)
                alg.process_env_step(o, rew, done, extras)
                runner.logger.process_env_step(rew, done, extras)
            alg.compute_returns(o)

    out = {"env_step": _top_level_ops(env_steps) / steps}
    n_roll = runner.cfg["num_steps_per_env"]
    out["ppo_rollout_step"] = _top_level_ops(lambda: rollout(n_roll)) / n_roll
    mbs = alg.num_learning_epochs * alg.num_mini_batches
    alg.train_mode()
    out["rsl_update_per_minibatch"] = _top_level_ops(alg.update) / mbs
    return out


def main(argv: list[str] | None = None) -> None:
    p = cli.ArgumentParser(prog="python benchmarks/ppo_throughput.py", description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda", choices=["cpu", "cuda"])
    p.add_argument("--num-envs", type=cli.positive_int, nargs="+", default=[8192, 16384])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    p.add_argument("--iterations", type=cli.positive_int, default=8, help="timed PPO iterations per variant")
    p.add_argument("--warmup-iterations", type=cli.nonnegative_int, default=2)
    p.add_argument("--env-seconds", type=cli.positive_float, default=3.0, help="timing of the environment alone")
    p.add_argument("--seed", type=cli.nonnegative_int, default=0)
    p.add_argument("--op-counts", action="store_true",
                   help="also count the torch operators per env step, rollout step and update mini-batch")
    p.add_argument("--label", default="", help="free text stored in the result (e.g. which code was measured)")
    p.add_argument("--json", type=Path, default=None, help="result file; none: out/ppo_throughput_<device>.json")
    args = p.parse_args(argv)
    out = args.json or ROOT / "out" / f"ppo_throughput_{args.device}.json"
    with cli.refusing():
        if len(set(args.variants)) != len(args.variants):
            raise cli.CliError(f"--variants repeats a value: {' '.join(args.variants)}")
        cli.refuse_missing_cuda(args.device)
        cli.refuse_unwritable_file(out, "--json")
    out.parent.mkdir(parents=True, exist_ok=True)
    ppo = PPOConfig()
    result = {"benchmark": "ppo_throughput", "label": args.label, **provenance(args.device),
              "gpu": machine_info(args.device)["gpu"], "torch": torch.__version__,
              "ppo": {"num_steps_per_env": ppo.num_steps_per_env, "num_learning_epochs": ppo.num_learning_epochs,
                      "num_mini_batches": ppo.num_mini_batches, "hidden_dims": ppo.hidden_dims,
                      "schedule": ppo.schedule},
              "task": {"reward": "r1r2+r3", "stage": 0, "nominal_scene": True}, "rows": []}
    log_root = Path(tempfile.mkdtemp(prefix="ppo_throughput_"))
    for n in args.num_envs:
        t_build = time.perf_counter()
        task = TaskConfig(reward="r1r2+r3", stage=0)
        env = make_training_env(n, args.device, task, args.seed)
        build_s = time.perf_counter() - t_build
        probe = _runner(env, ppo, tempfile.mkdtemp(prefix="probe_", dir=log_root), args.seed)
        env_row = measure_env(env, probe, args.env_seconds, min_steps=20)
        row = {"num_envs": n, "env_build_s": build_s, **env_row, "variants": []}
        if args.op_counts:
            row["torch_ops"] = op_counts(env, probe)
            print(f"  torch operators: {row['torch_ops']}", flush=True)
        del probe
        result["rows"].append(row)
        print(f"{n} envs: environment alone {env_row['env_control_steps_per_s']:,.0f} control steps/s", flush=True)
        for v in args.variants:
            try:
                vr = measure_variant(env, v, ppo, env_row["env_control_steps_per_s"], args, log_root)
            except Exception as exc:  # keep the other variants' numbers; say what broke
                traceback.print_exc()
                vr = {"variant": v, "error": f"{type(exc).__name__}: {exc}"}
            vr = {"num_envs": n, "env_control_steps_per_s": env_row["env_control_steps_per_s"], **vr}
            row["variants"].append(vr)
            if "error" not in vr:
                prof = vr["profile_s_per_iteration"]
                print(f"  {v:10s} {vr['ppo_env_steps_per_s']:12,.0f} env steps/s  ratio {vr['ratio']:.3f}  "
                      f"({', '.join(f'{k} {1e3 * s:.1f} ms' for k, s in prof.items())}; "
                      f"host syncs/it {vr['host_syncs'].get('total_per_iteration', '-')})", flush=True)
            atomic_write_json(out, result)  # partial results survive a later failure
        row["nan_resets"] = env.nan_resets
        del env
        gc.collect()
        if args.device == "cuda":
            torch.cuda.empty_cache()
    atomic_write_json(out, result)
    print(f"wrote {out}")


if __name__ == "__main__":
    sys.exit(cli.run_main(main))
