"""Data-parallel PPO over several processes (one mujoco-warp env batch per GPU, or per CPU process with gloo).

Launch with ``torchrun --nproc-per-node N -m policies.train ...`` or ``python -m policies.train --gpus N ...``.
rsl-rl-lib's distributed mode all-reduces gradients (and the adaptive learning rate) so every rank keeps identical
weights; rank 0 logs and writes checkpoints; each rank seeds its environments with ``seed + rank``.
rsl-rl itself only supports NCCL on ``cuda:LOCAL_RANK``; :class:`DistributedOnPolicyRunner` adds the gloo backend
for CPU processes (used by the tests and CPU-only machines).
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import sys

import numpy as np
import torch
from rsl_rl.runners import OnPolicyRunner

from infra.files import atomic_output
from policies.checkpoint import state_digest

# NVLink multicast stays off on the shared GPU hosts (see the device notes)
MULTICAST_OFF = {"NCCL_NVLS_ENABLE": "0", "TORCH_SYMM_MEM_DISABLE_MULTICAST": "1", "NVSHMEM_DISABLE_NVLS": "1"}


def seed_everything(seed: int) -> None:
    """Seed torch (CPU and CUDA), numpy and ``random`` for this process.

    rsl-rl-lib does not seed anything itself: without this the initial weights, the PPO action noise, the
    minibatch shuffling and the random episode-length start differ between runs of the same ``--seed``. The envs
    have their own
    generator (``LogLoadingEnv.generator``).
    """
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)  # also seeds every CUDA device


def world() -> tuple[int, int, int]:
    """(world_size, global rank, local rank) from the torchrun environment."""
    return int(os.getenv("WORLD_SIZE", "1")), int(os.getenv("RANK", "0")), int(os.getenv("LOCAL_RANK", "0"))


def rank_device(device: str) -> str:
    """``cuda`` → ``cuda:LOCAL_RANK`` under torchrun; ``cpu`` unchanged."""
    size, _, local = world()
    if device == "cuda" and size > 1:
        return f"cuda:{local}"
    return device


class DistributedOnPolicyRunner(OnPolicyRunner):
    """OnPolicyRunner whose process group uses NCCL on GPUs and gloo on CPUs.

    rsl-rl prints the resolved observation sets and the actor/critic architecture every time a runner is built; a
    transfer run builds four (evaluation before, fine-tuning, evaluation after, the low-fi path of the report), so
    the printout appears the first time a configuration is built in a process and is silenced after that. The
    command-line entry points turn these prints off altogether unless ``--verbose`` (:mod:`infra.quiet`).
    """

    _printed_configs: set[str] = set()  # model configurations whose architecture this process has printed

    def __init__(self, env, train_cfg: dict, log_dir: str | None = None, device: str = "cpu") -> None:
        key = json.dumps({k: train_cfg.get(k) for k in ("obs_groups", "actor", "critic")}, sort_keys=True,
                         default=str)
        quiet = key in DistributedOnPolicyRunner._printed_configs
        DistributedOnPolicyRunner._printed_configs.add(key)
        with contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext():
            super().__init__(env, train_cfg, log_dir=log_dir, device=device)

    def _configure_multi_gpu(self) -> None:
        size, rank, local = world()
        self.gpu_world_size, self.is_distributed = size, size > 1
        self.gpu_global_rank, self.gpu_local_rank = (rank, local) if size > 1 else (0, 0)
        if not self.is_distributed:
            self.cfg["multi_gpu"] = None
            return
        self.cfg["multi_gpu"] = {"global_rank": rank, "local_rank": local, "world_size": size}
        cuda = str(self.device).startswith("cuda")
        if cuda and str(self.device) != f"cuda:{local}":
            raise ValueError(f"device {self.device} does not match local rank {local} (expected cuda:{local})")
        for k, v in MULTICAST_OFF.items():
            os.environ.setdefault(k, v)
        if not torch.distributed.is_initialized():
            torch.distributed.init_process_group(backend="nccl" if cuda else "gloo", rank=rank, world_size=size)
        if cuda:
            torch.cuda.set_device(local)


    def load(self, path: str, load_cfg: dict | None = None, strict: bool = True,
             map_location: str | None = None) -> dict:
        """rsl-rl's ``load`` with ``torch.load(..., weights_only=True)`` (it uses ``weights_only=False``)."""
        loaded = torch.load(path, weights_only=True, map_location=map_location)
        if self.alg.load(loaded, load_cfg, strict):
            self.current_learning_iteration = loaded["iter"]
        return loaded.get("infos")

    def save(self, path: str, infos: dict | None = None) -> None:
        """rsl-rl's ``save`` (also used for its ``model_N.pt`` inside ``learn``), written atomically: a run killed
        mid-write keeps the previous file."""
        with atomic_output(path) as tmp:
            super().save(str(tmp), infos)


