"""Data-parallel PPO over several processes (one mujoco-warp env batch per GPU, or per CPU process with gloo).

Launch with ``torchrun --nproc-per-node N -m policies.train ...`` or ``python -m policies.train --gpus N ...``.
rsl-rl-lib's distributed mode all-reduces gradients (and the adaptive learning rate) so every rank keeps identical
weights; rank 0 logs and writes checkpoints; each rank seeds its environments with ``seed + rank``.
rsl-rl itself only supports NCCL on ``cuda:LOCAL_RANK``; :class:`DistributedOnPolicyRunner` adds the gloo backend
for CPU processes (used by the tests and CPU-only machines).
"""

from __future__ import annotations

import hashlib
import os
import sys

import torch
from rsl_rl.runners import OnPolicyRunner

# NVLink multicast stays off on the shared GPU hosts (see the device notes)
MULTICAST_OFF = {"NCCL_NVLS_ENABLE": "0", "TORCH_SYMM_MEM_DISABLE_MULTICAST": "1", "NVSHMEM_DISABLE_NVLS": "1"}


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
    """OnPolicyRunner whose process group uses NCCL on GPUs and gloo on CPUs."""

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


def barrier() -> None:
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        torch.distributed.barrier()


def params_digest(module: torch.nn.Module) -> str:
    """SHA-256 of a module's parameters (to check that ranks hold identical weights)."""
    h = hashlib.sha256()
    for p in module.state_dict().values():
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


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