def barrier() -> None:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.barrier()


def params_digest(module: torch.nn.Module) -> str:
    """SHA-256 of a module's parameters (to check that ranks hold identical weights)."""
    return state_digest(module.state_dict())


def launch(gpus: int, argv: list[str]) -> int:
    """Re-run ``policies.train`` under torchrun with ``gpus`` processes (``--gpus`` removed from argv)."""
    from torch.distributed import run as torchrun

    for k, v in MULTICAST_OFF.items():
        os.environ.setdefault(k, v)
    args = [f"--nproc-per-node={gpus}", "--standalone", "-m", "policies.train", *argv]
    torchrun.main(args)
    return 0


if __name__ == "__main__":
    sys.exit(launch(int(sys.argv[1]), sys.argv[2:]))


class SyncFreeLogger:
    """Mixin for rsl-rl's ``Logger``: per-step episode bookkeeping without a GPU→CPU sync.

    rsl-rl's ``process_env_step`` calls ``nonzero()`` and ``.cpu()`` every environment step, which stalls the GPU
    pipeline (docs/design.md, training). Here finished-episode returns and lengths are summed on the device and
    moved to the CPU once per
    iteration; ``Train/mean_reward`` is then the mean over the episodes finished in the last iterations (deque of
    per-iteration means) instead of over the last 100 episodes.
    """

    def process_env_step(self, rewards, dones, extras, intrinsic_rewards=None) -> None:
        if self.writer is None:
            return
        if "episode" in extras:
            self.ep_extras.append(extras["episode"])
        elif "log" in extras:
            self.ep_extras.append(extras["log"])
        if not hasattr(self, "_done_sums"):
            self._done_sums = torch.zeros(3, device=self.device)
        self.cur_reward_sum += rewards if intrinsic_rewards is None else rewards + intrinsic_rewards
        self.cur_episode_length += 1
        d = (dones > 0).float()
        self._done_sums += torch.stack([(self.cur_reward_sum * d).sum(), (self.cur_episode_length * d).sum(), d.sum()])
        keep = 1.0 - d
        self.cur_reward_sum *= keep
        self.cur_episode_length *= keep

    def log(self, *args, **kwargs):
        if self.writer is not None and hasattr(self, "_done_sums"):
            ret, length, n = self._done_sums.tolist()
            if n > 0:
                self.rewbuffer.append(ret / n)
                self.lenbuffer.append(length / n)
            del self._done_sums  # recreated inside the next rollout (an inference-mode tensor)
        return super().log(*args, **kwargs)


def freeze_actor_normalizer(runner) -> None:
    """Stop the actor's running observation statistics from adapting (for fine-tuning a trained actor).

    Observations that hardly vary on a clone's training path change scale a lot when the statistics adapt to the
    noisy first rollouts of PPO, which undoes the clone (docs/design.md, training). The critic's normalizer keeps
    adapting.
    """
    norm = runner.alg.actor.obs_normalizer
    if hasattr(norm, "until"):
        norm.until = int(norm.count)


def set_action_std(runner, std: float) -> None:
    """Set the actor's Gaussian action std (normalized action units) of a loaded runner, e.g. a clone's or a
    warm start's exploration noise before PPO."""
    with torch.no_grad():
        runner.alg.actor.distribution.std_param.fill_(std)


def set_actor_trainable(runner, trainable: bool) -> None:
    """Freeze (critic-only warm-up iterations) or unfreeze the actor's weights, action std included."""
    for prm in runner.alg.actor.parameters():
        prm.requires_grad_(trainable)


def use_sync_free_logger(runner: OnPolicyRunner) -> None:
    """Switch a runner's logger to :class:`SyncFreeLogger` bookkeeping (RND's intrinsic buffers not supported)."""
    if runner.cfg["algorithm"].get("rnd_cfg"):
        return
    base = type(runner.logger)
    runner.logger.__class__ = type("SyncFree" + base.__name__, (SyncFreeLogger, base), {})
